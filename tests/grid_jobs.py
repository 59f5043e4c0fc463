"""Toy grid jobs for tests/test_grid.py and tests/test_ray_backend.py.

They live in a module of their own, not in a test file, so that worker processes and Ray
workers import them by name. Each call appends a line to a log file, so a test counts the
calls that really ran, whichever process ran them.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any


def _log(log: str, line: str) -> None:
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(line + "\n")


def calls(log: Path) -> list[str]:
    """The calls logged so far, one line each."""
    return log.read_text(encoding="utf-8").splitlines() if log.exists() else []


def square(x: int, log: str) -> dict[str, Any]:
    """A job that always works."""
    _log(log, f"square {x}")
    return {"x": x, "square": x * x}


def flaky(x: int, log: str) -> dict[str, Any]:
    """A job that raises on its first call and works on the next ones."""
    first = f"flaky {x}" not in calls(Path(log))
    _log(log, f"flaky {x}")
    if first:
        raise RuntimeError(f"transient failure of job {x}")
    return {"x": x}


def dies_once(x: int, log: str) -> dict[str, Any]:
    """A job whose first call kills its worker process, as a dying node would."""
    first = f"dies {x}" not in calls(Path(log))
    _log(log, f"dies {x}")
    if first:
        os._exit(1)
    return {"x": x}


def broken(x: int, log: str) -> dict[str, Any]:
    """A job that always raises."""
    _log(log, f"broken {x}")
    raise ValueError(f"job {x} always fails")
