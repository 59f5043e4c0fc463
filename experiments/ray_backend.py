"""The Ray backend of the benchmark's grid (:mod:`experiments.grid`): each job a Ray task.

``rocket-attitude benchmark --backend ray [--address ADDR] [--ray-storage URI]`` runs the
training and the evaluation jobs as Ray tasks of one CPU each, on a new local Ray instance or
on the cluster at ``ADDR`` (see ``docs/scaling.md``). Ray is the optional ``ray`` extra and is
imported only here, when the backend is made.

Why tasks and not Ray Tune: the grid is fixed in advance (no search, no early stopping), each
job is one function call, and its result file is the checkpoint a rerun needs.

No shared file system is needed. Each task runs its job in a fresh folder on its node, with
the job's input files (a model to fly) and its output directory's current content (a
training run to resume) put there first, and sends the output directory's new content back;
the driver writes it into its own run directory (:func:`experiments.grid.install_output`).
The files travel through Ray's object store, or, with `storage`, through a file system that
``pyarrow.fs.FileSystem.from_uri`` opens (``s3://bucket/prefix``, ``gs://...``, or a local
path, which on a cluster must be the same shared folder on every node).

The backend retries failed attempts itself (the tasks have ``max_retries=0``): a job that
raised, a worker process that died, a node that died or whose results were lost with it are
all failures of one attempt, run again on any node with a free CPU, so each retry is counted
and named (:attr:`RayBackend.retried`).

On a cluster the project's own packages (``rocket_env`` with its compiled ``_kernel``,
``baselines``, ``agents``, ``experiments``) reach the nodes through Ray's ``runtime_env``
(``py_modules``, :func:`project_runtime_env`); their dependencies (numpy, gymnasium,
stable-baselines3, torch, ...) must be installed on every node.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

from experiments.grid import (
    MAX_RETRIES,
    RETRIES,
    Attempts,
    Done,
    Files,
    Job,
    JobFailure,
    Retry,
    describe_error,
    read_tree,
    write_tree,
)
from rocket_env.fields import check_int

__all__ = ["RayBackend", "import_ray", "local_cluster", "project_runtime_env"]

INSTALL = 'pip install -e ".[ray]"'
# Ray resolves a local instance's "127.0.0.1" to the machine's network address and listens on
# every interface; with this variable 0 (read when ray is imported) a local instance stays on
# the loopback interface. Set only for a local instance, and only if the user has not.
_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
LOOPBACK = "127.0.0.1"
PACKAGES = ("rocket_env", "baselines", "agents", "experiments")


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


def project_runtime_env() -> dict[str, Any]:
    """Ray's ``runtime_env`` that ships this project's packages to every node.

    ``py_modules`` holds the folders of :data:`PACKAGES`, as this process imports them (the
    source tree of an editable install, or site-packages); Ray zips each, caches it on each
    node and puts it first on the workers' ``sys.path``. ``rocket_env``'s folder holds its
    compiled ``_kernel`` extension, so it ships too: the nodes must run the same Python
    version on the same platform (Ray requires the same Python version anyway).

    Raises
    ------
    RuntimeError
        If a package is not importable here, or ``rocket_env._kernel`` is not built inside
        the ``rocket_env`` folder (``pip install -e .`` builds it there).
    """
    folders = []
    for name in PACKAGES:
        spec = importlib.util.find_spec(name)  # finds the folder without importing it
        if spec is None or not spec.submodule_search_locations:
            raise RuntimeError(f"package {name} is not importable: run `{INSTALL}`")
        folders.append(str(Path(next(iter(spec.submodule_search_locations))).resolve()))
    kernel = importlib.util.find_spec("rocket_env._kernel")
    if kernel is None or kernel.origin is None or Path(kernel.origin).parent != Path(folders[0]):
        raise RuntimeError(
            f"rocket_env/_kernel is not built in {folders[0]}, so it cannot ship to the nodes: "
            "run `pip install -e .` in the repository"
        )
    return {"py_modules": folders, "excludes": ["__pycache__/", "*.pyc"]}


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class _ObjectStore:
    """Files through Ray's object store: the inputs put once by the driver, the output in the
    task's return value (owned by the driver, so it outlives the worker that made it)."""

    def put_inputs(self, ray: Any, files: Files) -> dict[str, Any]:
        return {rel: ray.put(data) for rel, data in files.items()}

    def get_inputs(self, ray: Any, handles: Mapping[str, Any]) -> dict[str, bytes]:
        return dict(zip(handles, ray.get(list(handles.values())), strict=True))

    def put_output(self, files: Files) -> Any:
        return dict(files)

    def get_output(self, payload: Any) -> dict[str, bytes]:
        return dict(payload)


class _Storage:
    """Files through a ``pyarrow.fs`` file system, at ``<uri>/<path in the run directory>``;
    what travels in Ray is each file's SHA-256, checked on reading (a file that another
    attempt overwrote is an error of this one, not a silent mixture)."""

    def __init__(self, uri: str):
        self.uri = uri

    def _open(self) -> tuple[Any, str]:
        from pyarrow import fs

        filesystem, base = fs.FileSystem.from_uri(self.uri)
        return filesystem, base.rstrip("/")

    def put(self, files: Files) -> dict[str, str]:
        filesystem, base = self._open()
        for rel, data in files.items():
            path = f"{base}/{rel}"
            filesystem.create_dir(path.rsplit("/", 1)[0], recursive=True)
            with filesystem.open_output_stream(path) as fh:
                fh.write(data)
        return {rel: _sha256(data) for rel, data in files.items()}

    def get(self, digests: Mapping[str, str]) -> dict[str, bytes]:
        filesystem, base = self._open()
        files = {}
        for rel, digest in digests.items():
            with filesystem.open_input_stream(f"{base}/{rel}") as fh:
                data = fh.read()
            if _sha256(data) != digest:
                raise RuntimeError(f"{self.uri}/{rel} is not the file its job wrote")
            files[rel] = data
        return files

    def put_inputs(self, ray: Any, files: Files) -> dict[str, str]:
        return self.put(files)

    def get_inputs(self, ray: Any, handles: Mapping[str, str]) -> dict[str, bytes]:
        return self.get(handles)

    def put_output(self, files: Files) -> dict[str, str]:
        return self.put(files)

    def get_output(self, payload: Mapping[str, str]) -> dict[str, bytes]:
        return self.get(payload)


def _task(
    fn: Any,
    args: tuple[Any, ...],
    carrier: _ObjectStore | _Storage,
    inputs: Mapping[str, Any],
    output: str | None,
) -> tuple[dict[str, Any], Any]:
    """The body of every Ray task: one job in a fresh folder of its node, with its files."""
    import ray

    files = carrier.get_inputs(ray, inputs)
    with tempfile.TemporaryDirectory(prefix="rocket-attitude-job-") as tmp:
        write_tree(Path(tmp), files)
        result = fn(*args, tmp)
        return result, carrier.put_output(read_tree(Path(tmp), output) if output else {})


def _check_storage(storage: str) -> str:
    """`storage` as a URI the nodes can open: a local path made absolute, or the URI as given.

    Raises
    ------
    ValueError
        If ``pyarrow.fs`` cannot open it, naming it.
    gymnasium.error.DependencyNotInstalled
        If pyarrow is not installed.
    """
    try:
        from pyarrow import fs
    except ImportError as exc:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            f"storage={storage!r} needs pyarrow, which is not installed: run `{INSTALL}`"
        ) from exc
    uri = storage if "://" in storage else str(Path(storage).expanduser().resolve())
    try:
        fs.FileSystem.from_uri(uri)
    except (ValueError, OSError) as exc:  # pyarrow.lib.ArrowInvalid is a ValueError
        raise ValueError(
            f"storage={storage!r} is neither a local path nor a URI that pyarrow.fs opens "
            f"(s3://bucket/prefix, gs://..., file:///...): {exc}"
        ) from exc
    return uri


def _describe(ray: Any, exc: BaseException) -> str:
    """A failed attempt's error: the job's own exception, or what Ray says went wrong (its
    message's first line: the node or worker that died)."""
    cause = getattr(exc, "cause", None)
    if isinstance(exc, ray.exceptions.RayTaskError) and isinstance(cause, Exception):
        return describe_error(cause)
    if isinstance(exc, ray.exceptions.RayError):
        lines = str(exc).strip().splitlines()
        return f"{type(exc).__name__}: {lines[0] if lines else ''}".rstrip(": ")
    return describe_error(exc)


class RayBackend:
    """Jobs as Ray tasks, one CPU each, with no shared file system.

    Parameters
    ----------
    address : str, optional
        The Ray cluster to connect to, as :func:`ray.init` takes it: ``"auto"`` for the
        cluster this machine is a node of (``ray start --head`` or ``ray start --address``),
        or the head's ``"HOST:6379"``; the project's packages ship to its nodes
        (:func:`project_runtime_env`). Default None: start a new local instance with
        `workers` CPUs, on the loopback interface, for this run only.
    workers : int, optional
        CPUs of the local instance (ignored with `address`: the cluster has its own).
    retries : int, optional
        Attempts after a job's first, for exceptions and for dead workers or nodes alike.
        Default :data:`experiments.grid.RETRIES`.
    storage : str, optional
        Where the jobs' files travel: a local path (on a cluster, a folder every node shares)
        or a URI that ``pyarrow.fs.FileSystem.from_uri`` opens (``s3://bucket/prefix``).
        Default None: Ray's object store.

    Attributes
    ----------
    retried : list of experiments.grid.Retry
        Every failed attempt that was run again.

    Raises
    ------
    gymnasium.error.DependencyNotInstalled
        If Ray (or, with `storage`, pyarrow) is not installed.
    ValueError
        If `retries` is out of range or `storage` cannot be opened.

    Notes
    -----
    If Ray is already initialised in this process (``ray.init`` called by the caller) the
    backend uses that instance as it is (its ``runtime_env`` included) and leaves it running;
    otherwise the first :meth:`execute` connects (or starts the local instance) and
    :meth:`close` shuts that down.
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        workers: int = 2,
        retries: int = RETRIES,
        storage: str | None = None,
    ):
        check_int("retries", retries, 0, MAX_RETRIES)
        if address is None:
            os.environ.setdefault(_LOOPBACK_ENV, "0")
        self.ray = import_ray()
        self.address = address
        self.workers = workers
        self.retries = retries
        self.storage = None if storage is None else _check_storage(storage)
        self._carrier = _ObjectStore() if self.storage is None else _Storage(self.storage)
        self.retried: list[Retry] = []
        self._started = False

    def _connect(self) -> None:
        if self.ray.is_initialized():
            return  # the caller's instance, or ours from an earlier execute
        if self.address is None:
            self.ray.init(address="local", num_cpus=max(1, self.workers), include_dashboard=False)
        else:
            self.ray.init(address=self.address, runtime_env=project_runtime_env())
        self._started = True

    def close(self) -> None:
        """Shut down the connection (and the local instance) this backend started, if any."""
        if self._started:
            self.ray.shutdown()
            self._started = False

    def execute(self, jobs: Sequence[Job], root: Path, done: Done) -> list[JobFailure]:
        """Run `jobs` as Ray tasks; see :meth:`experiments.grid.Backend.execute`.

        Raises
        ------
        FileNotFoundError
            If a job's input is missing from `root`, before any job runs.
        """
        ray = self.ray
        missing = [
            f"{root / rel} (of {job.name})"
            for job in jobs
            for rel in job.inputs
            if not (root / rel).is_file()
        ]
        if missing:
            raise FileNotFoundError(f"the jobs' inputs do not exist: {missing}")
        self._connect()
        carrier = self._carrier
        # Each input file is sent once, however many jobs read it (a model flies two plans).
        distinct = sorted({rel for job in jobs for rel in job.inputs})
        shared = carrier.put_inputs(ray, {rel: (root / rel).read_bytes() for rel in distinct})
        handles = [
            {
                **{rel: shared[rel] for rel in job.inputs},
                **carrier.put_inputs(ray, read_tree(root, job.output) if job.output else {}),
            }
            for job in jobs
        ]
        # Retries are the backend's (below), so that each one is counted and named.
        task = ray.remote(num_cpus=1, max_retries=0)(_task)

        def submit(i: int) -> Any:
            job = jobs[i]
            return task.remote(job.fn, job.args, carrier, handles[i], job.output)

        attempts = Attempts(jobs, self.retries, self.retried)
        running = {submit(i): i for i in range(len(jobs))}
        while running:
            ready, _ = ray.wait(list(running), num_returns=1)
            for ref in ready:
                i = running.pop(ref)
                try:
                    result, payload = ray.get(ref)
                    files = carrier.get_output(payload)
                except Exception as exc:  # the job's error, a lost worker, node or object
                    if attempts.failed(i, _describe(ray, exc)):
                        running[submit(i)] = i
                else:
                    done(i, result, files)
        return attempts.final()


@contextlib.contextmanager
def local_cluster(nodes: int) -> Iterator[Any]:
    """A multi-node Ray cluster on this machine, for tests and measurements of node loss.

    A head node without CPUs (the driver's node: no job runs there) and `nodes` worker nodes
    of one CPU each, every node with its own temp dir, all on 127.0.0.1 only (it sets
    ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, and refuses to start if ray was imported without
    it); token authentication is off (nothing but this machine reaches the loopback interface).
    ``RAY_TMPDIR`` points into the cluster's folder while it runs, so the address file that
    :class:`ray.cluster_utils.Cluster` writes does not redirect other Ray users of the machine.

    Parameters
    ----------
    nodes : int
        Worker nodes, 1 to 16.

    Raises
    ------
    RuntimeError
        If ray would not stay on the loopback interface.

    Yields
    ------
    ray.cluster_utils.Cluster
        Connect with ``RayBackend(address=cluster.address)``; ``cluster.remove_node(node)``
        kills a worker node (``sorted(cluster.worker_nodes, key=...)`` to pick one).
    """
    check_int("nodes", nodes, 1, 16)
    # Without it (read when ray is imported) the driver turns the head's 127.0.0.1 into the
    # machine's network address and connects there.
    os.environ[_LOOPBACK_ENV] = "0"
    ray = import_ray()
    if ray.util.get_node_ip_address() != LOOPBACK:
        raise RuntimeError(
            f"ray was imported before {_LOOPBACK_ENV}=0 was set, so it would leave the loopback "
            f"interface; set it before importing ray (or call local_cluster first)"
        )
    from ray.cluster_utils import Cluster

    # A short path: Ray's Unix sockets live under each node's temp dir (at most 107 bytes).
    base = Path(tempfile.mkdtemp(prefix="ray-cluster-"))
    (base / "ray").mkdir()
    saved = os.environ.get("RAY_TMPDIR")
    os.environ["RAY_TMPDIR"] = str(base)
    try:
        head = {"num_cpus": 0, "temp_dir": str(base / "head"), "include_dashboard": False}
        cluster = Cluster(
            initialize_head=True,
            head_node_args={"node_ip_address": LOOPBACK, **head},
            enable_token_auth=False,
        )
        try:
            if not str(cluster.address).startswith(f"{LOOPBACK}:"):
                raise RuntimeError(f"the cluster's head is at {cluster.address}, not on loopback")
            for k in range(nodes):
                cluster.add_node(
                    node_ip_address=LOOPBACK, num_cpus=1, temp_dir=str(base / f"node{k + 1}")
                )
            yield cluster
        finally:
            cluster.shutdown()
    finally:
        if saved is None:
            os.environ.pop("RAY_TMPDIR", None)
        else:
            os.environ["RAY_TMPDIR"] = saved
        shutil.rmtree(base, ignore_errors=True)
