"""Toy grid jobs for tests/test_grid.py, tests/test_ray_backend.py and tests/test_ray_cluster.py.

They live in a module of their own, not in a test file, so that worker processes import them
by name (the Ray tests ship the module by value). Each call appends a line to a log file, so
a test counts the calls that really ran, whichever process or node ran them: every node of
the tests' clusters is this machine, so the log is the tests' oracle, never the grid's way of
passing anything. Each job's last argument is ``root``, the run directory as it sees it.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path
from typing import Any


def _log(log: str, line: str) -> None:
    with open(log, "a", encoding="utf-8") as fh:
        fh.write(line + "\n")


def calls(log: Path) -> list[str]:
    """The calls logged so far, one line each."""
    return log.read_text(encoding="utf-8").splitlines() if log.exists() else []


def files(root: Path) -> dict[str, bytes]:
    """Every file of a run directory, its job records aside, with its bytes."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.parent != root / "jobs"
    }


def records(root: Path) -> list[tuple[str, Any, Any]]:
    """A run directory's job records: name, spec and result (not the backend nor the time)."""
    found = [json.loads(p.read_text()) for p in sorted((root / "jobs").iterdir())]
    return [(r["job"], r["spec"], r["result"]) for r in found]


def square(x: int, log: str, root: str) -> dict[str, Any]:
    """A job that always works."""
    _log(log, f"square {x}")
    return {"x": x, "square": x * x}


def flaky(x: int, log: str, root: str) -> dict[str, Any]:
    """A job that raises on its first call and works on the next ones."""
    first = f"flaky {x}" not in calls(Path(log))
    _log(log, f"flaky {x}")
    if first:
        raise RuntimeError(f"transient failure of job {x}")
    return {"x": x}


def dies_once(x: int, log: str, root: str) -> dict[str, Any]:
    """A job whose first call kills its worker process, as a dying node would."""
    first = f"dies {x}" not in calls(Path(log))
    _log(log, f"dies {x}")
    if first:
        os._exit(1)
    return {"x": x}


def broken(x: int, log: str, root: str) -> dict[str, Any]:
    """A job that always raises."""
    _log(log, f"broken {x}")
    raise ValueError(f"job {x} always fails")


def writes(x: int, log: str, root: str) -> dict[str, Any]:
    """A job with an output: ``out/<x>/`` gets two files; logs the root it was given."""
    _log(log, f"writes {x} {root}")
    out = Path(root) / "out" / str(x)
    (out / "sub").mkdir(parents=True, exist_ok=True)
    (out / "square.txt").write_text(f"{x * x}\n")
    # 200 kB: more than Ray returns inline, so it goes through the object store proper.
    (out / "sub" / "bytes.bin").write_bytes(bytes((x + i) % 256 for i in range(256)) * 800)
    return {"x": x}


def reads(x: int, log: str, root: str) -> dict[str, Any]:
    """A job with an input: reads ``out/<x>/square.txt`` (made by :func:`writes`)."""
    _log(log, f"reads {x} {root}")
    return {"x": x, "read": int((Path(root) / "out" / str(x) / "square.txt").read_text())}


def _node() -> str:
    """The Ray node this call runs on, or "local" outside Ray."""
    ray = sys.modules.get("ray")
    if ray is None or not ray.is_initialized():
        return "local"
    return str(ray.get_runtime_context().get_node_id())


def slow(x: int, seconds: float, log: str, root: str) -> dict[str, Any]:
    """A job that takes `seconds` and writes ``out/<x>/square.txt``; logs its node when it
    starts and when it ends, and where it imported the project's compiled kernel from."""
    import rocket_env._kernel

    _log(log, f"start {x} {_node()} {rocket_env._kernel.__file__}")
    time.sleep(seconds)
    out = Path(root) / "out" / str(x)
    out.mkdir(parents=True, exist_ok=True)
    (out / "square.txt").write_text(f"{x * x}\n")
    _log(log, f"end {x} {_node()}")
    return {"x": x, "square": x * x}
