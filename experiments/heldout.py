"""One model on one held-out test set, scored as the benchmark scores it, without running the
benchmark (``rocket-attitude evaluate --set``).

The model (a run's ``model.zip`` or ``best_model.zip``, or ``pretrained:NAME``) flies every
flight of the test set (:func:`agents.flightsets.held_out_set`) in its own interface, beside
thesis-7.2 (the reference every score compares with) and the classical controllers asked
for; :func:`experiments.benchmark_scores.summarize` gives each its statistics on the set
(beats fraction, P(improvement), IQM IAE ratio with its 95 % interval, lost flights:
``docs/metrics.md``). The sets' default sizes are the ``standard`` budget's, the sets of the
published benchmark.

>>> record = score_model("pretrained:cma-flap", "nominal", against=())  # doctest: +SKIP
>>> record["statistics"]["CMA-flap"]["beats_fraction"]  # doctest: +SKIP
1.0
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from agents.config import EnvConfig
from agents.flightsets import TEST_SETS, held_out_set
from baselines import CONTROLLERS, make_controller
from experiments import stats
from experiments.benchmark_budgets import BUDGETS
from experiments.benchmark_flying import CLASSICAL, fly_flights
from experiments.benchmark_scores import REFERENCE, summarize
from experiments.benchmark_training import agent_name
from rocket_env.fields import check_choice
from rocket_env.records import package_versions, write_json

__all__ = ["AGAINST", "DEFAULT_SIZES", "score_model", "write_scores"]

AGAINST = tuple(c for c in CLASSICAL if c != REFERENCE)
"""The classical controllers a model can be flown beside (thesis-7.2 always is)."""

DEFAULT_SIZES = {name: BUDGETS["standard"].set_size(name) for name in TEST_SETS}
"""Each set's default size: the ``standard`` budget's (the published benchmark's sets)."""


def score_model(
    model: str | Path,
    set_name: str,
    size: int | None = None,
    against: Sequence[str] = ("lqr",),
    *,
    n_resamples: int = stats.N_RESAMPLES,
) -> dict[str, Any]:
    """Fly `model` and the reference, thesis-7.2, and the controllers `against` on every
    flight of the test set `set_name`, and score them as the benchmark does.

    Parameters
    ----------
    model : str or pathlib.Path
        A model file of a training run, or ``"pretrained:NAME"``; it flies its training
        env's interface (:meth:`agents.config.EnvConfig.flight`), never its training
        conditions.
    set_name : str
        A name of :data:`agents.flightsets.TEST_SETS`.
    size : int, optional
        The size argument of :func:`agents.flightsets.held_out_set` (rockets, or plans of
        ``random-plans``). Default :data:`DEFAULT_SIZES`'s; ``nominal`` takes none (it is
        its two flights).
    against : sequence of str
        Names of :data:`AGAINST` to fly beside it. Default ``("lqr",)``.
    n_resamples : int
        Bootstrap resamples of each interval.

    Returns
    -------
    dict
        ``model``, ``controller`` (the model's name in the table, the benchmark's: ``ALGO-mode``,
        with ``+faults`` for a model trained on faults, ``CMAParams.faults``, and ``+lqr`` for a
        residual on the LQR's flap commands, ``CMAParams.base``; a residual on thesis-7.2's
        gains is gain mode's own parametrization, as PPO-gain's, and keeps the family's
        name), ``set``, ``size``, ``flights`` (their names), ``reference``, ``statistics``
        (controller to its :func:`~experiments.benchmark_scores.summarize` entry on the set,
        the model first),
        ``episodes`` (every flight of every controller, ``Episode`` fields) and ``versions``.

    Raises
    ------
    ValueError
        If the set, its size or a controller of `against` is unknown, a size is given for
        ``nominal``, or the model file is corrupt or mismatched
        (:func:`agents.evaluate.load_model`).
    FileNotFoundError
        If the model file does not exist.
    """
    import torch

    from agents.evaluate import ModelPolicy, inspect_model, load_model

    check_choice("set_name", set_name, TEST_SETS)
    for name in against:
        check_choice("against", name, AGAINST)
    if set_name == "nominal" and size is not None:
        raise ValueError(f"the nominal set is its two flights: it takes no size (got {size})")
    size = DEFAULT_SIZES[set_name] if size is None else size
    flights = held_out_set(set_name, size)
    torch.set_num_threads(1)  # a small network: one thread is fastest (agents.vecenv)
    info = inspect_model(model)
    loaded = load_model(model)
    hyperparams = getattr(loaded, "hyperparams", None)
    # What a CMA-ES model trained on: faults (the benchmark's CMA-flap+faults is one), and
    # a residual on the LQR (CMAParams.base="lqr").
    trained_on_faults = bool(getattr(hyperparams, "faults", ()))
    controller = agent_name(info.algo, info.action_mode, "faults" if trained_on_faults else "")
    if getattr(hyperparams, "base", "none") == "lqr":  # residual gains stay the family's
        controller = f"{controller}+lqr"
    policy = ModelPolicy(loaded)
    episodes, _ = fly_flights(controller, None, policy, info.flight_env, set_name, flights)
    for name in dict.fromkeys((REFERENCE, *against)):
        interface = EnvConfig(action_mode=CONTROLLERS[name].action_mode)
        flown, _ = fly_flights(name, None, make_controller(name), interface, set_name, flights)
        episodes += flown
    scores = summarize(episodes, n_resamples=n_resamples)
    return {
        "model": str(model),
        "controller": controller,
        "set": set_name,
        "size": size,
        "flights": [f.name for f in flights],
        "reference": REFERENCE,
        "statistics": {c: scores[c][set_name] for c in scores},
        "episodes": [asdict(e) for e in episodes],
        "versions": package_versions(),
    }


def write_scores(record: dict[str, Any], out_dir: str | Path) -> Path:
    """Write `record` (:func:`score_model`'s) as ``scores.json`` into `out_dir` (created),
    atomically, and return the file's path.

    Raises
    ------
    NotADirectoryError
        If `out_dir` exists and is not a directory.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"out_dir {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "scores.json", record)
    return out / "scores.json"
