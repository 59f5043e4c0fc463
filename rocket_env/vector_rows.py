"""The rows a native vector env's envs read: each env's flight (commands, observation
offsets, info rows, steps and plan) in a slot, and the slots' rockets for the compiled step.

:class:`RocketAttitudeVectorEnv <rocket_env.vector.RocketAttitudeVectorEnv>` holds one of
two kinds: :class:`Stack`, the tables of a batch of different rockets (``params=[...]``),
each rocket once in a slot of its own that its envs share; :class:`Lanes`, the rows of
randomized rockets flown directly (``randomize``), a slot per env, written at each reset.
"""

from __future__ import annotations

from typing import Any

import numpy as np

import rocket_env._kernel as _kernel
from rocket_env import periods, plant
from rocket_env.disturbances import Fault, direct_fault, servo_speed
from rocket_env.env import CONTROL_PERIOD_S
from rocket_env.flights import (
    DirectFlights,
    FlightTables,
    interp_slopes,
    plan_columns,
)
from rocket_env.params import RocketParams
from rocket_env.plans import FlightPlan
from rocket_env.profile import FlightProfile

__all__ = ["Lanes", "Stack"]


class Rows:
    """The envs' rows of their flights, one slot each (env ``i`` in the vector env's
    ``_slot[i]``: its own, or the slot of the rocket it shares): ``cmd`` ``(n, rows, 2)``,
    ``obs_offset``, ``info_table`` (``FlightTables``', one a slot), the steps ``n_steps`` and
    the plan each slot flies (``plans``, set by :meth:`put_plan`)."""

    cmd: np.ndarray
    obs_offset: np.ndarray
    info_table: np.ndarray
    n_steps: np.ndarray
    vel: np.ndarray  # (slots, samples): each slot's velocity profile, lane-major
    slope: np.ndarray
    n_grid: np.ndarray
    dt: float
    params: list[RocketParams | None]
    plans: list[FlightPlan | None]

    def _rockets_of(self, consts: np.ndarray, substeps: int) -> _kernel.Rockets:
        """The slots' rockets for the compiled step: ``consts`` (a column a slot) with the
        slots' lane-major profiles (``vel``, ``slope``, ``n_grid`` and their step ``dt``, which
        both holders keep), read in place."""
        return _kernel.Rockets(
            consts,
            self.vel,
            self.slope,
            self.n_grid,
            CONTROL_PERIOD_S,
            substeps,
            self.dt,
            lane_major=True,
        )

    def put_plan(self, i: int, plan: FlightPlan) -> None:
        """Slot ``i`` flies ``plan``: its rows written in place
        (``rocket_env.flights.plan_columns``, as the single env's ``with_plan``), over the slot's
        rocket."""
        n = int(self.n_steps[i]) + 1
        rows = self.cmd[i, :n], self.obs_offset[i, :n], self.info_table[i, :n]
        plan_columns(plan, self.info_table[i, :n, 0], *rows)
        self.plans[i] = plan


class Stack(Rows):
    """The per-env tables of a batch of different flights, stacked so that a step gathers
    them.

    Slot ``s`` holds the rocket of the envs in it (with ``rockets``: one rocket per env,
    ``params=[...]``, a slot per distinct rocket on a fixed plan, else per env; or a disturbed
    flight's randomized rockets, a slot per env) and its plan's rows; arrays grow along the
    step axis when a longer flight arrives. Only the composed maps are kept, not the pieces'
    matrices (most of a flight's table): a state that needs the pieces gets its period's made
    for it by the compiled step from the slot's rocket (its constants and flight profile,
    :meth:`slots`: ``rocket_env._kernel.Rockets``, the pieces bit for bit the single env's
    table's). With ``wind`` the maps' wind
    columns are kept too, and with ``faulted`` the composed maps of each rocket's fault table
    (``rocket_env.disturbances.fault_table``: a weak flap's or a slow servo's), period by period as
    its own. Without ``rockets`` (random plans for the nominal rocket) every slot flies the
    nominal rocket of ``tables``, whose plant table the envs share, and holds only its plan's
    rows. Randomized rockets without disturbances are held by :class:`Lanes` instead.
    """

    _ARRAYS = (
        "phi",
        "gamma",
        "uniform",
        "gamma_w",
        "fault_phi",
        "fault_gamma",
        "fault_uniform",
        "fault_gamma_w",
        "obs_offset",
        "cmd",
        "info_table",
    )

    def __init__(
        self,
        n: int,
        tables: FlightTables,
        *,
        rockets: bool = True,
        wind: bool = False,
        faulted: bool = False,
    ) -> None:
        self.rockets = rockets
        self.params: list[RocketParams | None] = [None] * n
        self.profiles: list[FlightProfile | None] = [None] * n
        self.plans: list[FlightPlan | None] = [None] * n
        s = tables.n_steps
        held = s if rockets else 0  # the plant's periods: the nominal table's without rockets
        ns = plant.N_STATES
        self.phi = np.zeros((n, held, ns, ns))
        self.gamma = np.zeros((n, held, ns, 2))
        self.uniform = np.zeros((n, held), dtype=bool)
        self.gamma_w = np.zeros((n, held, ns, 2)) if wind else None
        self.fault_phi = np.zeros((n, held, ns, ns)) if faulted else None
        self.fault_gamma = np.zeros((n, held, ns, 2)) if faulted else None
        self.fault_uniform = np.zeros((n, held), dtype=bool) if faulted else None
        self.fault_gamma_w = np.zeros((n, held, ns, 2)) if faulted and wind else None
        self.obs_offset = np.zeros((n, s + 1, tables.obs_offset.shape[1]))
        self.cmd = np.zeros((n, s + 1, 2))
        self.info_table = np.zeros((n, s + 1, tables.info_table.shape[1]))
        self.n_steps = np.zeros(n, dtype=np.int64)
        # each slot's rocket as the compiled step reads it (Rockets), and its faulted rocket's
        # constants (the fault's servo speed is every slot's)
        profile = tables.profile
        self.consts = np.ones((_kernel.N_CONSTS, n))  # (filler: a slot is put before it flies)
        self.fault_consts = np.ones((_kernel.N_CONSTS, n)) if faulted else None
        self.vel = np.zeros((n, len(profile.time_s)))  # lane-major: slot i's profile is row i
        self.slope = np.zeros_like(self.vel)
        self.n_grid = np.zeros(n, dtype=np.int64)
        self.dt = float(profile.time_s[1])
        self.fault_speed: tuple[float, float] | None = None
        self._kernels: dict[bool, _kernel.Table] = {}
        self._slots: tuple[_kernel.Rockets, _kernel.Rockets | None] | None = None
        if not rockets:
            for name in ("obs_offset", "cmd", "info_table"):
                getattr(self, name)[:] = getattr(tables, name)
            self.n_steps[:] = s

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_kernels"] = {}  # the compiled views, made again on use
        state["_slots"] = None
        return state

    def slots(self, substeps: int) -> tuple[_kernel.Rockets, _kernel.Rockets | None]:
        """The slots' rockets for the compiled step, and their faulted rockets (None without a
        weak or slow fault): lane ``i`` slot ``i``'s, read in place (remade when the arrays
        grow)."""
        if self._slots is None:
            made = [
                None if c is None else self._rockets_of(c, substeps)
                for c in (self.consts, self.fault_consts)
            ]
            assert made[0] is not None
            self._slots = (made[0], made[1])
        return self._slots

    def kernel(self, servo: periods.StepTable, faulted: bool = False) -> _kernel.Table:
        """The stack's composed maps for the compiled integrator, period ``slot * steps + k``
        (no pieces: it reports the states that need them); with ``faulted`` the fault tables'
        maps. ``servo`` holds the servo's data (the nominal rocket's table, or its fault
        table's)."""
        table = self._kernels.get(faulted)
        if table is None:
            prefix = "fault_" if faulted else ""
            phi, gamma, uniform, gamma_w = (
                getattr(self, prefix + name) for name in ("phi", "gamma", "uniform", "gamma_w")
            )
            table = self._kernels[faulted] = _kernel.Table(
                phi.reshape(-1, plant.N_STATES, plant.N_STATES),
                gamma.reshape(-1, plant.N_STATES, 2),
                uniform.reshape(-1),
                servo.servo,
                servo.servo_clear,
                servo.servo_c0,
                servo.servo_c1,
                servo.servo_accel_bound,
                gamma_w=None if gamma_w is None else gamma_w.reshape(-1, plant.N_STATES, 2),
            )
        return table

    def put(
        self,
        i: int,
        params: RocketParams,
        tables: FlightTables,
        fault: periods.StepTable | None = None,
        faulted: tuple[RocketParams, tuple[float, float] | None] | None = None,
    ) -> None:
        """Slot ``i`` flies ``params`` (tabulated as ``tables``, its fault's table ``fault``, of
        the rocket and servo speed ``faulted``: ``disturbances.faulted_rocket``'s)."""
        n = tables.n_steps
        extra = n - self.cmd.shape[1] + 1
        if extra > 0:
            for name in self._ARRAYS:
                old = getattr(self, name)
                if old is None:
                    continue
                pad = [(0, 0)] * old.ndim
                pad[1] = (0, extra)
                setattr(self, name, np.pad(old, pad))
            self._kernels, self._slots = {}, None  # new arrays: the views are rebuilt
        profile = tables.profile
        samples = len(profile.time_s)
        if samples > self.vel.shape[1]:
            more = [(0, 0), (0, samples - self.vel.shape[1])]
            self.vel, self.slope = np.pad(self.vel, more), np.pad(self.slope, more)
            self._kernels, self._slots = {}, None
        # the slot's rocket as direct_flights gives it
        self.vel[i, :samples] = profile.velocity_fps
        dt = float(profile.time_s[1])  # the grid dt * i
        self.slope[i, :samples] = interp_slopes(profile.velocity_fps.reshape(samples, 1), dt)[:, 0]
        self.n_grid[i] = samples
        rail = profile.rail_exit_time_s
        self.consts[:, i] = plant.lane_constants(params, rail)
        if faulted is not None and self.fault_consts is not None:
            self.fault_consts[:, i] = plant.lane_constants(faulted[0], rail)
            self.fault_speed = faulted[1]
        maps = [("", tables.table)] + ([("fault_", fault)] if fault is not None else [])
        for prefix, t in maps:
            for name in ("phi", "gamma", "uniform", "gamma_w"):
                held = getattr(self, prefix + name)
                if held is not None:
                    held[i, :n] = getattr(t, name)
            getattr(self, prefix + "uniform")[i, n:] = False
        for name in ("obs_offset", "cmd", "info_table"):
            getattr(self, name)[i, : n + 1] = getattr(tables, name)
        self.n_steps[i] = n
        self.params[i], self.profiles[i] = params, tables.profile


class Lanes(Rows):
    """The randomized batch's rockets, env ``i`` in slot (lane) ``i``, flown directly
    (``rocket_env.flights.DirectFlights``) or, for a draw of the nominal rocket, by the nominal
    table, as the single env flies them. Arrays grow when a longer flight arrives; the
    compiled view is made again then."""

    def __init__(self, n: int, tables: FlightTables, fault: Fault | None = None) -> None:
        self.params: list[RocketParams | None] = [None] * n
        self.plans: list[FlightPlan | None] = [None] * n
        rows = tables.n_steps + 1
        self.obs_offset = np.zeros((n, rows, tables.obs_offset.shape[1]))
        self.cmd = np.zeros((n, rows, 2))
        self.info_table = np.zeros((n, rows, tables.info_table.shape[1]))
        self.n_steps = np.zeros(n, dtype=np.int64)
        self.direct = np.zeros(n, dtype=bool)
        self.consts = np.zeros((plant.N_LANE_CONSTANTS, n))
        self.vel = np.zeros((n, 2))  # lane-major: slot i's profile is row i
        self.slope = np.zeros((n, 2))
        self.n_grid = np.zeros(n, dtype=np.int64)
        self.dt = float(tables.profile.time_s[1])
        self._rockets: _kernel.Rockets | None = None
        # the fault from its onset (rocket_env.disturbances.direct_fault): a weak flap's
        # faulted rockets' constants, a slow servo's speeds
        self.fault = fault
        weak = fault is not None and fault.kind == "weak"
        self.fault_consts = np.zeros_like(self.consts) if weak else None
        self.fault_speed = servo_speed(fault)
        self._fault_rockets: _kernel.Rockets | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_rockets"] = state["_fault_rockets"] = None  # compiled views, made again on use
        return state

    def rockets(self, substeps: int) -> _kernel.Rockets:
        """The slots' rockets for the compiled step (remade when the arrays grow)."""
        if self._rockets is None:
            self._rockets = self._rockets_of(self.consts, substeps)
        return self._rockets

    def fault_rockets(self, substeps: int) -> _kernel.Rockets | None:
        """A weak flap's faulted rockets for the compiled step (None for another fault)."""
        if self.fault_consts is not None and self._fault_rockets is None:
            self._fault_rockets = self._rockets_of(self.fault_consts, substeps)
        return self._fault_rockets

    def _grow(self, names: tuple[str, ...], axis: int, size: int) -> None:
        for name in names:
            old = getattr(self, name)
            if old.shape[axis] < size:
                pad = [(0, 0)] * old.ndim
                pad[axis] = (0, size - old.shape[axis])
                setattr(self, name, np.pad(old, pad))
                self._rockets = self._fault_rockets = None

    def put_rows(self, i: np.ndarray, n_steps: np.ndarray, rows: tuple[np.ndarray, ...]) -> None:
        """Slots ``i`` fly flights of ``n_steps`` with these rows (``cmd``, ``obs_offset``,
        ``info_table``: ``(rows, 2)`` shared, then ``(len(i), rows, ...)``)."""
        cmd, obs_offset, info_table = rows
        self._grow(("obs_offset", "cmd", "info_table"), 1, cmd.shape[0])
        width = cmd.shape[0]
        self.cmd[i, :width] = cmd
        self.obs_offset[i, :width] = obs_offset
        self.info_table[i, :width] = info_table
        self.n_steps[i] = n_steps

    def put(self, i: np.ndarray, flights: DirectFlights) -> None:
        """Slots ``i`` fly ``flights``' rockets (lane ``j`` in slot ``i[j]``), directly."""
        self.put_rows(i, flights.n_steps, (flights.cmd, flights.obs_offset, flights.info_table))
        vel = flights.profiles.velocity_fps
        self._grow(("vel", "slope"), 1, vel.shape[0])
        self.vel[i, : vel.shape[0]] = vel.T  # samples past a lane's profile are not read
        self.slope[i, : vel.shape[0]] = flights.slope.T
        self.n_grid[i] = flights.profiles.n_grid
        self.consts[:, i] = flights.consts
        rails = flights.profiles.rail_exit_time_s.tolist()
        consts, _ = direct_fault(self.fault, flights.params, rails)
        if self.fault_consts is not None:
            self.fault_consts[:, i] = consts
        self.direct[i] = True
        for slot, p in zip(i.tolist(), flights.params, strict=True):
            self.params[slot] = p

    def put_nominal(self, i: np.ndarray, params: RocketParams, tables: FlightTables) -> None:
        """Slots ``i`` fly the nominal rocket by its table."""
        n = len(i)
        rows = (
            tables.cmd,
            np.broadcast_to(tables.obs_offset, (n, *tables.obs_offset.shape)),
            np.broadcast_to(tables.info_table, (n, *tables.info_table.shape)),
        )
        self.put_rows(i, np.full(n, tables.n_steps), rows)
        self.direct[i] = False
        for slot in i.tolist():
            self.params[slot] = params
