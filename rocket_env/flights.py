"""A flight's tables: what a step reads for one rocket and one flight plan, tabulated once
at the control samples and shared by the single env and the vector env; and the layout of
the observation and the info that the tables' rows follow (``docs/model.md``).

:func:`flight_tables` tabulates a rocket flown many times (its periods' maps, by
:func:`rocket_env.periods.step_table`); :func:`direct_flights` rockets flown once (a
randomized rocket: its periods integrated directly by the compiled step, nothing tabulated
per period).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

import rocket_env._kernel as _kernel
from rocket_env import periods, plant
from rocket_env.params import CONTROL_PERIOD_S, RocketParams
from rocket_env.plans import FlightPlan
from rocket_env.profile import FlightProfile, ProfileLanes, profile_lanes

# Fixed observation scales, so that a policy sees the same units whatever the plan.
OBS_SCALES = {
    "roll_error": math.radians(90.0),
    "pitch_error": math.radians(10.0),
    "roll_rate": math.radians(90.0),
    "pitch_rate": math.radians(10.0),
    "time": 15.0,
    "qbar": 350.0,
}
# The scales the compiled flight_rows divides by, in its order.
_ROW_SCALES = (
    OBS_SCALES["roll_error"],
    OBS_SCALES["pitch_error"],
    OBS_SCALES["time"],
    OBS_SCALES["qbar"],
)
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


@dataclass(frozen=True, eq=False)
class FlightTables:
    """What a step reads for one rocket and one flight plan, tabulated at the control samples
    (``n_steps + 1`` of them, t = 0 to the last before apogee); built once per rocket and
    shared by the single env and the vector env (``rocket_env.vector``).

    ``obs_offset[k]`` holds the observation's terms that do not depend on the state (the
    commands, time and dynamic pressure, already scaled), so that an observation is
    ``x @ observation_matrix(limit) + obs_offset[k]`` (:func:`observe`); ``info_table[k]``
    those of the info (:func:`step_info`).
    """

    profile: FlightProfile
    n_steps: int
    table: periods.StepTable
    cmd: np.ndarray  # (n + 1, 2) roll, pitch commands (rad)
    time: np.ndarray  # (n + 1,) flight time (s)
    obs_offset: np.ndarray  # (n + 1, 10)
    info_table: np.ndarray  # (n + 1, 6) the info's state-free values (INFO_KEYS[:4], commands)


def flight_tables(
    params: RocketParams, plan: FlightPlan, substeps: int, *, disturbance_inputs: bool = False
) -> FlightTables:
    """Integrate the profile of ``params`` and tabulate everything a step reads
    (``disturbance_inputs``: the step table's disturbance columns too, ``periods.step_table``)."""
    profile = FlightProfile.cached(params)
    n_steps = flight_steps(profile.apogee_time_s)
    table = periods.step_table(
        params,
        profile,
        CONTROL_PERIOD_S,
        n_steps,
        substeps,
        disturbance_inputs=disturbance_inputs,
    )
    t_ctrl, cmd = control_samples(plan, n_steps)
    samples = len(profile.time_s)
    offset, info = flight_rows(
        t_ctrl,
        cmd,
        profile.altitude_ft.reshape(samples, 1),
        profile.velocity_fps.reshape(samples, 1),
        np.array([samples], dtype=np.int64),
        float(profile.time_s[1]),
        np.array([params.air_density_slug_ft3], dtype=np.float64),
    )
    return FlightTables(
        profile=profile,
        n_steps=n_steps,
        table=table,
        cmd=cmd,
        time=t_ctrl,
        obs_offset=offset[0],
        info_table=info[0],
    )


def plan_columns(
    plan: FlightPlan, time: np.ndarray, cmd: np.ndarray, obs_offset: np.ndarray, info: np.ndarray
) -> None:
    """Write the plan's part of a flight's tables in place, at the control times ``time``:
    the commands ``cmd`` (rad), the observation offsets' error and command columns, the info
    table's command columns (deg). The rest of the tables does not depend on the plan."""
    roll_cmd, pitch_cmd = plan.commands(time)
    cmd[:] = np.radians(np.stack([roll_cmd, pitch_cmd], axis=-1))
    _command_columns(cmd, obs_offset, info)


def _command_columns(cmd: np.ndarray, obs_offset: np.ndarray, info: np.ndarray) -> None:
    """The columns of ``obs_offset`` and ``info`` (of one flight or of several, ``(..., n + 1,
    columns)``) that hold the commands ``cmd`` ``(n + 1, 2)`` (rad), written in place."""
    s = OBS_SCALES
    obs_offset[..., 0] = obs_offset[..., 6] = cmd[:, 0] / s["roll_error"]
    obs_offset[..., 1] = obs_offset[..., 7] = cmd[:, 1] / s["pitch_error"]
    deg = 180.0 / math.pi
    info[..., 4] = cmd[:, 0] * deg
    info[..., 5] = cmd[:, 1] * deg


def with_plan(tables: FlightTables, plan: FlightPlan) -> FlightTables:
    """``tables`` flying ``plan`` instead: new command rows over the same rocket's (shared)
    plant table and profile, without integrating anything again."""
    cmd, offset, info = (
        np.empty_like(tables.cmd),
        tables.obs_offset.copy(),
        tables.info_table.copy(),
    )
    plan_columns(plan, tables.time, cmd, offset, info)
    return dataclasses.replace(tables, cmd=cmd, obs_offset=offset, info_table=info)


def flight_steps(apogee_time_s: float) -> int:
    """The control steps of a flight: to the last control sample before apogee."""
    return max(1, math.floor(apogee_time_s / CONTROL_PERIOD_S + 1e-9))


@functools.lru_cache(maxsize=64)
def control_samples(plan: FlightPlan, n_steps: int) -> tuple[np.ndarray, np.ndarray]:
    """The control times ``(n + 1,)`` (s) and the plan's commands there ``(n + 1, 2)``
    (rad); computed once for a plan and a length (a plan flown again by other rockets), so
    the arrays are read-only."""
    t_ctrl = np.arange(n_steps + 1) * CONTROL_PERIOD_S
    roll_cmd, pitch_cmd = plan.commands(t_ctrl)
    cmd = np.radians(np.stack([roll_cmd, pitch_cmd], axis=-1))
    t_ctrl.flags.writeable = cmd.flags.writeable = False
    return t_ctrl, cmd


def flight_rows(
    t_ctrl: np.ndarray,
    cmd: np.ndarray,
    altitude: np.ndarray,
    velocity: np.ndarray,
    n_grid: np.ndarray,
    dt: float,
    rho: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """``FlightTables.obs_offset`` and ``info_table`` of several flights ``(lanes, n + 1,
    columns)``, from the control times ``t_ctrl`` ``(n + 1,)`` and commands ``cmd`` ``(n + 1,
    2)`` (rad), each flight's profile (``altitude``, ``velocity`` ``(N, lanes)`` on the grid
    ``dt * i``, lane ``l``'s first ``n_grid[l]`` samples, as :class:`ProfileLanes` holds them)
    and air density ``rho`` ``(lanes,)``: the altitude and velocity (>= 0) at the control times
    by ``np.interp``'s formula, the dynamic pressure ``rho U^2 / 2``
    (``FlightProfile.dynamic_pressure``), and the columns of :data:`OBS_NAMES` and
    :data:`INFO_KEYS` that do not depend on the state, in the compiled kernel
    (``rocket_env._kernel.flight_rows``; ``tests/python_step.py`` holds the numpy version it
    is tested against)."""
    return _kernel.flight_rows(t_ctrl, cmd, altitude, velocity, n_grid, dt, _ROW_SCALES, rho)


@dataclass(frozen=True, eq=False)
class DirectFlights:
    """Rockets flown once (``randomize``), tabulated together: what the compiled step reads to
    integrate their periods directly (``rocket_env._kernel.Rockets``, lane ``l`` rocket
    ``l``), and their rows as ``FlightTables`` holds them, up to the longest flight's
    ``n = max(n_steps)`` (a lane's rows past its own end are not read).

    A period flown once costs less integrated directly than its composed map costs to
    tabulate, so nothing is tabulated per period: ``docs/performance.md`` has the
    measurements.
    """

    params: tuple[RocketParams, ...]
    profiles: ProfileLanes
    n_steps: np.ndarray  # (lanes,) int64
    consts: np.ndarray  # (plant constants, lanes): plant.lane_constants, one column a lane
    slope: np.ndarray  # (N, lanes): the profile's velocity slopes, np.interp's
    time: np.ndarray  # (n + 1,) control times (s)
    cmd: np.ndarray  # (n + 1, 2) the plan's commands (rad)
    obs_offset: np.ndarray  # (lanes, n + 1, 10)
    info_table: np.ndarray  # (lanes, n + 1, 6)
    substeps: int

    def __getstate__(self) -> dict[str, Any]:
        """Pickled (and copied) without the compiled view, made again on use."""
        state = self.__dict__.copy()
        state.pop("rockets", None)
        return state

    @functools.cached_property
    def rockets(self) -> _kernel.Rockets:
        """These rockets for the compiled step, made on first use."""
        return self.rockets_with(self.consts)

    def rockets_with(self, consts: np.ndarray) -> _kernel.Rockets:
        """These rockets' flight profiles with the lane constants ``consts`` (a column a lane,
        as :attr:`consts`; e.g. a weak flap's rockets from its onset) for the compiled step."""
        return _kernel.Rockets(
            consts,
            self.profiles.velocity_fps,
            self.slope,
            self.profiles.n_grid,
            CONTROL_PERIOD_S,
            self.substeps,
            self.profiles.dt,
        )


def interp_slopes(values: np.ndarray, dt: float) -> np.ndarray:
    """``np.interp``'s slope of each grid interval of ``values`` ``(N, lanes)`` sampled at
    ``dt * i`` (along axis 0), ``dy / dx`` as ``np.interp`` computes it, 0 after the last
    sample: what the compiled step evaluates a profile with (``rocket_env._kernel.Rockets``);
    compiled (``rocket_env._kernel.interp_slopes``; ``tests/python_step.py`` holds the NumPy
    version it is tested against)."""
    return _kernel.interp_slopes(values, dt)


def direct_flights(
    params: Sequence[RocketParams], plan: FlightPlan, substeps: int
) -> DirectFlights:
    """Integrate the profiles of ``params`` together (``rocket_env.profile.profile_lanes``)
    and tabulate the rest of what a step reads of each, the same for one rocket as for many
    (a rocket's rows and constants do not depend on the others)."""
    profiles = profile_lanes(params)
    n_steps = np.array([flight_steps(t) for t in profiles.apogee_time_s.tolist()])
    t_ctrl, cmd = control_samples(plan, int(n_steps.max()))
    rho = np.array([p.air_density_slug_ft3 for p in params], dtype=np.float64)
    offset, info = flight_rows(
        t_ctrl,
        cmd,
        profiles.altitude_ft,
        profiles.velocity_fps,
        profiles.n_grid,
        profiles.dt,
        rho,
    )
    consts = np.array(
        [
            plant.lane_constants(p, rail)
            for p, rail in zip(params, profiles.rail_exit_time_s.tolist(), strict=True)
        ]
    ).T.copy()
    slope = interp_slopes(profiles.velocity_fps, profiles.dt)
    return DirectFlights(
        params=tuple(params),
        profiles=profiles,
        n_steps=n_steps,
        consts=consts,
        slope=slope,
        time=t_ctrl,
        cmd=cmd,
        obs_offset=offset,
        info_table=info,
        substeps=substeps,
    )


INFO_KEYS = (
    "time_s",
    "altitude_ft",
    "velocity_fps",
    "qbar_psf",
    "roll_deg",
    "pitch_deg",
    "roll_cmd_deg",
    "pitch_cmd_deg",
    "roll_flap_deg",
    "pitch_flap_deg",
)
