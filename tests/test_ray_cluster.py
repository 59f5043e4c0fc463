"""The Ray backend on a multi-node cluster of this machine: a head and two worker nodes
(experiments.ray_backend.local_cluster: each node its own temp dir, 127.0.0.1 only). A worker
node is removed in the middle of the grid; the grid finishes, retries exactly the jobs that
were running on the node, counts them, and writes the local backend's files and results."""

from __future__ import annotations

import os
import threading
import time

import pytest

# Read when ray is imported: no local instance of this process leaves the loopback interface.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
ray = pytest.importorskip("ray")

import grid_jobs  # noqa: E402

from experiments.backends import LocalBackend  # noqa: E402
from experiments.grid import Job, run_jobs  # noqa: E402
from experiments.ray_backend import RayBackend, local_cluster  # noqa: E402


def _grid(log):
    """Six two-second jobs writing a file each, then six jobs reading those files."""
    slow = [
        Job(f"slow-{x}", grid_jobs.slow, (x, 2.0, str(log)), {"x": x}, output=f"out/{x}")
        for x in range(6)
    ]
    readers = [
        Job(f"read-{x}", grid_jobs.reads, (x, str(log)), {"x": x}, inputs=(f"out/{x}/square.txt",))
        for x in range(6)
    ]
    return slow, readers


@pytest.mark.slow
def test_a_grid_survives_a_worker_node_lost_in_its_middle(tmp_path, monkeypatch):
    log = tmp_path / "calls.log"
    slow, readers = _grid(log)
    local = [run_jobs(phase, LocalBackend(2), tmp_path / "local") for phase in (slow, readers)]
    assert local[1] == [{"x": x, "read": x * x} for x in range(6)]
    before = len(grid_jobs.calls(log))

    ray.cloudpickle.register_pickle_by_value(grid_jobs)  # the tests' module; ours ship as code
    # Ray puts the driver's working directory on its workers' sys.path; on one machine the
    # repository's would hide whether the packages really came through the runtime_env.
    monkeypatch.chdir(tmp_path)
    root = tmp_path / "cluster"
    outcome = {}
    with local_cluster(2) as cluster:
        nodes = {node.node_id: node for node in cluster.worker_nodes}
        backend = RayBackend(address=cluster.address)

        def run_grid():
            try:
                outcome["results"] = [run_jobs(phase, backend, root) for phase in (slow, readers)]
            except BaseException as exc:  # re-raised below, in the test's thread
                outcome["error"] = exc

        thread = threading.Thread(target=run_grid)
        thread.start()
        deadline = time.monotonic() + 120
        started = []
        while not started:  # the first job to start on a worker node: remove that node
            assert thread.is_alive() and time.monotonic() < deadline, outcome
            started = [
                line.split()
                for line in grid_jobs.calls(log)[before:]
                if line.startswith("start ") and line.split()[2] in nodes
            ]
            time.sleep(0.05)
        victim = started[0][2]
        cluster.remove_node(nodes[victim], allow_graceful=False)
        thread.join(timeout=300)
        assert not thread.is_alive()
        # Ray may not have marked the node dead yet (its health checks take seconds): its
        # processes are gone, which is what the grid had to live through.
        victim_gone = not nodes[victim].any_processes_alive()
        addresses = {n["NodeManagerAddress"] for n in ray.nodes()}
        backend.close()
    if "error" in outcome:
        raise outcome["error"]

    assert victim_gone
    assert addresses == {"127.0.0.1"}
    # The grid finished with the local backend's results, files and records.
    assert outcome["results"] == local
    assert grid_jobs.files(root) == grid_jobs.files(tmp_path / "local")
    assert grid_jobs.records(root) == grid_jobs.records(tmp_path / "local")
    # What was retried is exactly what the node took with it, each retry named.
    calls = [line.split() for line in grid_jobs.calls(log)[before:]]
    on_victim = {int(c[1]) for c in calls if c[0] == "start" and c[2] == victim}
    ended_there = {int(c[1]) for c in calls if c[0] == "end" and c[2] == victim}
    lost = sorted(on_victim - ended_there)
    assert lost, calls
    assert sorted(r.name for r in backend.retried) == [f"slow-{x}" for x in lost]
    assert all(r.attempt == 1 for r in backend.retried)
    assert all(r.error.startswith(("NodeDiedError", "WorkerCrashedError")) for r in backend.retried)
    # The project's code, its compiled kernel included, came through the runtime_env.
    kernels = {c[3] for c in calls if c[0] == "start"}
    assert all("runtime_resources" in k and k.startswith("/tmp/ray-cluster-") for k in kernels)
