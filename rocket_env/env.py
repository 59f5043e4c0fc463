"""``RocketAttitude-v0``: roll and pitch control of the thesis rocket from ignition to apogee."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

import rocket_env._kernel as _kernel
from rocket_env import metrics as _metrics
from rocket_env import periods, plant
from rocket_env.disturbances import (
    Disturbances,
    Fault,
    FlightDisturbances,
    direct_fault,
    disturbed_spec,
    fault_onset_step,
    fault_table,
    get_disturbances,
    get_fault,
)
from rocket_env.fields import check_choice, check_flag, check_int, check_number
from rocket_env.flights import (
    INFO_KEYS,
    INTEGRAL_OBS_NAMES,
    OBS_NAMES,
    OBS_SCALES,
    DirectFlights,
    FlightTables,
    direct_flights,
    flight_tables,
    with_plan,
)
from rocket_env.lead import LEAD_REALIZATIONS, LeadFilter
from rocket_env.metrics import LossBounds
from rocket_env.params import CONTROL_PERIOD_S, RocketParams, field_names
from rocket_env.plans import FlightPlan, RandomPlanConfig, get_plan, random_plan
from rocket_env.profile import FlightProfile
from rocket_env.randomization import FlightSampler, RandomizationConfig, env_sampler
from rocket_env.specs import StepSpec

MAX_GAIN = 20.0  # the thesis's cap on K_R, K_P (§6)
FAR_ACTION = _kernel.FAR_ACTION  # beyond +-1.5 a gain-mode action is likely a raw gain
NO_EPISODE = (
    "step() called with no episode running (before reset() or after the episode ended); "
    "call reset()"
)
OBS_BOUND = 100.0  # observations are clipped to +-100 scale units
REWARD_ERROR_CAP = 5.0  # a lost channel costs at most 5 maneuver sizes a step
SETTLING_BAND = 0.05  # docs/metrics.md: settled within 5 % of the maneuver's size


def observation_matrix(limit_rad: float) -> np.ndarray:
    """``(9, 10)``: the observation's state-dependent part, ``x @ M`` (see ``## Observation
    Space``; errors are command minus angle, the flaps are divided by the limit)."""
    s = OBS_SCALES
    m = np.zeros((plant.N_STATES, len(OBS_NAMES)))
    m[plant.ROLL, 0] = -1.0 / s["roll_error"]
    m[plant.PITCH, 1] = -1.0 / s["pitch_error"]
    m[3, 2] = 1.0 / s["roll_rate"]
    m[8, 3] = 1.0 / s["pitch_rate"]
    m[plant.FLAPS[0], 4] = 1.0 / limit_rad
    m[plant.FLAPS[1], 5] = 1.0 / limit_rad
    return m


def observe(
    x: np.ndarray, offset: np.ndarray, matrix: np.ndarray, integral: np.ndarray | None = None
) -> np.ndarray:
    """The observation of state ``x`` (``(9,)``), float32, clipped to ``±OBS_BOUND``;
    ``offset`` is ``FlightTables.obs_offset`` at the step ``k``. With ``error_integral`` the
    errors' integrals (``(2,)``, ``T e / S`` summed per period) follow as the last two entries.
    The compiled step (``rocket_env._kernel``) does the same arithmetic."""
    values = x @ matrix + offset
    if integral is not None:
        values = np.concatenate([values, integral], axis=-1)
    obs = values.astype(np.float32)
    np.minimum(obs, OBS_BOUND, out=obs)
    return np.maximum(obs, -OBS_BOUND, out=obs)


def check_actions(action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """An action (or a batch) as a new float64 array of ``shape``, clipped to ``[-1, 1]``.

    Raises
    ------
    ValueError
        If the shape differs or a value is not finite (for a batch ``(n, 2)``, naming the
        first env whose action is not).
    """
    a = np.array(action, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"action must have shape {shape}, got {a.shape}")
    finite = all(map(math.isfinite, a.tolist())) if a.ndim == 1 else np.isfinite(a).all()
    if not finite and a.ndim == 2:  # a vector env's: name the first env with a bad action
        i = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
        raise ValueError(f"action of env {i} must be finite, got {a[i].tolist()}")
    if not finite:
        raise ValueError(f"action must be finite, got {a.tolist()}")
    return a


def gain_to_action(gain: npt.ArrayLike) -> np.ndarray:
    """The gain-mode action that flies the gains ``K`` (K_R, K_P): ``a = K / 10 - 1``.

    ``action_mode="gain"`` maps an action ``a`` in ``[-1, 1]`` to ``K = 10 (a + 1)`` in
    ``[0, 20]`` (the thesis's cap). Vectorised: any shape, e.g. ``(2,)`` or ``(n, 2)``.

    Raises
    ------
    ValueError
        If a gain is not finite or lies outside ``[0, 20]``.

    Examples
    --------
    >>> gain_to_action([5.0, 13.0])
    array([-0.5,  0.3])
    """
    k = np.asarray(gain, dtype=np.float64)
    if not np.all(np.isfinite(k)) or np.any(k < 0.0) or np.any(k > MAX_GAIN):
        raise ValueError(f"gain must be finite and in [0, {MAX_GAIN:g}], got {k.tolist()}")
    action: np.ndarray = k / (MAX_GAIN / 2.0) - 1.0
    return action


def action_to_gain(action: npt.ArrayLike) -> np.ndarray:
    """The gains ``K`` that a gain-mode action flies: ``K = 10 (a + 1)``, the action first
    clipped to ``[-1, 1]`` as the env's step clips it (so ``a = 5`` flies ``K = 20``).
    Vectorised: any shape. The inverse of :func:`gain_to_action` on the box.

    Raises
    ------
    ValueError
        If an action is not finite.

    Examples
    --------
    >>> action_to_gain([-0.5, 0.3])
    array([ 5., 13.])
    """
    a = np.asarray(action, dtype=np.float64)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a.tolist()}")
    gain: np.ndarray = (MAX_GAIN / 2.0) * (np.clip(a, -1.0, 1.0) + 1.0)
    return gain


_INTEGRAL_SCALE = CONTROL_PERIOD_S / np.array([OBS_SCALES["roll_error"], OBS_SCALES["pitch_error"]])


def step_info(
    roll: float, pitch: float, roll_flap: float, pitch_flap: float, row: Sequence[float]
) -> dict[str, Any]:
    """The per-step info of ``## Info`` (without ``metrics``) from the state's angles and
    flaps (rad) and the step's ``FlightTables.info_table`` row (the compiled step does the
    same)."""
    deg = 180.0 / math.pi
    time_s, alt, vel, qbar, roll_cmd, pitch_cmd = row
    return {
        "time_s": time_s,
        "altitude_ft": alt,
        "velocity_fps": vel,
        "qbar_psf": qbar,
        "roll_deg": roll * deg,
        "pitch_deg": pitch * deg,
        "roll_cmd_deg": roll_cmd,
        "pitch_cmd_deg": pitch_cmd,
        "roll_flap_deg": roll_flap * deg,
        "pitch_flap_deg": pitch_flap * deg,
    }


def loss_info(lost_step: int) -> dict[str, Any]:
    """The final info's ``lost_control`` and ``lost_control_time_s`` (the control time of
    sample ``k``, as the tables have it) from the step at which control was lost (-1:
    never)."""
    lost = lost_step >= 0
    return {
        "lost_control": lost,
        "lost_control_time_s": lost_step * CONTROL_PERIOD_S if lost else None,
    }


def reward_scale(plan: FlightPlan) -> tuple[float, float]:
    """``(1 / S_roll, 1 / S_pitch)`` (1/rad): the plan's maneuver sizes of ``## Rewards``."""
    roll_size, pitch_size = plan.maneuver_sizes_deg
    return 1.0 / math.radians(roll_size), 1.0 / math.radians(pitch_size)


def trajectory_of(time_s: np.ndarray, states: np.ndarray, cmd: np.ndarray) -> _metrics.Trajectory:
    """A flight's :class:`~rocket_env.metrics.Trajectory` (degrees) from its control times,
    plant states ``(n, 9)`` and commands ``(n, 2)`` (rad) at those times."""
    x = np.degrees(states)
    c = np.degrees(cmd)
    return _metrics.Trajectory(
        time_s=time_s,
        roll_deg=x[:, plant.ROLL],
        pitch_deg=x[:, plant.PITCH],
        roll_cmd_deg=c[:, 0],
        pitch_cmd_deg=c[:, 1],
        roll_flap_deg=x[:, plant.FLAPS[0]],
        pitch_flap_deg=x[:, plant.FLAPS[1]],
    )


def flight_frame(
    time_s: np.ndarray,
    states: np.ndarray,
    cmd: np.ndarray,
    *,
    altitude_ft: float,
    velocity_fps: float,
    flap_limit_deg: float,
    n_steps: int,
) -> np.ndarray:
    """The ``render_mode="rgb_array"`` frame of a flight so far (``rocket_env.render``, imported
    here so that the env imports without matplotlib): its control times, plant states
    ``(n, 9)`` and commands ``(n, 2)`` (rad) at those times (:func:`trajectory_of`), its
    altitude and velocity now, its flap limit and its number of steps to apogee (the time
    axis). The single env and the vector env render through it."""
    from rocket_env.render import render_frame

    tr = trajectory_of(time_s, states, cmd)
    return render_frame(
        tr.time_s,
        tr.roll_deg,
        tr.pitch_deg,
        tr.roll_cmd_deg,
        tr.pitch_cmd_deg,
        tr.roll_flap_deg,
        tr.pitch_flap_deg,
        flap_limit_deg=flap_limit_deg,
        t_end_s=n_steps * CONTROL_PERIOD_S,
        altitude_ft=altitude_ft,
        velocity_fps=velocity_fps,
    )


def window_metrics(
    trajectory: _metrics.Trajectory,
    finished: bool,
    flap_limit_deg: float,
    windows: Sequence[_metrics.Window],
) -> dict[str, _metrics.WindowMetrics]:
    """The metrics of a flight so far on the ``windows`` of its plan (``FlightPlan.windows``),
    those it covers (see :meth:`RocketAttitudeEnv.flight_metrics`)."""
    t_end = float(trajectory.time_s[-1])
    covered = []
    for w in windows:
        if w.end_s <= t_end + 1e-9:
            covered.append(w)
        elif finished and w.start_s + 1.0 <= t_end - 1e-9:
            covered.append(dataclasses.replace(w, end_s=t_end))
    return _metrics.flight_metrics(trajectory, covered, flap_limit_deg=flap_limit_deg)


def step_spec(
    table: _kernel.Table,
    cmd: np.ndarray,
    obs_offset: np.ndarray,
    info_table: np.ndarray,
    env: RocketAttitudeEnv,
) -> StepSpec:
    """What the compiled step (``rocket_env._kernel.Flight`` and ``Batch``) reads: the plant
    table and the flight's tabulated rows (``FlightTables``' ``cmd``, ``obs_offset``,
    ``info_table``, or a vector env's stack of them), with ``env``'s flap limit, action mode,
    lead filter, reward, observation and loss-of-control settings, by name
    (:class:`~rocket_env.specs.StepSpec`)."""
    lead, w = env._lead, env.reward_weights
    b0, b1, a1 = (tuple(float(v) for v in c) for c in (lead.b0, lead.b1, lead.a1))
    return StepSpec(
        table=table,
        cmd=cmd,
        obs_offset=obs_offset,
        obs_matrix=env._obs_matrix,
        info_table=info_table,
        info_keys=INFO_KEYS,
        check_actions=check_actions,
        flap_limit=env._limit,
        flap_drive=env._flap_drive,
        gain_mode=env.action_mode == "gain",
        lead_b0=(b0[0], b0[1]),
        lead_b1=(b1[0], b1[1]),
        lead_a1=(a1[0], a1[1]),
        lead_continuous=lead.realization == "continuous",
        lead_gain=(float(lead.gain[0]), float(lead.gain[1])),
        lead_zero=(float(lead.zero[0]), float(lead.zero[1])),
        lead_pole=(float(lead.pole[0]), float(lead.pole[1])),
        max_gain=MAX_GAIN,
        reward_scale=env._reward_scale,
        reward_weights=(w.roll, w.pitch, w.effort, w.band),
        reward_error_cap=REWARD_ERROR_CAP,
        settling_band=SETTLING_BAND,
        integral_scale=(float(_INTEGRAL_SCALE[0]), float(_INTEGRAL_SCALE[1])),
        error_integral=env.error_integral,
        obs_bound=OBS_BOUND,
        loss_bounds=(env.loss_bounds.roll_deg, env.loss_bounds.pitch_deg),
        terminate_on_loss=env.terminate_on_loss,
    )


class FlightMetrics(Mapping[str, dict[str, Any]]):
    """``info["metrics"]`` at an episode's last step: per maneuver window of the plan, its
    :meth:`~rocket_env.metrics.WindowMetrics.as_dict` (:func:`window_metrics` of the flight).

    A read-only mapping that computes the metrics when it is first read, not at the step: a
    flight's metrics cost about as much as its 150 steps, and most episodes' are never read
    (``dict(info["metrics"])`` gives a plain dict, for JSON). It holds a copy of the flight's
    states, so a later ``reset`` does not change it.
    """

    def __init__(
        self,
        time_s: np.ndarray,
        states: np.ndarray,
        cmd: np.ndarray,
        finished: bool,
        flap_limit_deg: float,
        windows: Sequence[_metrics.Window],
    ) -> None:
        self._flight = (time_s, states.copy(), cmd, finished, flap_limit_deg, tuple(windows))
        self._values: dict[str, dict[str, Any]] | None = None

    def windows(self) -> dict[str, _metrics.WindowMetrics]:
        """The metrics as :class:`~rocket_env.metrics.WindowMetrics`, computed now."""
        time_s, states, cmd, finished, limit, windows = self._flight
        return window_metrics(trajectory_of(time_s, states, cmd), finished, limit, windows)

    def _computed(self) -> dict[str, dict[str, Any]]:
        if self._values is None:
            self._values = {name: m.as_dict() for name, m in self.windows().items()}
        return self._values

    def __getitem__(self, window: str) -> dict[str, Any]:
        return self._computed()[window]

    def __iter__(self) -> Iterator[str]:
        return iter(self._computed())

    def __len__(self) -> int:
        return len(self._computed())

    def __repr__(self) -> str:
        return f"FlightMetrics({self._computed()!r})"


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward's terms (see the env's ``## Rewards``); all must be >= 0.

    ``band`` (default 0, off) pays, per channel, for an error inside the settling band
    (docs/metrics.md: 5 % of the maneuver's size): a reward for settling, the benchmark's
    own measure.
    """

    roll: float = 1.0
    pitch: float = 1.0
    effort: float = 0.05
    band: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            check_number(f.name, getattr(self, f.name), 0.0, math.inf, owner="RewardWeights")


class RocketAttitudeEnv(gym.Env[np.ndarray, np.ndarray]):
    r"""Roll and pitch attitude control of the rocket of R. E. Jones's thesis.

    ## Description

    A 7 ft, 1.14 slug rocket flies vertically: an Aerotech L1150R motor burns for 3.17 s,
    then it coasts to apogee at about 15.08 s, where control stops and the chute opens. Speed,
    dynamic pressure, mass and inertia change all the time (thesis Table 3.1). Four flaps,
    each limited to ±10°, are driven by servos ``1/(s^2 + 10 s + 40)`` in two channels, roll
    and pitch. The roll channel is a near double integrator whose authority grows with
    dynamic pressure; the short-period pitch channel is statically unstable in the thesis's
    coefficients. While the motor burns, the exhaust damps roll and pitch (jet damping,
    lost at burnout). Until it has climbed the launch rail the rocket's attitude is held.
    The task is to follow a flight plan: by default Table 7.1's (roll ramped to 90° over
    0-3 s; pitch ramped to 10° over 5-7 s and back over 10-12 s).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``, scaled inside ``step``. Finite actions outside the box are
    clipped to it; a non-finite action raises ``ValueError``. In gain mode an action beyond
    ±1.5 is warned of once (``UserWarning``): raw gains passed as actions fly as K = 20.
    :func:`gain_to_action` and :func:`action_to_gain` convert.

    | mode (``action_mode``) | index | meaning | scaled to |
    |---|---|---|---|
    | ``"flap"`` (default) | 0, 1 | roll, pitch flap commands | ±10° (the servo settles there) |
    | ``"gain"`` | 0, 1 | roll, pitch gains K_R, K_P | [0, 20]: K = 10 (a + 1), a = K/10 - 1 |

    In ``"gain"`` mode the env runs the thesis's loop itself: the angle error goes through
    the lead network (roll ``4(s+0.2)/(s+10)``, pitch ``27(s+0.4)/(s+20)``, ZOH at 0.1 s) and
    the agent's gain, ``e_a = K · Lead(z)(command − angle)``, so the agent chooses the gain
    schedule step by step. ``lead_realization`` says how the lead network is realised:
    ``"zoh"`` (the default, as above), ``"tustin"`` (the bilinear transform at 0.1 s) or
    ``"continuous"`` (the network integrated with the plant: ``e_a(t) = K Lead(s)(command −
    angle(t))`` within each period, ``K`` and the command held; without disturbances and
    faults only). ``rocket_env.lead`` has the forms.

    ## Observation Space

    ``Box(-100, 100, (10,), float32)``, what the gyros, the servos and the schedule know,
    each divided by its scale (values past ±100 scales, far outside the small-angle model's
    validity, are clipped):

    | index | observation | scale (value 1 means) |
    |---|---|---|
    | 0 | roll error, command − roll angle | 90° |
    | 1 | pitch error, command − pitch angle | 10° |
    | 2 | roll rate | 90°/s |
    | 3 | pitch rate | 10°/s |
    | 4 | roll flap deflection | 10° (the limit) |
    | 5 | pitch flap deflection | 10° (the limit) |
    | 6 | roll command | 90° |
    | 7 | pitch command | 10° |
    | 8 | flight time | 15 s |
    | 9 | dynamic pressure | 350 lbf/ft² |

    With ``error_integral=True`` the observation is ``(12,)``: two more entries, the time
    integrals of the errors since ignition, ``I_k = 0.1 s · Σ_{j=1..k} e_j`` (the error at
    the end of each step), each divided by its error's scale times 1 s (10 = a 1-scale error
    held for 10 s). They give a memoryless policy the integral action that removes the
    steady-state error: the pitch channel needs a trim flap that changes along the flight.

    ## Rewards

    Each step, with the angles and commands at the step's end and ``lim`` the flap limit:

    ``r = −w_roll min(|e_roll| / S_roll, 5) − w_pitch min(|e_pitch| / S_pitch, 5)
    − w_effort ((δ_roll/lim)² + (δ_pitch/lim)²) / 2
    + w_band (1[|e_roll| < 0.05 S_roll] + 1[|e_pitch| < 0.05 S_pitch]) / 2``

    ``S_roll, S_pitch`` are the plan's maneuver sizes (largest |command|, 90° and 10° for the
    thesis plans). The cap at 5 keeps a lost (diverging) channel from swamping the returns: the
    pitch channel is statically unstable, so a bad policy's pitch error grows without bound.
    Weights ``RewardWeights(roll=1, pitch=1, effort=0.05, band=0)`` by default. The band term
    (off by default) rewards being inside the settling band (docs/metrics.md), the
    benchmark's measure of settling; it is off in the learning agents' default configs too
    (``EnvConfig.reward_band``).

    ## Starting State

    On the pad at ignition (t = 0): attitude, rates and flaps all zero. By default every
    episode flies the same rocket (``params``). With ``randomize=True`` (or a
    ``RandomizationConfig``) each ``reset`` draws a new rocket around ``params`` through
    ``self.np_random``, so ``reset(seed=s)`` gives the same flight bit for bit, in any process;
    the reset's ``info`` then also holds ``params`` (the drawn fields that differ, by name) and
    ``velocity_scale``. ``docs/model.md`` has the ranges drawn. With ``flight_plan="random"``
    the plan is drawn at every reset too (after the rocket; ``docs/flight-plans.md``), and so
    are the random disturbances (turbulence, gyro noise).

    ## Episode End

    ``terminated`` at the last control sample before apogee (150 steps, t = 15.0 s, for the
    thesis rocket; a randomised rocket's apogee comes earlier or later): control stops at
    apogee. The registered ``TimeLimit`` (300 steps) only guards against a parameter set that
    flies much longer; it ``truncates``.

    **Loss of control.** A flight is lost at the first control sample after ignition where
    ``|command − angle|`` passes its channel's bound (``loss_bounds``, a ``LossBounds``):
    20° in pitch, where the linear short-period model about vertical flight stops holding,
    and 360° in roll, a pure rotation about the axis whose bound says the loop has run away
    (``docs/flight-plans.md`` gives the reasons). By default a lost flight flies on to
    apogee; with ``terminate_on_loss=True`` the episode is ``terminated`` at that sample.

    ## Info

    Every step: ``time_s``, ``altitude_ft``, ``velocity_fps``, ``qbar_psf``, ``roll_deg``,
    ``pitch_deg``, ``roll_cmd_deg``, ``pitch_cmd_deg``, ``roll_flap_deg``,
    ``pitch_flap_deg``. At the last step also ``metrics``: per maneuver window of the plan
    (``flight_plan.windows``; for the thesis plans roll 0-5 s, pitch-up 5-10 s, pitch-return
    10-15 s) the overshoot, settling time, steady-state error, IAE, time at the flap limit and
    effort of ``rocket_env.metrics``, as a read-only ``FlightMetrics`` mapping that computes
    them when first read (``dict()`` it for JSON); and beside it ``lost_control`` (bool) and
    ``lost_control_time_s`` (s, or None; ``## Episode End``). With ``randomize`` on, the
    reset's info also holds ``params`` and ``velocity_scale`` (``## Starting State``); with
    ``flight_plan="random"``, ``flight_plan``, the plan drawn (``FlightPlan.as_dict()``).

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | ``render_mode`` | ``None`` | ``"rgb_array"``: attitude picture and strip charts |
    | ``action_mode`` | ``"flap"`` | ``"flap"`` or ``"gain"`` (above) |
    | ``flight_plan`` | ``"ramped"`` | ``"stepped"``, ``"random"``, a ``RandomPlanConfig``, a |
    | | | ``FlightPlan`` or rows ``(t, roll, pitch)``; ``"random"``: a new plan each reset |
    | ``params`` | ``RocketParams()`` | the rocket; each field may also be a keyword |
    | ``reward_weights`` | ``RewardWeights()`` | or a mapping of its fields |
    | ``substeps`` | 10 | RK4 steps per 0.1 s control period |
    | ``randomize`` | ``False`` | a new rocket each reset: ``True``, a ``RandomizationConfig`` |
    | ``error_integral`` | ``False`` | append the errors' integrals to the observation (above) |
    | ``disturbances`` | ``None`` | a ``Disturbances`` or a mapping (below) |
    | ``fault`` | ``None`` | a fault's name, a ``Fault`` or a mapping (below) |
    | ``loss_bounds`` | ``LossBounds()`` | roll 360°, pitch 20° (``## Episode End``) or a mapping |
    | ``terminate_on_loss`` | ``False`` | end the episode when control is lost |
    | ``lead_realization`` | ``"zoh"`` | gain mode's lead network: ``"zoh"``, ``"tustin"``, |
    | | | ``"continuous"`` (above); other than ``"zoh"`` needs ``action_mode="gain"`` |

    ``disturbances`` (gusts, turbulence, sensor and servo errors) and ``fault`` (a stuck or
    weak flap, a slow servo) are all off by default, and with them off the env is bit for bit
    the env without them; ``docs/model.md`` has their options, units and ranges, and
    ``rocket_env.disturbances`` the models. ``randomize`` also takes a mapping of
    ``RandomizationConfig`` fields (over its defaults), ``disturbances`` of ``Disturbances``
    fields. Unknown keywords raise ``TypeError`` naming them; bad values raise ``ValueError``
    naming the field, the value and the allowed range.

    ## Vectorized environment

    ``gym.make_vec("RocketAttitude-v0", num_envs=N, vectorization_mode="vector_entry_point")``
    (the default mode of ``make_vec`` for this id) builds ``rocket_env.vector``'s native
    vector env: the ``N`` states as one ``(9, N)`` array through this env's own compiled step
    (``rocket_env._kernel``), the same keywords (``disturbances`` and ``fault`` too, each env
    drawing its own turbulence and gyro noise; not yet with ``randomize`` or one rocket per
    env, refused with ``ValueError``), Gymnasium's ``NEXT_STEP`` autoreset by default
    (``autoreset_mode="SameStep"`` on request); with the same seeds it flies the same flights
    as ``N`` of these envs, bit for bit, random plans included (one per env). Its infos and
    ``render()`` are ``SyncVectorEnv``'s of these envs (Gymnasium's batched infos with their
    masks, a tuple of frames), except that its infos leave out ``metrics``. ``"sync"`` and
    ``"async"`` wrap copies of this env as usual, and fly every combination.

    ## Version History

    * v0: the thesis rocket, both action modes, stepped and ramped plans; randomised flights
      (``randomize``); disturbances, sensor errors and actuator faults
      (``disturbances``, ``fault``); the native vector env; random flight plans
      (``flight_plan="random"``) and loss of control (``loss_bounds``,
      ``terminate_on_loss``).

    Examples
    --------
    >>> import gymnasium as gym
    >>> import rocket_env  # registers RocketAttitude-v0
    >>> env = gym.make("RocketAttitude-v0", action_mode="gain")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, obs.dtype
    ((10,), dtype('float32'))
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    >>> round(info["time_s"], 1)
    0.1
    >>> env = gym.make("RocketAttitude-v0", randomize=True)
    >>> obs, info = env.reset(seed=0)
    >>> 0.9 <= info["velocity_scale"] <= 1.1
    True
    >>> env.unwrapped.params.thrust_lbf == info["params"]["thrust_lbf"]
    True
    >>> env = gym.make(
    ...     "RocketAttitude-v0",
    ...     disturbances={"turbulence_deg": 1.0, "gyro_noise_dps": 0.2, "delay_steps": 1},
    ...     fault="stuck-roll-flap",
    ... )
    >>> obs, info = env.reset(seed=0)
    >>> env.unwrapped.fault.onset_s
    3.17
    >>> env = gym.make("RocketAttitude-v0", flight_plan="random", terminate_on_loss=True)
    >>> obs, info = env.reset(seed=0)
    >>> info["flight_plan"] == env.unwrapped.flight_plan.as_dict()
    True
    >>> obs, reward, terminated, truncated, info = env.step([0.0, 1.0])  # pitch flap hard over
    >>> "lost_control" in info  # only at the last step
    False
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        action_mode: str = "flap",
        flight_plan: str | FlightPlan | RandomPlanConfig | Any = "ramped",
        params: RocketParams | Mapping[str, Any] | None = None,
        reward_weights: RewardWeights | Mapping[str, float] | None = None,
        substeps: int = 10,
        randomize: bool | RandomizationConfig | Mapping[str, float] = False,
        error_integral: bool = False,
        disturbances: Disturbances | Mapping[str, Any] | None = None,
        fault: str | Fault | Mapping[str, Any] | None = None,
        loss_bounds: LossBounds | Mapping[str, float] | None = None,
        terminate_on_loss: bool = False,
        lead_realization: str = "zoh",
        **overrides: Any,
    ) -> None:
        unknown = sorted(set(overrides) - set(field_names()))
        if unknown:
            raise TypeError(
                f"RocketAttitudeEnv got unknown keyword argument(s): {', '.join(unknown)}"
            )
        check_choice("render_mode", render_mode, (None, *self.metadata["render_modes"]))
        check_choice("action_mode", action_mode, ("flap", "gain"))
        check_int("substeps", substeps, 1, periods.MAX_SUBSTEPS)
        check_flag("error_integral", error_integral)
        check_flag("terminate_on_loss", terminate_on_loss)
        check_choice("lead_realization", lead_realization, LEAD_REALIZATIONS)
        if lead_realization != "zoh" and action_mode != "gain":
            raise ValueError(
                f"lead_realization={lead_realization!r} needs action_mode='gain': "
                f"action_mode={action_mode!r} runs no lead network"
            )
        if params is None:
            params = RocketParams()
        elif isinstance(params, Mapping):
            params = RocketParams.from_mapping(params)
        if isinstance(reward_weights, Mapping):
            reward_weights = RewardWeights(**reward_weights)
        self.params: RocketParams = params.replace(**overrides) if overrides else params
        self.nominal_params: RocketParams = self.params  # randomised flights scatter around it
        self._sampler: FlightSampler | None = env_sampler(randomize, self.nominal_params)
        # A random plan is drawn at every reset; until the first, the first plan of seed 0.
        self._plan_config: RandomPlanConfig | None = None
        if isinstance(flight_plan, RandomPlanConfig) or (
            isinstance(flight_plan, str) and flight_plan == "random"
        ):
            self._plan_config = (
                flight_plan if isinstance(flight_plan, RandomPlanConfig) else RandomPlanConfig()
            )
            flight_plan = random_plan(np.random.default_rng(0), self._plan_config)
        self.flight_plan: FlightPlan = get_plan(flight_plan)
        if isinstance(loss_bounds, Mapping):
            loss_bounds = LossBounds(**loss_bounds)
        self.loss_bounds: LossBounds = loss_bounds or LossBounds()
        self.terminate_on_loss = terminate_on_loss
        self.reward_weights = reward_weights or RewardWeights()
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.substeps = substeps
        self.error_integral = error_integral
        self.obs_names = OBS_NAMES + (INTEGRAL_OBS_NAMES if error_integral else ())
        self.disturbances: Disturbances | None = get_disturbances(disturbances)
        self.fault: Fault | None = get_fault(fault)
        if lead_realization == "continuous" and (
            self.disturbances is not None or self.fault is not None
        ):
            raise ValueError(
                "lead_realization='continuous' flies without disturbances and faults "
                f"(got disturbances={self.disturbances!r}, fault={self.fault!r}): the sensor "
                "errors are samples, and the servo options and faults act on a held drive"
            )
        self.lead_realization = lead_realization

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(
            -OBS_BOUND, OBS_BOUND, shape=(len(self.obs_names),), dtype=np.float32
        )
        self._integral = np.zeros(2)
        self._lead = LeadFilter(CONTROL_PERIOD_S, realization=lead_realization)
        self._state = np.zeros(plant.N_STATES)  # the buffer behind _x, stepped in place
        # The compiled step (rocket_env._kernel.Flight) holds the step counter and steps every
        # flight (its Python oracle is tests/python_step.py).
        self._disturbed = self.disturbances is not None or self.fault is not None
        # The continuous lead integrates each period piece by piece from the flight's table,
        # so a randomized rocket's is tabulated too; wind, sensor errors, the servo options and
        # every fault fly directly (a weak flap by its faulted rocket's constants, a slow servo
        # by its speeds, from the onset: _direct_fault; a rate limit by the rocket's pieces).
        self._tabulated = lead_realization == "continuous"
        self._direct_fault: tuple[np.ndarray | None, tuple[float, float] | None] = (None, None)
        self._fault_table: periods.StepTable | None = None  # a weak or slow fault's, tabulated
        self._direct: DirectFlights | None = None  # a randomized rocket's, flown directly
        self._profile: FlightProfile | None = None  # a direct flight's, made on first use
        self._build_tables()
        self._nominal_tables: FlightTables = self._tables
        self._k = self.n_steps  # no episode until reset(): step() raises

    # --- set-up, once per parameter set ----------------------------------------------------

    def _take_rows(
        self, n_steps: int, cmd: np.ndarray, obs_offset: np.ndarray, info_table: np.ndarray
    ) -> None:
        """Fly a flight of ``n_steps`` with these rows (``FlightTables``'): the step's buffers
        and the compiled step over them."""
        self.n_steps = n_steps
        self._cmd = cmd
        self._reward_scale = reward_scale(self.flight_plan)
        self._obs_offset = obs_offset
        self._info_table = info_table
        self._time = info_table[:, 0]
        self._alt, self._vel = info_table[:, 1], info_table[:, 2]
        self._states = np.zeros((n_steps + 1, plant.N_STATES))
        self._flight = self._compiled_flight()

    def _fly_directly(self) -> None:
        """Fly ``params`` with its periods integrated directly (a randomized rocket, flown
        once: ``DirectFlights``), as a vector env's lane."""
        self._direct = flights = direct_flights([self.params], self.plan, self.substeps)
        self._profile = None  # made from flights.profiles on first use
        n = int(flights.n_steps[0])
        if self._disturbed:  # this flight's control samples: its draws, as if tabulated
            self._dist = FlightDisturbances(
                self.disturbances, 1, flights.time[: n + 1], CONTROL_PERIOD_S
            )
            self._fault_k = fault_onset_step(self.fault, n)
            self._fault_table = None  # the fault flies by its rocket's constants and speeds
            self._direct_fault = direct_fault(
                self.fault, [self.params], flights.profiles.rail_exit_time_s.tolist()
            )
        self._take_rows(
            n, flights.cmd[: n + 1], flights.obs_offset[0, : n + 1], flights.info_table[0, : n + 1]
        )

    def _build_tables(self) -> None:
        """Integrate the profile and tabulate everything the step reads."""
        p = self.params
        d, fault = self.disturbances, self.fault
        wind = d is not None and d.any_wind
        self._direct = None
        if p is self.nominal_params and hasattr(self, "_nominal_tables"):
            tables = self._nominal_tables  # tabulated once
            if self._plan_config is not None:  # for the plan drawn at this reset
                tables = with_plan(tables, self.flight_plan)
        else:
            tables = flight_tables(p, self.flight_plan, self.substeps, disturbance_inputs=wind)
        self._profile = tables.profile
        self._table = tables.table
        self._limit = p.flap_limit_rad
        self._flap_drive = p.servo_stiffness_per_s2 * self._limit  # e_a holding a flap at limit
        self._obs_matrix = observation_matrix(self._limit)
        # Disturbances and faults (rocket_env.disturbances): their runtime's arrays, the
        # fault's table; set before the compiled step is made over them (_use_tables).
        self._dist = FlightDisturbances(d, 1, tables.time, CONTROL_PERIOD_S)
        self._fault_k = fault_onset_step(fault, tables.n_steps)
        self._fault_table = fault_table(fault, p, self.profile, tables.n_steps, self.substeps, wind)
        self._use_tables(tables)

    def _use_tables(self, tables: FlightTables) -> None:
        """Fly ``tables`` (this rocket's, for ``flight_plan``) by its table: its rows, and the
        compiled step over them."""
        self._tables = tables
        self._take_rows(tables.n_steps, tables.cmd, tables.obs_offset, tables.info_table)

    @property
    def profile(self) -> FlightProfile:
        """The flight profile of the rocket flown (Appendix A's vertical flight)."""
        if self._profile is None:
            assert self._direct is not None
            self._profile = self._direct.profiles.profile(0)
        return self._profile

    @property
    def plan(self) -> FlightPlan:
        """The plan flown, :attr:`flight_plan` (the same object, under its older name)."""
        return self.flight_plan

    def _reset_disturbances(self) -> None:
        """Draw this flight's turbulence and gyro noise (through ``self.np_random``, always the
        same numbers of them), zero the actuators' memories and take the first measurement
        (``FlightDisturbances.reset``)."""
        self._dist.reset([0], [self.np_random])

    @property
    def _meas(self) -> np.ndarray | None:
        """What the gyros gave at each step so far ``(n_steps + 1, 4)``, None without sensor
        errors."""
        return None if self._dist.meas is None else self._dist.meas[0]

    def _sensed(self) -> tuple[float, float, float, float]:
        """The measured roll, pitch (rad) and their rates (rad/s) the flight computer has now:
        the true ones without sensor options, else those measured ``delay_steps`` ago."""
        if self._meas is None:
            x = self._x
            return x[plant.ROLL], x[plant.PITCH], x[3], x[8]
        assert self.disturbances is not None
        m = self._meas[max(self._k - self.disturbances.delay_steps, 0)]
        return m[0], m[1], m[2], m[3]

    def _measured_state(self) -> np.ndarray:
        """The state as the flight computer knows it: the true one, its angles and rates
        replaced by the measured ones (:meth:`_sensed`) when a sensor option is on."""
        if self._meas is None:
            return self._x
        x = self._x.copy()
        x[[plant.ROLL, plant.PITCH, 3, 8]] = self._sensed()
        return x

    # --- Gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Put the rocket on the pad at ignition, drawing a new rocket if ``randomize`` is on,
        then a new plan if ``flight_plan`` is random (in that order, through
        ``self.np_random``). ``options`` is not used yet and must be None or empty."""
        super().reset(seed=seed)
        if options:
            raise TypeError(f"reset got unknown option(s): {', '.join(sorted(options))}")
        drawn = None
        rebuild = False
        if self._sampler is not None:
            drawn = self._sampler.sample(self.np_random)
            rebuild = drawn.params != self.params
            self.params = drawn.params
        if self._plan_config is not None:  # drawn after the rocket, before its flight is built
            self.flight_plan = random_plan(self.np_random, self._plan_config)
        if rebuild and not self._tabulated and drawn is not None and drawn.changes:
            self._fly_directly()  # flown once: its periods directly, with the plan just drawn
        elif rebuild:
            self._build_tables()
        elif self._plan_config is not None:
            if self._direct is not None:  # the same randomized rocket, flying a new plan
                self._fly_directly()
            else:
                self._use_tables(with_plan(self._tables, self.flight_plan))
        self._k = 0
        self._flight.lost = -1
        self._x = 0.0
        self._states[:] = 0.0
        self._integral[:] = 0.0
        self._lead.reset()
        self._reset_disturbances()
        info = self._info()
        if drawn is not None:
            info["params"] = dict(drawn.changes)
            info["velocity_scale"] = drawn.velocity_scale
        if self._plan_config is not None:
            info["flight_plan"] = self.flight_plan.as_dict()
        return self._observation(), info

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Hold the action for one 0.1 s control period and advance the flight."""
        out = self._flight.step(action)  # the compiled step (rocket_env._kernel)
        if out[2]:
            out[4]["metrics"] = self._metrics_info()
            out[4].update(loss_info(self._flight.lost))
        return out

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """An RGB frame (``render_mode="rgb_array"``): the attitude and the strip charts."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        k = self._k
        return flight_frame(
            self._time[: k + 1],
            self._states[: k + 1],
            self._cmd[: k + 1],
            altitude_ft=float(self._alt[k]),
            velocity_fps=float(self._vel[k]),
            flap_limit_deg=self.params.flap_limit_deg,
            n_steps=self.n_steps,
        )

    def _compiled_flight(self) -> _kernel.Flight:
        """The compiled step over this env's buffers (state, filter memory, integrals,
        states), at step 0."""
        lead = self._lead
        table = self._tables.table.kernel  # a flight flown directly does not read it
        spec = step_spec(table, self._cmd, self._obs_offset, self._info_table, self)
        rockets = fault_rockets = speed = None
        if self._direct is not None:
            rockets = self._direct.rockets
            consts, speed = self._direct_fault
            fault_rockets = None if consts is None else self._direct.rockets_with(consts)
        disturbed = disturbed_spec(
            self.disturbances,
            self.fault,
            self._fault_k,
            self.params,
            self._dist,
            fault_kernel=None if self._fault_table is None else self._fault_table.kernel,
        )
        return _kernel.Flight(
            spec,
            self._state,
            lead.e_prev,
            lead.y_prev,
            self._integral,
            self._states,
            rockets,
            disturbed,
            fault_rockets,
            speed,
        )

    def __getstate__(self) -> dict[str, Any]:
        """Pickled and copied without the compiled step, which holds pointers to this env's
        buffers: ``__setstate__`` makes it again over the copy's own, at the same step."""
        state = self.__dict__.copy()
        state["_flight"] = (self._flight.k, self._flight.lost)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        k, lost = state.pop("_flight")
        self.__dict__.update(state)
        self._flight = self._compiled_flight()
        self._flight.k, self._flight.lost = k, lost

    # --- what the rocket knows and what a user reads -------------------------------------

    @property
    def _x(self) -> np.ndarray:
        """The plant state now (rocket_env.plant), the one buffer the compiled step writes."""
        return self._state

    @_x.setter
    def _x(self, value: Any) -> None:
        self._state[:] = value

    @property
    def _k(self) -> int:
        """The control step reached in this episode (held by the compiled step)."""
        k: int = self._flight.k
        return k

    @_k.setter
    def _k(self, value: int) -> None:
        self._flight.k = value

    def _observation(self) -> np.ndarray:
        """The one place observations leave the env (cast to float32 in :func:`observe`): the
        state as measured (:meth:`_measured_state`), the error integrals if asked for."""
        integral = self._integral if self.error_integral else None
        k = self._k
        return observe(self._measured_state(), self._obs_offset[k], self._obs_matrix, integral)

    def _info(self) -> dict[str, Any]:
        xl = self._x.tolist()
        i, j = plant.FLAPS
        return step_info(
            xl[plant.ROLL], xl[plant.PITCH], xl[i], xl[j], self._info_table[self._k].tolist()
        )

    @property
    def states(self) -> np.ndarray:
        """The plant states (see ``rocket_env.plant``) at the control samples so far,
        shape ``(steps + 1, 9)``, SI-like units (rad, rad/s)."""
        return self._states[: self._k + 1].copy()

    def trajectory(self) -> _metrics.Trajectory:
        """The flight so far at the control samples, in degrees, for metrics and plots."""
        n = self._k + 1
        return trajectory_of(self._time[:n], self._states[:n], self._cmd[:n])

    def _metrics_info(self) -> FlightMetrics:
        n = self._k + 1
        return FlightMetrics(
            self._time[:n],
            self._states[:n],
            self._cmd[:n],
            self._k >= self.n_steps,
            self.params.flap_limit_deg,
            self.flight_plan.windows,
        )

    def flight_metrics(self) -> dict[str, _metrics.WindowMetrics]:
        """The metrics of the flight so far, for every window of its plan it covers
        (``flight_plan.windows``; the thesis's for its two plans).

        A flight that reaches apogee before a window's end (a slower rocket of
        ``randomize=True``) ends that window at apogee, as long as at least its last second is
        flown: control stops there, so that is all of the maneuver there is to judge.
        """
        return self._metrics_info().windows()
