"""How much the benchmark trains and flies: the :class:`Budget` (each agent's training steps,
the seeds, the sizes of the held-out test sets), the named :data:`BUDGETS`, and the test sets
a budget flies (:func:`held_out_sets`)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any, NamedTuple

from agents.config import TRAINING_SEEDS
from agents.flightsets import TEST_SETS, Flight, held_out_set
from agents.hyperparams import HYPERPARAMS
from agents.sections import MAX_STEPS
from rocket_env.disturbances import FAULTS
from rocket_env.fields import check_choice, check_int

__all__ = ["BUDGETS", "VARIANTS", "Agent", "Budget", "held_out_sets"]

VARIANTS: dict[str, dict[str, Any]] = {
    "faults": {"faults": tuple(FAULTS), "lost_penalty": 10.0},
    "lqr": {
        "base": "lqr",
        "policy": "linear",
        "sigma": 0.1,
        "plans": ("ramped", "stepped", "random"),
        "iae_weight": 10.0,
        "select_on": "objective",
    },
}
"""Named variants of an agent's default config: the hyperparameters each changes. ``faults``
(CMA-ES): the training and validation rockets dealt to healthy flight and to every named
fault, a lost flight costing ten (``docs/learners.md``, "Training on faults, measured").
``lqr`` (CMA-ES, flap mode): a linear residual on the LQR's flap commands, trained on both
thesis plans and a random plan per rocket, its objective led by the IAE and its best model
chosen on the validation objective (``docs/learners.md``, "Lower IAE than the LQR,
measured")."""


class Agent(NamedTuple):
    """One agent family of a budget: algorithm `algo` in action mode `mode`, with its
    default config or, with `variant`, that config changed by ``VARIANTS[variant]``."""

    algo: str
    mode: str
    variant: str = ""


@dataclass(frozen=True)
class Budget:
    """How much the benchmark trains and how many flights it flies.

    ``timesteps`` holds each agent's training budget in env steps, keyed by algorithm
    (``"ppo"``), or for one action mode only by algorithm and mode (``"ppo-flap"``), or for
    one variant by ``algo-mode+variant`` (``"cma-flap+lqr"``), the most specific key taking
    precedence: :meth:`timesteps_of`. The set sizes count rockets (each flown on both
    thesis plans, and with every fault in ``faults``) or, for ``random-plans``, plans; the
    ``nominal`` set is always its two flights.
    """

    name: str
    seeds: int  # training seeds per agent, 0, 1, ... (agents.config.TRAINING_SEEDS)
    agents: tuple[tuple[str, ...], ...]  # Agent fields: algorithm, action mode[, variant]
    timesteps: Mapping[str, int] = field(default_factory=dict)
    validation_flights: int = 8  # flights of each evaluation during training
    randomized_rockets: int = 32
    random_plans: int = 32
    disturbed_rockets: int = 16
    fault_rockets: int = 4
    training_disturbances: Mapping[str, Any] | None = None  # Disturbances fields, or none

    def __post_init__(self) -> None:
        owner = f"Budget {self.name!r}"
        for a in self.agents:
            if not isinstance(a, tuple) or not 2 <= len(a) <= 3:
                raise ValueError(f"{owner}: agent {a!r} is not (algorithm, mode[, variant])")
        agents = tuple(Agent(*a) for a in self.agents)
        object.__setattr__(self, "agents", agents)
        for agent in agents:
            if agent.variant:
                check_choice("variant", agent.variant, tuple(VARIANTS), owner=owner)
                known = {f.name for f in fields(HYPERPARAMS[agent.algo])}
                if not set(VARIANTS[agent.variant]) <= known:
                    raise ValueError(
                        f"{owner}: variant {agent.variant!r} changes "
                        f"{sorted(set(VARIANTS[agent.variant]) - known)}, which "
                        f"{agent.algo!r} does not have"
                    )
        check_int("seeds", self.seeds, 1, len(TRAINING_SEEDS), owner=owner)
        check_int("validation_flights", self.validation_flights, 1, 1000, owner=owner)
        for name in ("randomized_rockets", "random_plans", "disturbed_rockets", "fault_rockets"):
            check_int(name, getattr(self, name), 1, 100_000, owner=owner)
        for key, steps in self.timesteps.items():
            check_int(f"timesteps[{key!r}]", steps, 1, MAX_STEPS, owner=owner)
        missing = [
            f"{a.algo}-{a.mode}" + (f"+{a.variant}" if a.variant else "")
            for a in agents
            if not self.timesteps_of(*a)
        ]
        if missing:
            raise ValueError(f"budget {self.name}: no timesteps for {missing}")
        keys = {
            k
            for a in agents
            for k in (a.algo, f"{a.algo}-{a.mode}", f"{a.algo}-{a.mode}+{a.variant}")
        }
        unknown = sorted(set(self.timesteps) - keys)
        if unknown:  # a misspelt key would leave its agent on another key's budget
            raise ValueError(
                f"{owner}: timesteps keys {unknown} name no agent of the budget "
                f"(an algo, algo-mode or algo-mode+variant of {sorted(keys)})"
            )

    def timesteps_of(self, algo: str, mode: str, variant: str = "") -> int:
        """The training budget (env steps) of agent ``algo`` in action mode ``mode`` (with
        its `variant`), 0 if the budget has none."""
        keys = [f"{algo}-{mode}+{variant}"] if variant else []
        for key in (*keys, f"{algo}-{mode}", algo):
            if key in self.timesteps:
                return self.timesteps[key]
        return 0

    def set_size(self, name: str) -> int:
        """The size argument of :func:`agents.flightsets.held_out_set` for the set `name`."""
        return {
            "nominal": 1,
            "randomized": self.randomized_rockets,
            "random-plans": self.random_plans,
            "disturbed": self.disturbed_rockets,
            "faults": self.fault_rockets,
        }[name]


_FOUR = (("ppo", "gain"), ("ppo", "flap"), ("sac", "gain"), ("sac", "flap"))
# CMA-ES (agents.es) in flap mode beside them: its budget is whole generations of its
# flap-mode defaults, 24 candidates × 64 flights × 150 steps = 230 400 steps each
# (docs/learners.md); `standard` and `full` train the defaults' 600 generations, 1.2 to 1.5
# minutes a seed on the shared 2 cores (docs/learners.md, "Longer searches").
_CMA = ("cma", "flap")
# From `standard` up, CMA-ES in gain mode too: residual gains on Table 7.2's schedule, 200
# generations of twice the size, 48 candidates (agents.config's gain defaults, tuned:
# docs/tuning.md, "CMA-ES in gain mode"), one to two minutes a seed.
_CMA_GAIN = ("cma", "gain")
# From `standard` up, CMA-ES also trains on the named faults (VARIANTS["faults"]): the same
# search and generation, 2 to 2.2 minutes a seed (docs/learners.md, "Training on faults").
_CMA_FAULTS = ("cma", "flap", "faults")
# From `standard` up, CMA-ES's residual on the LQR with the IAE leading (VARIANTS["lqr"]):
# 100 generations of 24 candidates on 32 rockets × 3 plans, 345 600 steps each (the measured
# searches' length; their best models came at generations 25 to 90), a minute a seed with
# three workers, two to three in one process as the benchmark trains it (docs/learners.md,
# "Lower IAE than the LQR").
_CMA_LQR = ("cma", "flap", "lqr")
_GENERATION = 24 * 64 * 150
# From `standard` up, the sb3-contrib families in flap mode (agents.contrib, docs/learners.md):
# recurrent PPO, before the gradient-free searches, and ARS. Their `standard` budgets keep
# the run well under two hours on 2 cores. ARS's 300,000 steps are its measured run's
# (52.5 s; best validation at 225,912 steps, so 150,000 would stop before it). Recurrent PPO
# costs about eight times PPO's wall time per step (387 s for 60,000 steps), so PPO-flap's
# 600,000 would take about an hour a seed; 90,000 (60 rollouts of 1500, 1.5 times the
# measured run) were estimated at about ten minutes a seed, so that its three seeds add
# about twenty minutes on two workers beside the 25 minutes of the rest. In the published
# run they took 493 to 1038 s a seed on a shared machine, and ARS 51 to 93 s
# (docs/benchmark.md). `full` gives both PPO-flap's 600,000.
_CONTRIB = (("rppo", "flap"), ("ars", "flap"))
BUDGETS: dict[str, Budget] = {
    "test": Budget(
        "test",
        1,
        (("ppo", "gain"), ("sac", "flap")),
        {"ppo": 1500, "sac": 1600},
        validation_flights=2,
        randomized_rockets=2,
        random_plans=2,
        disturbed_rockets=1,
        fault_rockets=1,
    ),
    # A few minutes on 2 cores (docs/benchmark.md): a smoke run of the method, not a ranking.
    "quick": Budget(
        "quick",
        1,
        (*_FOUR, _CMA),
        {"ppo": 15_000, "sac": 3_000, "cma": 10 * _GENERATION},
        validation_flights=2,
        randomized_rockets=2,
        random_plans=4,
        disturbed_rockets=2,
        fault_rockets=1,
    ),
    # PPO-flap beat thesis-7.2 on the nominal flight with 600k steps, not with 150k
    # (docs/benchmark.md, "What it took").
    "standard": Budget(
        "standard",
        3,
        (*_FOUR, _CONTRIB[0], _CMA, _CONTRIB[1], _CMA_FAULTS, _CMA_GAIN, _CMA_LQR),
        {
            "ppo": 150_000,
            "ppo-flap": 600_000,
            "sac": 20_000,
            "rppo": 90_000,
            "cma": 600 * _GENERATION,
            "cma-gain": 200 * 2 * _GENERATION,
            "cma-flap+lqr": 100 * _GENERATION * 3 // 2,
            "ars": 300_000,
        },
        validation_flights=16,
        randomized_rockets=32,
        random_plans=32,
        disturbed_rockets=16,
        fault_rockets=4,
    ),
    "full": Budget(
        "full",
        5,
        (
            *_FOUR,
            ("td3", "gain"),
            ("td3", "flap"),
            _CONTRIB[0],
            _CMA,
            _CONTRIB[1],
            _CMA_FAULTS,
            _CMA_GAIN,
            _CMA_LQR,
        ),
        {
            "ppo": 600_000,
            "sac": 150_000,
            "td3": 150_000,
            "rppo": 600_000,
            "cma": 600 * _GENERATION,
            "cma-gain": 200 * 2 * _GENERATION,
            "cma-flap+lqr": 100 * _GENERATION * 3 // 2,
            "ars": 600_000,
        },
        validation_flights=32,
        randomized_rockets=64,
        random_plans=64,
        disturbed_rockets=32,
        fault_rockets=8,
    ),
}


def held_out_sets(budget: Budget) -> dict[str, list[Flight]]:
    """The budget's held-out test sets by name, in report order."""
    return {name: held_out_set(name, budget.set_size(name)) for name in TEST_SETS}
