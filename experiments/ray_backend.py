"""The Ray backend of the benchmark's grid (:mod:`experiments.grid`): each job a Ray task.

``rocket-attitude benchmark --backend ray [--address ADDR]`` runs the training and the
evaluation jobs as Ray tasks of one CPU each, on a new local Ray instance or on the cluster
at ``ADDR`` (see ``docs/scaling.md``). Ray is the optional ``ray`` extra and is imported only
here, when the backend is made.

Why tasks and not Ray Tune: the grid is fixed in advance (no search, no early stopping), each
job is one function call, and its result file is the checkpoint a rerun needs. Tasks give
exactly that, and Ray's own retries of a task (``max_retries`` with ``retry_exceptions=True``)
cover both a job that raises and a worker or node that dies.

Every node must import this package (the same version) and see the benchmark's output
directory at the same path (a shared file system): the training jobs write their runs there
and the evaluation jobs read the models back.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any

from experiments.grid import MAX_RETRIES, RETRIES, Job, JobFailure, describe_error
from rocket_env.fields import check_int

__all__ = ["RayBackend", "import_ray"]

INSTALL = 'pip install -e ".[ray]"'
# Ray resolves a local instance's "127.0.0.1" to the machine's network address and listens on
# every interface; with this variable 0 (read when ray is imported) a local instance stays on
# the loopback interface. Set only for a local instance, and only if the user has not.
_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def import_ray() -> Any:
    """Import and return the ``ray`` module.

    Raises
    ------
    gymnasium.error.DependencyNotInstalled
        If Ray is not installed, with the command that installs the ``ray`` extra.
    """
    try:
        import ray
    except ImportError as exc:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            f"the ray backend needs Ray, which is not installed: run `{INSTALL}` "
            '(or `pip install "ray>=2.9"`)'
        ) from exc
    return ray


def _call(fn: Callable[..., dict[str, Any]], args: tuple[Any, ...]) -> dict[str, Any]:
    """The body of every Ray task: one job."""
    return fn(*args)


class RayBackend:
    """Jobs as Ray tasks, one CPU each.

    Parameters
    ----------
    address : str, optional
        The Ray cluster to connect to, as :func:`ray.init` takes it: ``"auto"`` for the
        cluster this machine is a node of (``ray start --head`` or ``ray start --address``),
        or the head's ``"HOST:6379"``. Default None: start a new local instance with
        `workers` CPUs, on the loopback interface, for this run only.
    workers : int, optional
        CPUs of the local instance (ignored with `address`: the cluster has its own).
    retries : int, optional
        Ray's ``max_retries`` of each task, for exceptions and for dead workers or nodes
        alike. Default :data:`experiments.grid.RETRIES`.

    Raises
    ------
    gymnasium.error.DependencyNotInstalled
        If Ray is not installed.

    Notes
    -----
    If Ray is already initialised in this process (``ray.init`` called by the caller) the
    backend uses that instance and leaves it running; otherwise the first :meth:`execute`
    connects (or starts the local instance) and :meth:`close` shuts that down.
    """

    name = "ray"

    def __init__(self, address: str | None = None, workers: int = 2, retries: int = RETRIES):
        check_int("retries", retries, 0, MAX_RETRIES)
        if address is None:
            os.environ.setdefault(_LOOPBACK_ENV, "0")
        self.ray = import_ray()
        self.address = address
        self.workers = workers
        self.retries = retries
        self._started = False

    def _connect(self) -> None:
        if self.ray.is_initialized():
            return  # the caller's instance, or ours from an earlier execute
        if self.address is None:
            self.ray.init(address="local", num_cpus=max(1, self.workers), include_dashboard=False)
        else:
            self.ray.init(address=self.address)
        self._started = True

    def close(self) -> None:
        """Shut down the connection (and the local instance) this backend started, if any."""
        if self._started:
            self.ray.shutdown()
            self._started = False

    def execute(
        self, jobs: Sequence[Job], done: Callable[[int, dict[str, Any]], None]
    ) -> list[JobFailure]:
        """Run `jobs` as Ray tasks; see :meth:`experiments.grid.Backend.execute`."""
        ray = self.ray
        self._connect()
        task = ray.remote(num_cpus=1, max_retries=self.retries, retry_exceptions=True)(_call)
        index = {task.remote(job.fn, job.args): i for i, job in enumerate(jobs)}
        failures: dict[int, JobFailure] = {}
        pending = list(index)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            for ref in ready:
                i = index[ref]
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayError as exc:
                    # A RayTaskError wraps the job's own exception as its cause.
                    cause = getattr(exc, "cause", None)
                    error = describe_error(cause if isinstance(cause, Exception) else exc)
                    failures[i] = JobFailure(jobs[i].name, self.retries + 1, error)
                else:
                    done(i, result)
        return [failures[i] for i in sorted(failures)]
