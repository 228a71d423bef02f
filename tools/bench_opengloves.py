#!/usr/bin/env python3
"""Development shortcut for ``python -m glovedrv.bench.opengloves`` (the benchmark ships in the package)."""

import runpy

runpy.run_module("glovedrv.bench.opengloves", run_name="__main__", alter_sys=True)
