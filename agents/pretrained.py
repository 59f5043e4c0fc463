"""The pretrained agents that ship with the package, each with its model card.

Each is the best training run of one agent family (algorithm and action mode) of a recorded
benchmark run, chosen on the validation set (never on a test set), in its own folder
``agents/pretrained_models/<NAME>/``:

===============  ==========================================================================
file             content
===============  ==========================================================================
``model.zip``    the run's ``best_model.zip``, loadable by :func:`agents.evaluate.load_model`
                 (for an SB3 model its optimizer's running moments are dropped: a resumed
                 training starts them afresh; the policy is the run's, bit for bit)
``config.json``  the run's training config (:func:`agents.config.save_config`)
``card.json``    the model card: training (config, distribution, steps, wall time,
                 versions), how the run was chosen, and its held-out scores from the
                 benchmark, every flight's window metrics included
``README.md``    the card for people
===============  ==========================================================================

A model is named ``pretrained:NAME`` wherever a model file's path is taken
(:func:`agents.evaluate.load_model`, ``rocket-attitude evaluate --model``);
``rocket-attitude pretrained`` lists them, one line each. :func:`fly` flies one on the
flights its card records, which is how the test suite checks that every card says what the
model flies now. ``experiments.pretrained`` exports them from a benchmark run.

Examples
--------
>>> from agents import pretrained
>>> pretrained.names()  # doctest: +NORMALIZE_WHITESPACE
['ars-flap', 'cma-flap', 'cma-flap-faults', 'cma-flap-lqr', 'cma-gain', 'ppo-flap',
 'ppo-gain', 'rppo-flap', 'sac-flap', 'sac-gain']
>>> pretrained.card("ppo-flap").held_out["benchmark"]["budget"]
'standard'
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = [
    "CARD_FORMAT",
    "PREFIX",
    "ROOT",
    "Card",
    "card",
    "fly",
    "model_path",
    "names",
    "resolve",
    "reused_commits",
]

PREFIX = "pretrained:"
"""How a pretrained model is named where a model file's path is taken: ``pretrained:NAME``."""

ROOT = Path(__file__).with_name("pretrained_models")
"""The folder of the pretrained models, one subfolder each."""

CARD_FORMAT = "rocket-attitude-model-card-1"
"""``card.json``'s ``format``."""

_CARD_KEYS = ("format", "name", "algo", "mode", "seed", "chosen_by", "training", "held_out")


@dataclass(frozen=True)
class Card:
    """A pretrained model's card (``card.json``), as read and checked by :func:`card`.

    Attributes
    ----------
    name : str
        The model's name (its folder's).
    algo : str
        Its algorithm, ``"ppo"``, ``"sac"``, ``"td3"`` or ``"cma"``.
    mode : {"gain", "flap"}
        Its action mode.
    seed : int
        The training seed of the run it is.
    chosen_by : str
        How this run was chosen among its family's seeds (on the validation set).
    training : dict
        ``config`` (``TrainConfig.to_dict``), ``distribution`` (what it trained on, in
        words), ``env_steps``, ``wall_time_s``, ``versions``, ``source_sha256`` (of the
        run's ``best_model.zip``).
    held_out : dict
        ``benchmark`` (budget, command, commit, ``reused_commits``: the commits of the
        earlier invocations whose jobs its last one reused, if others, and where its report
        is; a card written before there could be several holds ``reused_commit``, one commit
        or None: :func:`reused_commits` reads either) and
        ``sets``: per test set its ``size`` (the argument of
        :func:`agents.flightsets.held_out_set`), ``flights``, ``beats_fraction``,
        ``iae_ratio_iqm`` (against thesis-7.2) and
        ``per_flight`` (flight name to its window metrics, ``WindowMetrics.as_dict()``
        per window, and ``beats``).
    path : pathlib.Path
        The card's file.
    """

    name: str
    algo: str
    mode: str
    seed: int
    chosen_by: str
    training: dict[str, Any]
    held_out: dict[str, Any]
    path: Path

    def line(self) -> str:
        """One line: the name, what it is, and its held-out scores per set."""
        sets = self.held_out["sets"]
        scores = ", ".join(
            f"{s} {sets[s]['beats_fraction']:.0%}"
            for s in sets
            if sets[s].get("beats_fraction") is not None
        )
        steps = self.training["env_steps"]
        return (
            f"{self.name}  {self.algo.upper()} {self.mode} mode, seed {self.seed}, "
            f"{steps:,} steps; beats thesis-7.2 on: {scores}"
        )


def reused_commits(benchmark: Mapping[str, Any]) -> list[str]:
    """The reused commits a card's ``held_out["benchmark"]`` records, in the order given: its
    ``reused_commits`` list, or an older card's single ``reused_commit`` (none if None).

    Examples
    --------
    >>> reused_commits({"commit": "c", "reused_commits": ["a", "b"]})
    ['a', 'b']
    >>> reused_commits({"commit": "c", "reused_commit": "a"}), reused_commits({"commit": "c"})
    (['a'], [])
    """
    if "reused_commits" in benchmark:
        return [str(c) for c in benchmark["reused_commits"]]
    old = benchmark.get("reused_commit")
    return [] if old is None else [str(old)]


def names() -> list[str]:
    """The pretrained models' names, sorted."""
    if not ROOT.is_dir():
        return []
    return sorted(p.name for p in ROOT.iterdir() if (p / "card.json").is_file())


def _folder(name: str) -> Path:
    if not isinstance(name, str) or name not in names():
        known = ", ".join(names()) or "none are installed"
        raise ValueError(f"no pretrained model named {name!r}; known: {known}")
    return ROOT / name


def model_path(name: str) -> Path:
    """The model file of the pretrained model `name`.

    Raises
    ------
    ValueError
        If there is no pretrained model `name` (the message lists the known ones).
    """
    return _folder(name) / "model.zip"


def resolve(model: str | os.PathLike[str]) -> Path:
    """The model file `model` names: ``pretrained:NAME`` (:func:`model_path`), or a path.

    Raises
    ------
    ValueError
        If `model` is ``pretrained:NAME`` with an unknown NAME.
    """
    text = os.fspath(model)
    if isinstance(text, str) and text.startswith(PREFIX):
        return model_path(text[len(PREFIX) :])
    return Path(text)


def card(name: str) -> Card:
    """The card of the pretrained model `name`.

    Raises
    ------
    ValueError
        If there is no such model, or its ``card.json`` is not valid JSON, not of
        :data:`CARD_FORMAT`, or misses a field (naming the file and the problem).
    """
    path = _folder(name) / "card.json"
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"model card {path} is not valid JSON: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != CARD_FORMAT:
        raise ValueError(f"model card {path} is not a {CARD_FORMAT} file")
    missing = [k for k in _CARD_KEYS if k not in data]
    if missing:
        raise ValueError(f"model card {path} misses {missing}")
    if data["name"] != name:
        raise ValueError(f"model card {path} is for {data['name']!r}, not {name!r}")
    return Card(**{k: data[k] for k in _CARD_KEYS if k != "format"}, path=path)


def fly(
    name: str, set_name: str, flights: Iterable[str] | None = None
) -> dict[str, dict[str, Any]]:
    """Fly the pretrained model `name` on flights of the held-out set `set_name` its card
    records, as the benchmark flew them (deterministic actions, each flight's own seed).

    Parameters
    ----------
    name : str
        The model.
    set_name : str
        A test set of its card (:data:`agents.flightsets.TEST_SETS`).
    flights : iterable of str, optional
        Names of flights of that set; default all of them.

    Returns
    -------
    dict
        Flight name to its window metrics (window name to ``WindowMetrics.as_dict()``), as
        the card's ``per_flight`` holds them.

    Raises
    ------
    ValueError
        If the model, the set or a flight is unknown to the card.
    """
    import torch

    from agents.config import EnvConfig
    from agents.evaluate import ModelPolicy, inspect_model, load_model
    from agents.flightsets import held_out_set
    from baselines.rollout import run_episode

    c = card(name)
    sets: Mapping[str, Any] = c.held_out["sets"]
    if set_name not in sets:
        raise ValueError(f"the card of {name} has no set {set_name!r}; it has {list(sets)}")
    by_name = {f.name: f for f in held_out_set(set_name, int(sets[set_name]["size"]))}
    wanted = list(by_name) if flights is None else list(flights)
    unknown = [f for f in wanted if f not in by_name]
    if unknown:
        raise ValueError(f"the {set_name} set has no flights {unknown}")
    path = model_path(name)
    torch.set_num_threads(1)  # a small network: one thread is fastest (agents.vecenv)
    policy = ModelPolicy(load_model(path, action_mode=c.mode))
    interface: EnvConfig = inspect_model(path).flight_env
    out = {}
    for flight_name in wanted:
        env = by_name[flight_name].make_env(interface)
        try:
            _, metrics, _ = run_episode(env, policy, seed=by_name[flight_name].seed)
        finally:
            env.close()
        out[flight_name] = {w: m.as_dict() for w, m in metrics.items()}
    return out
