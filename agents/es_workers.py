"""Worker processes that fly a CMA-ES search's training batches (``rocket-attitude train
--algo cma --workers N``).

A generation flies every candidate on every training batch (one per plan and fault group,
``agents.es._training_items``). With ``N`` workers, worker ``w`` builds and flies the items
``w, w + N, ...``: the search process sends each worker the generation's candidates and
gathers their scores by item, then combines them as it does its own, so the search is the
same for any ``N``, bit for bit (``tests/test_es.py``). The workers are started with
``multiprocessing``'s ``spawn`` method: a script that trains with ``workers > 1`` needs the
usual ``if __name__ == "__main__":`` guard.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import traceback
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from agents.config import TrainConfig

__all__ = ["Workers", "check_workers"]


def _work(conn: Connection, config: dict[str, Any], part: int, parts: int) -> None:
    """A worker's life: build its share of the training flights, then score the candidates
    it is sent until it is sent None."""
    try:
        import torch

        from agents.es import _Training

        train_config = TrainConfig.from_dict(config)
        torch.set_num_threads(train_config.torch_threads)
        training = _Training(train_config, part, parts)
        conn.send(("ready", None))
        while True:
            weights = conn.recv()
            if weights is None:
                break
            conn.send(("scores", training.scores(weights)))
    except BaseException:  # noqa: BLE001 - the search process raises it, with this text
        with contextlib.suppress(BrokenPipeError, OSError):  # the search may be gone
            conn.send(("error", traceback.format_exc()))
    finally:
        conn.close()


def check_workers(config: TrainConfig, n: int) -> None:
    """Raise ValueError unless `n` workers fit the search `config`: 1 (none: the batches
    flown in the search's process) or 2 up to its training batches' count."""
    from agents.es import _training_items

    items = len(_training_items(config))
    if isinstance(n, bool) or not isinstance(n, int) or not (n == 1 or 2 <= n <= items):
        raise ValueError(
            f"workers={n!r}: a search of {items} training batches (plans x fault groups) "
            f"takes 1 (the batches flown in its own process) to {items} workers"
        )


class Workers:
    """`n` worker processes, each flying its share of the training batches of `config`.

    Parameters
    ----------
    config : TrainConfig
        The search (``algo="cma"``).
    n : int
        Worker processes, at least 2 (one search flies its batches itself).

    Raises
    ------
    ValueError
        If `n` is below 2 or above the search's training batches (a worker would have
        none).
    """

    def __init__(self, config: TrainConfig, n: int) -> None:
        check_workers(config, n)
        if n < 2:
            raise ValueError(f"workers={n}: Workers starts 2 or more (1 needs none)")
        context = multiprocessing.get_context("spawn")
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        try:
            for part in range(n):
                mine, theirs = context.Pipe()
                proc = context.Process(
                    target=_work,
                    args=(theirs, config.to_dict(), part, n),
                    name=f"cma-worker-{part}",
                    daemon=True,
                )
                proc.start()
                theirs.close()
                self._conns.append(mine)
                self._procs.append(proc)
        except BaseException:
            self.close()
            raise

    def _receive(self, index: int, expected: str) -> Any:
        """Worker `index`'s next reply, which must be `expected`; its error raised here."""
        try:
            kind, value = self._conns[index].recv()
        except (EOFError, OSError) as exc:
            code = self._procs[index].exitcode
            raise RuntimeError(
                f"CMA-ES worker {index} ended without replying (exit code {code})"
            ) from exc
        if kind == "error":
            raise RuntimeError(f"CMA-ES worker {index} failed:\n{value}")
        assert kind == expected, (kind, expected)
        return value

    def wait_ready(self) -> None:
        """Wait until every worker has built its flights."""
        for i in range(len(self._conns)):
            self._receive(i, "ready")

    def send(self, weights: np.ndarray) -> None:
        """Send every worker the candidates `weights` ``(P, n_params)`` to fly; they fly
        while this process goes on, until :meth:`receive`."""
        for i, conn in enumerate(self._conns):
            try:
                conn.send(weights)
            except (BrokenPipeError, OSError) as exc:
                code = self._procs[i].exitcode
                raise RuntimeError(f"CMA-ES worker {i} has ended (exit code {code})") from exc

    def receive(self) -> tuple[list[tuple[int, np.ndarray, np.ndarray]], int]:
        """Every worker's scores of the candidates last sent (``_Training.scores``): the
        items' objectives and flights beaten by item index, and the env steps flown."""
        results: list[tuple[int, np.ndarray, np.ndarray]] = []
        flown_steps = 0
        for i in range(len(self._conns)):
            own, steps = self._receive(i, "scores")
            results += own
            flown_steps += steps
        return results, flown_steps

    def close(self) -> None:
        """Stop the workers (each is sent None; one that does not end in 5 s is killed)."""
        for conn in self._conns:
            with contextlib.suppress(BrokenPipeError, OSError):  # a worker that has ended
                conn.send(None)
        for proc in self._procs:
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []
