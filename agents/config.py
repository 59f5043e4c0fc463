"""Typed, validated training configurations for ``RocketAttitude-v0`` agents.

One :class:`TrainConfig` describes one training run completely: the environment
(:class:`EnvConfig`), the algorithm and its hyperparameters (a section of
:mod:`agents.hyperparams`: :class:`~agents.hyperparams.PPOParams`, ``SACParams``,
``TD3Params``, ``ARSParams``, ``RecurrentPPOParams`` or ``CMAParams``), the budget, the
seed, the evaluations (:class:`EvalConfig`) and the checkpoints. Every section is a frozen
dataclass (:class:`agents.sections.Section`) whose fields are typed, documented with their
units and allowed ranges, declared with those ranges (:mod:`rocket_env.fields`) and checked
when the section is made: a bad value raises :class:`ValueError` naming the field, the value
and the allowed range; an unknown key (in :meth:`TrainConfig.from_dict` or ``replace``)
raises :class:`TypeError` naming it. A config round-trips through JSON exactly
(:meth:`TrainConfig.to_dict`, :meth:`TrainConfig.from_dict`), and :func:`save_config` writes
it beside a run with the package versions that produced it.

:func:`default_config` gives the defaults for each algorithm and action mode. They are
starting points taken from the algorithms' papers and stable-baselines3's defaults, adapted
to this task (150 control steps of 0.1 s from ignition to apogee, a 10-dimensional
observation, 12 with the error integrals of the flap-mode defaults, 2 actions in
``[-1, 1]``), and measured here (``docs/learners.md``); CMA-ES's gain-mode search settings
come from an Optuna study (``docs/tuning.md``), no other defaults do.

This module imports neither torch nor stable-baselines3, so configs can be made, checked and
compared cheaply.

Examples
--------
>>> cfg = default_config("sac", "gain", total_timesteps=30_000)
>>> cfg.hyperparams.gamma, cfg.hyperparams.learning_starts
(0.99, 1500)
>>> TrainConfig.from_dict(cfg.to_dict()) == cfg
True
>>> cfg.replace(hyperparams={"gamma": 1.5})
Traceback (most recent call last):
...
ValueError: SACParams.gamma=1.5 is outside the allowed range (0.0, 1.0]
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from agents.hyperparams import (
    ES_BASE_MODES,
    HYPERPARAMS,
    RESIDUAL_OCTAVES,
    ARSParams,
    CMAParams,
    Hyperparams,
    PPOParams,
)
from agents.sections import EPISODE_STEPS, MAX_STEPS, Section
from rocket_env.disturbances import FAULTS, Disturbances, get_disturbances
from rocket_env.env import RewardWeights
from rocket_env.fields import (
    check_choice,
    check_int,
    check_names,
    chosen,
    flag,
    ranged,
    validate_ranges,
)
from rocket_env.io import atomic_open
from rocket_env.lead import LEAD_REALIZATIONS
from rocket_env.periods import MAX_SUBSTEPS
from rocket_env.plans import PLANS
from rocket_env.records import package_versions

__all__ = [
    "ACTION_MODES",
    "ALGORITHMS",
    "CONFIG_FORMAT",
    "CONTRIB_ALGORITHMS",
    "SB3_ALGORITHMS",
    "ENV_ID",
    "RESUMABLE_FIELDS",
    "TRAINING_SEEDS",
    "EnvConfig",
    "EvalConfig",
    "TrainConfig",
    "default_config",
    "load_config",
    "save_config",
]

ENV_ID = "RocketAttitude-v0"
SB3_ALGORITHMS = ("ppo", "sac", "td3")
"""The stable-baselines3 algorithms (:mod:`agents.train`)."""
CONTRIB_ALGORITHMS = ("ars", "rppo")
"""The sb3-contrib algorithms (:mod:`agents.train`): ARS, augmented random search, and
recurrent PPO (an LSTM policy)."""
ALGORITHMS = (*SB3_ALGORITHMS, *CONTRIB_ALGORITHMS, "cma")
"""Every agent: the SB3 and sb3-contrib algorithms and CMA-ES (:mod:`agents.es`)."""
ACTION_MODES = ("flap", "gain")

CONFIG_FORMAT = "rocket-attitude/train-config/2"
"""The ``format`` tag of a saved ``config.json``. Version 1 evaluated on the nominal flight
(``eval.episodes``, ``eval.seed``); :func:`load_config` reads it with the validation set's
defaults instead."""
_CONFIG_FORMAT_1 = "rocket-attitude/train-config/1"

TRAINING_SEEDS = range(0, 1_000_000)
"""The seeds a run may train with (``TrainConfig.seed``): the benchmark's validation and test
flights draw from other seeds (``agents.flightsets.SEED_RANGES``)."""

RESUMABLE_FIELDS = (
    "total_timesteps",
    "requested_timesteps",
    "progress_bar",
    "torch_threads",
    "verbose",
)
"""Fields that a resumed run may change: the budget (to extend a run) and how it is shown
and run. Everything else must equal the saved config, or the resumed run would not be the
run the config describes."""

_DEFAULT_WEIGHTS = RewardWeights()


# --- checks -------------------------------------------------------------------------------


def _reward_weight(default: float, doc: str) -> Any:
    """A reward weight of the env (``rocket_env.RewardWeights``): finite and >= 0."""
    return ranged(default, None, 0.0, math.inf, doc, high_open=True)


# --- sections -----------------------------------------------------------------------------
@dataclass(frozen=True)
class EnvConfig(Section):
    """The ``RocketAttitude-v0`` env a run trains on.

    Two kinds of fields: those that define the agent's interface with the env, which every
    flight of the agent keeps (the action mode, the observation's ``error_integral``, the
    integration's ``substeps``, the plan and the reward weights of the returns it is scored
    by), and the training conditions (``randomize``, ``disturbances``, ``fault``: domain
    randomisation), which only training flies. :meth:`flight` drops the training
    conditions: the evaluation during training and every later flight of the model
    (``agents.evaluate.evaluate``, the benchmark) fly ``flight()``, under their own
    conditions (the nominal flight, or rockets and faults they name).

    Parameters
    ----------
    action_mode : {"gain", "flap"}
        ``"gain"``: the agent schedules the thesis loop's gains K_R, K_P in [0, 20];
        ``"flap"``: it commands the two flaps directly (±10°). Default ``"gain"``.
    plan : {"ramped", "stepped", "random"}
        Flight plan: Table 7.1 (ramped, the env's default), Table 3.1 (stepped), or
        ``"random"``, a new plan drawn by the env at every reset
        (``rocket_env.plans.random_plan``; the benchmark's training plan).
    substeps : int
        RK4 steps per 0.1 s control period, in [1, 1000]. Default 10 (the env's).
    reward_roll, reward_pitch, reward_effort, reward_band : float
        The env's reward weights (``rocket_env.RewardWeights``), each finite and >= 0.
        Defaults 1, 1, 0.05 and 0, the env's.
    error_integral : bool
        Append the errors' time integrals to the observation (the env's ``error_integral``).
        Default False, the env's.
    randomize : bool
        Train on a new rocket each episode, drawn by the env from its default ranges
        (``rocket_env.randomization.RandomizationConfig()``; the env's ``randomize=True``).
        Default False: the thesis rocket every episode.
    disturbances : Disturbances or None
        Disturbance, sensor and servo options of the training env
        (``rocket_env.disturbances.Disturbances``: gusts, turbulence, gyro noise, a
        measurement delay...). Given as a ``Disturbances`` or a mapping of its fields and held
        as the env holds it (``rocket_env.disturbances.get_disturbances``): a frozen
        ``Disturbances``, or None when every option is off. :meth:`to_dict` and
        :attr:`disturbance_options` give the fields that differ from the defaults. Each value
        is checked by ``Disturbances`` itself (its messages name the option and its range).
        Default None: no disturbances.
    fault : str or None
        An actuator fault of the training env, a name of ``rocket_env.disturbances.FAULTS``
        (``"stuck-roll-flap"``, ``"weak-pitch-flap"``, ``"slow-pitch-servo"``). Default None.
    gain_residual_octaves : float
        Gain mode only, in [0, 4]: with ``s > 0`` the agent's action ``r`` corrects
        thesis-7.2's gains, ``K = K_7.2(t) · 2^(s r)`` (:mod:`agents.residual`; ``r = 0``
        flies thesis-7.2), converted in training and whenever the model flies; the env
        itself is unchanged. Default 0: the action is the gain itself, ``K = 10 (a + 1)``.
    lead_realization : {"zoh", "tustin", "continuous"}
        How gain mode's lead network is realised (the env's ``lead_realization``,
        ``rocket_env.lead``): part of the agent's interface, kept by :meth:`flight`. Other
        than ``"zoh"`` (the default) only in gain mode, ``"continuous"`` without
        disturbances and fault.

    Examples
    --------
    >>> env = EnvConfig(randomize=True, disturbances={"gust_deg": 2.0}, fault="stuck-roll-flap")
    >>> env.disturbance_options
    {'gust_deg': 2.0}
    >>> sorted(k for k in env.make_kwargs() if k in ("randomize", "disturbances", "fault"))
    ['disturbances', 'fault', 'randomize']
    >>> env.flight() == EnvConfig()
    True
    >>> EnvConfig(disturbances={"delay_steps": 1.5})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: EnvConfig.disturbances: delay_steps=1.5 must be an integer in [0, 10] ...
    """

    action_mode: str = chosen("gain", ACTION_MODES, "what the actions set: gains or flaps")
    plan: str = chosen("ramped", (*PLANS, "random"), "the flight plan trained on")
    substeps: int = ranged(10, None, 1, MAX_SUBSTEPS, "RK4 steps per control period", integer=True)
    reward_roll: float = _reward_weight(_DEFAULT_WEIGHTS.roll, "roll error weight")
    reward_pitch: float = _reward_weight(_DEFAULT_WEIGHTS.pitch, "pitch error weight")
    reward_effort: float = _reward_weight(_DEFAULT_WEIGHTS.effort, "control effort weight")
    reward_band: float = _reward_weight(_DEFAULT_WEIGHTS.band, "in-band bonus weight")
    error_integral: bool = flag(False, "observe the errors' time integrals")
    randomize: bool = flag(False, "a new rocket each training episode")
    # Given as a mapping or a Disturbances; held as a Disturbances, or None when all off.
    disturbances: Disturbances | Mapping[str, Any] | None = None
    fault: str | None = chosen(None, (None, *sorted(FAULTS)), "an actuator fault, or None")
    gain_residual_octaves: float = ranged(
        0.0, None, 0.0, 4.0, "gain mode: act on thesis-7.2's gains, in octaves (0: absolute)"
    )
    lead_realization: str = chosen("zoh", LEAD_REALIZATIONS, "gain mode's lead network")

    def __post_init__(self) -> None:
        owner = type(self).__name__
        validate_ranges(self, owner=owner)
        if self.gain_residual_octaves and self.action_mode != "gain":
            raise ValueError(
                f"{owner}.gain_residual_octaves={self.gain_residual_octaves!r} needs "
                f"action_mode='gain', got {self.action_mode!r}"
            )
        lead = self.lead_realization
        if lead != "zoh" and self.action_mode != "gain":
            raise ValueError(
                f"{owner}.lead_realization={lead!r} needs action_mode='gain', got "
                f"action_mode={self.action_mode!r}"
            )
        value = self.disturbances
        if not isinstance(value, (Disturbances, Mapping, type(None))):
            raise ValueError(
                f"{owner}.disturbances={value!r} must be None or a mapping of Disturbances fields"
            )
        try:  # the env's own checks and messages (unknown names: TypeError)
            value = get_disturbances(value)
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"{owner}.disturbances: {exc}") from None
        object.__setattr__(self, "disturbances", value)  # frozen: the normal form, set once
        if lead == "continuous" and (value is not None or self.fault is not None):
            raise ValueError(
                f"{owner}.lead_realization='continuous' trains without disturbances and fault"
            )

    @property
    def disturbance_options(self) -> dict[str, Any]:
        """:attr:`disturbances` as a dict of the ``Disturbances`` fields that differ from
        their defaults (empty for none)."""
        d = self.disturbances
        if not isinstance(d, Disturbances):
            return {}
        default = Disturbances().as_dict()
        return {k: v for k, v in d.as_dict().items() if v != default[k]}

    def to_dict(self) -> dict[str, Any]:
        """The fields as plain JSON types; ``disturbances`` as an object (or None)."""
        out = super().to_dict()
        out["disturbances"] = None if self.disturbances is None else self.disturbance_options
        return out

    def flight(self) -> EnvConfig:
        """This env without its training conditions (randomize, disturbances, fault): the
        agent's interface (action mode, observation, substeps, plan, reward weights) on the
        nominal flight. What the evaluation during training and every later flight of the
        agent fly, adding their own rockets, disturbances or faults if any."""
        return dataclasses.replace(self, randomize=False, disturbances=None, fault=None)

    def make_kwargs(self, plan: str | None = None) -> dict[str, Any]:
        """Keyword arguments of ``gym.make(ENV_ID, ...)`` for this env.

        The training conditions are passed only when set (``randomize=True``,
        ``disturbances`` as a dict, ``fault`` as its name), so ``flight().make_kwargs()``
        holds none of them and the caller can add its own.

        Parameters
        ----------
        plan : str, optional
            Fly this flight plan instead of :attr:`plan` (for evaluation).
        """
        kwargs: dict[str, Any] = {
            "action_mode": self.action_mode,
            "flight_plan": self.plan if plan is None else plan,
            "substeps": self.substeps,
            "reward_weights": {
                "roll": self.reward_roll,
                "pitch": self.reward_pitch,
                "effort": self.reward_effort,
                "band": self.reward_band,
            },
            "error_integral": self.error_integral,
        }
        if self.randomize:
            kwargs["randomize"] = True
        if self.disturbances is not None:
            kwargs["disturbances"] = self.disturbance_options
        if self.fault is not None:
            kwargs["fault"] = self.fault
        if self.lead_realization != "zoh":
            kwargs["lead_realization"] = self.lead_realization
        return kwargs


@dataclass(frozen=True)
class EvalConfig(Section):
    """Periodic evaluation on the validation set (``agents.flightsets.validation_set``).

    The evaluations fly a fixed set of validation flights drawn like the training
    distribution (the training env's randomized rockets, plan, disturbances and fault) from
    seeds of their own, which neither training nor any test set of the benchmark uses
    (``agents.flightsets.SEED_RANGES``), in the agent's interface (:meth:`EnvConfig.flight`)
    with deterministic actions. Every evaluation flies the same flights, turbulence and gyro
    noise included, so evaluations differ only by the model. The best model by mean return
    over the validation flights is kept as ``best_model.zip``. A training env with nothing
    random (the thesis rocket on a fixed plan, no turbulence or gyro noise) has one
    validation flight: every other would be the same. Evaluations run at rollout
    boundaries, so the model evaluated at step N is the one checkpointed at N.

    Parameters
    ----------
    freq : int
        Env steps between evaluations, in [1, 1e9]. Default 7 500 (50 training flights).
    flights : int
        Validation flights per evaluation, in [1, 1000]. Default 8.
    """

    freq: int = ranged(7_500, None, 1, MAX_STEPS, "env steps between evaluations", integer=True)
    flights: int = ranged(8, None, 1, 1000, "validation flights per evaluation", integer=True)

    def __post_init__(self) -> None:
        validate_ranges(self, owner=type(self).__name__)


@dataclass(frozen=True)
class TrainConfig(Section):
    """Everything that defines one training run.

    Parameters
    ----------
    algo : {"ppo", "sac", "td3", "ars", "rppo", "cma"}
        The stable-baselines3 algorithm, the sb3-contrib one (``"ars"``, augmented random
        search; ``"rppo"``, recurrent PPO), or CMA-ES (:mod:`agents.es`).
    hyperparams : PPOParams, SACParams, TD3Params, ARSParams, RecurrentPPOParams or CMAParams
        The algorithm's hyperparameters; their type must be exactly the one of `algo`.
    env : EnvConfig
        The env trained on; the evaluations fly its nominal flight, ``env.flight()``
        (without the training conditions ``randomize``, ``disturbances``, ``fault``).
    total_timesteps : int
        Training budget (env steps), in [1, 1e9], a multiple of :attr:`rollout_steps`: for
        PPO and recurrent PPO of ``hyperparams.n_steps × n_envs`` (they train on whole
        rollouts, so any other budget would be overrun), otherwise of ``n_envs``;
        :meth:`with_timesteps` rounds any budget up to one. ARS flies whole iterations of
        ``2 × n_delta × n_eval_episodes`` flights, whose length depends on the rockets: it
        stops at the first iteration's end at or after the budget, and ``train_info.json``
        records the steps flown. Default 150 000;
        :func:`default_config` sets one per algorithm and mode.
    requested_timesteps : int or None
        The budget asked for, when :meth:`with_timesteps` rounded it up to
        `total_timesteps`; None when the two are the same. Recorded, not used.
    seed : int
        Seed of the algorithm (torch, numpy, Python) and of the training env, one of
        :data:`TRAINING_SEEDS`, [0, 999 999 - (n_envs - 1)] (training env ``i`` is seeded
        ``seed + i``, and every one of those seeds must be a training seed). Default 0.
    n_envs : int
        Training flights stepped together, in [1, 4096]: the native vector env
        (``agents.vecenv.RocketVecEnv``, one array step for all of them, disturbances and
        faults included; env ``i`` seeded ``seed + i``). PPO's rollout is then
        ``n_steps × n_envs`` env steps. ARS needs 1: it flies its candidates one flight at
        a time, and sb3-contrib's count of steps on several envs is not the steps flown.
        Default 1.
    eval : EvalConfig
        Periodic evaluation.
    checkpoint_freq : int
        Env steps between checkpoints (model, and replay buffer for SAC/TD3), in [1, 1e9];
        taken at the first rollout boundary at or after each multiple. Default 15 000.
    log_interval : int
        SB3's ``log_interval``: episodes (SAC, TD3), rollouts (PPO, recurrent PPO) or
        iterations (ARS) between log dumps, in [1, 1e6]. Default 1, one TensorBoard point
        per training flight (SAC, TD3), per rollout or per iteration (the mean of its
        flights).
    progress_bar : bool
        Show SB3's tqdm/rich progress bar. Default False.
    torch_threads : int
        ``torch.set_num_threads`` during training, in [1, 64]. Default 1: the networks are
        small and the env steps in the same process, so a second thread mostly contends
        for the second of the machine's two cores.
    verbose : int
        SB3's verbosity, 0 (quiet), 1 (log tables) or 2 (debug). Default 0.
    """

    algo: str  # one of ALGORITHMS: checked in __post_init__ (a field without a default)
    hyperparams: Hyperparams
    env: EnvConfig = field(default_factory=EnvConfig)
    total_timesteps: int = ranged(150_000, None, 1, MAX_STEPS, "env steps", integer=True)
    requested_timesteps: int | None = None  # in [1, total_timesteps]: __post_init__
    seed: int = 0  # training env i is seeded seed + i: its range depends on n_envs
    n_envs: int = ranged(1, None, 1, 4096, "training flights stepped together", integer=True)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint_freq: int = ranged(15_000, None, 1, MAX_STEPS, "env steps", integer=True)
    log_interval: int = ranged(1, None, 1, 10**6, "episodes or rollouts", integer=True)
    progress_bar: bool = flag(False, "show SB3's progress bar")
    torch_threads: int = ranged(1, None, 1, 64, "torch.set_num_threads", integer=True)
    verbose: int = ranged(0, None, 0, 2, "SB3's verbosity", integer=True)

    _SECTIONS: ClassVar[tuple[str, ...]] = ("env", "eval", "hyperparams")

    def __post_init__(self) -> None:
        owner = type(self).__name__
        check_choice("algo", self.algo, ALGORITHMS, owner=owner)
        validate_ranges(self, owner=owner)
        expected = HYPERPARAMS[self.algo]
        # Exactly: RecurrentPPOParams is a PPOParams, but not PPO's.
        if type(self.hyperparams) is not expected:
            raise ValueError(
                f"{owner}.hyperparams={self.hyperparams!r} is not {expected.__name__}, "
                f"which algo={self.algo!r} needs"
            )
        if not isinstance(self.env, EnvConfig):
            raise ValueError(f"{owner}.env={self.env!r} is not an EnvConfig")
        if not isinstance(self.eval, EvalConfig):
            raise ValueError(f"{owner}.eval={self.eval!r} is not an EvalConfig")
        if self.requested_timesteps is not None:
            top = self.total_timesteps
            check_int("requested_timesteps", self.requested_timesteps, 1, top, owner=owner)
        # Env i trains with seed + i: all of them must stay training seeds (TRAINING_SEEDS),
        # away from the validation and test flights' seeds.
        top_seed = TRAINING_SEEDS.stop - self.n_envs
        check_int("seed", self.seed, TRAINING_SEEDS.start, top_seed, owner=owner)
        hp = self.hyperparams
        if isinstance(hp, ARSParams) and self.n_envs != 1:
            raise ValueError(
                f"{owner}.n_envs={self.n_envs!r}: ARS needs n_envs=1 (it flies its candidates "
                "one flight at a time, and sb3-contrib counts the steps of several envs "
                "wrongly)"
            )
        if isinstance(hp, CMAParams) and self.env.gain_residual_octaves:
            raise ValueError(
                f"{owner}: env.gain_residual_octaves is for the SB3 and sb3-contrib agents; "
                "CMA-ES corrects thesis-7.2's gains with hyperparams.base='thesis-7.2'"
            )
        if isinstance(hp, CMAParams) and hp.faults and self.env.fault is not None:
            raise ValueError(
                f"{owner}: hyperparams.faults={hp.faults!r} deals faults to the training "
                f"rockets; it cannot be combined with env.fault={self.env.fault!r}"
            )
        if isinstance(hp, CMAParams) and hp.base != "none":
            mode = ES_BASE_MODES[hp.base]
            if self.env.action_mode != mode:
                what = "flap commands" if mode == "flap" else "gains"
                raise ValueError(
                    f"{owner}: hyperparams.base={hp.base!r} corrects a {mode}-mode "
                    f"controller's {what}; it needs env.action_mode={mode!r}, got "
                    f"{self.env.action_mode!r}"
                )
        if isinstance(hp, CMAParams) and self.env.randomize != (hp.train_rockets > 0):
            raise ValueError(
                f"{owner}: CMA-ES trains on randomized rockets exactly when env.randomize: "
                f"env.randomize={self.env.randomize!r} needs hyperparams.train_rockets "
                f"{'> 0' if self.env.randomize else '= 0'}, got {hp.train_rockets}"
            )
        rollout = self.rollout_steps
        if self.total_timesteps % rollout:
            raise ValueError(
                f"{owner}.total_timesteps={self.total_timesteps!r} is not a multiple of "
                f"{self._rollout_text} (TrainConfig.with_timesteps rounds a budget up to one)"
            )

    @property
    def rollout_steps(self) -> int:
        """Env steps of one rollout: (recurrent) PPO's ``hyperparams.n_steps × n_envs``;
        ``n_envs`` for the off-policy methods, which can stop after any step of their envs,
        and for ARS, whose iterations have no fixed length; for CMA-ES a
        generation, ``population × flights × 150`` (each flight counted as the nominal
        flight's 150 steps, whatever its rocket's)."""
        return _rollout_steps(self.hyperparams, self.n_envs)

    @property
    def _rollout_text(self) -> str:
        """What :attr:`rollout_steps` is, for messages."""
        hp = self.hyperparams
        if isinstance(hp, PPOParams):
            return (
                f"hyperparams.n_steps × n_envs = {hp.n_steps} × {self.n_envs} = "
                f"{self.rollout_steps} ({self.algo.upper()} trains on whole rollouts)"
            )
        if isinstance(hp, CMAParams):
            return (
                f"a generation, population × flights × {EPISODE_STEPS} = {hp.population} × "
                f"{hp.flights} × {EPISODE_STEPS} = {self.rollout_steps} (CMA-ES flies whole "
                "generations)"
            )
        return f"n_envs={self.n_envs} (each step steps every env)"

    def with_timesteps(self, timesteps: int, *, n_envs: int | None = None) -> TrainConfig:
        """Return a copy that trains for `timesteps` env steps, rounded up to whole rollouts.

        SB3's convention: any positive budget is accepted. PPO trains whole rollouts, so its
        budget becomes the next multiple of :attr:`rollout_steps` (SB3's ``learn`` would
        overrun to it too); the copy's ``total_timesteps`` is that multiple and its
        ``requested_timesteps`` the budget asked for, if they differ.

        Parameters
        ----------
        timesteps : int
            The budget, in [1, 1e9].
        n_envs : int, optional
            Also change :attr:`n_envs` (the rollout is then that of the new ``n_envs``).

        Raises
        ------
        ValueError
            If `timesteps` is not an integer in [1, 1e9] or rounds up past 1e9, or `n_envs`
            not allowed.

        Examples
        --------
        >>> cfg = default_config("ppo", "gain").with_timesteps(4_000)
        >>> cfg.total_timesteps, cfg.requested_timesteps
        (4500, 4000)
        >>> cfg = default_config("ppo", "gain").with_timesteps(4_000, n_envs=4)
        >>> cfg.rollout_steps, cfg.total_timesteps
        (6000, 6000)
        """
        check_int("timesteps", timesteps, 1, MAX_STEPS, owner="TrainConfig.with_timesteps")
        n = self.n_envs if n_envs is None else n_envs
        check_int("n_envs", n, 1, 4096, owner="TrainConfig.with_timesteps")
        rollout = _rollout_steps(self.hyperparams, n)
        rounded = -(-timesteps // rollout) * rollout
        if rounded > MAX_STEPS:
            raise ValueError(
                f"TrainConfig.with_timesteps: timesteps {timesteps:,} rounds up to {rounded:,} "
                f"(whole rollouts of {rollout:,}), past {MAX_STEPS:,}; ask for at most "
                f"{MAX_STEPS // rollout * rollout:,}"
            )
        return self.replace(
            n_envs=n,
            total_timesteps=rounded,
            requested_timesteps=None if rounded == timesteps else timesteps,
        )

    @property
    def action_mode(self) -> str:
        """The env's action mode, ``env.action_mode``."""
        return self.env.action_mode

    @property
    def off_policy(self) -> bool:
        """Whether the algorithm learns from a replay buffer (SAC, TD3)."""
        return self.algo in ("sac", "td3")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> TrainConfig:
        """Make a config from nested mappings (as :meth:`to_dict` gives, or read from JSON).

        ``algo`` is required; a missing section or field takes its default (for
        ``hyperparams``, the algorithm's defaults).

        Raises
        ------
        TypeError
            If a key, at any level, is unknown; naming it.
        ValueError
            If a value is outside its allowed range, or ``algo`` is missing.
        """
        if not isinstance(data, Mapping):
            raise TypeError(f"TrainConfig needs a mapping of its fields, got {data!r}")
        check_names(cls, data)
        if "algo" not in data:
            raise ValueError(f"TrainConfig needs 'algo', one of {', '.join(ALGORITHMS)}")
        algo = data["algo"]
        check_choice("algo", algo, ALGORITHMS, owner=cls.__name__)
        kwargs = dict(data)
        kwargs["hyperparams"] = HYPERPARAMS[algo].from_dict(data.get("hyperparams", {}))
        kwargs["env"] = EnvConfig.from_dict(data.get("env", {}))
        kwargs["eval"] = EvalConfig.from_dict(data.get("eval", {}))
        return cls(**kwargs)

    def replace(self, **changes: Any) -> TrainConfig:
        """Return a copy with `changes` applied; a section may be given as a mapping of the
        fields to change in it, e.g. ``replace(hyperparams={"gamma": 0.98})``.

        Raises
        ------
        TypeError
            If a key, at any level, is unknown; naming it.
        ValueError
            If a value is outside its allowed range.
        """
        check_names(type(self), changes)
        for name in self._SECTIONS:
            value = changes.get(name)
            if isinstance(value, Mapping):
                changes[name] = getattr(self, name).replace(**value)
        return dataclasses.replace(self, **changes)

    def differences(
        self, other: TrainConfig, ignore: Iterable[str] = ()
    ) -> dict[str, tuple[Any, Any]]:
        """The fields in which `other` differs from this config.

        Parameters
        ----------
        other : TrainConfig
            The config to compare.
        ignore : iterable of str
            Top-level field names to leave out.

        Returns
        -------
        dict of str to (value here, value in other)
            Keyed by dotted field name (``"hyperparams.gamma"``); empty if they agree.
        """
        skip = set(ignore)
        mine, theirs = _flatten(self.to_dict()), _flatten(other.to_dict())
        return {
            key: (mine.get(key), theirs.get(key))
            for key in sorted(set(mine) | set(theirs))
            if key.split(".")[0] not in skip and mine.get(key) != theirs.get(key)
        }

    def hparams(self) -> dict[str, bool | str | float | int]:
        """The config flattened for TensorBoard's HParams (``"hyperparams.gamma"``: 0.99);
        layer widths become text (``"64x64"``), an unset field ``"none"``."""
        out: dict[str, bool | str | float | int] = {}
        for key, value in _flatten(self.to_dict()).items():
            if isinstance(value, list):
                value = "x".join(map(str, value))
            elif value is None:  # TensorBoard takes no None (fault, disturbances unset)
                value = "none"
            out[key] = value
        return out


def _rollout_steps(hyperparams: Hyperparams, n_envs: int) -> int:
    """:attr:`TrainConfig.rollout_steps` of `hyperparams` on `n_envs` envs."""
    if isinstance(hyperparams, PPOParams):
        return hyperparams.n_steps * n_envs
    if isinstance(hyperparams, CMAParams):
        return hyperparams.population * hyperparams.flights * EPISODE_STEPS
    return n_envs


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


# --- defaults -----------------------------------------------------------------------------

# Budgets (env steps) per algorithm and action mode. Gain mode flies the thesis's loop, so the
# agent only schedules two gains; flap mode must learn the loop itself, statically unstable
# pitch included, and gets three times the budget. PPO, on-policy, gets more steps than the
# off-policy methods; its budgets are multiples of its n_steps = 1 500.
_DEFAULT_BUDGET: dict[tuple[str, str], int] = {
    ("ppo", "gain"): 300_000,
    ("ppo", "flap"): 900_000,
    ("sac", "gain"): 100_000,
    ("sac", "flap"): 300_000,
    ("td3", "gain"): 100_000,
    ("td3", "flap"): 300_000,
    # ARS: a gradient-free search like CMA-ES, on PPO's budgets (an iteration of the
    # default 16 flights is 2 400 steps); recurrent PPO: PPO's.
    ("ars", "gain"): 300_000,
    ("ars", "flap"): 900_000,
    ("rppo", "gain"): 300_000,
    ("rppo", "flap"): 900_000,
    # CMA-ES: gain mode, 200 generations of 48 candidates on 64 flights (_CMA_GAIN); flap
    # mode, 600 of them (_CMA_FLAP; docs/learners.md, "Two minutes" and "Longer searches":
    # 600 generations beat 300 on fresh validation flights in five seeds of five).
    ("cma", "gain"): 200 * 48 * 64 * EPISODE_STEPS,
    ("cma", "flap"): 600 * 24 * 64 * EPISODE_STEPS,
}

_CMA_FLAP: dict[str, Any] = {
    "policy": "scheduled",
    "schedule_on": "time",
    "population": 24,
    "train_rockets": 31,
    "sigma": 0.5,
    "validation_rockets": 32,
    "lost_penalty": 1.0,
}
"""CMA-ES's flap-mode defaults, changed from :class:`~agents.hyperparams.CMAParams`'s: a
linear law scheduled over the flight time, 24 candidates on 32 rockets, an initial step of
0.5. In three seeds the search with them beat the class's defaults on the validation rockets
and both test sets in each seed, and the same search with a step of 1 on both test sets in
each seed and on the validation rockets in two (docs/learners.md, "Two minutes")."""


_CMA_GAIN: dict[str, Any] = {
    **_CMA_FLAP,
    "sigma": 0.27,
    "population": 48,
    "knots": 6,
    "base": "thesis-7.2",
    "iae_weight": 0.1,
    "select_on": "objective",
}
"""CMA-ES's gain-mode defaults: residual gains on Table 7.2's schedule (``base``), the flap
defaults' time-scheduled law and rockets, the IAE weighed in the objective at 0.1 and the
best model chosen on the validation objective (docs/learners.md, "Residual gains by
CMA-ES"), with the search's settings an Optuna study chose (docs/tuning.md, "CMA-ES in gain
mode"): 48 candidates, 6 knots, an initial step of 0.27; over three seeds 74 of 128 fresh
validation flights beaten (the study's trial, step 0.269: 77) against the earlier 24
candidates, 3 knots and step 0.3's 64. Zero
weights fly thesis-7.2 exactly, and they "beat" it on every flight by the tie rule, so
choosing on the flights beaten would keep them; on absolute gains the search beat thesis-7.2
on at most 7 of 64 randomized flights."""


_RESIDUAL_OCTAVES = {
    ("ppo", "gain"): RESIDUAL_OCTAVES,
    ("sac", "gain"): RESIDUAL_OCTAVES,
    ("ars", "gain"): RESIDUAL_OCTAVES,
}
"""The agents whose default gain-mode actions correct thesis-7.2's gains, as measured for PPO,
SAC and ARS (docs/learners.md, "Residual gains", "SAC on residual gains" and "TD3 and ARS on
residual gains"); TD3 keeps absolute gains (measured: a lower IAE but a lower return on the
validation flights in each seed), recurrent PPO too (unmeasured)."""


def default_config(algo: str, action_mode: str = "gain", **changes: Any) -> TrainConfig:
    """The default config of `algo` in `action_mode`, with `changes` applied.

    In flap mode the env observes the errors' time integrals (``EnvConfig.error_integral``):
    with them a memoryless flap policy can have integral action, and PPO's then cuts the
    1–2° pitch steady-state error it keeps without them to under 1° on average
    (``docs/benchmark.md``). PPO, SAC and ARS in gain mode act on thesis-7.2's gains
    (``EnvConfig.gain_residual_octaves = 1``): with it PPO-gain's IAE falls below
    thesis-7.2's in three seeds of three, where with absolute gains it stays about 1.5 times
    it (``docs/learners.md``, "Residual gains"), and SAC-gain's validation IAE in three seeds
    of three is below its absolute gains' ("SAC on residual gains"); so do ARS's, whose
    validation return is higher too ("TD3 and ARS on residual gains"). CMA-ES in flap mode
    searches a linear law scheduled over the flight time (3 knots) with 24 candidates on 32
    training rockets and an initial step of 0.5 for 600 generations, where
    :class:`~agents.hyperparams.CMAParams`'s defaults are a linear law, 12 candidates, 8
    rockets and a step of 1 (``docs/learners.md``, "Two minutes" and "Longer searches"); in
    gain mode a law of 6 knots corrects Table 7.2's gains (``base="thesis-7.2"``) on the same
    flights, 48 candidates for 200 generations, its objective weighing the IAE
    (``docs/learners.md``, "Residual gains by CMA-ES"; ``docs/tuning.md``, "CMA-ES in gain
    mode").

    Parameters
    ----------
    algo : {"ppo", "sac", "td3", "ars", "rppo", "cma"}
        The algorithm.
    action_mode : {"gain", "flap"}, optional
        The env's action mode. Default ``"gain"``.
    **changes
        As for :meth:`TrainConfig.replace`: fields, or sections as mappings of the fields
        to change (``hyperparams={"net_arch": (16, 16)}``).

    Returns
    -------
    TrainConfig

    Raises
    ------
    TypeError
        If a key in `changes` is unknown.
    ValueError
        If `algo`, `action_mode` or a changed value is not allowed.
    """
    check_choice("algo", algo, ALGORITHMS, owner="default_config")
    check_choice("action_mode", action_mode, ACTION_MODES, owner="default_config")
    hyperparams = HYPERPARAMS[algo]()
    es = isinstance(hyperparams, CMAParams)
    if es:
        hyperparams = hyperparams.replace(**(_CMA_FLAP if action_mode == "flap" else _CMA_GAIN))
    # CMA-ES trains on randomized rockets (CMAParams.train_rockets); a generation is its
    # rollout, and it validates every 5 generations and checkpoints every 10.
    generation = _rollout_steps(hyperparams, 1)
    base = TrainConfig(
        algo=algo,
        hyperparams=hyperparams,
        # A flap policy needs the error integrals for integral action (docs/benchmark.md).
        env=EnvConfig(
            action_mode=action_mode,
            error_integral=action_mode == "flap",
            randomize=es,
            gain_residual_octaves=_RESIDUAL_OCTAVES.get((algo, action_mode), 0.0),
        ),
        total_timesteps=_DEFAULT_BUDGET[algo, action_mode],
        eval=EvalConfig(freq=5 * generation) if es else EvalConfig(),
        checkpoint_freq=10 * generation if es else TrainConfig.checkpoint_freq,
    )
    if not changes:
        return base
    if es and isinstance(changes.get("hyperparams"), Mapping):
        # A changed generation keeps the budget, validations and checkpoints in generations.
        hp = base.hyperparams.replace(**changes.pop("hyperparams"))
        env = changes.pop("env", {})
        scaled = _rollout_steps(hp, 1)
        base = dataclasses.replace(
            base,
            hyperparams=hp,
            env=base.env.replace(**env) if isinstance(env, Mapping) else env,
            total_timesteps=base.total_timesteps // generation * scaled,
            eval=EvalConfig(freq=5 * scaled),
            checkpoint_freq=10 * scaled,
        )
    return base.replace(**changes) if changes else base


# --- files --------------------------------------------------------------------------------


def save_config(config: TrainConfig, path: str | os.PathLike[str]) -> None:
    """Write `config` as JSON at `path` (atomically), with the package versions.

    The file holds ``{"format": CONFIG_FORMAT, "config": config.to_dict(), "versions":
    package_versions()}``; the seed is ``config["seed"]``.
    """
    record = {"format": CONFIG_FORMAT, "config": config.to_dict(), "versions": package_versions()}
    with atomic_open(path) as f:
        json.dump(record, f, indent=2, allow_nan=False)
        f.write("\n")


def load_config(path: str | os.PathLike[str]) -> TrainConfig:
    """Read a config written by :func:`save_config`.

    Raises
    ------
    FileNotFoundError
        If `path` does not exist.
    ValueError
        If it is not such a file, naming it and the problem.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"config file {p} does not exist")
    try:
        record = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"config file {p} is not valid JSON: {exc}") from exc
    if not isinstance(record, dict) or record.get("format") not in (
        CONFIG_FORMAT,
        _CONFIG_FORMAT_1,
    ):
        raise ValueError(f"config file {p} is not a {CONFIG_FORMAT} file")
    try:
        data = record["config"]
        if record["format"] == _CONFIG_FORMAT_1:  # its nominal-flight evaluation is gone
            data = {**data, "eval": {"freq": data.get("eval", {}).get("freq", EvalConfig.freq)}}
        return TrainConfig.from_dict(data)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"config file {p} holds an invalid config: {exc}") from exc
