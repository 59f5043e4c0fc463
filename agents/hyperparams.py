"""The hyperparameters of each learning algorithm, one config section each: PPO, SAC and TD3
(stable-baselines3), ARS and recurrent PPO (sb3-contrib), all trained by :mod:`agents.train`,
and CMA-ES (:mod:`agents.es`), their fields declared with their allowed ranges
(:mod:`rocket_env.fields`) and checked when made.

Examples
--------
>>> SACParams().gamma, PPOParams().n_steps
(0.99, 1500)
>>> TD3Params(policy_delay=0)
Traceback (most recent call last):
...
ValueError: TD3Params.policy_delay=0 is outside the allowed range [1, 100]
>>> ARSParams(n_delta=4, n_top=6)
Traceback (most recent call last):
...
ValueError: ARSParams.n_top=6 is outside the allowed range [1, 4] (at most n_delta)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from agents.sections import EPISODE_STEPS, MAX_STEPS, Section
from rocket_env.disturbances import FAULTS
from rocket_env.fields import (
    check_choice,
    check_int,
    chosen,
    flag,
    is_int,
    is_number,
    ranged,
    validate_ranges,
)
from rocket_env.plans import PLANS

__all__ = [
    "ARS_POLICIES",
    "COUPLINGS",
    "ES_BASES",
    "ES_BASE_MODES",
    "RESIDUAL_OCTAVES",
    "ES_POLICIES",
    "ES_SELECTIONS",
    "HYPERPARAMS",
    "LR_SCHEDULES",
    "SCHEDULE_VARIABLES",
    "CMAParams",
    "Hyperparams",
    "ARSParams",
    "PPOParams",
    "RecurrentPPOParams",
    "SACParams",
    "TD3Params",
]

ES_POLICIES = ("linear", "scheduled", "mlp")
ES_BASE_MODES = {"lqr": "flap", "thesis-7.2": "gain"}
"""The controllers a CMA-ES policy can be a residual on (``CMAParams.base``), each with the
action mode it corrects: the LQR's flap commands, thesis-7.2's gains."""
ES_BASES = ("none", *ES_BASE_MODES)
RESIDUAL_OCTAVES = 1.0
"""The octaves of the residual gains (``agents.residual``) the agents fly by default:
PPO-gain's and SAC-gain's ``EnvConfig.gain_residual_octaves`` and CMA-ES's
``base="thesis-7.2"``."""
ES_SELECTIONS = ("beaten", "objective")
SCHEDULE_VARIABLES = ("time", "qbar")
COUPLINGS = ("decoupled", "full", "none")
LR_SCHEDULES = ("constant", "linear")
ARS_POLICIES = ("linear", "mlp")


def _net_arch(
    owner: str, value: Any, name: str = "net_arch", layers: int = 8, widest: int = 4096
) -> None:
    if (
        not isinstance(value, tuple)
        or not 1 <= len(value) <= layers
        or not all(is_int(v) and 1 <= v <= widest for v in value)
    ):
        raise ValueError(
            f"{owner}.{name}={value!r} is not a tuple of 1 to {layers} layer widths, "
            f"each an integer in [1, {widest}]"
        )


@dataclass(frozen=True)
class PPOParams(Section):
    """Hyperparameters of PPO (stable-baselines3 ``PPO``, ``MlpPolicy``).

    Parameters
    ----------
    learning_rate : float
        Adam step size, in (0, 1]. Default 3e-4 (PPO paper, SB3).
    lr_schedule : {"constant", "linear"}
        ``"linear"`` anneals the step size from `learning_rate` to 0 over the run (SB3's
        ``LinearSchedule``, as rl-zoo3's ``lin_3e-4``), which settles the final policy;
        ``"constant"`` keeps it. Default ``"constant"`` (SB3).
    n_steps : int
        Env steps per rollout, in [2, 1e7]. Default 1 500: ten whole flights, so that every
        rollout holds complete episodes of all three maneuver windows.
    batch_size : int
        Mini-batch size, in [2, n_steps]. Default 150, one flight's worth: ten mini-batches
        per epoch.
    n_epochs : int
        Passes over each rollout, in [1, 100]. Default 10 (SB3).
    gamma : float
        Discount, in (0, 1]. Default 0.99: a horizon of about 100 steps (10 s), long enough
        to see a maneuver's consequences across its 5 s window.
    gae_lambda : float
        GAE lambda, in [0, 1]. Default 0.95 (SB3).
    clip_range : float
        PPO's ratio clip, in (0, 1]. Default 0.2 (SB3).
    ent_coef : float
        Entropy bonus, in [0, 1]. Default 0 (SB3).
    vf_coef : float
        Value-loss weight, in (0, 10]. Default 0.5 (SB3).
    max_grad_norm : float
        Gradient clip, in (0, 1e3]. Default 0.5 (SB3).
    log_std_init : float
        Initial log standard deviation of the Gaussian policy, in [-5, 2]. Default -0.5
        (std 0.61): with SB3's 0 (std 1) most exploratory actions would land on the clip at
        ±1, a bang-bang gain or flap schedule.
    net_arch : tuple of int
        Hidden layer widths of the policy and value networks (separate, tanh). Default
        ``(64, 64)`` (SB3).
    """

    learning_rate: float = ranged(3e-4, None, 0.0, 1.0, "Adam step size", low_open=True)
    lr_schedule: str = chosen("constant", LR_SCHEDULES, "the step size over the run")
    n_steps: int = ranged(10 * EPISODE_STEPS, None, 2, 10**7, "rollout length", integer=True)
    batch_size: int = EPISODE_STEPS  # in [2, n_steps]: checked in __post_init__
    n_epochs: int = ranged(10, None, 1, 100, "passes over each rollout", integer=True)
    gamma: float = ranged(0.99, None, 0.0, 1.0, "discount", low_open=True)
    gae_lambda: float = ranged(0.95, None, 0.0, 1.0, "GAE lambda")
    clip_range: float = ranged(0.2, None, 0.0, 1.0, "PPO's ratio clip", low_open=True)
    ent_coef: float = ranged(0.0, None, 0.0, 1.0, "entropy bonus")
    vf_coef: float = ranged(0.5, None, 0.0, 10.0, "value-loss weight", low_open=True)
    max_grad_norm: float = ranged(0.5, None, 0.0, 1e3, "gradient clip", low_open=True)
    log_std_init: float = ranged(-0.5, None, -5.0, 2.0, "initial log std of the policy")
    net_arch: tuple[int, ...] = (64, 64)

    def __post_init__(self) -> None:
        owner = type(self).__name__
        validate_ranges(self, owner=owner)
        check_int("batch_size", self.batch_size, 2, self.n_steps, owner=owner)
        _net_arch(owner, self.net_arch)


@dataclass(frozen=True)
class RecurrentPPOParams(PPOParams):
    """Hyperparameters of recurrent PPO (sb3-contrib ``RecurrentPPO``, ``MlpLstmPolicy``).

    PPO's fields, with PPO's defaults (:class:`PPOParams`; `net_arch` is then the layers
    after the LSTM), and the LSTM's. The policy carries a memory from step to step, reset
    at each flight's start: what a flight whose sensors lag (``delay_steps``) or whose
    actuator fails needs, where the observation alone does not tell the state.

    Parameters
    ----------
    lstm_hidden_size : int
        Units of each LSTM layer, in [1, 1024]. Default 64 (RL Baselines3 Zoo's recurrent
        PPO settings for the classic-control tasks; sb3-contrib's 256 is sized for
        images).
    n_lstm_layers : int
        Stacked LSTM layers, in [1, 4]. Default 1 (sb3-contrib).
    shared_lstm : bool
        One LSTM for the actor and the critic. Default False (sb3-contrib).
    enable_critic_lstm : bool
        A separate LSTM for the critic; at most one of this and `shared_lstm` (with
        neither, the critic sees the observation only). Default True (sb3-contrib).
    """

    lstm_hidden_size: int = ranged(64, None, 1, 1024, "units per LSTM layer", integer=True)
    n_lstm_layers: int = ranged(1, None, 1, 4, "stacked LSTM layers", integer=True)
    shared_lstm: bool = flag(False, "one LSTM for actor and critic")
    enable_critic_lstm: bool = flag(True, "a critic LSTM of its own")

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.shared_lstm and self.enable_critic_lstm:
            raise ValueError(
                f"{type(self).__name__}: shared_lstm=True and enable_critic_lstm=True "
                "exclude each other (a shared LSTM serves the critic already); set one False"
            )


@dataclass(frozen=True)
class _OffPolicyParams(Section):
    """The fields SAC and TD3 share, in the order both declare them (their own follow)."""

    learning_rate: float = ranged(3e-4, None, 0.0, 1.0, "Adam step size", low_open=True)
    buffer_size: int = ranged(300_000, None, 1, 10**8, "replay capacity", integer=True)
    learning_starts: int = ranged(
        10 * EPISODE_STEPS, None, 0, MAX_STEPS, "random steps first", integer=True
    )
    batch_size: int = ranged(256, None, 1, 100_000, "mini-batch size", integer=True)
    tau: float = ranged(0.005, None, 0.0, 1.0, "target averaging", low_open=True)
    gamma: float = ranged(0.99, None, 0.0, 1.0, "discount", low_open=True)
    train_freq: int = ranged(1, None, 1, 100_000, "env steps per update", integer=True)
    gradient_steps: int = ranged(1, None, 1, 100_000, "gradient steps per update", integer=True)


@dataclass(frozen=True)
class SACParams(_OffPolicyParams):
    """Hyperparameters of SAC (stable-baselines3 ``SAC``, ``MlpPolicy``).

    Parameters
    ----------
    learning_rate : float
        Adam step size of actor, critics and entropy coefficient, in (0, 1]. Default 3e-4
        (SAC paper, SB3).
    buffer_size : int
        Replay buffer capacity (transitions), in [1, 1e8]. Default 300 000: at least the
        default budgets, so no experience is overwritten; about 30 MB per saved buffer.
    learning_starts : int
        Uniform-random steps before learning, in [0, 1e9]. Default 1 500: ten random flights
        fill the buffer with every phase of the flight (rail, burn, coast) first.
    batch_size : int
        Mini-batch size, in [1, 1e5]. Default 256 (SAC paper, SB3).
    tau : float
        Target-network averaging coefficient, in (0, 1]. Default 0.005 (SB3).
    gamma : float
        Discount, in (0, 1]. Default 0.99 (about 100 steps, 10 s).
    train_freq : int
        Env steps between updates, in [1, 1e5]. Default 1.
    gradient_steps : int
        Gradient steps per update, in [1, 1e5]. Default 1 (one per env step).
    ent_coef : str or float
        ``"auto"`` (learnt, SB3's default), ``"auto_<initial value>"``, or a fixed
        coefficient >= 0.
    target_entropy : str or float
        ``"auto"`` (−2, minus the action dimension) or a number.
    net_arch : tuple of int
        Hidden layer widths of the actor and of each critic (ReLU). Default ``(256, 256)``
        (SAC paper, SB3).
    """

    ent_coef: str | float = "auto"
    target_entropy: str | float = "auto"
    net_arch: tuple[int, ...] = (256, 256)

    def __post_init__(self) -> None:
        owner = type(self).__name__
        validate_ranges(self, owner=owner)
        _net_arch(owner, self.net_arch)
        ec = self.ent_coef
        if isinstance(ec, str):
            ok = ec == "auto" or (ec.startswith("auto_") and _positive_float(ec[5:]))
        else:
            ok = is_number(ec) and ec >= 0
        if not ok:
            raise ValueError(
                f"{owner}.ent_coef={ec!r} is not 'auto', 'auto_<number > 0>' or a number >= 0"
            )
        te = self.target_entropy
        if not (te == "auto" or is_number(te)):
            raise ValueError(f"{owner}.target_entropy={te!r} is not 'auto' or a finite number")


def _positive_float(text: str) -> bool:
    try:
        value = float(text)
    except ValueError:
        return False
    return math.isfinite(value) and value > 0


@dataclass(frozen=True)
class TD3Params(_OffPolicyParams):
    """Hyperparameters of TD3 (stable-baselines3 ``TD3``, ``MlpPolicy``).

    Parameters
    ----------
    learning_rate : float
        Adam step size, in (0, 1]. Default 1e-3 (TD3 paper, SB3).
    buffer_size : int
        Replay buffer capacity, in [1, 1e8]. Default 300 000 (see :class:`SACParams`).
    learning_starts : int
        Uniform-random steps before learning, in [0, 1e9]. Default 1 500 (ten flights).
    batch_size : int
        Mini-batch size, in [1, 1e5]. Default 256.
    tau : float
        Target-network averaging coefficient, in (0, 1]. Default 0.005 (TD3 paper).
    gamma : float
        Discount, in (0, 1]. Default 0.99.
    train_freq : int
        Env steps between updates, in [1, 1e5]. Default 1.
    gradient_steps : int
        Gradient steps per update, in [1, 1e5]. Default 1.
    policy_delay : int
        Critic updates per actor update, in [1, 100]. Default 2 (TD3 paper).
    target_policy_noise : float
        Std of the target-policy smoothing noise, in [0, 1]. Default 0.2 (TD3 paper).
    target_noise_clip : float
        Clip of that noise, in [0, 1]. Default 0.5 (TD3 paper).
    action_noise_sigma : float
        Std of the Gaussian exploration noise added to the actions (action units, the box
        is [-1, 1]), in [0, 1]; 0 for none. Default 0.1 (TD3 paper; SB3 adds none unless
        asked).
    net_arch : tuple of int
        Hidden layer widths of actor and critics (ReLU). Default ``(256, 256)``, as SAC's,
        instead of SB3's ``(400, 300)``: the same capacity for the comparison, and cheaper
        on two CPU cores.
    """

    # TD3's own default step size; the field keeps its place, first.
    learning_rate: float = ranged(1e-3, None, 0.0, 1.0, "Adam step size", low_open=True)
    policy_delay: int = ranged(2, None, 1, 100, "critic updates per actor update", integer=True)
    target_policy_noise: float = ranged(0.2, None, 0.0, 1.0, "target smoothing noise std")
    target_noise_clip: float = ranged(0.5, None, 0.0, 1.0, "clip of that noise")
    action_noise_sigma: float = ranged(0.1, None, 0.0, 1.0, "exploration noise std")
    net_arch: tuple[int, ...] = (256, 256)

    def __post_init__(self) -> None:
        owner = type(self).__name__
        validate_ranges(self, owner=owner)
        _net_arch(owner, self.net_arch)


@dataclass(frozen=True)
class ARSParams(Section):
    """Hyperparameters of ARS, augmented random search (sb3-contrib ``ARS``).

    Each iteration flies the current weights perturbed by ``±delta_std × δ_k`` for
    ``k = 1..n_delta`` (``2 n_delta`` candidates, `n_eval_episodes` training flights each),
    and steps the weights along the `n_top` best directions, the step scaled by the spread
    of their returns (Mania et al. 2018, V1-t: no observation normalization, as the other
    learners here fly the env's scaled observations). Like CMA-ES it needs no gradients of
    the policy, but it scores candidates by their training return rather than against
    thesis-7.2, and its population is flown one flight at a time.

    Parameters
    ----------
    policy : {"linear", "mlp"}
        ``"linear"``: ``clip(W x, -1, 1)``, sb3-contrib's ``LinearPolicy`` (no bias, as in
        the ARS paper); ``"mlp"``: ``tanh`` of a ReLU MLP of `net_arch`, its
        ``MlpPolicy``. Default ``"linear"``.
    net_arch : tuple of int
        Hidden layer widths of the ``"mlp"`` policy (ignored by ``"linear"``). Default
        ``(16,)`` (RL Baselines3 Zoo's ARS settings for Pendulum).
    n_delta : int
        Random directions per iteration, in [1, 1024]. Default 8 (sb3-contrib).
    n_top : int or None
        Best directions kept for the step, in [1, n_delta]; None for all `n_delta`.
        Default None (sb3-contrib).
    learning_rate : float
        Step size, in (0, 10]. Default 0.02 (ARS paper, sb3-contrib).
    delta_std : float
        Std of the weight perturbations, in (0, 10]. Default 0.05 (sb3-contrib).
    zero_policy : bool
        Start from zero weights (the ARS paper), else from torch's initialisation seeded
        by the run's seed. Default True (sb3-contrib).
    n_eval_episodes : int
        Training flights per candidate, in [1, 100]. Default 1 (sb3-contrib).
    """

    policy: str = chosen("linear", ARS_POLICIES, "the policy's form")
    net_arch: tuple[int, ...] = (16,)
    n_delta: int = ranged(8, None, 1, 1024, "random directions per iteration", integer=True)
    n_top: int | None = None  # in [1, n_delta] or None: checked in __post_init__
    learning_rate: float = ranged(0.02, None, 0.0, 10.0, "step size", low_open=True)
    delta_std: float = ranged(0.05, None, 0.0, 10.0, "perturbation std", low_open=True)
    zero_policy: bool = flag(True, "start from zero weights")
    n_eval_episodes: int = ranged(1, None, 1, 100, "flights per candidate", integer=True)

    def __post_init__(self) -> None:
        owner = type(self).__name__
        validate_ranges(self, owner=owner)
        _net_arch(owner, self.net_arch)
        if self.n_top is not None:
            check_int("n_top", self.n_top, 1, self.n_delta, owner=owner, unit="at most n_delta")

    @property
    def top(self) -> int:
        """The directions the step uses: `n_top`, or `n_delta` when it is None."""
        return self.n_delta if self.n_top is None else self.n_top

    @property
    def flights(self) -> int:
        """Training flights per iteration: ``2 × n_delta × n_eval_episodes``."""
        return 2 * self.n_delta * self.n_eval_episodes


@dataclass(frozen=True)
class CMAParams(Section):
    """Hyperparameters of CMA-ES over a policy's weights (:mod:`agents.es`, ``cmaes.CMA``).

    Each generation flies the whole population on every training flight (the nominal rocket
    and `train_rockets` randomized ones, each on every plan of `plans`) as one native
    vector-env batch per plan, and scores each candidate by how far it is from beating the
    thesis's Table 7.2 controller on those flights (``docs/learners.md``). The defaults below
    are the class's; :func:`agents.config.default_config` flies a time-scheduled law
    (``policy="scheduled"``, ``schedule_on="time"``) with ``population=24``,
    ``train_rockets=31``, ``sigma=0.5`` (``docs/learners.md``, "Two minutes"),
    ``validation_rockets=32`` and ``lost_penalty=1`` (``docs/learners.md``, "Losses of
    control") in flap mode, and in gain mode the same law on the same rockets as residual
    gains (``base="thesis-7.2"``, ``iae_weight=0.1``, ``select_on="objective"``;
    ``docs/learners.md``, "Residual gains by CMA-ES") with ``population=48``, ``knots=6`` and
    ``sigma=0.27`` (an Optuna study's: ``docs/tuning.md``, "CMA-ES in gain mode").

    Parameters
    ----------
    policy : {"linear", "scheduled", "mlp"}
        ``"linear"``: each action is a clipped affine function of the observation;
        ``"scheduled"``: the same with its weights interpolated linearly between `knots`
        values over `schedule_on`; ``"mlp"``: a small torch MLP (tanh hidden layers,
        `hidden`) of the whole observation. In gain mode the action is the gain pair, so
        the policy maps the observation to the gains. Default ``"linear"``.
    coupling : {"decoupled", "full", "none"}
        Linear and scheduled policies: ``"decoupled"``, each action sees its own channel's
        observations (error, rate, flap, command, error integral) and the shared ones (time,
        dynamic pressure); ``"full"``, all of them; ``"none"``, none: each action is its
        constant, or with ``policy="scheduled"`` its knots' values interpolated over
        `schedule_on`, an open-loop schedule (on residual gains with ``schedule_on="time"``,
        a correction of Table 7.2's schedule by time alone; an ablation,
        ``docs/learners.md``). Ignored by ``"mlp"``.
        Default ``"decoupled"``.
    schedule_on : {"time", "qbar"}
        The scheduled policy's variable: flight time (``obs[8]``, 0 to 15 s) or dynamic
        pressure (``obs[9]``, in 350 lbf/ft^2). Default ``"qbar"``.
    knots : int
        Knots of the scheduled policy, evenly spaced over [0, 1] of the scaled variable, in
        [2, 16]. Default 3.
    hidden : tuple of int
        Hidden layer widths of the MLP, 1 to 4 layers of 1 to 256. Default ``(8,)``.
    population : int
        Candidates per generation, in [4, 1024]. Default 12.
    sigma : float
        Initial step size of the search (weights are in action units per observation unit),
        in (0, 100]. Default 1.
    train_rockets : int
        Randomized training rockets besides the nominal one, in [0, 256], drawn once per run
        from the env's default ranges with the run's seed (a stream of its own, disjoint from
        the validation and evaluation flights). Default 7.
    plans : tuple of str
        The training flight plans: thesis plans by name (``rocket_env.plans.PLANS``) and
        ``"random"``, a random plan for each training rocket (``rocket_env.plans.random_plan``),
        drawn at its reset from its seed (``agents.es_flights.training_seeds``), so fixed for
        the run. Default ``("ramped", "stepped")``, both thesis plans.
    validation_rockets : int
        Validation flights per plan, in [1, 1000]: the validation set on which
        ``best_model.zip`` is chosen. Default 16 (flap mode's is 32).
    lost_penalty : float
        The objective's cost of losing control, in [0, 100]. Above 0, a training flight on
        which a candidate loses control (``rocket_env.metrics.LossBounds``) counts as a
        flight not beaten, whatever its windows, and adds ``lost_penalty`` times the share
        of the flight flown after the loss; 0 leaves losses out of the objective. Default 0
        (flap mode's is 1). Validation never counts a lost flight as beaten.
    faults : tuple of str
        Named actuator faults (``rocket_env.disturbances.FAULTS``) in the training and
        validation flights: the randomized training rockets are dealt in turn to healthy
        flight and to each fault (rocket ``i`` of ``1..train_rockets`` to
        ``(None, *faults)[i % (1 + len(faults))]``; the nominal rocket flies healthy), and so
        are the validation rockets (rocket ``i`` from 0), each group one batch per plan with
        thesis-7.2 under the same fault; the flights per generation stay
        :attr:`flights`. Every fault needs a rocket of each kind: ``train_rockets >=
        len(faults)`` and ``validation_rockets >= 1 + len(faults)``. It cannot be combined
        with the training env's own ``fault``.
        Default ``()``, none (``docs/learners.md``, "Training on faults").
    base : {"none", "lqr", "thesis-7.2"}
        ``"none"``: the policy's output is the action. ``"lqr"`` (flap mode only): a
        residual policy, whose output is added to the flap commands of the gain-scheduled LQR
        (``baselines.lqr.LQRPolicy``, designed on the thesis rocket, as the benchmark flies
        it) and the sum clipped to [-1, 1]; zero weights fly the LQR exactly
        (``docs/learners.md``, "Residual on the LQR"). ``"thesis-7.2"`` (gain mode only):
        residual gains, the policy's output ``r`` scaling Table 7.2's gains at the
        observation's flight time by ``2^r`` (``agents.residual.residual_to_action`` at one
        octave, as PPO-gain's); zero weights fly thesis-7.2 exactly (``docs/learners.md``,
        "Residual gains by CMA-ES"). Default ``"none"``.
    iae_weight : float
        The objective's weight of each flight's IAE (per window, in units of its maneuver size
        times its length, capped at 10), beside the count of flights not beaten and the
        hinges, in [0, 100]. Default 0.001: a tie-break; at 10 the IAE leads
        (``docs/learners.md``, "Lower IAE than the LQR").
    select_on : {"beaten", "objective"}
        How ``best_model.zip`` is chosen among the validated means: ``"beaten"``, the most
        validation flights beaten with control kept, then the lower validation objective;
        ``"objective"``, the lower validation objective alone (with a large `iae_weight`,
        the lower IAE). Default ``"beaten"``.
    """

    policy: str = chosen("linear", ES_POLICIES, "the policy's form")
    coupling: str = chosen("decoupled", COUPLINGS, "what each action sees")
    schedule_on: str = chosen("qbar", SCHEDULE_VARIABLES, "the scheduled policy's variable")
    knots: int = ranged(3, None, 2, 16, "knots of the scheduled policy", integer=True)
    hidden: tuple[int, ...] = (8,)
    population: int = ranged(12, None, 4, 1024, "candidates per generation", integer=True)
    sigma: float = ranged(1.0, None, 0.0, 100.0, "initial step size", low_open=True)
    train_rockets: int = ranged(7, None, 0, 256, "randomized training rockets", integer=True)
    plans: tuple[str, ...] = ("ramped", "stepped")
    validation_rockets: int = ranged(16, None, 1, 1000, "validation flights", integer=True)
    lost_penalty: float = ranged(0.0, None, 0.0, 100.0, "the objective's cost of a loss")
    base: str = chosen("none", ES_BASES, "the controller the policy's output adds to")
    faults: tuple[str, ...] = ()
    iae_weight: float = ranged(1e-3, None, 0.0, 100.0, "the objective's weight of the IAE")
    select_on: str = chosen("beaten", ES_SELECTIONS, "how best_model.zip is chosen")

    def __post_init__(self) -> None:
        owner = type(self).__name__
        validate_ranges(self, owner=owner)
        _net_arch(owner, self.hidden, "hidden", 4, 256)
        if (
            not isinstance(self.plans, tuple)
            or not self.plans
            or len(set(self.plans)) != len(self.plans)
        ):
            raise ValueError(f"{owner}.plans={self.plans!r} is not a tuple of distinct plans")
        for plan in self.plans:
            check_choice("plans", plan, (*PLANS, "random"), owner=owner)
        if not isinstance(self.faults, tuple) or len(set(self.faults)) != len(self.faults):
            raise ValueError(f"{owner}.faults={self.faults!r} is not a tuple of distinct faults")
        for fault in self.faults:
            check_choice("faults", fault, tuple(FAULTS), owner=owner)
        if self.faults and (
            self.train_rockets < len(self.faults) or self.validation_rockets < 1 + len(self.faults)
        ):
            raise ValueError(
                f"{owner}.faults={self.faults!r} needs a randomized training rocket and a "
                f"validation rocket for each fault and a healthy validation rocket: "
                f"train_rockets >= {len(self.faults)} and validation_rockets >= "
                f"{1 + len(self.faults)}, got {self.train_rockets} and {self.validation_rockets}"
            )

    @property
    def flights(self) -> int:
        """Training flights of one candidate per generation: rockets × plans."""
        return (1 + self.train_rockets) * len(self.plans)


Hyperparams = PPOParams | RecurrentPPOParams | SACParams | TD3Params | ARSParams | CMAParams
"""Any of the algorithms' hyperparameter sections."""
HYPERPARAMS: dict[str, type[Hyperparams]] = {
    "ppo": PPOParams,
    "sac": SACParams,
    "td3": TD3Params,
    "ars": ARSParams,
    "rppo": RecurrentPPOParams,
    "cma": CMAParams,
}
"""The hyperparameter section of each algorithm name (``TrainConfig.algo``)."""
