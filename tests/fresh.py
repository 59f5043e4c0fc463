"""Run code in a fresh Python process with this checkout first on the path (seeding tests)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def fresh_python(code: str) -> list[str]:
    """The lines that ``code`` prints in a new interpreter, run from the repository root."""
    child_env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *sys.path])}
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
        env=child_env,
    ).stdout.splitlines()
