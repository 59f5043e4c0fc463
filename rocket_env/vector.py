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
``substeps``, ``randomize``, ``error_integral``, ``loss_bounds``, ``terminate_on_loss``,
``disturbances``, ``fault``, ``lead_realization``), same spaces per env (``(12,)``
observations with ``error_integral``), same episode end
(``terminated`` at the last control sample before apogee, or when control is lost with
``terminate_on_loss``; ``truncated`` after ``max_episode_steps``, 300 from the registration).
With ``flight_plan="random"`` each env draws its own plan at each of its resets
(:meth:`~RocketAttitudeVectorEnv.flight_plan` gives env ``i``'s).

**Disturbances and faults** (``disturbances``, ``fault``: wind, gyro errors and delay, servo
rate limit and deadband, fin mixing, named and custom actuator faults) fly in every env, each
env drawing its own turbulence and gyro noise at each of its resets from its own generator
(after its rocket and its plan; as many as its flight has control samples), exactly as the
single env draws them: through the same compiled step, env by env within a step's runs
(``rocket_env._kernel``). With the nominal rocket the envs share its tables
(and its fault's table); with ``randomize`` each env's rocket is flown directly with its wind,
sensor errors, servo options and fault (a weak flap by its faulted rocket's constants, a slow
servo by its speeds, from the onset; a rate-limited servo by the rocket's pieces), as its
single env flies it; one rocket per env (``params=[...]``) is tabulated once (the wind's
columns and its weak or slow fault's table included, see **Memory**); so those fly the same
flights too (``tests/test_vector_api.py``).

**Seeding.** ``reset(seed=s)`` seeds env ``i`` with ``s + i`` (as ``SyncVectorEnv`` does), or
with ``seed[i]`` for a list. With ``randomize`` on, env ``i`` draws its rockets from its own
generator (and with ``flight_plan="random"`` its plans, after its rocket), exactly as a
single env reset with that seed and then reset without a seed at each later episode (a later
``reset()`` without a seed, or a ``None`` in a list, keeps that env's generator, as a single
env's does): the vector env flies the same flights as ``N`` single envs, bit for bit
(``tests/test_vector.py``: states, observations, rewards and infos, stops, randomized flights
and random plans included; ``tests/test_vector_api.py``: disturbed and faulted flights).
Without ``randomize``, random plans or random disturbances (turbulence, gyro noise) nothing
is drawn.

**Autoreset.** ``autoreset_mode=AutoresetMode.NEXT_STEP`` (the default, Gymnasium's and
``CartPoleVectorEnv``'s): the step after an env's episode ends resets it, ignoring its action,
and returns its first observation with reward 0 and ``terminated = truncated = False``, its
info the reset's. ``AutoresetMode.SAME_STEP``: an ending env is reset within the step that
ends it; the returned observation is the new episode's first, its info the reset's, and the
info holds ``final_obs`` and ``final_info`` (with their ``_final_obs`` / ``_final_info``
masks) of the ending episode. ``DISABLED`` is not supported (``ValueError``).

**Info.** Exactly what ``SyncVectorEnv`` and ``AsyncVectorEnv`` give for the same single envs
and seeds (Gymnasium's ``VectorEnv._add_info`` batching; ``tests/test_vector_api.py`` compares
every return with ``gymnasium.utils.env_checker.data_equivalence``, bit for bit, in both
autoreset modes and for every kind of flight), except that it has no ``metrics``:

* each key of the single env's per-step info (``rocket_env.flights.INFO_KEYS``) as a float64 array
  of shape ``(N,)`` beside its ``_key`` mask (every env has every key: the masks are all True,
  one read-only array);
* with ``randomize`` on, the info of a reset (by ``reset()`` or an autoreset) also holds
  ``velocity_scale`` (float64, 0.0 for an env not reset) and ``params``, a dict of each drawn
  field's values (0.0 where an env did not draw it) beside its ``_field`` mask, each with its
  ``_velocity_scale`` / ``_params`` mask: True for the envs reset;
* with ``flight_plan="random"``, the info of a reset also holds ``flight_plan``: each reset
  env's ``FlightPlan.as_dict()``, batched likewise;
* at the step an env terminates, ``lost_control`` (bool) and ``lost_control_time_s`` (an
  object array: the time, or ``None`` when control was not lost), masked to the envs that
  terminate, as the single env's last info holds them;
* ``SAME_STEP``: ``final_obs`` is an object array holding each ended env's last observation
  and ``None`` elsewhere; ``final_info`` holds the ``INFO_KEYS`` of that last step, 0.0 where
  no episode ended, its masks those of the ended envs.

The single env's last info also holds ``metrics`` (so ``SyncVectorEnv``'s infos hold a
``metrics`` object array); the vector env keeps no trajectories, so its infos leave it out:
score flights with ``baselines.rollout.evaluate_flights``.

**Rendering.** ``render_mode="rgb_array"`` (the single env's one mode): :meth:`render` gives
what ``SyncVectorEnv.render`` gives, a tuple of ``N`` frames, env ``i``'s frame the single
env's picture of its flight so far (``rocket_env.render``, imported at the first
``render()``), pixel for pixel. With a render mode the vector env keeps every env's states at
the control samples of its current episode (``(N, n_steps + 1, 9)`` float64); without one,
``render()`` warns and gives ``N`` ``None`` (as the single envs do).

**Memory.** Without ``randomize`` all envs share one table of the flight, held once (the
composed maps, the pieces' matrices and maps; a weak or slow fault adds its own), so it does
not grow with ``num_envs``; each env then costs only its state, step counter and filter
memory plus its share of a step's temporary arrays, the same few numbers whatever the flight.
Disturbances add each env's draws and measurements, which grow with the flight's length
(``rocket_env.disturbances.FlightDisturbances``). With ``randomize`` each env holds its
rocket's constants, flight profile (its velocity and the velocity's slopes) and tabulated
commands: a rocket flown once has its periods integrated directly
(``rocket_env.flights.DirectFlights``), and the rockets drawn at one step are tabulated together.
With one rocket per env (``params=[...]``, flown at every episode) each rocket's composed
maps and commands are tabulated at the first reset and held once for all the envs that fly
it (on a fixed plan; with ``flight_plan="random"`` each env holds its own copy of its
rocket's maps and its own rows, those of its plan), with its constants and flight profile,
but not the pieces' matrices (envs that fly one rocket side by side step together, as the
nominal flight's envs do): the compiled step makes a period's pieces from the env's rocket
when a state needs them (a period that meets a stop, the rail exit's and burnout's; bit for
bit the single env's table's, ``_kernel.Rockets.pieces_advance``), once for all the envs of
a step that fly it, and keeps them for the next time (up to
``rocket_env._kernel.KEPT_PIECES_BYTES`` in all; not with the continuous lead, which needs
every period's). Randomized rockets under wind, sensor errors, servo options or a fault fly
directly as well (the direct integrator holds each env's wind over its period and, from a
fault's onset, a weak flap's faulted constants or a slow servo's speeds; a period in which a
rate-limited servo meets its limit is integrated from the rocket's pieces, made when needed),
as the single env's do. Only with the continuous lead is a randomized env's rocket tabulated,
at each of its resets that draws a new one (the single env tabulates it too), held the same
way as per-env rockets. The bytes per env of
each kind of flight are measured by ``rocket-attitude perf`` (its ``B/env`` column);
``docs/performance.md`` gives a run's figures with its command.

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
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import logger, spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import rocket_env._kernel as _kernel
from rocket_env import plant
from rocket_env.disturbances import (
    FlightDisturbances,
    disturbed_spec,
    fault_table,
    faulted_rocket,
)
from rocket_env.env import (
    CONTROL_PERIOD_S,
    RocketAttitudeEnv,
    check_actions,
    flight_frame,
    loss_info,
    step_spec,
)
from rocket_env.fields import check_int
from rocket_env.flights import (
    INFO_KEYS,
    direct_flights,
    flight_tables,
)
from rocket_env.lead import LeadFilter
from rocket_env.params import RocketParams, field_names
from rocket_env.plans import FlightPlan, random_plan
from rocket_env.vector_rows import Lanes, Stack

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


def _is_number_type(kind: type) -> bool:
    """A Python or NumPy number type, which ``_add_info`` batches in an array of its dtype."""
    return kind in (int, float, bool) or issubclass(kind, np.number)


def _batch_infos(infos: Sequence[tuple[int, Mapping[str, Any]]], num_envs: int) -> dict[str, Any]:
    """Envs' info dicts ``(env index, info)`` batched as Gymnasium's ``VectorEnv._add_info``
    batches them one env after the other, key by key at once: a key's values in an array of
    the first one's type (``int``, ``float``, ``bool``, a NumPy scalar's dtype, an array's
    shape and dtype, else objects; zeros or ``None`` where an env has no value) beside its
    ``_key`` mask, a dict's values batched the same way in a dict, the keys in the order they
    first appear (``final_obs``, an object array in ``_add_info``, is not among the infos this
    env batches)."""
    by_key: dict[str, list[tuple[int, Any]]] = {}
    for i, info in infos:
        for key, value in info.items():
            by_key.setdefault(key, []).append((i, value))
    # Keys of numbers of one type at the same envs (a reset's drawn fields, mostly) are
    # batched together: one block of values and one of masks, a row each (each key's arrays
    # are views of its block's rows: separate memory, the block kept alive by any of them).
    groups: dict[tuple[type, tuple[int, ...]], list[str]] = {}
    for key, items in by_key.items():
        kind = type(items[0][1])
        if _is_number_type(kind) and all(type(v) is kind for _, v in items):
            groups.setdefault((kind, tuple(i for i, _ in items)), []).append(key)
    batched: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for (kind, envs), keys in groups.items():
        values = np.zeros((len(keys), num_envs), dtype=kind)
        values[:, envs] = [[v for _, v in by_key[key]] for key in keys]
        masks = np.zeros((len(keys), num_envs), dtype=np.bool_)
        masks[:, envs] = True
        for key, row, mask in zip(keys, values, masks, strict=True):
            batched[key] = row, mask
    out: dict[str, Any] = {}
    for key, items in by_key.items():
        if key in batched:
            out[key], out["_" + key] = batched[key]
            continue
        envs_of = [i for i, _ in items]
        first = items[0][1]
        array: Any
        if isinstance(first, dict):
            array = _batch_infos(items, num_envs)
        else:
            kind = type(first)
            if _is_number_type(kind):  # of mixed types
                array = np.zeros(num_envs, dtype=kind)
            elif isinstance(first, np.ndarray):
                array = np.zeros((num_envs, *first.shape), dtype=first.dtype)
            else:
                array = np.full(num_envs, None, dtype=object)
            for i, v in items:  # one at a time, as _add_info assigns them
                array[i] = v
        mask = np.zeros(num_envs, dtype=np.bool_)
        mask[envs_of] = True
        out[key], out["_" + key] = array, mask
    return out


class RocketAttitudeVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` flights of ``RocketAttitude-v0`` as arrays (see the module docstring).

    Parameters
    ----------
    num_envs : int
        Number of flights, >= 1.
    max_episode_steps : int, optional
        Steps after which an episode is truncated (``make_vec`` passes the registration's 300).
    render_mode : {None, "rgb_array"}, optional
        ``"rgb_array"``: :meth:`render` gives each env's frame (see the module docstring).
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
        ``reward_weights``, ``substeps``, ``randomize``, ``error_integral``,
        ``disturbances``, ``fault``, ``lead_realization`` and ``RocketParams`` fields),
        checked by the single env's
        own constructor.

    Raises
    ------
    TypeError
        For an unknown keyword.
    ValueError
        For a bad value, a render mode other than ``"rgb_array"`` or an autoreset mode other
        than the two above; at a step, for an action that is not finite, naming its env.
    """

    metadata = {**RocketAttitudeEnv.metadata, "autoreset_mode": AutoresetMode.NEXT_STEP}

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
        # The single env validates every keyword (render_mode too) and holds the nominal
        # rocket's tables.
        self.single_env = RocketAttitudeEnv(render_mode=render_mode, params=params, **kwargs)
        single = self.single_env
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.num_envs = num_envs
        self.render_mode = render_mode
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
        self._plan_config = single._plan_config
        self._limit = single._limit
        self._fixed = fixed
        # Each env's rocket tabulated: one per env, or the randomized ones of a flight the
        # single env tabulates (with the continuous lead); otherwise
        # Lanes flies randomized rockets directly.
        rockets = self._fixed is not None or (single._tabulated and self._sampler is not None)
        # Env i's slot of what holds the envs' own tables (the stack's or the lanes'): its own,
        # except that the envs flying one of the rockets of `params` on a fixed plan share that
        # rocket's slot, so that the compiled step runs them together.
        self._slot = np.arange(num_envs, dtype=np.int64)
        self._shared_slots = fixed is not None and self._plan_config is None
        n_slots = num_envs
        if self._shared_slots:
            assert fixed is not None
            first: dict[RocketParams, int] = {}
            self._slot[:] = [first.setdefault(p, len(first)) for p in fixed]
            n_slots = len(first)
        self._stack: Stack | None = None
        if rockets or (self._plan_config is not None and self._sampler is None):
            d = single.disturbances
            self._stack = Stack(
                n_slots,
                self._nominal,
                rockets=rockets,
                wind=d is not None and d.any_wind,
                faulted=single._fault_table is not None,
            )
            if not rockets:  # every env flies the nominal rocket
                self._stack.params[:] = [single.nominal_params] * num_envs
                self._stack.profiles[:] = [self._nominal.profile] * num_envs
        self._lanes: Lanes | None = None
        if self._sampler is not None and not rockets:
            self._lanes = Lanes(num_envs, self._nominal, single.fault)
        # Disturbances and a fault: each env's own arrays (its draws at its resets)
        self._dist: FlightDisturbances | None = None
        if single._disturbed:
            self._dist = FlightDisturbances(
                single.disturbances, num_envs, self._nominal.time, CONTROL_PERIOD_S
            )
        d = single.disturbances
        random_disturbances = d is not None and d.random
        # each env's own generator: its rockets, plans and random disturbances
        self._draws = (
            self._sampler is not None or self._plan_config is not None or random_disturbances
        )
        self._rngs: list[np.random.Generator] = []
        self._lead = LeadFilter(
            CONTROL_PERIOD_S, batch=(num_envs,), realization=single.lead_realization
        )
        self._x = np.zeros((plant.N_STATES, num_envs))  # state-major: env i's state is [:, i]
        self._integral = np.zeros((num_envs, 2))  # the error integrals (error_integral)
        self._k = np.zeros(num_envs, dtype=np.int64)
        self._steps = np.zeros(num_envs, dtype=np.int64)
        self._lost = np.full(num_envs, -1, dtype=np.int64)  # the step each lost control at
        self._pending: np.ndarray | None = None  # NEXT_STEP: the envs to reset at the next step
        every = np.ones(num_envs, dtype=bool)
        every.flags.writeable = False  # one mask, in every step's info
        self._info_masks = {"_" + key: every for key in INFO_KEYS}  # every env has each value
        self._rows = np.arange(num_envs)
        self._ready = False
        self._batch: _kernel.Batch | None = None  # the compiled step, made at first use
        self._batch_table: _kernel.Table | _kernel.Rockets | None = None
        # With a render mode: every env's states at the control samples of its episode so far,
        # (num_envs, steps + 1, 9), grown for a longer flight (the compiled step keeps none).
        self._trail: np.ndarray | None = None
        if render_mode is not None:
            self._trail = np.zeros((num_envs, self._nominal.n_steps + 1, plant.N_STATES))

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
        ``(n + 1, 2)`` (rad), ``n`` its number of steps to apogee (copies: a reset rewrites
        the tables of a random plan in place)."""
        held = self._held()
        if held is None:
            return self._nominal.time.copy(), self._nominal.cmd.copy()
        s = self._slot[i]
        n = int(held.n_steps[s])
        return held.info_table[s, : n + 1, 0].copy(), held.cmd[s, : n + 1].copy()

    def flight_plan(self, i: int) -> FlightPlan:
        """The flight plan env ``i`` flies in its current episode (drawn at its reset with
        ``flight_plan="random"``)."""
        if self._plan_config is None:
            return self.single_env.flight_plan
        held = self._held()
        assert held is not None
        plan = held.plans[self._slot[i]]
        if plan is None:
            raise RuntimeError("reset() the vector env first")
        return plan

    def _held(self) -> Stack | Lanes | None:
        """What holds the envs' own rows: the randomized rockets', else the stack's, else
        None (every env flies the nominal flight)."""
        return self._lanes if self._lanes is not None else self._stack

    def rocket(self, i: int) -> RocketParams:
        """The rocket env ``i`` flies in its current episode."""
        held = self._held()
        if held is None:
            return self.single_env.nominal_params
        p = held.params[self._slot[i]]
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
        if self._draws:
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
        self._record()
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
        lost = self._lost_info(terminated) if ended else {}
        done = terminated | truncated if ended else None
        if self.autoreset_mode is AutoresetMode.NEXT_STEP:
            self._pending = done
        if self.autoreset_mode is AutoresetMode.SAME_STEP and done is not None:
            # The ended envs reset now; their last step goes in final_obs and final_info.
            final = self._final(obs, values, done, lost)
            obs, info = self._observe(self._reset_rows(np.flatnonzero(done)))
            info.update(final)
        else:
            info = self._info(values, drawn)
            info.update(lost)
        self._record()
        return obs, reward, terminated, truncated, info

    def render(self) -> tuple[np.ndarray | None, ...]:  # type: ignore[override]
        """Each env's frame, as ``SyncVectorEnv.render`` gives them: a tuple of ``num_envs``
        single-env frames (``render_mode="rgb_array"``: ``(540, 960, 3)`` uint8, env ``i``'s
        flight so far, the single env's picture), or of ``None`` without a render mode."""
        if self._trail is None:
            logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return (None,) * self.num_envs
        return tuple(self._frame(i) for i in range(self.num_envs))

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
        shared = st is None or not st.rockets  # one rocket: the nominal's plant table
        table = self._nominal.table.kernel
        if st is not None and st.rockets:
            table = st.kernel(self._nominal.table)
        rockets = None if lanes is None else lanes.rockets(self.single_env.substeps)
        key = table if rockets is None else rockets
        if self._batch is not None and self._batch_table is key:
            return self._batch
        lead = self._lead
        buffers = (self._x, self._k, self._steps, lead.e_prev, lead.y_prev, self._integral)
        limit = -1 if self.max_episode_steps is None else self.max_episode_steps
        single = self.single_env
        disturbed = None
        if self._dist is not None:  # each env's own draws
            fault = single._fault_table
            if shared:  # the nominal rocket's tables
                fault_kernel = None if fault is None else fault.kernel
            else:  # the stack's: each env's rocket and its fault's maps
                assert st is not None
                fault_kernel = None if fault is None else st.kernel(fault, faulted=True)
            disturbed = disturbed_spec(
                single.disturbances,
                single.fault,
                single._fault_k,
                single.nominal_params,
                self._dist,
                fault_kernel=fault_kernel,
            )
        if st is None and lanes is None:
            t = self._nominal
            spec = step_spec(table, t.cmd, t.obs_offset, t.info_table, single)
            self._batch = _kernel.Batch(spec, *buffers, limit, lost=self._lost, disturbed=disturbed)
        else:
            held = self._held()
            assert held is not None
            rows = held.cmd.shape[1]  # each slot's control samples, n_steps + 1
            spec = step_spec(
                table,
                held.cmd.reshape(-1, 2),
                held.obs_offset.reshape(-1, held.obs_offset.shape[2]),
                held.info_table.reshape(-1, held.info_table.shape[2]),
                self.single_env,
            )
            slots = self._slot
            n_steps = held.n_steps[slots] if self._shared_slots else held.n_steps
            extra: dict[str, Any]
            periods: np.ndarray | None
            if lanes is not None:  # directly, or by the nominal table (its periods from 0)
                periods = np.zeros_like(slots)
                extra = {
                    "rockets": rockets,
                    "direct": lanes.direct,
                    "fault_rockets": lanes.fault_rockets(single.substeps),
                    "fault_speed": lanes.fault_speed,
                }
            elif shared:  # random plans alone: the nominal table's periods, with its pieces
                periods, extra = None, {}
            else:  # each slot's maps; the pieces a period needs made from the slot's rocket
                assert st is not None
                periods = slots * (rows - 1)
                own, faulted = st.slots(single.substeps)
                extra = {"slots": own, "fault_slots": faulted, "fault_speed": st.fault_speed}
                if self._shared_slots:
                    extra["slot"] = slots
                # one rocket per env: a slot's rocket is tabulated once, so the pieces made
                # from it for a period are kept for the next time (not the continuous lead's,
                # which needs every period's pieces: made again, they cost less than read)
                keep = self._fixed is not None and single.lead_realization != "continuous"
                extra["keep_pieces"] = _kernel.KEPT_PIECES_BYTES if keep else 0
            self._batch = _kernel.Batch(
                spec,
                *buffers,
                limit,
                slots * rows,
                periods,
                n_steps,
                lost=self._lost,
                disturbed=disturbed,
                **extra,
            )
        self._batch_table = key
        return self._batch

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

    def _final(
        self,
        obs: np.ndarray,
        values: tuple[np.ndarray, ...],
        done: np.ndarray,
        lost: dict[str, Any],
    ) -> dict[str, Any]:
        """SAME_STEP: the ending step's entries of the info, as ``SyncVectorEnv`` batches the
        single envs' (``VectorEnv._add_info``): ``final_obs`` an object array holding the
        observation of each env that ended and ``None`` elsewhere, ``final_info`` each key's
        values where an env ended and 0.0 elsewhere, and the terminated envs' ``lost``
        entries (:meth:`_lost_info`); every mask of the keys is one read-only copy of ``done``
        (as the step's masks are one array: a user's write cannot change another)."""
        done = done.copy()
        done.flags.writeable = False
        final_obs = np.full(self.num_envs, None, dtype=object)
        for i in np.flatnonzero(done):
            final_obs[i] = obs[i]
        final_info: dict[str, Any] = {}
        for key, value in zip(INFO_KEYS, values, strict=True):
            final_info[key] = np.where(done, value, 0.0)
            final_info["_" + key] = done
        final_info.update(lost)
        return {
            "final_obs": final_obs,
            "_final_obs": done,
            "final_info": final_info,
            "_final_info": done,
        }

    def _batched_info(self, infos: Mapping[int, Mapping[str, Any]]) -> dict[str, Any]:
        """Single envs' info entries (env index: entries) batched as ``SyncVectorEnv`` batches
        its envs' infos (``_batch_infos``): e.g. a reset's ``params`` a dict of each changed
        field's values and ``_field`` masks, 0.0 and ``False`` where an env did not draw it
        (or was not reset)."""
        return _batch_infos(list(infos.items()), self.num_envs)

    def _lost_info(self, terminated: np.ndarray) -> dict[str, Any]:
        """The single envs' last-step ``lost_control`` entries (``env.loss_info``) of the envs
        that terminated, batched as ``VectorEnv._add_info`` batches them (empty when none
        did): the first terminated env's entries decide each array's type, as there; so
        ``lost_control_time_s`` is a float64 array (NaN for None) when that env lost control,
        else an object array (None where control was kept). Made at once, not env by env:
        every env of a batch ends together."""
        ended = np.flatnonzero(terminated)
        if not ended.size:
            return {}
        first = loss_info(int(self._lost[ended[0]]))
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[ended] = True
        lost = self._lost[ended]
        flags = np.zeros(self.num_envs, dtype=type(first["lost_control"]))
        flags[ended] = lost >= 0
        if isinstance(first["lost_control_time_s"], float):
            times = np.zeros(self.num_envs)
            times[ended] = np.where(lost >= 0, lost * CONTROL_PERIOD_S, np.nan)
        else:
            times = np.full(self.num_envs, None, dtype=object)
            for i in ended[lost >= 0].tolist():
                times[i] = loss_info(int(self._lost[i]))["lost_control_time_s"]
        return {
            "lost_control": flags,
            "_lost_control": mask,
            "lost_control_time_s": times,
            "_lost_control_time_s": mask.copy(),
        }

    def _record(self) -> None:
        """With a render mode: keep each env's state now at its step, for :meth:`render`."""
        trail = self._trail
        if trail is None:
            return
        k = self._k
        longest = int(k.max()) + 1
        if longest > trail.shape[1]:  # a longer flight than any before
            self._trail = trail = np.pad(trail, [(0, 0), (0, longest - trail.shape[1]), (0, 0)])
        trail[self._rows, k] = self._x.T

    def _frame(self, i: int) -> np.ndarray:
        """Env ``i``'s frame: its flight so far, drawn as the single env draws its own."""
        assert self._trail is not None
        k = int(self._k[i])
        time, cmd = self.flight_schedule(i)
        held = self._held()
        info = self._nominal.info_table if held is None else held.info_table[self._slot[i]]
        return flight_frame(
            time[: k + 1],
            self._trail[i, : k + 1],
            cmd[: k + 1],
            altitude_ft=float(info[k, 1]),
            velocity_fps=float(info[k, 2]),
            flap_limit_deg=self.rocket(i).flap_limit_deg,
            n_steps=len(time) - 1,
        )

    def _reset_rows(self, rows: np.ndarray) -> dict[str, Any]:
        """Put the envs ``rows`` on the pad, drawing each one's rocket if ``randomize`` is on,
        then its plan if ``flight_plan`` is random (from its generator, as a single env's
        reset); returns the draws' info entries (``velocity_scale``, ``params``,
        ``flight_plan``), empty without."""
        self._x[:, rows] = 0.0
        self._integral[rows] = 0.0
        self._k[rows] = 0
        self._steps[rows] = 0
        self._lost[rows] = -1
        self._lead.reset(rows)
        single, st, lanes = self.single_env, self._stack, self._lanes
        held = self._held()
        if held is None:
            self._reset_disturbances(rows)
            return {}
        draws: dict[int, dict[str, Any]] = {i: {} for i in rows.tolist()}  # as a single env's
        if lanes is not None:
            assert self._sampler is not None
            # Each env draws from its own generator; the drawn rockets are tabulated together
            # (with the plan's rows rewritten below when the plans are random).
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
                draws[i]["params"] = dict(d.changes)
                draws[i]["velocity_scale"] = d.velocity_scale
        elif self._sampler is not None:  # tabulated (the continuous lead)
            assert st is not None
            drawn = self._sampler.sample_lanes([self._rngs[i] for i in rows])
            for i, d in zip(rows.tolist(), drawn, strict=True):
                if st.params[i] != d.params:  # (the same rocket: the same tables)
                    self._tabulate([i], d.params)
                draws[i]["params"] = dict(d.changes)
                draws[i]["velocity_scale"] = d.velocity_scale
        if self._fixed is not None:  # one rocket per env: tabulated at its first reset, once
            assert st is not None  # for all the envs that fly it (in their slot)
            fixed, slot = self._fixed, self._slot
            new = [i for i in rows.tolist() if st.params[slot[i]] is None]
            for p in dict.fromkeys(fixed[i] for i in new):
                self._tabulate(sorted({int(slot[i]) for i in new if fixed[i] == p}), p)
        for i in rows.tolist():
            if self._plan_config is not None:  # drawn after the rocket, from its generator
                plan = random_plan(self._rngs[i], self._plan_config)
                held.put_plan(i, plan)
                draws[i]["flight_plan"] = plan.as_dict()
        self._reset_disturbances(rows)
        return self._batched_info({i: one for i, one in draws.items() if one})

    def _tabulate(self, slots: Sequence[int], p: RocketParams) -> None:
        """The stack's ``slots`` fly rocket ``p``, tabulated once into them as the single env
        tabulates it (``flight_tables``, with the wind's columns when there is wind, and its
        fault's table); the nominal rocket's tables are the single env's own."""
        st, single = self._stack, self.single_env
        assert st is not None
        if self._fixed is not None:  # made again: it holds the envs' steps and the pieces it
            self._batch = None  # made from the slots' rockets
        faulted = None if single.fault is None else faulted_rocket(single.fault, p)
        if p == single.nominal_params:
            tables, fault = self._nominal, single._fault_table
        else:
            d = single.disturbances
            wind = d is not None and d.any_wind
            tables = flight_tables(p, single.plan, single.substeps, disturbance_inputs=wind)
            fault = fault_table(
                single.fault, p, tables.profile, tables.n_steps, single.substeps, wind
            )
        for i in slots:
            st.put(i, p, tables, fault, faulted)

    def _reset_disturbances(self, rows: np.ndarray) -> None:
        """The disturbances of the envs ``rows``, each drawn from its generator after its
        rocket and plan (``FlightDisturbances.reset``, as a single env's reset draws them: as
        many as its flight's control samples)."""
        dist = self._dist
        if dist is None:
            return
        st, lanes = self._stack, self._lanes
        samples = None
        held = lanes if lanes is not None else st if st is not None and st.rockets else None
        if held is not None:  # flights of different lengths
            width = held.cmd.shape[1]
            if width > len(dist.time):  # a longer flight than any before
                dist.grow(np.arange(width) * CONTROL_PERIOD_S)
                self._batch = None  # the compiled step reads the new arrays
            samples = held.n_steps[self._slot[rows]] + 1
        dist.reset(rows, [self._rngs[i] for i in rows] if self._rngs else [], samples)
