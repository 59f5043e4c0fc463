"""The vertical flight profile of thesis §3, integrated exactly as Appendix A does.

Appendix A integrates altitude and velocity with RK4 at ``dt = 0.01`` s, thrust constant for
the burn, the mass taken from ``linspace(m_total, m_total - m_fuel, burn/dt)`` one sample per
step, drag ``qbar S CD`` with constant density, and stops once the velocity turns negative.
Its time vector is ``t = dt:dt:sim_time``: the initial state is labelled ``t = dt``, so every
row of Table 3.1 is the state one step earlier than its label. This module keeps the thesis's
clock (flight time ``t`` here is Appendix A's ``t``), which is what makes Table 3.1, the gain
schedules and the flight plans line up to the printed digit; the rocket sits still on the pad
for the first ``dt``. ``docs/thesis-notes.md`` discusses the choice.

The profile is computed once per parameter set; everything else samples it.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

import rocket_env._kernel as _kernel
from rocket_env.params import RocketParams

PROFILE_DT_S = 0.01  # Appendix A's integration step (s)
MAX_FLIGHT_S = 300.0  # a flight that has not reached apogee by then is rejected

TABLE_3_1: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0),
    (1.0, 91.2, 184.7),
    (2.0, 368.1, 367.6),
    (3.0, 821.3, 535.4),
    (4.0, 1351.9, 491.8),
    (5.0, 1806.1, 418.8),
    (6.0, 2193.2, 356.9),
    (7.0, 2522.7, 303.2),
    (8.0, 2801.7, 255.6),
    (9.0, 3035.4, 212.6),
    (10.0, 3228.0, 173.0),
    (11.0, 3382.4, 136.1),
    (12.0, 3500.9, 101.1),
    (13.0, 3585.1, 67.5),
    (14.0, 3636.2, 34.8),
    (15.0, 3654.8, 2.5),
)
"""Table 3.1 of the thesis as printed: (time s, altitude ft, velocity ft/s)."""


@dataclass(frozen=True, eq=False)
class FlightProfile:
    """Altitude and velocity on Appendix A's time grid, with the flight's key instants.

    Attributes
    ----------
    time_s : ndarray
        Grid times ``0, dt, 2 dt, ...`` (s), up to the first sample past apogee.
    altitude_ft, velocity_fps : ndarray
        Altitude (ft) and vertical velocity (ft/s) on the grid.
    apogee_time_s : float
        Time where the velocity crosses zero (linear interpolation between grid samples).
    burnout_time_s : float
        End of the burn (s), ``params.burn_time_s``.
    rail_exit_time_s : float
        Time at which the rocket has climbed ``params.rail_length_ft`` and leaves the rail.
    """

    time_s: np.ndarray
    altitude_ft: np.ndarray
    velocity_fps: np.ndarray
    apogee_time_s: float
    burnout_time_s: float
    rail_exit_time_s: float

    @classmethod
    def from_params(cls, params: RocketParams, dt: float = PROFILE_DT_S) -> FlightProfile:
        """Integrate the vertical flight of Appendix A for ``params`` (:func:`profile_lanes`
        with one lane).

        Raises
        ------
        ValueError
            If the thrust does not lift the rocket off the pad, or the flight does not reach
            apogee within ``MAX_FLIGHT_S``.
        """
        return profile_lanes([params], dt).profile(0)

    @classmethod
    def cached(cls, params: RocketParams) -> FlightProfile:
        """:meth:`from_params` at the default step, computed once per parameter set."""
        return _cached_profile(params)

    def altitude(self, t: float | np.ndarray) -> np.ndarray:
        """Altitude (ft) at flight time ``t`` (s), linear between grid samples."""
        return np.interp(t, self.time_s, self.altitude_ft)

    def velocity(self, t: float | np.ndarray) -> np.ndarray:
        """Velocity (ft/s) at flight time ``t`` (s), linear between samples, >= 0."""
        return np.maximum(np.interp(t, self.time_s, self.velocity_fps), 0.0)

    def dynamic_pressure(self, t: float | np.ndarray, params: RocketParams) -> np.ndarray:
        """Dynamic pressure qbar = rho U^2 / 2 (lbf/ft^2) at flight time ``t``."""
        u = self.velocity(t)
        return 0.5 * params.air_density_slug_ft3 * u * u


def profile_constants(params: RocketParams, dt: float = PROFILE_DT_S) -> tuple[float, ...]:
    """What Appendix A's integrator reads of ``params``, in the compiled integrator's order:
    thrust, lift-off and burnout mass, g, rho / 2, S, CD, rail length and the burn's steps.

    Raises
    ------
    ValueError
        If the thrust does not lift the rocket off the pad.
    """
    p = params
    if p.thrust_lbf <= p.total_mass_slug * p.gravity_ft_s2:
        raise ValueError(
            f"thrust_lbf={p.thrust_lbf!r} does not lift the rocket: the lift-off weight is "
            f"{p.total_mass_slug * p.gravity_ft_s2:.1f} lbf"
        )
    n_burn = math.floor(p.burn_time_s / dt + 1e-9)  # Appendix A: floor(Ttime/dt)
    return (
        p.thrust_lbf,
        p.total_mass_slug,
        p.burnout_mass_slug,
        p.gravity_ft_s2,
        0.5 * p.air_density_slug_ft3,
        p.reference_area_ft2,
        p.drag_coefficient,
        p.rail_length_ft,
        float(n_burn),
    )


@dataclass(frozen=True, eq=False)
class ProfileLanes:
    """The flight profiles of several rockets, integrated together (:func:`profile_lanes`).

    Lane ``l``'s profile is column ``l``: its first ``n_grid[l]`` samples of ``altitude_ft``
    and ``velocity_fps`` (shape ``(N, lanes)``, ``N = max(n_grid)``; the rest is zero) on
    the grid ``dt * i``, as :class:`FlightProfile` holds them.
    """

    dt: float
    burnout_time_s: np.ndarray  # (lanes,)
    n_grid: np.ndarray  # (lanes,) int64
    altitude_ft: np.ndarray  # (N, lanes)
    velocity_fps: np.ndarray  # (N, lanes)
    apogee_time_s: np.ndarray  # (lanes,)
    rail_exit_time_s: np.ndarray  # (lanes,)

    def profile(self, lane: int) -> FlightProfile:
        """Lane ``lane`` as a :class:`FlightProfile`."""
        n = int(self.n_grid[lane])
        time = self.dt * np.arange(n)
        altitude = self.altitude_ft[:n, lane].copy()
        velocity = self.velocity_fps[:n, lane].copy()
        for array in (time, altitude, velocity):
            array.flags.writeable = False  # shared by every user of a cached profile
        return FlightProfile(
            time_s=time,
            altitude_ft=altitude,
            velocity_fps=velocity,
            apogee_time_s=float(self.apogee_time_s[lane]),
            burnout_time_s=float(self.burnout_time_s[lane]),
            rail_exit_time_s=float(self.rail_exit_time_s[lane]),
        )


_LANES = 128  # the compiled integrator's lanes per call


def profile_lanes(params: Sequence[RocketParams], dt: float = PROFILE_DT_S) -> ProfileLanes:
    """Appendix A's integration (see the module docstring) of every rocket of ``params`` at
    once, one lane each, in the compiled integrator (``rocket_env._kernel.profiles``): RK4 at
    ``dt`` with the mass from ``linspace(m_total, m_burnout, floor(burn / dt))``, stopped at
    the first sample past apogee, the apogee interpolated linearly between the last two
    samples and the rail exit by ``np.interp`` on the altitude. The same operations as
    Appendix A's script in the same order: a lane's profile is the same, to the bit, whatever
    the other lanes (``tests/test_profile.py`` holds it against a Python integrator).

    Raises
    ------
    ValueError
        If a rocket does not lift off the pad, or does not reach apogee within
        ``MAX_FLIGHT_S``.
    """
    consts = np.array([profile_constants(p, dt) for p in params], dtype=np.float64)
    n_max = math.ceil(MAX_FLIGHT_S / dt)
    parts = [
        _kernel.profiles(np.ascontiguousarray(consts[i : i + _LANES]), dt, n_max)
        for i in range(0, len(consts), _LANES)
    ]
    n_grid = parts[0][0] if len(parts) == 1 else np.concatenate([part[0] for part in parts])
    if np.any(n_grid < 0):
        raise ValueError(f"the flight does not reach apogee within {MAX_FLIGHT_S} s")
    if len(parts) == 1:  # the integrator's own arrays ((rows, lanes), zero past a lane's end)
        _, altitude, velocity, apogee, rail = parts[0]
    else:
        apogee, rail = (np.concatenate([part[j] for part in parts]) for j in (3, 4))
        altitude, velocity = (_stacked([part[j] for part in parts], n_grid) for j in (1, 2))
    return ProfileLanes(
        dt=dt,
        burnout_time_s=np.array([p.burn_time_s for p in params], dtype=np.float64),
        n_grid=n_grid,
        altitude_ft=altitude,
        velocity_fps=velocity,
        apogee_time_s=apogee,
        rail_exit_time_s=rail,
    )


def _stacked(blocks: Sequence[np.ndarray], n_grid: np.ndarray) -> np.ndarray:
    """The integrator's blocks of lanes side by side, ``(max(n_grid), lanes)``, zero past a
    lane's end."""
    out = np.zeros((int(n_grid.max()), len(n_grid)))
    col = 0
    for block in blocks:
        out[: block.shape[0], col : col + block.shape[1]] = block
        col += block.shape[1]
    return out


@functools.lru_cache(maxsize=256)
def _cached_profile(params: RocketParams) -> FlightProfile:
    return FlightProfile.from_params(params)
