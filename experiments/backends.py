"""The grid's backends by name, and the local one (:mod:`experiments.grid` is their interface).

- :class:`LocalBackend` (the default): plain processes on this machine
  (:class:`concurrent.futures.ProcessPoolExecutor`), no Ray needed. Its jobs see the run
  directory itself and write their files in place.
- :class:`experiments.ray_backend.RayBackend`: Ray tasks on a local Ray instance or a
  cluster (the ``ray`` extra), imported only when :func:`make_backend` makes it.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from experiments.grid import (
    MAX_RETRIES,
    RETRIES,
    Attempts,
    Backend,
    Done,
    Job,
    JobFailure,
    Retry,
    describe_error,
)
from rocket_env.fields import check_choice, check_int

__all__ = ["BACKENDS", "LocalBackend", "make_backend"]

BACKENDS = ("local", "ray")


class LocalBackend:
    """Jobs in processes on this machine, ``workers`` at a time.

    Jobs run in rounds: every pending job is submitted to a fresh
    :class:`~concurrent.futures.ProcessPoolExecutor`; the ones that raised, or were lost
    with a worker process that died (``BrokenProcessPool``), go to the next round, at most
    `retries` times. With ``workers <= 1`` the jobs run one after another in this process.

    Parameters
    ----------
    workers : int, optional
        Processes at a time. Default 2, the cores of the machines this project targets.
    retries : int, optional
        Attempts after the first. Default :data:`experiments.grid.RETRIES`.
    """

    name = "local"

    def __init__(self, workers: int = 2, retries: int = RETRIES):
        check_int("retries", retries, 0, MAX_RETRIES)
        self.workers = workers
        self.retries = retries
        self.retried: list[Retry] = []

    def execute(self, jobs: Sequence[Job], root: Path, done: Done) -> list[JobFailure]:
        """Run `jobs`; see :meth:`experiments.grid.Backend.execute`."""
        attempts = Attempts(jobs, self.retries, self.retried)
        pending = list(range(len(jobs)))
        while pending:
            errors = self._round(jobs, pending, str(root), done)
            pending = [i for i, error in errors.items() if attempts.failed(i, error)]
        return attempts.final()

    def close(self) -> None:
        """Nothing to release: each round's processes end with the round."""

    def _round(
        self, jobs: Sequence[Job], indices: Sequence[int], root: str, done: Done
    ) -> dict[int, str]:
        errors: dict[int, str] = {}
        if self.workers <= 1:
            for i in indices:
                try:
                    result = jobs[i].fn(*jobs[i].args, root)
                except Exception as exc:
                    errors[i] = describe_error(exc)
                else:
                    done(i, result, None)
            return errors
        with ProcessPoolExecutor(max_workers=min(self.workers, len(indices))) as pool:
            futures = {pool.submit(jobs[i].fn, *jobs[i].args, root): i for i in indices}
            for future in as_completed(futures):
                i = futures[future]
                try:
                    result = future.result()
                except Exception as exc:  # the job's own error, or BrokenProcessPool
                    errors[i] = describe_error(exc)
                else:
                    done(i, result, None)
        return dict(sorted(errors.items()))  # retried in job order, whatever order they failed


def make_backend(
    name: str,
    workers: int = 2,
    address: str | None = None,
    retries: int = RETRIES,
    storage: str | None = None,
) -> Backend:
    """The backend called `name` (one of :data:`BACKENDS`).

    Parameters
    ----------
    name : {"local", "ray"}
        ``"ray"`` needs the ``ray`` extra.
    workers : int, optional
        Local processes, or the CPUs of the local Ray instance started when `address` is
        None. Default 2.
    address : str, optional
        Ray only: the cluster to connect to (``"auto"``, ``"HEAD:6379"``); default a new
        local Ray instance.
    retries : int, optional
        Attempts after a job's first. Default :data:`experiments.grid.RETRIES`.
    storage : str, optional
        Ray only: where the jobs' files travel, a local path or a ``pyarrow.fs`` URI
        (:class:`experiments.ray_backend.RayBackend`); default Ray's object store.

    Raises
    ------
    ValueError
        If `name` is not a backend, or `address` or `storage` is given for the local one.
    gymnasium.error.DependencyNotInstalled
        If `name` is ``"ray"`` and Ray is not installed, with the command that installs it.
    """
    check_choice("backend", name, BACKENDS)
    if name == "local":
        for option, value in (("address", address), ("storage", storage)):
            if value is not None:
                raise ValueError(f"{option}={value!r} is for the ray backend, not the local one")
        return LocalBackend(workers, retries)
    from experiments.ray_backend import RayBackend

    return RayBackend(address=address, workers=workers, retries=retries, storage=storage)
