"""Helpers for tests that run `glovedrv` commands."""

from __future__ import annotations

import subprocess
import sys


def quick_run_argv(sink: str = "none", frames: int = 3) -> list[str]:
    """`glovedrv run` on the synthetic camera, ground-truth pipeline, a few frames, nothing slow."""
    return ["run", "--source", "synthetic:open_to_fist", "--pipeline", "truth", "--frames", str(frames),
            "--no-realtime", "--render-in-process", "--sink", sink, "--no-control", "--warm-up", "0",
            "--stats-interval", "0"]


def run_cli(argv: list[str], timeout_s: float = 120) -> subprocess.CompletedProcess[str]:
    """``python -m glovedrv ARGV`` in a subprocess (this environment), output captured."""
    return subprocess.run([sys.executable, "-m", "glovedrv", *argv], capture_output=True, text=True,
                          timeout=timeout_s)
