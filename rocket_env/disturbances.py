r"""Disturbances, sensor realism and actuator faults: options of the env, all off by default.

``gym.make("RocketAttitude-v0", disturbances={...}, fault="stuck-roll-flap")``. With every
option off (the default) the env is bit for bit the env without them. The options, their
units and their modelling (``docs/model.md`` gives the same table with defaults and ranges):

============================  =======  ==========================================================
option (``Disturbances``)     unit     meaning
============================  =======  ==========================================================
``gust_deg``                  deg      peak wind angle of attack of a 1-cosine gust,
                                       :math:`\alpha_w = \tfrac{A}{2}(1 - \cos 2\pi (t - t_0)/L)`
``gust_start_s``              s        its start :math:`t_0`
``gust_duration_s``           s        its length :math:`L`
``turbulence_deg``            deg      rms wind angle of attack of Dryden-like turbulence
``turbulence_time_s``         s        its correlation time :math:`\tau`
``roll_misalignment_deg``     deg      fin misalignment, a constant extra roll-flap deflection
                                       in the roll moment (it scales with dynamic pressure)
``gyro_bias_roll_dps``        deg/s    roll gyro bias
``gyro_bias_pitch_dps``       deg/s    pitch gyro bias
``gyro_noise_dps``            deg/s    standard deviation of each gyro's rate samples
``delay_steps``               steps    measurement delay, in 0.1 s control periods
``servo_rate_limit_dps``      deg/s    flap rate limit (0: none)
``servo_deadband_deg``        deg      servo command deadband
``fin_mixing``                bool     four fins carry pitch ± roll, each within ±limit
============================  =======  ==========================================================

**Wind.** The wind angle :math:`\alpha_w` enters the aerodynamic terms as :math:`\alpha`
does (``rocket_env.plant``: the normal force and the pitching moment, including the
:math:`C_{m_{\dot\alpha}}` term's share through the normal force; the rate of
:math:`\alpha_w` itself is not modelled). It is held over each control period at its
*average* over the period (the 1-cosine shape's average in closed form), so a gust much
shorter than 0.1 s is smoothed. The turbulence is a first-order Gauss-Markov process (the
form of Dryden's longitudinal spectrum, :math:`H(s) = \sigma\sqrt{2\tau}/(\tau s + 1)`), with
a constant correlation time (Dryden's :math:`L/V` is not used: V runs from 0 to 600 ft/s);
it is discretised exactly at the control period (Van Loan's method, ``scipy.linalg.expm``)
and sampled at the control instants, starting from its stationary distribution. The fin
misalignment acts as an extra roll-flap deflection :math:`\delta_b` in the roll moment,
:math:`\bar q S d C_{l_\delta} \delta_b / I_{xx}`.

**Gyros.** The flight computer measures each rate as rate + bias + noise (white noise at the
control rate, independent each sample) and its angle as the integral of the measured rate
since ignition: angle + bias · t + T Σ noise, so the bias drifts the angle linearly and the
noise makes it a random walk. With a delay of ``d`` steps the observations' angles and rates,
the gain-mode loop's error and the ``error_integral`` observations are those measured ``d``
periods earlier (held at the pad's values for the first ``d``). The reward, the metrics and
``info`` use the true state.

**Servos.** The rate limit holds a flap's rate at the limit as the stop holds its
deflection (the compiled step's ``servo_path``, ``rocket_env/csrc/rate_limit.c``): a period
in which a servo meets its rate limit integrates the servos exactly and splits the airframe's
pieces at the servo's events; a
period in which neither servo meets a limit is the plain linear one and takes the composed
map as without the option. The deadband keeps a servo's command unless the new one
differs from it by more than the band. Fin mixing: the roll and pitch commands share the
four fins, fin deflections ``pitch ± roll``, each limited to ±``flap_limit_deg``, so
``|pitch| + |roll| <= limit``; commands outside that diamond are allocated with pitch
priority (pitch clipped to the limit, roll to what remains), as pitch is the unstable
channel. The servos follow the allocated commands; a linear servo's output stays in the
diamond scaled by its impulse response's L1 norm (1.03 for the thesis servo), and each
channel stays within its stop.

**Faults** (:class:`Fault`, named in :data:`FAULTS`) act from the first control instant at
or after ``onset_s``: ``"stuck"`` freezes the flap at its deflection then (its rate is zeroed
and it is driven with ``c0 δ``, an exact equilibrium of the servo); ``"weak"`` scales the
channel's control derivatives by ``factor`` (roll: ``cl_delta``; pitch: ``cm_delta`` and
``cz_delta``), exactly a change of ``params`` from the onset (a fin misalignment bias on a
weak roll flap weakens with it); ``"slow"`` scales the servo's natural frequency by
``factor`` with its damping ratio and its DC gain kept (a servo that still reaches its
command, later).

Every random draw (turbulence, gyro noise) is made at ``reset`` through the env's
``np_random``, the same number whichever options are on, so ``reset(seed=s)`` gives the same
flight in any process.

Examples
--------
>>> Disturbances(gust_deg=2.0).any_wind
True
>>> Disturbances(delay_steps=1.5)
Traceback (most recent call last):
...
ValueError: delay_steps=1.5 must be an integer in [0, 10] (control steps)
>>> FAULTS["stuck-roll-flap"].channel
'roll'
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg

from rocket_env import periods, plant
from rocket_env.fields import (
    check_choice,
    check_flag,
    check_int,
    check_names,
    ranged,
    replace_fields,
    validate_ranges,
)
from rocket_env.params import CONTROL_PERIOD_S, RocketParams
from rocket_env.specs import DisturbedSpec

if TYPE_CHECKING:
    import rocket_env._kernel as _kernel
    from rocket_env.profile import FlightProfile

__all__ = [
    "FAULTS",
    "FAULT_KINDS",
    "Disturbances",
    "Fault",
    "FlightDisturbances",
    "get_disturbances",
    "get_fault",
    "gust_averages",
    "turbulence_model",
]

MAX_DELAY_STEPS = 10
FAULT_KINDS = ("stuck", "weak", "slow")
CHANNELS = ("roll", "pitch")


@dataclass(frozen=True)
class Disturbances:
    """Wind, fin misalignment, gyro and servo options of the env; every default is off.

    The module docstring gives each option's model.

    Raises
    ------
    ValueError
        If a value is outside its range (the message names the option, the value and the
        range), ``delay_steps`` is not an integer or ``fin_mixing`` not a bool.
    """

    gust_deg: float = ranged(0.0, "deg", -10.0, 10.0, "1-cosine gust peak wind angle of attack")
    gust_start_s: float = ranged(5.0, "s", 0.0, 60.0, "the gust's start")
    gust_duration_s: float = ranged(1.0, "s", 0.01, 60.0, "the gust's length")
    turbulence_deg: float = ranged(0.0, "deg", 0.0, 5.0, "turbulence rms wind angle of attack")
    turbulence_time_s: float = ranged(0.5, "s", 0.01, 100.0, "turbulence correlation time")
    roll_misalignment_deg: float = ranged(0.0, "deg", -2.0, 2.0, "fin misalignment (roll)")
    gyro_bias_roll_dps: float = ranged(0.0, "deg/s", -10.0, 10.0, "roll gyro bias")
    gyro_bias_pitch_dps: float = ranged(0.0, "deg/s", -10.0, 10.0, "pitch gyro bias")
    gyro_noise_dps: float = ranged(0.0, "deg/s", 0.0, 10.0, "gyro rate noise, per sample")
    delay_steps: int = 0  # measurement delay (control steps), 0 to MAX_DELAY_STEPS
    servo_rate_limit_dps: float = ranged(0.0, "deg/s", 0.0, 10_000.0, "flap rate limit, 0: none")
    servo_deadband_deg: float = ranged(0.0, "deg", 0.0, 5.0, "servo command deadband")
    fin_mixing: bool = False  # four fins carry pitch ± roll, |pitch| + |roll| <= limit

    def __post_init__(self) -> None:
        validate_ranges(self)
        check_int("delay_steps", self.delay_steps, 0, MAX_DELAY_STEPS, unit="control steps")
        check_flag("fin_mixing", self.fin_mixing)

    def replace(self, **changes: Any) -> Disturbances:
        """A copy with some options changed; unknown names raise ``TypeError`` naming them."""
        return replace_fields(self, **changes)

    def as_dict(self) -> dict[str, Any]:
        """The options by name, e.g. to save beside a run."""
        return dataclasses.asdict(self)

    @property
    def off(self) -> bool:
        """True when every option is off (the env is then the env without disturbances)."""
        return self == Disturbances(
            gust_start_s=self.gust_start_s,
            gust_duration_s=self.gust_duration_s,
            turbulence_time_s=self.turbulence_time_s,
        )

    @property
    def any_wind(self) -> bool:
        """True when a disturbance input of the plant (gust, turbulence, misalignment) is on."""
        return bool(self.gust_deg or self.turbulence_deg or self.roll_misalignment_deg)

    @property
    def any_sensor(self) -> bool:
        """True when the measurements differ from the true state (gyro errors, delay)."""
        return bool(
            self.gyro_bias_roll_dps
            or self.gyro_bias_pitch_dps
            or self.gyro_noise_dps
            or self.delay_steps
        )

    @property
    def random(self) -> bool:
        """True when a reset draws random numbers (turbulence or gyro noise)."""
        return bool(self.turbulence_deg or self.gyro_noise_dps)


def get_disturbances(value: Disturbances | Mapping[str, Any] | None) -> Disturbances | None:
    """The env's ``disturbances`` argument as a config, or ``None`` when every option is off.

    Raises
    ------
    TypeError
        If a mapping names an unknown option.
    ValueError
        If a value is out of range, or ``value`` is of another type.
    """
    if value is None:
        return None
    if isinstance(value, Mapping):
        value = Disturbances().replace(**dict(value))
    if not isinstance(value, Disturbances):
        raise ValueError(
            f"disturbances={value!r} must be None, a Disturbances or a mapping of its fields"
        )
    return None if value.off else value


@dataclass(frozen=True)
class Fault:
    """An actuator fault of one channel from ``onset_s`` on (module docstring: the models).

    Parameters
    ----------
    kind : {"stuck", "weak", "slow"}
        Flap stuck at its deflection; flap with reduced effectiveness; servo slowed down.
    channel : {"roll", "pitch"}
    onset_s : float
        Flight time (s) from which it acts (from the first control instant at or after it).
    factor : float
        ``"weak"``: the effectiveness left, in [0, 1]; ``"slow"``: the natural frequency left,
        in (0, 1]; ``"stuck"``: 0 (a stuck servo has no speed left).
    name : str
        A label for reports.

    Raises
    ------
    ValueError
        If a field is outside its range or the kind and the factor do not fit.
    """

    kind: str
    channel: str
    onset_s: float = ranged(3.17, "s", 0.0, 60.0, "flight time from which the fault acts")
    factor: float = ranged(0.0, "-", 0.0, 1.0, "effectiveness or servo speed left")
    name: str = "custom"

    def __post_init__(self) -> None:
        check_choice("kind", self.kind, FAULT_KINDS, owner="Fault")
        check_choice("channel", self.channel, CHANNELS, owner="Fault")
        validate_ranges(self)
        if self.kind == "stuck" and self.factor != 0.0:
            raise ValueError(
                f"a stuck flap has factor 0 (no servo speed left), got {self.factor!r}"
            )
        if self.kind == "slow" and self.factor == 0.0:
            raise ValueError("a slow servo with factor 0 is a stuck flap: use kind='stuck'")

    @property
    def index(self) -> int:
        """The channel's index in the actions and drives (0 roll, 1 pitch)."""
        return CHANNELS.index(self.channel)


BURNOUT_S = 3.17  # Table 2.1's burn time: the faults' default onset (the motor's shock)

FAULTS: dict[str, Fault] = {
    "stuck-roll-flap": Fault("stuck", "roll", BURNOUT_S, 0.0, "stuck-roll-flap"),
    "weak-pitch-flap": Fault("weak", "pitch", BURNOUT_S, 0.5, "weak-pitch-flap"),
    "slow-pitch-servo": Fault("slow", "pitch", BURNOUT_S, 0.5, "slow-pitch-servo"),
}
"""The named fault scenarios: each at burnout (3.17 s); half the pitch flap's effectiveness;
half the pitch servo's natural frequency."""


def get_fault(value: str | Fault | Mapping[str, Any] | None) -> Fault | None:
    """The env's ``fault`` argument: ``None``, a name of :data:`FAULTS`, a :class:`Fault` or a
    mapping of its fields.

    Raises
    ------
    TypeError
        If a mapping names an unknown field.
    ValueError
        For an unknown name, a bad field or a value of another type.
    """
    if value is None or isinstance(value, Fault):
        return value
    if isinstance(value, str):
        check_choice("fault", value, sorted(FAULTS))
        return FAULTS[value]
    if isinstance(value, Mapping):
        check_names(Fault, value)
        return Fault(**dict(value))
    raise ValueError(
        f"fault={value!r} must be None, a name of {sorted(FAULTS)}, a Fault or a mapping"
    )


def gust_averages(
    t_start: np.ndarray, period: float, amplitude: float, start: float, duration: float
) -> np.ndarray:
    """The 1-cosine gust's average over each period ``[t, t + period]`` (same unit as
    ``amplitude``), in closed form: the integral of ``A/2 (1 - cos 2 pi u / L)`` is
    ``A/2 (u - L/(2 pi) sin 2 pi u / L)``."""
    lo = np.clip(np.asarray(t_start, dtype=float) - start, 0.0, duration)
    hi = np.clip(np.asarray(t_start, dtype=float) + period - start, 0.0, duration)
    w = 2.0 * math.pi / duration

    def integral(u: np.ndarray) -> np.ndarray:
        return 0.5 * amplitude * (u - np.sin(w * u) / w)

    return (integral(hi) - integral(lo)) / period


@functools.lru_cache(maxsize=64)
def turbulence_model(rms: float, correlation_time: float, period: float) -> tuple[float, float]:
    """``(phi, q)`` of the turbulence sampled at ``period``: ``x_{k+1} = phi x_k + sqrt(q) n_k``
    with ``n_k`` standard normal, from ``x' = -x / tau + sqrt(2 rms^2 / tau) w(t)`` by Van Loan's
    method (the exact discretisation of a white-noise-driven linear system)."""
    a = np.array([[-1.0 / correlation_time]])
    gqg = np.array([[2.0 * rms * rms / correlation_time]])
    m = np.block([[-a, gqg], [np.zeros((1, 1)), a.T]]) * period
    e = scipy.linalg.expm(m)
    phi = e[1:, 1:].T
    q = phi @ e[:1, 1:]
    return float(phi[0, 0]), float(q[0, 0])


class FlightDisturbances:
    """The disturbance runtime of ``n_envs`` flights of ``len(time) - 1`` control steps each
    (the single env's one, a vector env's envs): the per-env arrays that the compiled step
    (``rocket_env._kernel``, through :func:`disturbed_spec`) reads and writes in
    place, and their draws at a reset.

    A reset draws each flight's standard normals (``normals`` ``(n_envs, 3 (n + 1))``: the
    turbulence's ``n + 1``, then the gyro noise's ``(n + 1, 2)``, through the env's own
    generator, always all of them); the compiled step makes the turbulence and the gyro
    errors from them step by step (``turbulence`` ``(n_envs,)``, the turbulence at the
    current step; ``drift`` ``(n_envs, 2)``, the gyros' summed rate errors less their bias),
    the same arithmetic as :meth:`wind_of` and :meth:`gyro_of`, which make a whole flight's at
    once (for the step's Python oracle, ``tests/python_step.py``). ``meas``
    ``(n_envs, n + 1, 4)``: what the gyros gave at each control sample (roll and pitch angle,
    roll and pitch rate; None without sensor errors); ``held`` ``(n_envs, 2)``: the drives the
    deadband holds; ``stuck`` ``(n_envs,)``: a stuck flap's angle (rad). ``time``: the control
    times (s), ``period`` the control period (s).
    """

    def __init__(
        self, d: Disturbances | None, n_envs: int, time: np.ndarray, period: float
    ) -> None:
        self.disturbances, self.period, self.time = d, period, np.asarray(time)
        n = len(time)
        self.turbulence_model: tuple[float, float] | None = None  # (phi, sqrt(q))
        self.rms = 0.0
        self.meas: np.ndarray | None = None
        self.bias = np.zeros(2)
        self.noise = 0.0
        # the gust and the misalignment over every flight's periods
        self.fixed_wind: np.ndarray | None = self._fixed_wind()
        if d is not None and d.any_wind and d.turbulence_deg:
            self.rms = math.radians(d.turbulence_deg)
            phi, q = turbulence_model(self.rms, d.turbulence_time_s, period)
            self.turbulence_model = (phi, math.sqrt(q))
        if d is not None and d.any_sensor:
            self.meas = np.zeros((n_envs, n, 4))
            self.bias = np.radians([d.gyro_bias_roll_dps, d.gyro_bias_pitch_dps])
            self.noise = math.radians(d.gyro_noise_dps)
        self.normals = np.zeros((n_envs, 3 * n))
        self.turbulence = np.zeros(n_envs)
        self.drift = np.zeros((n_envs, 2))
        self.held = np.zeros((n_envs, 2))
        self.stuck = np.zeros(n_envs)

    def _fixed_wind(self) -> np.ndarray | None:
        """The gust's period averages and the fin misalignment at each period of
        :attr:`time` ``(n, 2)`` (rad), None without wind."""
        d, time = self.disturbances, self.time
        if d is None or not d.any_wind:
            return None
        wind = np.zeros((len(time) - 1, 2))
        if d.gust_deg:
            wind[:, 0] = gust_averages(
                time[:-1], self.period, math.radians(d.gust_deg), d.gust_start_s, d.gust_duration_s
            )
        wind[:, 1] = math.radians(d.roll_misalignment_deg)
        return wind

    def grow(self, time: np.ndarray) -> None:
        """Hold flights up to the control times ``time`` (a longer grid that starts with
        :attr:`time`, e.g. a vector env's longer randomized flight): the arrays grown, each
        env's draws, measurements and state kept where they are read."""
        old, new = len(self.time), len(time)
        if new <= old:
            return
        self.time = np.asarray(time)
        self.fixed_wind = self._fixed_wind()
        normals = np.zeros((len(self.normals), 3 * new))
        normals[:, :old] = self.normals[:, :old]  # the turbulence's, then the gyro noise's
        normals[:, new : new + 2 * old] = self.normals[:, old:]
        self.normals = normals
        if self.meas is not None:
            self.meas = np.pad(self.meas, [(0, 0), (0, new - old), (0, 0)])

    def reset(
        self,
        envs: Sequence[int] | np.ndarray,
        rngs: Sequence[np.random.Generator],
        samples: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        """Start the flights of ``envs`` (indices), each drawing its normals from its own
        generator (``rngs[j]`` for env ``envs[j]``) when a disturbance is random, with the
        actuators' memories zeroed and the gyros' first measurement taken (on the pad, at
        rest). ``samples[j]``: env ``envs[j]``'s flight has that many control samples
        (fewer than :attr:`time`'s), so it draws the normals of a flight of that length, as a
        single env of that flight does (its turbulence's, then its gyro noise's; the rest
        zero); by default every flight has all of them."""
        d, idx = self.disturbances, np.asarray(envs, dtype=np.intp)
        self.held[idx] = 0.0
        self.stuck[idx] = 0.0
        if d is None:
            return
        n = len(self.time)
        if d.random:
            lengths = [n] * len(idx) if samples is None else [int(m) for m in samples]
            for j, rng, m in zip(idx.tolist(), rngs, lengths, strict=True):
                if m == n:
                    rng.standard_normal(out=self.normals[j])
                    continue
                z = rng.standard_normal(3 * m)
                self.normals[j] = 0.0
                self.normals[j, :m] = z[:m]
                self.normals[j, n : n + 2 * m] = z[m:]
        self.turbulence[idx] = self.rms * self.normals[idx, 0]  # the stationary distribution
        self.drift[idx] = -0.0  # an empty sum (-0.0 + v is v, signed zeros too)
        if self.meas is not None:
            self.meas[idx, 0, :2] = 0.0 + self.bias * self.time[0]
            self.meas[idx, 0, 2:] = 0.0 + (self.bias + self.noise * self.normals[idx, n : n + 2])

    def wind_of(self, i: int) -> np.ndarray | None:
        """Env ``i``'s wind inputs over its flight ``(n, 2)`` (alpha_w, delta_b; rad) from its
        normals: the period averages of the gust, the turbulence sampled at the control
        instants (a first-order Gauss-Markov process from its stationary distribution) and
        the fin misalignment. None without wind."""
        if self.fixed_wind is None:
            return None
        wind = self.fixed_wind.copy()
        if self.turbulence_model is not None:
            phi, root = self.turbulence_model
            z = self.normals[i, : len(self.time)]
            series = np.empty(len(z))
            series[0] = self.rms * z[0]
            for k in range(1, len(z)):
                series[k] = phi * series[k - 1] + root * z[k]
            wind[:, 0] += series[:-1]
        return wind

    def gyro_of(self, i: int) -> np.ndarray | None:
        """Env ``i``'s gyro errors at the control samples ``(n + 1, 4)`` (roll and pitch
        angle, rad; roll and pitch rate, rad/s) from its normals: each rate's bias plus white
        noise, each angle the integral of its rate's error. None without sensor errors."""
        if self.meas is None:
            return None
        n = len(self.time)
        noise = self.normals[i, n:].reshape(n, 2)
        rate_error = self.bias + self.noise * noise
        angle_error = self.bias * self.time[:, None]
        angle_error[1:] += self.period * np.cumsum(rate_error[:-1] - self.bias, axis=0)
        return np.concatenate([angle_error, rate_error], axis=1)


# --- what the compiled step reads of a flight's disturbances and fault -------------------


def fault_onset_step(fault: Fault | None, n_steps: int) -> int:
    """The control step from which ``fault`` acts (``n_steps + 1``, never, without one)."""
    if fault is None:
        return n_steps + 1
    return math.ceil(fault.onset_s / CONTROL_PERIOD_S - 1e-9)


def faulted_rocket(
    fault: Fault, params: RocketParams
) -> tuple[RocketParams, tuple[float, float] | None]:
    """The rocket a weak or slow ``fault`` flies from its onset: ``params`` with a weak flap's
    control derivatives scaled, and a slow servo's speeds (``plant.system_matrices``'
    ``servo_speed``, None for the nominal servos)."""
    if fault.kind == "weak":
        if fault.channel == "roll":
            return params.replace(cl_delta=params.cl_delta * fault.factor), None
        return (
            params.replace(
                cm_delta=params.cm_delta * fault.factor, cz_delta=params.cz_delta * fault.factor
            ),
            None,
        )
    return params, servo_speed(fault)


def servo_speed(fault: Fault | None) -> tuple[float, float] | None:
    """A slow servo's speeds (roll, pitch), ``plant.system_matrices``' ``servo_speed``; None
    for the nominal servos (no fault, or another kind)."""
    if fault is None or fault.kind != "slow":
        return None
    return (fault.factor, 1.0) if fault.channel == "roll" else (1.0, fault.factor)


def fault_table(
    fault: Fault | None,
    params: RocketParams,
    profile: FlightProfile,
    n_steps: int,
    substeps: int,
    wind: bool,
) -> periods.StepTable | None:
    """The table a weak or slow ``fault`` flies from its onset (:func:`faulted_rocket`, with
    the wind's columns when ``wind``); None without a fault or for a stuck flap, which flies
    the rocket's own table."""
    if fault is None or fault.kind == "stuck":
        return None
    faulted, speed = faulted_rocket(fault, params)
    return periods.step_table(
        faulted,
        profile,
        CONTROL_PERIOD_S,
        n_steps,
        substeps,
        disturbance_inputs=wind,
        servo_speed=speed,
    )


def direct_fault(
    fault: Fault | None, params: Sequence[RocketParams], rail_exit_s: Sequence[float]
) -> tuple[np.ndarray | None, tuple[float, float] | None]:
    """What ``fault`` changes from its onset in rockets flown directly
    (``rocket_env.flights.DirectFlights``): a weak flap's rockets' lane constants
    (``plant.lane_constants`` of :func:`faulted_rocket`'s, a column a rocket, with their rail
    exits ``rail_exit_s``; None for another fault) and a slow servo's speeds (None for
    another). A stuck flap changes neither: its drive and state are the actuation's."""
    if fault is None or fault.kind != "weak":
        return None, servo_speed(fault)
    consts = [
        plant.lane_constants(faulted_rocket(fault, p)[0], rail)
        for p, rail in zip(params, rail_exit_s, strict=True)
    ]
    return np.array(consts).T.copy(), None


def rate_limit_rad(disturbances: Disturbances | None) -> float:
    """The servo rate limit of ``disturbances`` (rad/s), 0.0 without one."""
    d = disturbances
    return math.radians(d.servo_rate_limit_dps) if d is not None and d.servo_rate_limit_dps else 0.0


def disturbed_spec(
    disturbances: Disturbances | None,
    fault: Fault | None,
    fault_step: int,
    params: RocketParams,
    runtime: FlightDisturbances,
    *,
    fault_kernel: _kernel.Table | None,
) -> DisturbedSpec | None:
    """What the compiled step reads of a flight's disturbances and fault, by name (``None``
    when there are none): the options (``rocket_env.disturbances``), the control step
    ``fault_step`` from which the fault acts, the fault's own table (``fault_kernel``, of
    :func:`fault_table`; a vector env's stack of them) and the per-env arrays of ``runtime``
    (``tests/python_step.py`` is the step's Python oracle)."""
    if disturbances is None and fault is None:
        return None
    d = disturbances or Disturbances()
    c0 = params.servo_stiffness_per_s2
    rate = rate_limit_rad(d)
    return DisturbedSpec(
        delay_steps=d.delay_steps,
        fin_mixing=d.fin_mixing,
        deadband=c0 * math.radians(d.servo_deadband_deg) if d.servo_deadband_deg else None,
        rate_limit=rate,
        fault=None if fault is None else fault.kind,
        fault_index=0 if fault is None else fault.index,
        fault_step=fault_step,
        slow_gain=1.0 if fault is None else fault.factor**2,
        c0=c0,
        fault_table=fault_kernel,
        fixed_wind=runtime.fixed_wind,
        turbulence_model=runtime.turbulence_model,
        gyro=None
        if runtime.meas is None
        else (float(runtime.bias[0]), float(runtime.bias[1]), runtime.noise),
        period=runtime.period,
        normals=runtime.normals,
        turbulence=runtime.turbulence,
        drift=runtime.drift,
        meas=runtime.meas,
        held_drive=runtime.held,
        stuck=runtime.stuck,
    )
