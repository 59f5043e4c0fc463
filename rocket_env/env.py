"""``RocketAttitude-v0``: roll and pitch control of the thesis rocket from ignition to apogee."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rocket_env import metrics as _metrics
from rocket_env import plant
from rocket_env.disturbances import (
    Disturbances,
    Fault,
    get_disturbances,
    get_fault,
    gust_averages,
    turbulence_model,
)
from rocket_env.lead import LeadFilter
from rocket_env.params import RocketParams, field_names
from rocket_env.plans import FlightPlan, get_plan
from rocket_env.profile import FlightProfile
from rocket_env.randomization import FlightSampler, RandomizationConfig, env_sampler

CONTROL_PERIOD_S = 0.1  # "the refresh rate of the equipment" (thesis §6)
MAX_GAIN = 20.0  # the thesis's cap on K_R, K_P (§6)
OBS_BOUND = 100.0  # observations are clipped to +-100 scale units
REWARD_ERROR_CAP = 5.0  # a lost channel costs at most 5 maneuver sizes a step
SETTLING_BAND = 0.05  # DESIGN §6: settled within 5 % of the maneuver's size
# Fixed observation scales, so that a policy sees the same units whatever the plan.
OBS_SCALES = {
    "roll_error": math.radians(90.0),
    "pitch_error": math.radians(10.0),
    "roll_rate": math.radians(90.0),
    "pitch_rate": math.radians(10.0),
    "time": 15.0,
    "qbar": 350.0,
}
OBS_NAMES = (
    "roll_error",
    "pitch_error",
    "roll_rate",
    "pitch_rate",
    "roll_flap",
    "pitch_flap",
    "roll_cmd",
    "pitch_cmd",
    "time",
    "qbar",
)
# Appended with ``error_integral=True``: the time integrals of the two errors, each in its
# error's scale times one second.
INTEGRAL_OBS_NAMES = ("roll_error_integral", "pitch_error_integral")


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward's terms (see the env's ``## Rewards``); all must be >= 0.

    ``band`` (default 0, off) pays, per channel, for an error inside DESIGN §6's settling
    band (5 % of the maneuver's size): a reward for settling, the benchmark's own measure.
    """

    roll: float = 1.0
    pitch: float = 1.0
    effort: float = 0.05
    band: float = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"reward weight {f.name}={value!r} must be a finite number >= 0")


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
    clipped to it; a non-finite action raises ``ValueError``.

    | mode (``action_mode``) | index | meaning | scaled to |
    |---|---|---|---|
    | ``"flap"`` (default) | 0, 1 | roll, pitch flap commands | ±10° (the servo settles there) |
    | ``"gain"`` | 0, 1 | roll, pitch gains K_R, K_P | [0, 20], ``K = 10 (a + 1)`` |

    In ``"gain"`` mode the env runs the thesis's loop itself: the angle error goes through
    the lead network (roll ``4(s+0.2)/(s+10)``, pitch ``27(s+0.4)/(s+20)``, ZOH at 0.1 s) and
    the agent's gain, ``e_a = K · Lead(z)(command − angle)``, so the agent chooses the gain
    schedule step by step.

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
    (off by default) rewards being inside DESIGN §6's settling band, the benchmark's measure of
    settling; the learning agents' default configs turn it on (``agents.config``).

    ## Starting State

    On the pad at ignition (t = 0): attitude, rates and flaps all zero. By default every
    episode flies the same rocket (``params``). With ``randomize=True`` (or a
    ``RandomizationConfig``) each ``reset`` draws a new rocket around ``params`` through
    ``self.np_random``, so ``reset(seed=s)`` gives the same flight bit for bit, in any process.
    Each drawn value is ``nominal (1 + w u)``, ``u`` uniform on [-1, 1]; the default
    half-widths ``w`` (``rocket_env.randomization`` gives the reasons):

    | range | default | drawn field(s) of ``RocketParams`` |
    |---|---|---|
    | ``velocity`` | ±10 % | ``thrust_lbf``, for ``s`` times the velocity at 3 s (§5.1) |
    | ``burn_time`` | ±5 % | ``burn_time_s`` |
    | ``mass`` | ±5 % | the dry mass (``total_mass_slug`` − ``fuel_mass_slug``) |
    | ``roll_inertia``, ``pitch_inertia`` | ±10 % | ``ixx_*``, ``iyy_*`` (initial and final) |
    | ``drag_coefficient`` | ±10 % | ``drag_coefficient`` |
    | ``cl_delta``, ``cm_delta``, ``cz_delta``, ``cz_alpha`` | ±10 % | the same names |
    | ``cl_p``, ``cm_q``, ``cm_alphadot``, ``cm_alpha`` | ±20 % | the same names |
    | ``jet_damping`` | ±50 % | ``jet_damping_scale`` |

    Drawn values are clipped into ``RocketParams``'s ranges; a config whose slowest, heaviest
    rocket would not lift off is refused when the env is made. The reset's ``info`` then also
    holds ``params`` (the drawn fields that differ from ``params``, by name) and
    ``velocity_scale`` (``s``). ``rocket_env.randomization.evaluation_flights(n, seed)`` is
    the benchmark's fixed set of such rockets; fly one with ``params=p``.

    ## Disturbances and faults

    All off by default; with them off the env is bit for bit the env without them.
    ``disturbances`` takes a ``Disturbances`` or a mapping of its fields
    (``rocket_env.disturbances`` gives each model in full):

    | option | default | unit | meaning |
    |---|---|---|---|
    | ``gust_deg`` | 0 | deg | 1-cosine gust, peak wind angle of attack (range ±10) |
    | ``gust_start_s``, ``gust_duration_s`` | 5, 1 | s | its start and length |
    | ``turbulence_deg`` | 0 | deg | Dryden-like (first-order) turbulence, rms angle (0-5) |
    | ``turbulence_time_s`` | 0.5 | s | its correlation time |
    | ``roll_misalignment_deg`` | 0 | deg | fin misalignment, an extra roll-flap angle (±2) |
    | ``gyro_bias_roll_dps``, ``gyro_bias_pitch_dps`` | 0 | deg/s | gyro biases (±10) |
    | ``gyro_noise_dps`` | 0 | deg/s | gyro rate noise, per 0.1 s sample (0-10) |
    | ``delay_steps`` | 0 | steps | measurement delay (0-10 control periods) |
    | ``servo_rate_limit_dps`` | 0 (none) | deg/s | flap rate limit |
    | ``servo_deadband_deg`` | 0 | deg | servo command deadband (0-5) |
    | ``fin_mixing`` | ``False`` | | four fins carry pitch ± roll: ``|pitch| + |roll| <= limit`` |

    The wind acts on the angle of attack the aerodynamics see, held over each control period
    at its average. The gyros' angles are integrals of their measured rates, so a bias drifts
    them; observations (the error integrals too) and the gain-mode loop see the measured,
    delayed values, the reward, the metrics and ``info`` the true ones. Fin mixing allocates
    the commands with pitch priority.

    ``fault`` takes a name, a ``Fault(kind, channel, onset_s, factor)`` or a mapping of its
    fields; it acts from the first control instant at or after ``onset_s``:

    | name | kind | effect |
    |---|---|---|
    | ``"stuck-roll-flap"`` | ``"stuck"`` | roll flap frozen at its angle at burnout (3.17 s) |
    | ``"weak-pitch-flap"`` | ``"weak"`` | pitch flap at half its effectiveness from burnout |
    | ``"slow-pitch-servo"`` | ``"slow"`` | pitch servo at half its natural frequency from burnout |

    A random disturbance (turbulence, gyro noise) is drawn at ``reset`` through
    ``self.np_random``: ``reset(seed=s)`` flies the same flight in any process.

    ## Episode End

    ``terminated`` at the last control sample before apogee (150 steps, t = 15.0 s, for the
    thesis rocket; a randomised rocket's apogee comes earlier or later): control stops at
    apogee. The registered ``TimeLimit`` (300 steps) only guards against a parameter set that
    flies much longer; it ``truncates``.

    ## Info

    Every step: ``time_s``, ``altitude_ft``, ``velocity_fps``, ``qbar_psf``, ``roll_deg``,
    ``pitch_deg``, ``roll_cmd_deg``, ``pitch_cmd_deg``, ``roll_flap_deg``,
    ``pitch_flap_deg``. At the last step also ``metrics``: per maneuver window (roll 0-5 s,
    pitch-up 5-10 s, pitch-return 10-15 s) the overshoot, settling time, steady-state error,
    IAE, time at the flap limit and effort of ``rocket_env.metrics``. With ``randomize`` on,
    the reset's info also holds ``params`` and ``velocity_scale`` (``## Starting State``).

    ## Arguments

    | argument | default | meaning |
    |---|---|---|
    | ``render_mode`` | ``None`` | ``"rgb_array"``: attitude picture and strip charts |
    | ``action_mode`` | ``"flap"`` | ``"flap"`` or ``"gain"`` (above) |
    | ``flight_plan`` | ``"ramped"`` | ``"stepped"``, a ``FlightPlan``, rows ``(t, roll, pitch)`` |
    | ``params`` | ``RocketParams()`` | the rocket; each field may also be a keyword |
    | ``reward_weights`` | ``RewardWeights()`` | or a mapping of its fields |
    | ``substeps`` | 10 | RK4 steps per 0.1 s control period |
    | ``randomize`` | ``False`` | a new rocket each reset: ``True``, a ``RandomizationConfig`` |
    | ``error_integral`` | ``False`` | append the errors' integrals to the observation (above) |
    | ``disturbances`` | ``None`` | a ``Disturbances`` or a mapping (see its section) |
    | ``fault`` | ``None`` | a fault's name, a ``Fault`` or a mapping (same section) |

    ``randomize`` also takes a mapping of ``RandomizationConfig`` fields (over its defaults),
    ``disturbances`` of ``Disturbances`` fields.
    Unknown keywords raise ``TypeError`` naming them; bad values raise ``ValueError`` naming
    the field, the value and the allowed range.

    ## Vectorized environment

    Not yet: ``gym.make_vec`` wraps copies of this env (``vectorization_mode="sync"``).

    ## Version History

    * v0: the thesis rocket, both action modes, stepped and ramped plans; randomised flights
      (``randomize``, issue 6); disturbances, sensor errors and actuator faults
      (``disturbances``, ``fault``, issue 6).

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
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        render_mode: str | None = None,
        *,
        action_mode: str = "flap",
        flight_plan: str | FlightPlan | Any = "ramped",
        params: RocketParams | Mapping[str, Any] | None = None,
        reward_weights: RewardWeights | Mapping[str, float] | None = None,
        substeps: int = 10,
        randomize: bool | RandomizationConfig | Mapping[str, float] = False,
        error_integral: bool = False,
        disturbances: Disturbances | Mapping[str, Any] | None = None,
        fault: str | Fault | Mapping[str, Any] | None = None,
        **overrides: Any,
    ) -> None:
        unknown = sorted(set(overrides) - set(field_names()))
        if unknown:
            raise TypeError(
                f"RocketAttitudeEnv got unknown keyword argument(s): {', '.join(unknown)}"
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} is not one of [None, 'rgb_array']")
        if action_mode not in ("flap", "gain"):
            raise ValueError(f"action_mode={action_mode!r} is not one of 'flap', 'gain'")
        if isinstance(substeps, bool) or not isinstance(substeps, int) or not 1 <= substeps <= 1000:
            raise ValueError(f"substeps={substeps!r} must be an integer in [1, 1000]")
        if not isinstance(error_integral, bool):
            raise ValueError(f"error_integral={error_integral!r} must be True or False")
        if params is None:
            params = RocketParams()
        elif isinstance(params, Mapping):
            params = RocketParams.from_mapping(params)
        if isinstance(reward_weights, Mapping):
            reward_weights = RewardWeights(**reward_weights)
        self.params: RocketParams = params.replace(**overrides) if overrides else params
        self.nominal_params: RocketParams = self.params  # randomised flights scatter around it
        self._sampler: FlightSampler | None = env_sampler(randomize, self.nominal_params)
        self.plan: FlightPlan = get_plan(flight_plan)
        self.reward_weights = reward_weights or RewardWeights()
        self.action_mode = action_mode
        self.render_mode = render_mode
        self.substeps = substeps
        self.error_integral = error_integral
        self.obs_names = OBS_NAMES + (INTEGRAL_OBS_NAMES if error_integral else ())
        self.disturbances: Disturbances | None = get_disturbances(disturbances)
        self.fault: Fault | None = get_fault(fault)

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(
            -OBS_BOUND, OBS_BOUND, shape=(len(self.obs_names),), dtype=np.float32
        )
        self._integral = np.zeros(2)
        self._lead = LeadFilter(CONTROL_PERIOD_S)
        self._build_tables()
        self._k = 0
        self._x = np.zeros(plant.N_STATES)
        self._wind: np.ndarray | None = None
        self._meas: np.ndarray | None = None
        self._gyro_errors = np.zeros((self.n_steps + 1, 4))
        self._held_drive = np.zeros(2)
        self._stuck = 0.0

    # --- set-up, once per parameter set ----------------------------------------------------

    def _build_tables(self) -> None:
        """Integrate the profile and tabulate everything the step reads."""
        p = self.params
        self.profile = FlightProfile.cached(p)
        self.n_steps = max(1, math.floor(self.profile.apogee_time_s / CONTROL_PERIOD_S + 1e-9))
        d, fault = self.disturbances, self.fault
        wind = d is not None and d.any_wind
        self._table = plant.step_table(
            p, self.profile, CONTROL_PERIOD_S, self.n_steps, self.substeps, disturbance_inputs=wind
        )
        t_ctrl = np.arange(self.n_steps + 1) * CONTROL_PERIOD_S
        roll_cmd, pitch_cmd = self.plan.commands(t_ctrl)
        self._cmd = np.radians(np.stack([roll_cmd, pitch_cmd], axis=-1))
        self._time = t_ctrl
        self._alt = self.profile.altitude(t_ctrl)
        self._vel = self.profile.velocity(t_ctrl)
        self._qbar = self.profile.dynamic_pressure(t_ctrl, p)
        self._limit = p.flap_limit_rad
        self._flap_drive = p.servo_stiffness_per_s2 * self._limit  # e_a holding a flap at limit
        roll_size, pitch_size = self.plan.maneuver_sizes_deg
        self._reward_scale = np.array(
            [1.0 / math.radians(roll_size), 1.0 / math.radians(pitch_size)]
        )
        self._integral_scale = CONTROL_PERIOD_S / np.array(
            [OBS_SCALES["roll_error"], OBS_SCALES["pitch_error"]]
        )
        self._states = np.zeros((self.n_steps + 1, plant.N_STATES))
        # Disturbances and faults (rocket_env.disturbances); None when off.
        self._wind_fixed: np.ndarray | None = None  # (n_steps, 2) alpha_w, delta_b (rad)
        if wind:
            assert d is not None
            self._wind_fixed = np.zeros((self.n_steps, 2))
            if d.gust_deg:
                self._wind_fixed[:, 0] = gust_averages(
                    t_ctrl[:-1],
                    CONTROL_PERIOD_S,
                    math.radians(d.gust_deg),
                    d.gust_start_s,
                    d.gust_duration_s,
                )
            self._wind_fixed[:, 1] = math.radians(d.roll_misalignment_deg)
        self._fault_table: plant.StepTable | None = None
        self._fault_k = self.n_steps + 1  # the control step from which the fault acts
        if fault is not None:
            self._fault_k = math.ceil(fault.onset_s / CONTROL_PERIOD_S - 1e-9)
            if fault.kind == "weak":
                if fault.channel == "roll":
                    changes = {"cl_delta": p.cl_delta * fault.factor}
                else:
                    changes = {
                        "cm_delta": p.cm_delta * fault.factor,
                        "cz_delta": p.cz_delta * fault.factor,
                    }
                faulted, speed = p.replace(**changes), None
            else:
                faulted, speed = p, None
                if fault.kind == "slow":
                    speed = (fault.factor, 1.0) if fault.channel == "roll" else (1.0, fault.factor)
            if fault.kind != "stuck":
                self._fault_table = plant.step_table(
                    faulted,
                    self.profile,
                    CONTROL_PERIOD_S,
                    self.n_steps,
                    self.substeps,
                    disturbance_inputs=wind,
                    servo_speed=speed,
                )

    def _reset_disturbances(self) -> None:
        """Draw this flight's turbulence and gyro noise (through ``self.np_random``, always the
        same numbers of them) and zero the actuators' memories."""
        d, n = self.disturbances, self.n_steps + 1
        self._wind = None if self._wind_fixed is None else self._wind_fixed.copy()
        self._meas = None
        self._held_drive = np.zeros(2)
        self._stuck = 0.0
        if d is None:
            return
        turbulence, noise = np.zeros(n), np.zeros((n, 2))
        if d.random:
            turbulence = self.np_random.standard_normal(n)
            noise = self.np_random.standard_normal((n, 2))
        if d.turbulence_deg and self._wind is not None:
            rms = math.radians(d.turbulence_deg)
            phi, q = turbulence_model(rms, d.turbulence_time_s, CONTROL_PERIOD_S)
            series = np.empty(n)
            series[0] = rms * turbulence[0]  # the stationary distribution
            for k in range(1, n):
                series[k] = phi * series[k - 1] + math.sqrt(q) * turbulence[k]
            self._wind[:, 0] += series[:-1]
        if d.any_sensor:
            bias = np.radians([d.gyro_bias_roll_dps, d.gyro_bias_pitch_dps])
            rate_error = bias + math.radians(d.gyro_noise_dps) * noise
            angle_error = bias * self._time[:, None]
            angle_error[1:] += CONTROL_PERIOD_S * np.cumsum(rate_error[:-1] - bias, axis=0)
            self._gyro_errors = np.concatenate([angle_error, rate_error], axis=1)
            self._meas = np.zeros((n, 4))
            self._measure(0)

    def _measure(self, k: int) -> None:
        """Record what the gyros give at step ``k``: (roll, pitch, roll rate, pitch rate)."""
        assert self._meas is not None
        self._meas[k] = self._x[[plant.ROLL, plant.PITCH, 3, 8]] + self._gyro_errors[k]

    def _sensed(self) -> tuple[float, float, float, float]:
        """The measured roll, pitch (rad) and their rates (rad/s) the flight computer has now:
        the true ones without sensor options, else those measured ``delay_steps`` ago."""
        if self._meas is None:
            x = self._x
            return x[plant.ROLL], x[plant.PITCH], x[3], x[8]
        assert self.disturbances is not None
        m = self._meas[max(self._k - self.disturbances.delay_steps, 0)]
        return m[0], m[1], m[2], m[3]

    def _actuate(self, drive: np.ndarray, k: int) -> np.ndarray:
        """The drives the servos get: fin mixing, deadband and the fault applied."""
        d, fault = self.disturbances, self.fault
        c0 = self.params.servo_stiffness_per_s2
        if d is not None and d.fin_mixing:  # the diamond |e_r| + |e_p| <= c0 lim, pitch first
            pitch = float(np.clip(drive[1], -self._flap_drive, self._flap_drive))
            room = self._flap_drive - abs(pitch)
            drive = np.array([float(np.clip(drive[0], -room, room)), pitch])
        if d is not None and d.servo_deadband_deg:
            moved = np.abs(drive - self._held_drive) > c0 * math.radians(d.servo_deadband_deg)
            self._held_drive = np.where(moved, drive, self._held_drive)
            drive = self._held_drive.copy()
        if fault is not None and k >= self._fault_k:
            i = fault.index
            drive = drive.copy()
            if fault.kind == "stuck":
                flap = plant.FLAPS[i]
                if k == self._fault_k:  # frozen where it is: rate zeroed, held by c0 delta
                    self._stuck = float(self._x[flap])
                    self._x = self._x.copy()
                    self._x[flap + 1] = 0.0
                drive[i] = c0 * self._stuck
            elif fault.kind == "slow":
                drive[i] *= fault.factor**2  # the DC gain kept: e_a scaled as c0 is
        return drive

    # --- Gymnasium API ----------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Put the rocket on the pad at ignition, drawing a new rocket if ``randomize`` is on.
        ``options`` is not used yet and must be None or empty."""
        super().reset(seed=seed)
        if options:
            raise TypeError(f"reset got unknown option(s): {', '.join(sorted(options))}")
        drawn = None
        if self._sampler is not None:
            drawn = self._sampler.sample(self.np_random)
            if drawn.params != self.params:
                self.params = drawn.params
                self._build_tables()
        self._k = 0
        self._x = np.zeros(plant.N_STATES)
        self._states[:] = 0.0
        self._integral[:] = 0.0
        self._lead.reset()
        self._reset_disturbances()
        info = self._info()
        if drawn is not None:
            info["params"] = dict(drawn.changes)
            info["velocity_scale"] = drawn.velocity_scale
        return self._observation(), info

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        """Hold the action for one 0.1 s control period and advance the flight."""
        if self._k >= self.n_steps:
            raise RuntimeError("step() called after the episode ended; call reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a.tolist()}")
        a = np.clip(a, -1.0, 1.0)
        k = self._k
        x = self._x
        if self.action_mode == "flap":
            drive = self._flap_drive * a
        else:
            if self._meas is None:
                error = self._cmd[k] - x[[plant.ROLL, plant.PITCH]]
            else:
                error = self._cmd[k] - np.array(self._sensed()[:2])
            drive = (MAX_GAIN / 2.0) * (a + 1.0) * self._lead.step(error)
        if self.disturbances is None and self.fault is None:
            self._x = x = plant.advance(x, drive, self._table, k, self._limit)
        else:
            self._x = x = self._advance_disturbed(drive, k)
        self._k = k = k + 1
        self._states[k] = x
        if self._meas is not None:
            self._measure(k)
        error = self._cmd[k] - x[[plant.ROLL, plant.PITCH]]
        flaps = x[[plant.FLAPS[0], plant.FLAPS[1]]] / self._limit
        w = self.reward_weights
        relative = np.abs(error) * self._reward_scale
        tracking = np.minimum(relative, REWARD_ERROR_CAP)
        reward = -(w.roll * tracking[0] + w.pitch * tracking[1]) - w.effort * 0.5 * float(
            flaps @ flaps
        )
        if w.band:
            reward += w.band * 0.5 * float(np.count_nonzero(relative < SETTLING_BAND))
        if self.error_integral:  # the flight computer integrates the error it measures
            if self._meas is not None:
                error = self._cmd[k] - np.array(self._sensed()[:2])
            self._integral += error * self._integral_scale
        terminated = k >= self.n_steps
        info = self._info()
        if terminated:
            info["metrics"] = {name: m.as_dict() for name, m in self.flight_metrics().items()}
        return self._observation(), float(reward), terminated, False, info

    def _advance_disturbed(self, drive: np.ndarray, k: int) -> np.ndarray:
        """One control period with the disturbances and the fault (``_actuate``, then the
        plant with the wind inputs, the fault's table and the servo rate limit)."""
        drive = self._actuate(drive, k)
        d, fault = self.disturbances, self.fault
        table = self._table
        if self._fault_table is not None and k >= self._fault_k:
            table = self._fault_table
        w = None if self._wind is None else self._wind[k]
        if d is not None and d.servo_rate_limit_dps:
            rate = math.radians(d.servo_rate_limit_dps)
            x = plant.advance_rate_limited(self._x, drive, table, k, self._limit, rate, w)
        else:
            x = plant.advance(self._x, drive, table, k, self._limit, w)
        if fault is not None and fault.kind == "stuck" and k >= self._fault_k:
            flap = plant.FLAPS[fault.index]  # exactly where it stuck (the map's round-off off)
            x[flap], x[flap + 1] = self._stuck, 0.0
        return x

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """An RGB frame (``render_mode="rgb_array"``): the attitude and the strip charts."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        from rocket_env.render import render_frame

        tr = self.trajectory()
        return render_frame(
            tr.time_s,
            tr.roll_deg,
            tr.pitch_deg,
            tr.roll_cmd_deg,
            tr.pitch_cmd_deg,
            tr.roll_flap_deg,
            tr.pitch_flap_deg,
            flap_limit_deg=self.params.flap_limit_deg,
            t_end_s=self.n_steps * CONTROL_PERIOD_S,
            altitude_ft=float(self._alt[self._k]),
            velocity_fps=float(self._vel[self._k]),
        )

    # --- what the rocket knows and what a user reads -------------------------------------

    def _observation(self) -> np.ndarray:
        """The one place observations leave the env (cast to float32 here)."""
        k, x, s = self._k, self._x, OBS_SCALES
        cmd = self._cmd[k]
        roll, pitch, roll_rate, pitch_rate = self._sensed()
        obs = np.array(
            [
                (cmd[0] - roll) / s["roll_error"],
                (cmd[1] - pitch) / s["pitch_error"],
                roll_rate / s["roll_rate"],
                pitch_rate / s["pitch_rate"],
                x[0] / self._limit,
                x[4] / self._limit,
                cmd[0] / s["roll_error"],
                cmd[1] / s["pitch_error"],
                self._time[k] / s["time"],
                self._qbar[k] / s["qbar"],
                *(self._integral if self.error_integral else ()),
            ],
            dtype=np.float32,
        )
        return np.clip(obs, -OBS_BOUND, OBS_BOUND, out=obs)

    def _info(self) -> dict[str, Any]:
        k, x = self._k, self._x
        deg = 180.0 / math.pi
        return {
            "time_s": float(self._time[k]),
            "altitude_ft": float(self._alt[k]),
            "velocity_fps": float(self._vel[k]),
            "qbar_psf": float(self._qbar[k]),
            "roll_deg": float(x[plant.ROLL] * deg),
            "pitch_deg": float(x[plant.PITCH] * deg),
            "roll_cmd_deg": float(self._cmd[k, 0] * deg),
            "pitch_cmd_deg": float(self._cmd[k, 1] * deg),
            "roll_flap_deg": float(x[plant.FLAPS[0]] * deg),
            "pitch_flap_deg": float(x[plant.FLAPS[1]] * deg),
        }

    @property
    def states(self) -> np.ndarray:
        """The plant states (see ``rocket_env.plant``) at the control samples so far,
        shape ``(steps + 1, 9)``, SI-like units (rad, rad/s)."""
        return self._states[: self._k + 1].copy()

    def trajectory(self) -> _metrics.Trajectory:
        """The flight so far at the control samples, in degrees, for metrics and plots."""
        n = self._k + 1
        x = np.degrees(self._states[:n])
        cmd = np.degrees(self._cmd[:n])
        return _metrics.Trajectory(
            time_s=self._time[:n],
            roll_deg=x[:, plant.ROLL],
            pitch_deg=x[:, plant.PITCH],
            roll_cmd_deg=cmd[:, 0],
            pitch_cmd_deg=cmd[:, 1],
            roll_flap_deg=x[:, plant.FLAPS[0]],
            pitch_flap_deg=x[:, plant.FLAPS[1]],
        )

    def flight_metrics(self) -> dict[str, _metrics.WindowMetrics]:
        """DESIGN §6 metrics of the flight so far, for every window it covers.

        A flight that reaches apogee before a window's end (a slower rocket of
        ``randomize=True``) ends that window at apogee, as long as at least its last second is
        flown: control stops there, so that is all of the maneuver there is to judge.
        """
        tr = self.trajectory()
        t_end = float(tr.time_s[-1])
        finished = self._k >= self.n_steps
        windows = []
        for w in _metrics.THESIS_WINDOWS:
            if w.end_s <= t_end + 1e-9:
                windows.append(w)
            elif finished and w.start_s + 1.0 <= t_end - 1e-9:
                windows.append(dataclasses.replace(w, end_s=t_end))
        return _metrics.flight_metrics(tr, windows, flap_limit_deg=self.params.flap_limit_deg)
