"""Worker processes that fly a CMA-ES search's training batches (``rocket-attitude train
--algo cma --workers N``).

A generation flies every candidate on every training batch (one per plan and fault group,
``agents.es._training_items``). With ``N`` workers, worker ``w`` builds and flies the items
``w, w + N, ...``: the search process sends each worker the generation's candidates and
gathers their scores by item, then combines them as it does its own, so the search is the
same for any ``N``, bit for bit (``tests/test_es.py``).

Each worker is ``python -m agents.es_workers`` in a process of its own, with the search
process's interpreter, environment and ``sys.path``; the two talk by pickles over the
worker's standard input and output (a worker's own prints go to its standard error). A
worker imports nothing of the script that started the search, so no
``if __name__ == "__main__":`` guard is needed, and a search can start workers from any
script, notebook or here-document.
"""

from __future__ import annotations

import contextlib
import operator
import os
import pickle
import subprocess
import sys
import traceback
from typing import IO, Any

import numpy as np

from agents.config import TrainConfig

__all__ = ["Workers", "check_workers"]

_REPLY_TIMEOUT_S = 5.0  # how long a stopped worker may take to end before it is killed


def check_workers(config: TrainConfig, n: Any) -> int:
    """`n` as an int, if that many workers fit the search `config`: 1 (none: the batches
    flown in the search's process) or 2 up to its training batches' count; else
    ValueError."""
    from agents.es import _training_items

    items = len(_training_items(config))
    try:
        count = -1 if isinstance(n, bool) else operator.index(n)
    except TypeError:
        count = -1
    if not (count == 1 or 2 <= count <= items):
        raise ValueError(
            f"workers={n!r}: a search of {items} training batches (plans x fault groups) "
            f"takes 1 (the batches flown in its own process) to {items} workers"
        )
    return count


def _send(stream: IO[bytes], message: Any) -> None:
    """One message down a pipe (a worker's input or output), as one pickle."""
    stream.write(pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL))
    stream.flush()


def main() -> None:
    """A worker: ``python -m agents.es_workers PART PARTS`` reads the search's config, builds
    its share of the training flights (items ``PART``, ``PART + PARTS``, ...), then scores
    the candidates it is sent until it is sent None, each reply a pickle on its output."""
    # The protocol's streams; anything else printed to the output goes to the error stream.
    inp = os.fdopen(os.dup(sys.stdin.fileno()), "rb")
    out = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    try:
        import torch

        from agents.es import _Training

        part, parts = int(sys.argv[1]), int(sys.argv[2])
        config = TrainConfig.from_dict(pickle.load(inp))
        torch.set_num_threads(config.torch_threads)
        training = _Training(config, part, parts)
        _send(out, ("ready", None))
        while True:
            weights = pickle.load(inp)
            if weights is None:
                break
            _send(out, ("scores", training.scores(weights)))
    except EOFError:  # the search has gone
        pass
    except BaseException:  # noqa: BLE001 - the search process raises it, with this text
        with contextlib.suppress(OSError):  # the search may be gone
            _send(out, ("error", traceback.format_exc()))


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
        if check_workers(config, n) < 2:
            raise ValueError(f"workers={n}: Workers starts 2 or more (1 needs none)")
        # the search's own import path, as multiprocessing's spawn gives its children
        path = os.pathsep.join(p for p in sys.path if isinstance(p, str) and p)
        env = {**os.environ, "PYTHONPATH": path}
        self._procs: list[subprocess.Popen[bytes]] = []
        try:
            for part in range(n):
                proc = subprocess.Popen(
                    [sys.executable, "-m", "agents.es_workers", str(part), str(n)],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    env=env,
                )
                self._procs.append(proc)
                _send(self._stdin(part), config.to_dict())
        except BaseException:
            self.close()
            raise

    def _stdin(self, index: int) -> IO[bytes]:
        stream = self._procs[index].stdin
        assert stream is not None
        return stream

    def _ended(self, index: int) -> RuntimeError:
        """The error of worker `index`, found ended."""
        proc = self._procs[index]
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(1.0)  # reaped, for its exit code
        return RuntimeError(f"CMA-ES worker {index} has ended (exit code {proc.returncode})")

    def _receive(self, index: int, expected: str) -> Any:
        """Worker `index`'s next reply, which must be `expected`; its error raised here."""
        stream = self._procs[index].stdout
        assert stream is not None
        try:
            kind, value = pickle.load(stream)
        except (EOFError, OSError, pickle.UnpicklingError) as exc:
            raise self._ended(index) from exc
        if kind == "error":
            raise RuntimeError(f"CMA-ES worker {index} failed:\n{value}")
        assert kind == expected, (kind, expected)
        return value

    def wait_ready(self) -> None:
        """Wait until every worker has built its flights."""
        for i in range(len(self._procs)):
            self._receive(i, "ready")

    def send(self, weights: np.ndarray) -> None:
        """Send every worker the candidates `weights` ``(P, n_params)`` to fly; they fly
        while this process goes on, until :meth:`receive`."""
        for i in range(len(self._procs)):
            try:
                _send(self._stdin(i), weights)
            except OSError as exc:  # BrokenPipeError: the worker has ended
                raise self._ended(i) from exc

    def receive(self) -> tuple[list[tuple[int, np.ndarray, np.ndarray]], int]:
        """Every worker's scores of the candidates last sent (``_Training.scores``): the
        items' objectives and flights beaten by item index, and the env steps flown."""
        results: list[tuple[int, np.ndarray, np.ndarray]] = []
        flown_steps = 0
        for i in range(len(self._procs)):
            own, steps = self._receive(i, "scores")
            results += own
            flown_steps += steps
        return results, flown_steps

    def close(self) -> None:
        """Stop the workers (each is sent None and its input closed; one that does not end
        in a few seconds is killed)."""
        for proc in self._procs:
            if proc.stdin is not None:
                with contextlib.suppress(OSError):  # a worker that has ended
                    _send(proc.stdin, None)
                with contextlib.suppress(OSError):
                    proc.stdin.close()
        for proc in self._procs:
            try:
                proc.wait(_REPLY_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        self._procs = []


if __name__ == "__main__":
    main()
