"""Run a few lines of Python in a fresh interpreter: what a new process loads and does, apart from the tests'."""

from __future__ import annotations

import subprocess
import sys


def run_python(code: str, env: dict[str, str] | None = None, timeout: float = 120.0) -> list[str]:
    """Run ``code`` with ``python -c`` (inheriting the environment unless ``env`` is given); return its stdout lines.

    The run must exit with status 0; its stderr is the assertion's message otherwise.
    """
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=env)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.strip().splitlines()
