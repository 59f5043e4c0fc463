r"""Randomised flights: a new rocket at every ``reset``, and a fixed set of evaluation flights.

``gym.make("RocketAttitude-v0", randomize=True)`` draws, at each ``reset``, a rocket around
the env's nominal :class:`~rocket_env.params.RocketParams` (the thesis's by default), through
the env's ``self.np_random`` only. Every draw is a plain :class:`RocketParams`: the flight
profile is integrated from it as for any other rocket, so a drawn flight can be flown again,
without randomising, with ``gym.make(..., params=p)`` (the same flight to rounding: a
randomized rocket, flown once, has its periods integrated directly, a fixed one by its
composed maps, the same RK4 pieces multiplied out in another order; ``docs/performance.md``),
and :func:`evaluation_flights` hands out the benchmark's fixed set of them.

Each range is a relative half-width ``w`` of :class:`RandomizationConfig`: the drawn value is
``nominal * (1 + w u)`` with ``u`` uniform on ``[-1, 1]`` (uniform, as in the dynamics
randomisation of Peng et al., *Sim-to-Real Transfer of Robotic Control with Dynamics
Randomization*, ICRA 2018), ``w = 0`` keeps the field nominal.

=======================  =======  ===============================  ==========================
range                    default  acts on                          why
=======================  =======  ===============================  ==========================
``velocity``             ±10 %    ``thrust_lbf`` (see below)       §5.1: "a 10% change in
                                                                   the expected velocity"
``burn_time``            ±5 %     ``burn_time_s``                  burn-time definitions
                                                                   (NFPA 1125's 5 % threshold)
                                                                   move burnout by ~0.1 s
``mass``                 ±5 %     the dry mass                     as built vs. as estimated
                                  ``total_mass_slug - fuel``       (the propellant is the
                                                                   motor's, held)
``roll_inertia``         ±10 %    ``ixx_initial/final_slug_ft2``   estimated, not measured
``pitch_inertia``        ±10 %    ``iyy_initial/final_slug_ft2``   estimated, not measured
``drag_coefficient``     ±10 %    ``drag_coefficient``             estimated (§3)
``cl_delta``             ±10 %    ``cl_delta``                     control derivatives
``cm_delta``             ±10 %                                     (Table 2.2, "valued
``cz_delta``             ±10 %                                     through analysis", §2)
``cz_alpha``             ±10 %    ``cz_alpha``                     normal-force slope
``cl_p``                 ±20 %    ``cl_p``                         damping derivatives, the
``cm_q``                 ±20 %    ``cm_q``                         least certain estimates
``cm_alphadot``          ±20 %    ``cm_alphadot``
``cm_alpha``             ±20 %    ``cm_alpha``                     a small difference of
                                                                   large moments (thesis notes §5)
``jet_damping``          ±50 %    ``jet_damping_scale``            the nozzle-to-CG arm is an
                                                                   estimate (thesis notes):
                                                                   ±0.5 ft on 2.5 ft is ±40 %
                                                                   on the arm squared
=======================  =======  ===============================  ==========================

The velocity range is realised physically, through the thrust, not by rescaling the
integrated velocity. A draw ``s`` in ``[1 - w, 1 + w]`` sets ``thrust_lbf`` to the thrust at
which the nominal rocket's velocity at ``VELOCITY_REFERENCE_TIME_S`` = 3 s (the time of §5.1's
example, 588.9 and 481.9 ft/s around 535.4 ft/s) is ``s`` times its own. The thrusts for
``s = 1 ± w`` are found once per nominal rocket by root finding on the integrated profile; in
between, the thrust is the parabola through them and the nominal thrust (for the thesis
rocket, ±10 % velocity is -9.4 % / +9.6 % thrust). Why not scale the profile's velocity: a
drawn flight then stays one consistent :class:`RocketParams` (altitude, rail exit, burnout and
apogee all follow from it, and ``params=p`` replays it), its velocity solves the same equations
of motion as the nominal flight's, and the thrust is the assumption the thesis itself calls
uncertain (§3: constant thrust "needs to be carefully considered"). The price: the change is
exactly ``s`` at 3 s only. It stays within 1 % of ``s`` from 1 s to 8 s, and grows near apogee,
which comes earlier or later (14.4 s at ``s = 0.9``, 15.6 s at 1.1). The mass, burn-time and
drag draws change the velocity too, on top of ``s``, as they would in flight.

Every reset draws the same number of uniforms (one per range, in the order of the config's
fields), whichever ranges are enabled, so turning one range off leaves the others' draws
unchanged. Drawn values are clipped into :class:`RocketParams`'s ranges, and the config is
checked against the nominal rocket when the env is made (the slowest, heaviest draw must lift
off), so a draw never raises during training.

Examples
--------
>>> flights = evaluation_flights(3, seed=0)
>>> len(flights), flights == evaluation_flights(3, seed=0)
(3, True)
>>> RandomizationConfig(velocity=0.6)
Traceback (most recent call last):
...
ValueError: velocity=0.6 is outside the allowed range [0.0, 0.5] (relative half-width)
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.optimize import brentq

from rocket_env.fields import check_int, ranged, replace_fields, validate_ranges
from rocket_env.params import RocketParams
from rocket_env.profile import FlightProfile

__all__ = [
    "VELOCITY_REFERENCE_TIME_S",
    "DrawnFlight",
    "FlightSampler",
    "RandomizationConfig",
    "env_sampler",
    "evaluation_flights",
    "range_names",
]

VELOCITY_REFERENCE_TIME_S = 3.0  # §5.1's example time for the ±10 % velocity check (s)
_EVALUATION_STREAM = 6  # spawn key of evaluation_flights' random stream
_HW = "relative half-width"


def _width(default: float, high: float, doc: str) -> Any:
    return ranged(default, _HW, 0.0, high, doc)


@dataclass(frozen=True)
class RandomizationConfig:
    """The ranges of a randomised flight, as relative half-widths (0.1 is ±10 %, 0 is off).

    The module docstring's table gives each range's field, default and reason. Half-widths of
    physical quantities stop below 1 so that a drawn mass, inertia, time or thrust stays
    positive; those of the aerodynamic coefficients may reach 1 (the coefficient may reach zero,
    never change sign: a sign change is a different rocket, set it in ``params``).

    Raises
    ------
    ValueError
        If a half-width is outside its range; the message names the field, the value and the
        range.

    Examples
    --------
    >>> RandomizationConfig().velocity
    0.1
    >>> RandomizationConfig.disabled().cm_alpha
    0.0
    """

    velocity: float = _width(0.10, 0.5, "velocity at 3 s, through thrust_lbf (§5.1)")
    burn_time: float = _width(0.05, 0.5, "burn_time_s")
    mass: float = _width(0.05, 0.5, "dry mass, total_mass_slug - fuel_mass_slug")
    roll_inertia: float = _width(0.10, 0.5, "ixx_initial_slug_ft2 and ixx_final_slug_ft2")
    pitch_inertia: float = _width(0.10, 0.5, "iyy_initial_slug_ft2 and iyy_final_slug_ft2")
    drag_coefficient: float = _width(0.10, 0.5, "drag_coefficient")
    cl_p: float = _width(0.20, 1.0, "cl_p")
    cl_delta: float = _width(0.10, 1.0, "cl_delta")
    cm_q: float = _width(0.20, 1.0, "cm_q")
    cm_alpha: float = _width(0.20, 1.0, "cm_alpha")
    cm_alphadot: float = _width(0.20, 1.0, "cm_alphadot")
    cm_delta: float = _width(0.10, 1.0, "cm_delta")
    cz_alpha: float = _width(0.10, 1.0, "cz_alpha")
    cz_delta: float = _width(0.10, 1.0, "cz_delta")
    jet_damping: float = _width(0.50, 0.95, "jet_damping_scale")

    def __post_init__(self) -> None:
        validate_ranges(self)

    @classmethod
    def disabled(cls) -> RandomizationConfig:
        """Every range off: each reset flies the nominal rocket."""
        return cls(**{name: 0.0 for name in range_names()})

    def replace(self, **changes: float) -> RandomizationConfig:
        """A copy with some ranges changed; unknown names raise ``TypeError`` naming them."""
        return replace_fields(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """The half-widths by name, e.g. to save beside a run."""
        return dataclasses.asdict(self)


@functools.cache
def range_names() -> tuple[str, ...]:
    """The ranges of :class:`RandomizationConfig`, in the order their uniforms are drawn."""
    return tuple(f.name for f in dataclasses.fields(RandomizationConfig))


# Ranges that scale one RocketParams field, or several fields by one factor.
_SCALED_FIELDS: dict[str, tuple[str, ...]] = {
    "burn_time": ("burn_time_s",),
    "roll_inertia": ("ixx_initial_slug_ft2", "ixx_final_slug_ft2"),
    "pitch_inertia": ("iyy_initial_slug_ft2", "iyy_final_slug_ft2"),
    "drag_coefficient": ("drag_coefficient",),
    "cl_p": ("cl_p",),
    "cl_delta": ("cl_delta",),
    "cm_q": ("cm_q",),
    "cm_alpha": ("cm_alpha",),
    "cm_alphadot": ("cm_alphadot",),
    "cm_delta": ("cm_delta",),
    "cz_alpha": ("cz_alpha",),
    "cz_delta": ("cz_delta",),
    "jet_damping": ("jet_damping_scale",),
}
_FIELD_RANGES = {
    f.name: f.metadata["range"] for f in dataclasses.fields(RocketParams) if "range" in f.metadata
}


def _clip(name: str, value: float) -> float:
    low, high = _FIELD_RANGES[name]
    return float(_clamp(value, low, high))


def _clamp(x: float, low: float, high: float) -> float:
    """``min(max(x, low), high)`` (``np.clip``'s value for a number), written out: it costs
    less."""
    return low if low > x else high if high < x else x


@dataclass(frozen=True)
class DrawnFlight:
    """One randomised flight: the rocket and the velocity factor its thrust was drawn for.

    Attributes
    ----------
    params : RocketParams
        The drawn rocket.
    velocity_scale : float
        The drawn ``s``: the thrust is the one that makes the nominal rocket's velocity at
        3 s ``s`` times its own (1 with the velocity range off).
    changes : dict of str to float
        The fields of ``params`` that differ from the nominal rocket's.
    """

    params: RocketParams
    velocity_scale: float
    changes: dict[str, float]


def _velocity_at(params: RocketParams, t: float) -> float:
    return float(FlightProfile.from_params(params).velocity(t))


def _reference_time(nominal: RocketParams) -> float:
    """3 s, or half the flight for a rocket whose apogee comes before 6 s."""
    apogee = FlightProfile.cached(nominal).apogee_time_s
    return min(VELOCITY_REFERENCE_TIME_S, 0.5 * apogee)


def _thrust_for_velocity(nominal: RocketParams, scale: float) -> float:
    """The thrust (lbf) at which ``nominal``'s velocity at the reference time is ``scale``
    times its own, by Brent's method on the integrated profile.

    Raises
    ------
    ValueError
        If no thrust that lifts the rocket gives so slow a flight, or none below the
        RocketParams limit so fast a one.
    """
    if scale == 1.0:
        return nominal.thrust_lbf
    t_ref = _reference_time(nominal)
    target = scale * _velocity_at(nominal, t_ref)
    lift_off = nominal.total_mass_slug * nominal.gravity_ft_s2  # thrust must exceed it
    high_limit = _FIELD_RANGES["thrust_lbf"][1]

    def excess(thrust: float) -> float:
        return _velocity_at(nominal.replace(thrust_lbf=thrust), t_ref) - target

    # Velocity grows with thrust, about one for one for the thesis rocket: try a bracket
    # around scale * thrust, then the whole interval from the lift-off weight (or the nominal
    # thrust) to the nominal thrust (or up, a quarter of it at a time).
    floor = lift_off * (1.0 + 1e-6)
    thrust = nominal.thrust_lbf
    if scale < 1.0:
        low, high = max(thrust * (scale - 0.05), floor), max(thrust * (scale + 0.05), floor)
        if excess(high) < 0.0:
            high = thrust
        if excess(low) > 0.0:
            low = floor
            if excess(low) > 0.0:
                raise ValueError(
                    f"a velocity scale of {scale!r} at {t_ref} s needs less thrust than the "
                    f"lift-off weight, {lift_off:.1f} lbf"
                )
    else:
        low, high = thrust * (scale - 0.05), min(thrust * (scale + 0.05), high_limit)
        if excess(low) > 0.0:
            low = thrust
        while excess(high) < 0.0:
            if high == high_limit:
                raise ValueError(f"a velocity scale of {scale!r} needs more than {high_limit} lbf")
            low, high = high, min(high + 0.25 * thrust, high_limit)
    return float(brentq(excess, low, high, xtol=1e-9, rtol=1e-12))


@functools.lru_cache(maxsize=32)
def _thrust_nodes(nominal: RocketParams, width: float) -> tuple[float, float, float]:
    """Thrusts for velocity scales ``1 - width``, 1 and ``1 + width`` (cached: the root
    finding integrates a dozen profiles)."""
    return (
        _thrust_for_velocity(nominal, 1.0 - width),
        nominal.thrust_lbf,
        _thrust_for_velocity(nominal, 1.0 + width),
    )


class FlightSampler:
    """Draws rockets around a nominal one, within the ranges of a :class:`RandomizationConfig`.

    The env holds one and calls :meth:`sample` with its ``self.np_random`` at each reset;
    :func:`evaluation_flights` calls it with its own seeded generator.

    Parameters
    ----------
    config : RandomizationConfig, optional
        The ranges; default ``RandomizationConfig()``.
    nominal : RocketParams, optional
        The rocket the draws scatter around; default the thesis's.

    Raises
    ------
    ValueError
        If the ranges can draw a rocket that does not lift off (the slowest thrust against
        the heaviest mass), or if the velocity range cannot be reached by any thrust.
    """

    def __init__(
        self, config: RandomizationConfig | None = None, nominal: RocketParams | None = None
    ) -> None:
        self.config = RandomizationConfig() if config is None else config
        self.nominal = RocketParams() if nominal is None else nominal
        w = self.config
        self._thrust_nodes = _thrust_nodes(self.nominal, w.velocity) if w.velocity else None
        lowest_thrust = self._thrust_nodes[0] if self._thrust_nodes else self.nominal.thrust_lbf
        heaviest = self._total_mass(1.0 + w.mass) * self.nominal.gravity_ft_s2
        if lowest_thrust <= heaviest:
            raise ValueError(
                f"RandomizationConfig(velocity={w.velocity!r}, mass={w.mass!r}) can draw a "
                f"rocket that does not lift off: {lowest_thrust:.1f} lbf of thrust against a "
                f"weight of {heaviest:.1f} lbf"
            )

    def _total_mass(self, factor: float) -> float:
        p = self.nominal
        total = p.fuel_mass_slug + p.burnout_mass_slug * factor
        return _clip("total_mass_slug", total)

    def thrust_for_velocity(self, scale: Any) -> Any:
        """The thrust (lbf) that gives the nominal rocket ``scale`` times its velocity at 3 s,
        ``scale`` in ``[1 - w, 1 + w]``: the parabola through the three thrusts found by root
        finding at ``1 - w``, 1 and ``1 + w`` (within 5e-6 of the velocity ratio at w = 0.1,
        4e-4 at w = 0.5)."""
        if self._thrust_nodes is None:
            return self.nominal.thrust_lbf
        low, mid, high = self._thrust_nodes
        w, x = self.config.velocity, scale - 1.0
        slope = (high - low) / (2.0 * w)
        curvature = (high - 2.0 * mid + low) / (2.0 * w * w)
        return mid + x * (slope + x * curvature)

    def sample(self, rng: np.random.Generator) -> DrawnFlight:
        """Draw one rocket with ``rng`` (always ``len(range_names())`` uniforms):
        :meth:`sample_lanes` with one generator."""
        return self.sample_lanes([rng])[0]

    def sample_lanes(self, rngs: Sequence[np.random.Generator]) -> list[DrawnFlight]:
        """Draw one rocket with each generator of ``rngs`` (a vector env's envs, each with its
        own): each draws its uniforms and computes its rocket from them alone, in plain floats
        (a few envs reset together, for which NumPy's calls cost more than the arithmetic), so
        a rocket is the same whichever envs draw beside it."""
        names = range_names()
        widths = self._widths
        fields, nominal, low, high, of_range = self._drawn_fields
        p = self.nominal
        mass, velocity = names.index("mass"), names.index("velocity")
        drawn_thrust = self._thrust_nodes is not None
        out = []
        for rng in rngs:
            u = rng.uniform(-1.0, 1.0, size=len(names)).tolist()
            factor = [1.0 + w * x for w, x in zip(widths, u, strict=True)]
            values = [
                _clamp(v * factor[r], lo, hi)
                for v, r, lo, hi in zip(nominal, of_range, low, high, strict=True)
            ]
            lift_off = p.fuel_mass_slug + p.burnout_mass_slug * factor[mass]
            values[-2] = _clamp(lift_off, low[-2], high[-2])
            scale = factor[velocity]
            if drawn_thrust:
                values[-1] = _clamp(self.thrust_for_velocity(scale), low[-1], high[-1])
            # a factor of 1 keeps the nominal value (so does an undrawn thrust)
            changes = {
                name: v
                for name, v, v0, r in zip(fields, values, nominal, of_range, strict=True)
                if factor[r] != 1.0 and v != v0 and (drawn_thrust or name != "thrust_lbf")
            }
            params = _drawn(p, changes)
            out.append(DrawnFlight(params=params, velocity_scale=scale, changes=changes))
        return out

    @functools.cached_property
    def _widths(self) -> list[float]:
        return [float(getattr(self.config, name)) for name in range_names()]

    @functools.cached_property
    def _drawn_fields(
        self,
    ) -> tuple[list[str], list[float], list[float], list[float], list[int]]:
        """The drawn fields in the order of a draw's changes (the scaled ones, the lift-off
        mass, the thrust), their nominal values, ranges and the range that draws each."""
        names = range_names()
        fields: list[str] = []
        of_range: list[int] = []
        for key, scaled in _SCALED_FIELDS.items():
            fields += scaled
            of_range += [names.index(key)] * len(scaled)
        fields += ["total_mass_slug", "thrust_lbf"]
        of_range += [names.index("mass"), names.index("velocity")]
        low = [float(_FIELD_RANGES[name][0]) for name in fields]
        high = [float(_FIELD_RANGES[name][1]) for name in fields]
        nominal = [float(getattr(self.nominal, name)) for name in fields]
        return fields, nominal, low, high, of_range


def _drawn(nominal: RocketParams, changes: dict[str, float]) -> RocketParams:
    """``nominal.replace(**changes)`` for a draw, without its range checks: every drawn
    value is clipped into its field's range, and the lift-off mass stays above the fuel's (it
    is the fuel plus a positive dry mass), so the checks cannot fail; they cost more than the
    rest of a draw."""
    if not changes:
        return nominal
    params = object.__new__(RocketParams)
    params.__dict__.update(nominal.__dict__)
    params.__dict__.update(changes)
    return params


def evaluation_flights(
    n: int,
    seed: int = 0,
    config: RandomizationConfig | None = None,
    *,
    params: RocketParams | None = None,
) -> list[RocketParams]:
    """The benchmark's fixed set of ``n`` randomised flights, the same in every process.

    Fly flight ``p`` with ``gym.make("RocketAttitude-v0", params=p)`` (no randomisation).
    The flights come from their own random stream (``SeedSequence(seed, spawn_key=(6,))``),
    which no ``reset(seed=...)`` of an env produces, so training never replays the evaluation
    set. The first ``n`` flights of a longer set are the set of ``n``.

    Parameters
    ----------
    n : int
        Number of flights, >= 0.
    seed : int, optional
        Seed of the set, >= 0. Default 0.
    config : RandomizationConfig, optional
        The ranges; default ``RandomizationConfig()``.
    params : RocketParams, optional
        The nominal rocket; default the thesis's.

    Returns
    -------
    list of RocketParams

    Raises
    ------
    ValueError
        If ``n`` or ``seed`` is not a non-negative integer, or the config cannot fly (see
        :class:`FlightSampler`).

    Examples
    --------
    >>> import gymnasium as gym
    >>> import rocket_env
    >>> p = evaluation_flights(1)[0]
    >>> env = gym.make("RocketAttitude-v0", params=p)
    >>> env.unwrapped.params == p
    True
    """
    check_int("n", n, 0, math.inf)
    check_int("seed", seed, 0, math.inf)
    sampler = FlightSampler(config, params)
    rng = np.random.Generator(
        np.random.PCG64(np.random.SeedSequence(seed, spawn_key=(_EVALUATION_STREAM,)))
    )
    return [sampler.sample(rng).params for _ in range(n)]


def env_sampler(
    randomize: bool | RandomizationConfig | Any, nominal: RocketParams
) -> FlightSampler | None:
    """The env's sampler for its ``randomize`` argument: ``False`` (none), ``True`` (the
    defaults), a :class:`RandomizationConfig`, or a mapping of its fields (over the defaults).

    Raises
    ------
    TypeError
        If a mapping names an unknown range.
    ValueError
        If ``randomize`` is of another type, or the config cannot fly.
    """
    if randomize is False or randomize is None:
        return None
    if randomize is True:
        return FlightSampler(RandomizationConfig(), nominal)
    if isinstance(randomize, RandomizationConfig):
        return FlightSampler(randomize, nominal)
    if isinstance(randomize, Mapping):
        return FlightSampler(RandomizationConfig().replace(**dict(randomize)), nominal)
    raise ValueError(
        f"randomize={randomize!r} must be a bool, a RandomizationConfig or a mapping of its fields"
    )
