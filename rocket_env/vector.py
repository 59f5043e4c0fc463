r"""``RocketAttitude-v0`` as a native vector env: ``num_envs`` flights stepped as arrays.

``gym.make_vec("RocketAttitude-v0", num_envs=N, vectorization_mode="vector_entry_point")``
builds a :class:`RocketAttitudeVectorEnv`. The states are one ``(9, N)`` array (state-major:
env ``i``'s state is column ``i``; :attr:`~RocketAttitudeVectorEnv.states` gives them as
``(N, 9)``) stepped by the single env's own compiled step (``rocket_env._kernel``: ``Batch``
runs the envs at one control step together, lane by lane, through the same code as the single
env's ``Flight``: action checks and scaling, the gain loop, the plant's control period,
observation, reward and info), so nothing of the single env is copied and a flight is bit for
bit the single env's.

Each env is one :class:`~rocket_env.env.RocketAttitudeEnv`: same keywords (``action_mode``,
``flight_plan``, ``params`` and its fields, ``reward_weights`` with its settling-band term,
``substeps``, ``randomize``, ``error_integral``), same spaces per env (``(12,)``
observations with ``error_integral``), same episode end (``terminated`` at the last control
sample before apogee, ``truncated`` after ``max_episode_steps``, 300 from the registration).

**Not supported:** the single env's ``disturbances`` and ``fault`` (wind, gyro errors and
delay, servo rate limit and deadband, fin mixing, actuator faults). Asking for either (with
an option on) raises ``ValueError``; fly them through
``gym.make_vec(..., vectorization_mode="sync")`` (or ``"async"``), which wraps copies of the
single env.

**Seeding.** ``reset(seed=s)`` seeds env ``i`` with ``s + i`` (as ``SyncVectorEnv`` does), or
with ``seed[i]`` for a list. With ``randomize`` on, env ``i`` draws its rockets from its own
generator, exactly as a single env reset with that seed and then reset without a seed at each
later episode (a later ``reset()`` without a seed, or a ``None`` in a list, keeps that env's
generator, as a single env's does): the vector env flies the same flights as ``N`` single
envs, bit for bit (``tests/test_vector.py``: states, observations, rewards and infos, stops
and randomized flights included). Without ``randomize`` nothing is drawn.

**Autoreset.** ``autoreset_mode=AutoresetMode.NEXT_STEP`` (the default, Gymnasium's and
``CartPoleVectorEnv``'s): the step after an env's episode ends resets it, ignoring its action,
and returns its first observation with reward 0 and ``terminated = truncated = False``, its
info the reset's. ``AutoresetMode.SAME_STEP``: an ending env is reset within the step that
ends it; the returned observation is the new episode's first, and the info holds
``final_obs`` and ``final_info`` (with their ``_final_obs`` / ``_final_info`` masks) of the
ending episode. ``DISABLED`` is not supported.

**Info.** Gymnasium's vector format: each key of the single env's per-step info
(``rocket_env.env.INFO_KEYS``) as an array of shape ``(N,)`` beside a ``_key`` mask. The vector
env keeps no trajectories, so its infos have no ``metrics``: score flights with
``baselines.rollout.evaluate_flights``. With ``randomize`` on, a reset's info also holds
``velocity_scale`` and ``params`` (the changed fields per env, an object array of dicts).

**Memory.** Without ``randomize`` all envs share one table of the flight (about 4.4 MB,
once: the composed maps, the pieces' matrices and maps); each env then costs its state, step
counter and filter memory plus its share of a step's temporary arrays, under 1 kB per env at
65,536 envs (``rocket-attitude perf`` measures it; ``docs/performance.md``). With
``randomize`` each env holds its rocket's constants, flight profile (its velocity and the
velocity's slopes, about 25 kB) and tabulated commands (about 20 kB for a 150-step flight):
a rocket flown once has its periods integrated directly (``rocket_env.env.DirectFlights``),
and the rockets drawn at one step are tabulated together. With one rocket per env
(``params=[...]``, flown at every episode) each env holds its rocket's composed maps and
commands, about 140 kB per env, tabulated at its first reset; a state that meets a stop then
has its period's pieces rebuilt for it (bit for bit the single env's).

Examples
--------
>>> import gymnasium as gym
>>> import numpy as np
>>> import rocket_env
>>> envs = gym.make_vec("RocketAttitude-v0", num_envs=4, vectorization_mode="vector_entry_point")
>>> obs, info = envs.reset(seed=0)
>>> obs.shape, obs.dtype
((4, 10), dtype('float32'))
>>> obs, reward, terminated, truncated, info = envs.step(np.zeros((4, 2), dtype=np.float32))
>>> info["time_s"].round(1).tolist()
[0.1, 0.1, 0.1, 0.1]
>>> envs.close()
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import rocket_env._kernel as _kernel
from rocket_env import plant
from rocket_env.env import (
    CONTROL_PERIOD_S,
    INFO_KEYS,
    DirectFlights,
    FlightTables,
    RocketAttitudeEnv,
    check_actions,
    direct_flights,
    flight_tables,
    step_spec,
)
from rocket_env.fields import check_int
from rocket_env.lead import LeadFilter
from rocket_env.params import RocketParams, field_names
from rocket_env.profile import FlightProfile

__all__ = ["RocketAttitudeVectorEnv"]


# The rocket fields the envs of one vector env share: the flap stop, and the servo, whose
# maps decide which periods take the composed map.
_SHARED_FIELDS = ("flap_limit_deg", "servo_stiffness_per_s2", "servo_damping_per_s")


def _as_params(p: object, n: int) -> RocketParams:
    """Item ``n`` of a per-env ``params`` sequence as ``RocketParams`` (a mapping of its
    fields is accepted, as the single env accepts one)."""
    if isinstance(p, RocketParams):
        return p
    if isinstance(p, Mapping):
        return RocketParams.from_mapping(p)
    raise ValueError(f"params[{n}] is a {type(p).__name__}, not a RocketParams or a mapping")


class _Stack:
    """The per-env tables of a batch of one rocket per env, stacked so that a step gathers
    them.

    Slot ``i`` holds env ``i``'s rocket; arrays grow along the step axis when a longer flight
    arrives. Only the composed maps are kept, not the pieces' matrices (2.9 MB a flight): a
    state that needs the pieces gets its period's rebuilt (``plant.period_pieces``, bit for
    bit the single env's).
    """

    _ARRAYS = ("phi", "gamma", "uniform", "obs_offset", "cmd", "info_table")

    def __init__(self, n: int, tables: FlightTables) -> None:
        self.params: list[RocketParams | None] = [None] * n
        self.profiles: list[FlightProfile | None] = [None] * n
        s = tables.n_steps
        self.phi = np.zeros((n, s, plant.N_STATES, plant.N_STATES))
        self.gamma = np.zeros((n, s, plant.N_STATES, 2))
        self.uniform = np.zeros((n, s), dtype=bool)
        self.obs_offset = np.zeros((n, s + 1, tables.obs_offset.shape[1]))
        self.cmd = np.zeros((n, s + 1, 2))
        self.info_table = np.zeros((n, s + 1, tables.info_table.shape[1]))
        self.n_steps = np.zeros(n, dtype=np.int64)
        self._kernel: _kernel.Table | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_kernel"] = None  # the compiled view, made again on use
        return state

    def kernel(self, servo: plant.StepTable) -> _kernel.Table:
        """The stack's composed maps for the compiled integrator, period ``slot * steps + k``
        (no pieces: it reports the states that need them); ``servo`` holds the servo's data."""
        if self._kernel is None:
            self._kernel = _kernel.Table(
                self.phi.reshape(-1, plant.N_STATES, plant.N_STATES),
                self.gamma.reshape(-1, plant.N_STATES, 2),
                self.uniform.reshape(-1),
                servo.servo,
                servo.servo_clear,
                servo.servo_c0,
                servo.servo_c1,
                servo.servo_accel_bound,
            )
        return self._kernel

    def put(self, i: int, params: RocketParams, tables: FlightTables) -> None:
        """Slot ``i`` flies ``params`` (tabulated as ``tables``)."""
        n = tables.n_steps
        extra = n - self.phi.shape[1]
        if extra > 0:
            for name in self._ARRAYS:
                old = getattr(self, name)
                pad = [(0, 0)] * old.ndim
                pad[1] = (0, extra)
                setattr(self, name, np.pad(old, pad))
            self._kernel = None  # new arrays: the kernel's view is rebuilt
        t = tables.table
        self.phi[i, :n], self.gamma[i, :n], self.uniform[i, :n] = t.phi, t.gamma, t.uniform
        self.uniform[i, n:] = False
        for name in ("obs_offset", "cmd", "info_table"):
            getattr(self, name)[i, : n + 1] = getattr(tables, name)
        self.n_steps[i] = n
        self.params[i], self.profiles[i] = params, tables.profile


class _Lanes:
    """The randomized batch's rockets, env ``i`` in slot (lane) ``i``, flown directly
    (``rocket_env.env.DirectFlights``) or, for a draw of the nominal rocket, by the nominal
    table, as the single env flies them. Arrays grow when a longer flight arrives; the
    compiled view is made again then."""

    def __init__(self, n: int, tables: FlightTables) -> None:
        self.params: list[RocketParams | None] = [None] * n
        rows = tables.n_steps + 1
        self.obs_offset = np.zeros((n, rows, tables.obs_offset.shape[1]))
        self.cmd = np.zeros((n, rows, 2))
        self.info_table = np.zeros((n, rows, tables.info_table.shape[1]))
        self.n_steps = np.zeros(n, dtype=np.int64)
        self.direct = np.zeros(n, dtype=bool)
        self.consts = np.zeros((plant.N_LANE_CONSTANTS, n))
        self.vel = np.zeros((2, n))
        self.slope = np.zeros((2, n))
        self.n_grid = np.zeros(n, dtype=np.int64)
        self.dt = tables.profile.time_s[1]
        self._rockets: _kernel.Rockets | None = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_rockets"] = None  # the compiled view, made again on use
        return state

    def rockets(self, substeps: int) -> _kernel.Rockets:
        """The slots' rockets for the compiled step (remade when the arrays grow)."""
        if self._rockets is None:
            self._rockets = _kernel.Rockets(
                self.consts, self.vel, self.slope, self.n_grid, CONTROL_PERIOD_S, substeps, self.dt
            )
        return self._rockets

    def _grow(self, names: tuple[str, ...], axis: int, size: int) -> None:
        for name in names:
            old = getattr(self, name)
            if old.shape[axis] < size:
                pad = [(0, 0)] * old.ndim
                pad[axis] = (0, size - old.shape[axis])
                setattr(self, name, np.pad(old, pad))
                self._rockets = None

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
        self._grow(("vel", "slope"), 0, vel.shape[0])
        self.vel[: vel.shape[0], i] = vel  # rows past a lane's profile are not read
        self.slope[: vel.shape[0], i] = flights.slope
        self.n_grid[i] = flights.profiles.n_grid
        self.consts[:, i] = flights.consts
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


def _pieces_of(
    ref: weakref.ref[RocketAttitudeVectorEnv],
) -> Callable[[int, int, tuple[float, float]], np.ndarray]:
    """The compiled step's callback for a period's pieces, holding the vector env weakly (a
    bound method would make a cycle through the compiled step, which the collector cannot
    see)."""

    def pieces(i: int, k: int, drive: tuple[float, float]) -> np.ndarray:
        env = ref()
        if env is None:
            raise RuntimeError("the vector env is gone")
        return env._stack_pieces(i, k, drive)

    return pieces


class RocketAttitudeVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` flights of ``RocketAttitude-v0`` as arrays (see the module docstring).

    Parameters
    ----------
    num_envs : int
        Number of flights, >= 1.
    max_episode_steps : int, optional
        Steps after which an episode is truncated (``make_vec`` passes the registration's 300).
    render_mode : None
        The vector env does not render; anything else raises ``ValueError``.
    autoreset_mode : AutoresetMode or str, optional
        ``NEXT_STEP`` (default) or ``SAME_STEP``.
    params : RocketParams, mapping, or sequence of RocketParams or mappings, optional
        The rocket of every env (as for the single env), or one rocket per env (a list of
        ``num_envs``, e.g. ``rocket_env.evaluation_flights(n)``), flown at every episode
        (then without ``randomize`` and without field keywords). The rockets of one vector
        env share the flap limit and the servo (``flap_limit_deg``,
        ``servo_stiffness_per_s2``, ``servo_damping_per_s``); rockets that differ in those
        raise ``ValueError``: fly them in separate vector envs.
    **kwargs
        The single env's other keywords (``action_mode``, ``flight_plan``,
        ``reward_weights``, ``substeps``, ``randomize``, ``error_integral`` and
        ``RocketParams`` fields), checked by the single env's own constructor.

    Raises
    ------
    TypeError
        For an unknown keyword.
    ValueError
        For a bad value, a render mode, an autoreset mode other than the two above, or
        ``disturbances`` or ``fault`` (not supported: use ``vectorization_mode="sync"``).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        *,
        max_episode_steps: int | None = 300,
        render_mode: str | None = None,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        params: RocketParams
        | Mapping[str, Any]
        | Sequence[RocketParams | Mapping[str, Any]]
        | None = None,
        **kwargs: Any,
    ) -> None:
        check_int("num_envs", num_envs, 1, math.inf)
        if render_mode is not None:
            raise ValueError(
                f"render_mode={render_mode!r}: the vector env does not render; render a single "
                "env (gym.make('RocketAttitude-v0', render_mode='rgb_array'))"
            )
        mode = AutoresetMode(autoreset_mode)
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(
                f"autoreset_mode={mode!r} is not supported: use AutoresetMode.NEXT_STEP or "
                "AutoresetMode.SAME_STEP"
            )
        if max_episode_steps is not None:
            check_int("max_episode_steps", max_episode_steps, 1, math.inf)
        fixed: list[RocketParams] | None = None
        if isinstance(params, Sequence):
            if len(params) != num_envs:
                raise ValueError(
                    f"params as a sequence must hold num_envs={num_envs} rockets, got "
                    f"{len(params)} item(s)"
                )
            fixed = [_as_params(p, n) for n, p in enumerate(params)]
            for n, p in enumerate(fixed[1:], start=1):
                for name in _SHARED_FIELDS:
                    if getattr(p, name) != getattr(fixed[0], name):
                        raise ValueError(
                            f"params[{n}].{name}={getattr(p, name)!r} differs from params[0]'s "
                            f"{getattr(fixed[0], name)!r}: the envs of one vector env share "
                            f"{', '.join(_SHARED_FIELDS)}"
                        )
            if kwargs.get("randomize") or set(kwargs) & set(field_names()):
                raise ValueError(
                    "params as one RocketParams per env excludes randomize and RocketParams "
                    "field keywords; set the fields in each RocketParams"
                )
            params = fixed[0]
        # The single env validates every keyword and holds the nominal rocket's tables.
        self.single_env = RocketAttitudeEnv(params=params, **kwargs)
        single = self.single_env
        unsupported = {"disturbances": single.disturbances, "fault": single.fault}
        for name, value in unsupported.items():
            if value is not None:
                raise ValueError(
                    f"{name}={kwargs[name]!r}: the native vector env does not support "
                    f"{name}; use gym.make_vec(..., vectorization_mode='sync') (or 'async'), "
                    "which wraps copies of the single env"
                )
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.num_envs = num_envs
        self.render_mode = None
        self.max_episode_steps = max_episode_steps
        self.autoreset_mode = mode
        self.action_mode = single.action_mode
        self.single_action_space = single.action_space
        self.single_observation_space = single.observation_space
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        assert isinstance(self.action_space, spaces.Box)

        self._nominal = single._tables
        self._sampler = single._sampler
        self._limit = single._limit
        self._fixed = fixed
        self._stack = _Stack(num_envs, self._nominal) if fixed is not None else None
        self._lanes = _Lanes(num_envs, self._nominal) if self._sampler is not None else None
        self._rngs: list[np.random.Generator] = []
        self._lead = LeadFilter(CONTROL_PERIOD_S, batch=(num_envs,))
        self._x = np.zeros((plant.N_STATES, num_envs))  # state-major: env i's state is [:, i]
        self._integral = np.zeros((num_envs, 2))  # the error integrals (error_integral)
        self._k = np.zeros(num_envs, dtype=np.int64)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._pending: np.ndarray | None = None  # NEXT_STEP: the envs to reset at the next step
        every = np.ones(num_envs, dtype=bool)
        every.flags.writeable = False  # one mask, in every step's info
        self._info_masks = {"_" + key: every for key in INFO_KEYS}  # every env has each value
        self._rows = np.arange(num_envs)
        self._ready = False
        self._batch: _kernel.Batch | None = None  # the compiled step, made at first use
        self._batch_table: _kernel.Table | _kernel.Rockets | None = None

    # --- state a user reads ----------------------------------------------------------------

    @property
    def states(self) -> np.ndarray:
        """The plant states of every env now, shape ``(num_envs, 9)`` (a copy)."""
        return self._x.T.copy()

    @property
    def step_index(self) -> np.ndarray:
        """Each env's control step within its episode, shape ``(num_envs,)`` (a copy)."""
        return self._k.copy()

    def flight_schedule(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Env ``i``'s current flight: its control times ``(n + 1,)`` (s) and commands
        ``(n + 1, 2)`` (rad), ``n`` its number of steps to apogee."""
        st = self._stack if self._lanes is None else self._lanes
        if st is None:
            return self._nominal.time, self._nominal.cmd
        n = int(st.n_steps[i])
        return st.info_table[i, : n + 1, 0], st.cmd[i, : n + 1]

    def rocket(self, i: int) -> RocketParams:
        """The rocket env ``i`` flies in its current episode."""
        st = self._stack if self._lanes is None else self._lanes
        if st is None:
            return self.single_env.nominal_params
        p = st.params[i]
        if p is None:
            raise RuntimeError("reset() the vector env first")
        return p

    # --- Gymnasium API ---------------------------------------------------------------------

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Put every env on the pad (see the module docstring for the seeds).

        Raises
        ------
        TypeError
            If ``options`` is not empty (no options are supported).
        ValueError
            If a list of seeds does not have ``num_envs`` entries.
        """
        if options:
            raise TypeError(f"reset got unknown option(s): {', '.join(sorted(options))}")
        if isinstance(seed, (list, tuple)):
            if len(seed) != self.num_envs:
                raise ValueError(f"seed has {len(seed)} entries, not num_envs={self.num_envs}")
            seeds = list(seed)
            super().reset(seed=seeds[0])
        else:
            super().reset(seed=seed)
            seeds = [None if seed is None else seed + i for i in range(self.num_envs)]
        if self._sampler is not None:
            # A seed restarts that env's generator; None keeps it, as a single env's reset
            # does (a generator from OS entropy only for an env that has none yet).
            if not self._rngs:
                self._rngs = [seeding.np_random(s)[0] for s in seeds]
            else:
                self._rngs = [
                    rng if s is None else seeding.np_random(s)[0]
                    for rng, s in zip(self._rngs, seeds, strict=True)
                ]
        self._pending = None
        drawn = self._reset_rows(self._rows)
        self._ready = True
        return self._observe(drawn)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Hold each env's action for one 0.1 s control period (see the module docstring).

        Raises
        ------
        ValueError
            If ``actions`` does not have shape ``(num_envs, 2)`` or holds a non-finite value.
        """
        if not self._ready:
            raise RuntimeError("reset() the vector env first")
        pending = self._pending
        live, drawn = None, {}
        if pending is not None:  # NEXT_STEP: the envs that ended last step reset now, the rest step
            check_actions(actions, (self.num_envs, 2))  # bad actions raise before any reset
            drawn = self._reset_rows(np.flatnonzero(pending))
            live = ~pending
        obs, reward, terminated, truncated, values, ended = self._kernel_batch().step(actions, live)
        info = self._info(values, drawn)
        done = terminated | truncated if ended else None
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._pending = done
        elif done is not None:
            final_obs, final_info = obs, info
            obs, info = self._observe(self._reset_rows(np.flatnonzero(done)))
            info["final_obs"], info["_final_obs"] = final_obs, done
            info["final_info"], info["_final_info"] = final_info, done
        return obs, reward, terminated, truncated, info

    def __getstate__(self) -> dict[str, Any]:
        """Pickled and copied without the compiled step (made again on use)."""
        state = self.__dict__.copy()
        state["_batch"] = state["_batch_table"] = None
        return state

    # --- internals -----------------------------------------------------------------------

    def _kernel_batch(self) -> _kernel.Batch:
        """The compiled step of every env (``rocket_env._kernel.Batch``) over this vector env's
        buffers: the nominal flight's tables, or the stack's (remade when the stack grows)."""
        st, lanes = self._stack, self._lanes
        table = self._nominal.table.kernel if st is None else st.kernel(self._nominal.table)
        rockets = None if lanes is None else lanes.rockets(self.single_env.substeps)
        key = table if rockets is None else rockets
        if self._batch is not None and self._batch_table is key:
            return self._batch
        lead = self._lead
        buffers = (self._x, self._k, self._steps, lead.e_prev, lead.y_prev, self._integral)
        limit = -1 if self.max_episode_steps is None else self.max_episode_steps
        if st is None and lanes is None:
            t = self._nominal
            spec = step_spec(table, t.cmd, t.obs_offset, t.info_table, self.single_env)
            self._batch = _kernel.Batch(spec, *buffers, limit)
        else:
            held = lanes if lanes is not None else st
            assert held is not None
            rows = held.cmd.shape[1]  # each slot's control samples, n_steps + 1
            spec = step_spec(
                table,
                held.cmd.reshape(-1, 2),
                held.obs_offset.reshape(-1, held.obs_offset.shape[2]),
                held.info_table.reshape(-1, held.info_table.shape[2]),
                self.single_env,
            )
            slots = np.arange(self.num_envs, dtype=np.int64)
            extra: tuple[Any, ...]
            if lanes is not None:  # directly, or by the nominal table (its periods from 0)
                extra = (np.zeros_like(slots), lanes.n_steps, None, rockets, lanes.direct)
            else:  # the servo is not randomized: the stack's table has the nominal's
                assert st is not None
                extra = (slots * (rows - 1), st.n_steps, _pieces_of(weakref.ref(self)))
            self._batch = _kernel.Batch(spec, *buffers, limit, slots * rows, *extra)
        self._batch_table = key
        return self._batch

    def _stack_pieces(self, i: int, k: int, drive: tuple[float, float]) -> np.ndarray:
        """Env ``i``'s period ``k`` piece by piece, its pieces rebuilt for it (the stack keeps
        only the composed maps): what the compiled step asks for a period that meets a stop."""
        st = self._stack
        assert st is not None
        p, profile = st.params[i], st.profiles[i]
        assert p is not None and profile is not None
        pieces = plant.period_pieces(p, profile, CONTROL_PERIOD_S, self.single_env.substeps, k)
        return plant.integrate_pieces(
            self._x[:, i].copy(), np.array(drive), pieces, self._nominal.table, self._limit
        )

    def _observe(self, drawn: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
        """Every env's observation and info now (with a reset's ``drawn`` entries)."""
        obs, values = self._kernel_batch().observe()
        return obs, self._info(values, drawn)

    def _info(self, values: tuple[np.ndarray, ...], drawn: dict[str, Any]) -> dict[str, Any]:
        """The info's keys with their values (one array each) and masks, and ``drawn``."""
        info: dict[str, Any] = dict(zip(INFO_KEYS, values, strict=True))
        info.update(self._info_masks)
        info.update(drawn)
        return info

    def _reset_rows(self, rows: np.ndarray) -> dict[str, Any]:
        """Put the envs ``rows`` on the pad, drawing their rockets if ``randomize`` is on;
        returns the draw's info entries (``velocity_scale``, ``params``), empty without."""
        self._x[:, rows] = 0.0
        self._integral[rows] = 0.0
        self._k[rows] = 0
        self._steps[rows] = 0
        self._lead.reset(rows)
        single = self.single_env
        if self._fixed is not None:  # one rocket per env: tabulated at its first reset
            assert self._stack is not None
            for i in rows:
                p = self._fixed[i]
                if self._stack.params[i] is not p:
                    self._stack.put(int(i), p, flight_tables(p, single.plan, single.substeps))
            return {}
        if self._sampler is None:
            return {}
        lanes = self._lanes
        assert lanes is not None
        scale = np.ones(self.num_envs)
        changes = np.empty(self.num_envs, dtype=object)
        # Each env draws from its own generator; the drawn rockets are tabulated together.
        drawn = self._sampler.sample_lanes([self._rngs[i] for i in rows])
        varied = np.array([bool(d.changes) for d in drawn], dtype=bool)
        if varied.any():
            flights = direct_flights(
                [d.params for d, v in zip(drawn, varied, strict=True) if v],
                single.plan,
                single.substeps,
            )
            lanes.put(rows[varied], flights)
        if not varied.all():
            lanes.put_nominal(rows[~varied], single.nominal_params, self._nominal)
        for i, d in zip(rows.tolist(), drawn, strict=True):
            scale[i] = d.velocity_scale
            changes[i] = dict(d.changes)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[rows] = True
        return {
            "velocity_scale": scale,
            "_velocity_scale": mask,
            "params": changes,
            "_params": mask,
        }
