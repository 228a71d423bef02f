#!/usr/bin/env python3
"""Development shortcut for ``python -m glovedrv.bench.generalise`` (the benchmark ships in the package)."""

import runpy

runpy.run_module("glovedrv.bench.generalise", run_name="__main__", alter_sys=True)
