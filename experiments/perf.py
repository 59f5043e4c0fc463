"""Speed of ``RocketAttitude-v0`` against Gymnasium's own CartPole, measured in the same run.

``rocket-attitude perf`` (or ``python -m experiments.perf``) prints tables of env-steps per
second and their ratio to a Gymnasium reference measured in the same process, so the ratio
holds on a shared, noisy machine where the absolute numbers do not:

- single envs through ``gym.make`` (the wrappers a user gets: ``TimeLimit``,
  ``OrderEnforcing``, ``PassiveEnvChecker``) against ``CartPole-v1`` through ``gym.make``;
- native vector envs through ``gym.make_vec(..., vectorization_mode="vector_entry_point")``
  against Gymnasium's ``CartPoleVectorEnv`` at the same ``num_envs``;
- the flap-mode model-based controllers' step (a policy call: estimate, law, and for the MPC
  its QP) against the LQR's, each replaying the observations of its own nominal ramped flight;
- with ``--full``: the vector env's cost against its actions (random ones against the fixed
  one; randomized rockets with random actions), with one rocket per env against the nominal
  flight, from 1 to 65,536 envs, the single env's cost against the episode length (a
  ``TimeLimit`` cut, so resets and end-of-flight metrics weigh more), the share of the env in
  the wall time of PPO training on ``agents.vecenv.RocketVecEnv``, and the time to evaluate
  the classical controllers on 1,000 randomized flights.

Unless a row says otherwise, every measurement steps a fixed mid-range action (0.3: away from
the flap stops in flap mode, gain 13 in gain mode), resetting at episode ends, for a fixed
wall time. Each row is measured in ``repeats`` rounds taken in turn with rounds of its
reference (:func:`paired`), and its ratio is the best round of the row over the best round of
its reference: the two see the same load, where one reference for a whole table would drift
from its later rows on a shared machine. A reference row shows the best of all its rounds. The
random actions (``/U`` rows) are uniform in [-1, 1], new for every env at every step (drawn
before the clock starts, 64 batches used in turn): the flaps then meet their stops often,
as an untrained policy drives them. Memory per env (``B/env``) is what
``tracemalloc`` (which sees NumPy's buffers) finds the env holding once made and reset, plus
the peak of a step's temporaries, divided by ``num_envs``.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
from collections.abc import Callable, Mapping, Sequence
from functools import partial
from itertools import cycle
from typing import Any

import gymnasium as gym
import numpy as np

import rocket_env  # noqa: F401  (registers RocketAttitude-v0)
from experiments.argtypes import float_in, int_in

__all__ = [
    "action_rows",
    "controller_steps",
    "disturbed_rows",
    "lead_rows",
    "evaluation_seconds",
    "measure",
    "measure_vector",
    "memory_per_env",
    "paired",
    "per_env_rows",
    "perf_table",
    "ppo_env_share",
]

ROCKET = "RocketAttitude-v0"
CARTPOLE = "CartPole-v1"
Row = tuple[str, str, int, float, float, float]  # env, mode, num_envs, steps/s, ratio, B/env


def _rate(step: Callable[[], None], steps_per_call: int, seconds: float) -> float:
    """Calls of ``step`` per second, times ``steps_per_call``, over ``seconds`` of wall
    time."""
    n = 0
    start = time.perf_counter()
    deadline = start + seconds
    while True:
        for _ in range(20):
            step()
        n += 20
        now = time.perf_counter()
        if now >= deadline:
            return n * steps_per_call / (now - start)


def measure(env_id: str, seconds: float = 1.0, **kwargs: Any) -> float:
    """Single-env steps per second through ``gym.make``, one round of ``seconds``."""
    env = gym.make(env_id, **kwargs)
    action: Any = 1 if env_id == CARTPOLE else np.full(2, 0.3, dtype=np.float32)
    env.reset(seed=0)

    def step() -> None:
        _, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            env.reset()

    for _ in range(200):  # warm up: tables, caches
        step()
    return _rate(step, 1, seconds)


def _make_vec(env_id: str, num_envs: int, **kwargs: Any) -> gym.vector.VectorEnv:
    return gym.make_vec(
        env_id, num_envs=num_envs, vectorization_mode="vector_entry_point", **kwargs
    )


def _vector_action(env_id: str, num_envs: int) -> np.ndarray:
    if env_id == CARTPOLE:
        return np.ones(num_envs, dtype=np.int64)
    return np.full((num_envs, 2), 0.3, dtype=np.float32)


def measure_vector(
    env_id: str,
    num_envs: int,
    seconds: float = 1.0,
    random_actions: bool = False,
    **kwargs: Any,
) -> float:
    """Env-steps per second (steps times ``num_envs``) of the native vector env through
    ``gym.make_vec``, one round of ``seconds``; it resets ended episodes itself. The action is
    the fixed one, or with ``random_actions`` uniform in [-1, 1] at every step."""
    env = _make_vec(env_id, num_envs, **kwargs)
    rng = np.random.default_rng(0)
    actions = (
        [rng.uniform(-1.0, 1.0, (num_envs, 2)).astype(np.float32) for _ in range(64)]
        if random_actions
        else [_vector_action(env_id, num_envs)]
    )
    env.reset(seed=0)
    for _ in range(5):
        env.step(actions[0])
    batches = cycle(actions)

    def step() -> None:
        env.step(next(batches))

    rate = _rate(step, num_envs, seconds)
    env.close()
    return rate


def memory_per_env(env_id: str, num_envs: int | None = None, **kwargs: Any) -> float:
    """Bytes per env (``tracemalloc``): what the env holds after it is made and reset, plus
    the peak of the temporaries of 20 steps; a single env through ``gym.make`` when
    ``num_envs`` is None, else the vector env (whose shared tables are divided among its
    envs). One env is made and closed first, so that the modules an env imports when it is
    first made (python-control, for the lead networks) are not counted as the env's."""
    gym.make(env_id).close()
    tracemalloc.start()
    try:
        if num_envs is None:
            env: Any = gym.make(env_id, **kwargs)
            action: Any = 1 if env_id == CARTPOLE else np.full(2, 0.3, dtype=np.float32)
        else:
            env = _make_vec(env_id, num_envs, **kwargs)
            action = _vector_action(env_id, num_envs)
        env.reset(seed=0)
        tracemalloc.reset_peak()
        for _ in range(20):
            out = env.step(action)
            if num_envs is None and (out[2] or out[3]):
                env.reset()
        _, peak = tracemalloc.get_traced_memory()
        env.close()
    finally:
        tracemalloc.stop()
    return peak / (num_envs or 1)


def paired(
    subject: Callable[[], float], reference: Callable[[], float], repeats: int
) -> tuple[float, float]:
    """Rounds of ``subject`` and ``reference`` (each a rate measured once) in turn, ``repeats``
    times: the best of each, ``(subject, reference)``. Taken in turn, the two see the same
    load on a shared machine, so their ratio holds where one reference for a whole table
    would drift from its later rows."""
    best_subject = best_reference = 0.0
    for _ in range(repeats):
        best_reference = max(best_reference, reference())
        best_subject = max(best_subject, subject())
    return best_subject, best_reference


class _Table:
    """Rows against one reference env: each row's ratio is to the reference measured in turn
    with it (:func:`paired`); the reference row shows the best of all its rounds."""

    def __init__(self, reference: Callable[[], float], repeats: int) -> None:
        self.reference, self.repeats = reference, repeats
        self.rows: list[Row] = []
        self.best_reference = 0.0

    def add(
        self,
        env_id: str,
        mode: str,
        n: int,
        subject: Callable[[], float],
        mem: float,
        repeats: int | None = None,
    ) -> None:
        """Measure ``subject`` in turn with the reference (``repeats`` rounds, the table's by
        default) and add its row."""
        rate, ref = paired(subject, self.reference, repeats or self.repeats)
        self.best_reference = max(self.best_reference, ref)
        self.rows.append((env_id, mode, n, rate, rate / ref, mem))


def perf_table(
    seconds: float = 1.0, repeats: int = 3, num_envs: int = 1024
) -> tuple[list[Row], list[Row]]:
    """The single-env rows and the vector-env rows, each reference first:
    ``(env, mode, num_envs, steps/s, ratio to the reference, bytes per env)``."""
    single = _Table(partial(measure, CARTPOLE, seconds), repeats)
    for mode in ("flap", "gain"):
        single.add(
            ROCKET,
            mode,
            1,
            partial(measure, ROCKET, seconds, action_mode=mode),
            memory_per_env(ROCKET, action_mode=mode),
        )
    vector = _Table(partial(measure_vector, CARTPOLE, num_envs, seconds), repeats)
    for mode in ("flap", "gain"):
        vector.add(
            ROCKET,
            mode,
            num_envs,
            partial(measure_vector, ROCKET, num_envs, seconds, action_mode=mode),
            memory_per_env(ROCKET, num_envs, action_mode=mode),
        )
    return (
        [(CARTPOLE, "-", 1, single.best_reference, 1.0, memory_per_env(CARTPOLE)), *single.rows],
        [
            (
                "CartPoleVectorEnv",
                "-",
                num_envs,
                vector.best_reference,
                1.0,
                memory_per_env(CARTPOLE, num_envs),
            ),
            *vector.rows,
        ],
    )


def action_rows(seconds: float, repeats: int, num_envs: int = 1024) -> list[Row]:
    """The vector env in both modes, with the fixed action and with random ones (the ``mode``
    column: mode/action, ``U`` for uniform random), and randomized (``rand/U``, flap mode: a new
    rocket for every env at every episode, reset as they end), against ``CartPoleVectorEnv``
    at the same ``num_envs``."""
    table = _Table(partial(measure_vector, CARTPOLE, num_envs, seconds), repeats)
    for mode in ("flap", "gain"):
        for label, random_actions in (("0.3", False), ("U", True)):
            table.add(
                ROCKET,
                f"{mode}/{label}",
                num_envs,
                partial(
                    measure_vector, ROCKET, num_envs, seconds, random_actions, action_mode=mode
                ),
                float("nan"),
            )
    table.add(
        ROCKET,
        "rand/U",
        num_envs,
        partial(measure_vector, ROCKET, num_envs, seconds, True, randomize=True),
        float("nan"),
    )
    return table.rows


# The disturbed and faulted flights of disturbed_rows: mode label, env keywords.
DISTURBED: dict[str, dict[str, Any]] = {
    "dist": {"disturbances": {"turbulence_deg": 1.0, "gyro_noise_dps": 0.5, "delay_steps": 1}},
    # dist's parts: its turbulence alone, its sensors alone, and wind that draws nothing
    "turb": {"disturbances": {"turbulence_deg": 1.0}},
    "gyro": {"disturbances": {"gyro_noise_dps": 0.5, "delay_steps": 1}},
    "gust": {"disturbances": {"gust_deg": 2.0}},
    "stuck": {"fault": "stuck-roll-flap"},
    "weak": {"fault": "weak-pitch-flap"},
    "slow": {"fault": "slow-pitch-servo"},
    # a 60 deg/s servo rate limit: met in most periods of random actions
    "rate": {"disturbances": {"servo_rate_limit_dps": 60.0}},
    # dist's disturbances on randomized rockets (each env's tabulated at its reset, as the
    # single env tabulates a disturbed flight)
    "rand+dist": {
        "randomize": True,
        "disturbances": {"turbulence_deg": 1.0, "gyro_noise_dps": 0.5, "delay_steps": 1},
    },
    # a weak pitch flap on randomized rockets (flown directly, the faulted rocket's constants
    # from the onset)
    "rand+weak": {"randomize": True, "fault": "weak-pitch-flap"},
    # rate's 60 deg/s servo rate limit on randomized rockets (their pieces where it is met)
    "rand+rate": {"randomize": True, "disturbances": {"servo_rate_limit_dps": 60.0}},
}


def _variant_tables(
    single_reference: Callable[[], float],
    vector_reference: Callable[[], float],
    variants: Mapping[str, Mapping[str, Any]],
    seconds: float,
    repeats: int,
    num_envs: int,
) -> tuple[_Table, _Table]:
    """``RocketAttitude-v0`` with each variant's keywords, by label: as a single env with the
    fixed action against `single_reference`, and as a vector env of `num_envs` with random
    actions (row ``label/U``) against `vector_reference`, episodes reset as they end."""
    single = _Table(single_reference, repeats)
    vector = _Table(vector_reference, repeats)
    for label, kwargs in variants.items():
        single.add(ROCKET, label, 1, partial(measure, ROCKET, seconds, **kwargs), float("nan"))
        vector.add(
            ROCKET,
            f"{label}/U",
            num_envs,
            partial(measure_vector, ROCKET, num_envs, seconds, True, **kwargs),
            float("nan"),
        )
    return single, vector


def disturbed_rows(
    seconds: float, repeats: int, num_envs: int = 1024
) -> tuple[list[Row], list[Row]]:
    """The single env and the vector env (flap mode) flying disturbances and the named faults
    (:data:`DISTURBED`: ``dist`` is 1 deg rms turbulence, 0.5 deg/s gyro noise and a 1-step
    delay, ``turb`` and ``gyro`` its turbulence and its sensors alone, ``gust`` a 2 deg gust
    (wind without random draws); ``stuck``, ``weak``, ``slow`` the faults of
    ``rocket_env.disturbances.FAULTS``; ``rate`` a 60 deg/s servo rate limit; ``rand+dist``
    dist's on randomized rockets, ``rand+weak`` the weak pitch flap and ``rand+rate`` rate's
    limit on them),
    against CartPole-v1 and ``CartPoleVectorEnv`` at ``num_envs``: the single env with the
    fixed action, the vector env with random ones (``/U``), episodes reset as they end; each
    table's reference row first."""
    single, vector = _variant_tables(
        partial(measure, CARTPOLE, seconds),
        partial(measure_vector, CARTPOLE, num_envs, seconds),
        DISTURBED,
        seconds,
        repeats,
        num_envs,
    )
    return (
        [(CARTPOLE, "-", 1, single.best_reference, 1.0, float("nan")), *single.rows],
        [
            ("CartPoleVectorEnv", "-", num_envs, vector.best_reference, 1.0, float("nan")),
            *vector.rows,
        ],
    )


def lead_rows(seconds: float, repeats: int, num_envs: int = 1024) -> tuple[list[Row], list[Row]]:
    """Gain mode with each realisation of the lead network (``lead_realization``,
    ``rocket_env.lead``) against gain mode with the default one (``"zoh"``), measured in turn:
    the single env with the fixed action, the vector env with random actions (``/U``, the
    flaps on their stops often), episodes reset as they end; each table's reference row
    first."""
    gain = {"action_mode": "gain"}
    single, vector = _variant_tables(
        partial(measure, ROCKET, seconds, **gain),
        partial(measure_vector, ROCKET, num_envs, seconds, True, **gain),
        {lead: {**gain, "lead_realization": lead} for lead in ("tustin", "continuous")},
        seconds,
        repeats,
        num_envs,
    )
    return (
        [(ROCKET, "zoh", 1, single.best_reference, 1.0, float("nan")), *single.rows],
        [(ROCKET, "zoh/U", num_envs, vector.best_reference, 1.0, float("nan")), *vector.rows],
    )


def per_env_rows(
    seconds: float, num_envs: int = 1024, repeats: int = 1, rockets: int = 32
) -> list[Row]:
    """The vector env with a rocket per env flown at every episode, against the nominal vector
    env at the same ``num_envs``, flap mode, the fixed action, ``repeats`` rounds each, in
    turn (each round makes the env, and its first reset tabulates every rocket, outside the
    timed steps): ``flap/per`` flies ``num_envs`` different rockets
    (``params=evaluation_flights(num_envs)``), ``flap/shared`` ``rockets`` of them, each in
    ``num_envs // rockets`` envs side by side (as CMA-ES's batches fly them; the rest of the
    envs the last rocket)."""
    from rocket_env import evaluation_flights

    flights = evaluation_flights(num_envs)
    few = evaluation_flights(min(rockets, num_envs))
    copies = max(num_envs // len(few), 1)
    shared = [few[min(i // copies, len(few) - 1)] for i in range(num_envs)]
    table = _Table(partial(measure_vector, ROCKET, num_envs, seconds), repeats)
    for mode, params in (("flap/per", flights), ("flap/shared", shared)):
        table.add(
            ROCKET,
            mode,
            num_envs,
            partial(measure_vector, ROCKET, num_envs, seconds, params=params),
            float("nan"),
        )
    return [(ROCKET, "flap", num_envs, table.best_reference, 1.0, float("nan")), *table.rows]


def scaling_rows(
    seconds: float, repeats: int, counts: Sequence[int] = (1, 16, 256, 4096, 65536)
) -> list[Row]:
    """The vector env (flap mode, nominal and randomized) at each ``num_envs``, with the
    ratio to ``CartPoleVectorEnv`` at the same ``num_envs``."""
    rows: list[Row] = []
    for n in counts:
        table = _Table(partial(measure_vector, CARTPOLE, n, seconds), repeats)
        table.add(
            ROCKET,
            "flap",
            n,
            partial(measure_vector, ROCKET, n, seconds),
            memory_per_env(ROCKET, n),
        )
        if n <= 256:  # a randomized batch tabulates every env's own rocket at reset
            table.add(
                ROCKET,
                "flap+rand",
                n,
                partial(measure_vector, ROCKET, n, seconds, randomize=True),
                memory_per_env(ROCKET, n, randomize=True),
                repeats=1,
            )
        rows += table.rows
    return rows


def episode_length_rows(
    seconds: float, repeats: int, lengths: Sequence[int] = (10, 50, 150)
) -> list[Row]:
    """The single env (flap mode, nominal and randomized) with episodes cut at ``lengths``
    steps (150 is the whole flight to apogee), against CartPole-v1 through ``gym.make``."""
    table = _Table(partial(measure, CARTPOLE, seconds), repeats)
    for n in lengths:
        for mode, extra in (("flap", {}), ("flap+rand", {"randomize": True})):
            table.add(
                ROCKET,
                mode,
                n,
                partial(measure, ROCKET, seconds, max_episode_steps=n, **extra),
                float("nan"),
            )
    return table.rows


def ppo_env_share(num_envs: int = 16, total_steps: int = 32_768) -> tuple[float, float]:
    """Train PPO (SB3 defaults, ``n_steps=256``) on ``RocketVecEnv(num_envs)`` and time the
    env's calls (``reset`` and ``step_wait``): returns ``(env share of the wall time, wall
    time s)``. Needs the ``train`` extra (torch, stable-baselines3)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecMonitor

    from agents.vecenv import RocketVecEnv

    class _Timed(VecEnvWrapper):
        def __init__(self, venv: Any) -> None:
            super().__init__(venv)
            self.seconds = 0.0

        def reset(self) -> Any:
            start = time.perf_counter()
            obs = self.venv.reset()
            self.seconds += time.perf_counter() - start
            return obs

        def step_wait(self) -> Any:
            start = time.perf_counter()
            out = self.venv.step_wait()
            self.seconds += time.perf_counter() - start
            return out

    torch.set_num_threads(1)
    env = _Timed(VecMonitor(RocketVecEnv(num_envs)))
    env.seed(0)
    model = PPO("MlpPolicy", env, n_steps=256, seed=0, device="cpu")
    start = time.perf_counter()
    model.learn(total_steps)
    wall = time.perf_counter() - start
    return env.seconds / wall, wall


def evaluation_seconds(n: int = 1000) -> dict[str, float]:
    """Wall time (s) of ``baselines.rollout.evaluate_flights`` flying each classical controller
    (the thesis's Table 7.2 schedule, PID, LQR) on the first ``n`` evaluation flights."""
    from baselines.registry import make_controller
    from baselines.rollout import evaluate_flights
    from rocket_env import evaluation_flights

    flights = evaluation_flights(n)
    out = {}
    for name in ("thesis-7.2", "pid", "lqr"):
        policy = make_controller(name)
        start = time.perf_counter()
        evaluate_flights(policy, flights)
        out[name] = time.perf_counter() - start
    return out


def controller_steps(
    seconds: float = 1.0, repeats: int = 3, names: Sequence[str] = ("lqr", "mpc")
) -> list[tuple[str, float, float]]:
    """Each controller's step, a policy call, in microseconds, and its ratio to the LQR's
    measured in turn with it (:func:`paired`): ``(name, us/step, ratio)``. Each replays the
    observations of its own flight on the nominal ramped plan (its own constraints active
    where they were), resetting at the flight's end."""
    from baselines.registry import make_controller
    from baselines.rollout import run_episode

    def rate_of(name: str) -> Callable[[], float]:
        policy = make_controller(name)
        env = gym.make(ROCKET, action_mode="flap", flight_plan="ramped")
        observations = []
        obs, _ = env.reset(seed=0)
        run_episode(env, policy, seed=0)
        obs, _ = env.reset(seed=0)
        policy.reset()  # type: ignore[attr-defined]
        done = False
        while not done:
            observations.append(obs)
            obs, _, terminated, truncated, _ = env.step(policy(obs))
            done = terminated or truncated
        replay = cycle(enumerate(observations))

        def step() -> None:
            i, o = next(replay)
            if i == 0:
                policy.reset()  # type: ignore[attr-defined]
            policy(o)

        return lambda: _rate(step, 1, seconds)

    reference = rate_of("lqr")
    rows = []
    for name in names:
        rate, ref = paired(rate_of(name), reference, repeats)
        rows.append((name, 1e6 / rate, ref / rate))
    return rows


def _print(title: str, rows: Sequence[Row], ratio: str) -> None:
    print(title)
    print(f"{'env':<20} {'mode':<9} {'num_envs':>8} {'steps/s':>13} {ratio:>10} {'B/env':>10}")
    for env_id, mode, n, rate, r, mem in rows:
        mem_s = "-" if mem != mem else f"{mem:,.0f}"
        print(f"{env_id:<20} {mode:<9} {n:>8} {rate:>13,.0f} {r:>10.2f} {mem_s:>10}")
    print()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``perf``'s options to `parser` (``rocket-attitude perf`` and ``python -m
    experiments.perf`` share them)."""
    parser.add_argument(
        "--seconds",
        type=float_in(0, 600, low_open=True),
        default=1.0,
        help="wall time of each measured round, in (0, 600] s",
    )
    parser.add_argument(
        "--repeats",
        type=int_in(1, 100),
        default=3,
        help="rounds per row, in turn with its reference's; the best round counts",
    )
    parser.add_argument(
        "--num-envs",
        type=int_in(1, 65_536),
        default=1024,
        help="envs of the vector env rows (and of CartPoleVectorEnv, their reference)",
    )
    parser.add_argument(
        "--full",
        action="store_true",
        help="also the cost against the actions, num_envs (1 to 65,536) and episode length, "
        "disturbed and faulted flights, the env's share of PPO training time and the classical "
        "controllers' evaluation time (several minutes)",
    )
    parser.add_argument(
        "--disturbed",
        action="store_true",
        help="only the disturbed and faulted flights' tables (a part of --full)",
    )
    parser.add_argument(
        "--per-env",
        action="store_true",
        help="only the vector env with one rocket per env against the nominal one (a part of "
        "--full)",
    )
    parser.add_argument(
        "--leads",
        action="store_true",
        help="only gain mode's lead realisations against the default zoh (a part of --full)",
    )


DESCRIPTION = (
    "Env steps per second of RocketAttitude-v0 (single env and native vector env) beside "
    "Gymnasium's CartPole-v1 and CartPoleVectorEnv, measured in the same run, and their "
    "ratios, which hold on a shared machine where the absolute rates do not. About 30 s by "
    "default; --full takes several minutes. docs/performance.md explains each row."
)


def main(argv: Sequence[str] | None = None) -> int:
    """Parse `argv` (``python -m experiments.perf``) and print the tables."""
    parser = argparse.ArgumentParser(
        prog="python -m experiments.perf",
        description=DESCRIPTION,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_arguments(parser)
    return run(parser.parse_args(argv))


def _print_pair(
    single: Sequence[Row], vector: Sequence[Row], single_env: str, vector_env: str
) -> None:
    """A single-env table and a vector-env table against CartPole, titled by what they fly."""
    _print(f"single env{single_env} (ratio: CartPole-v1 via gym.make)", single, "x CartPole")
    _print(
        f"vector env{vector_env} (ratio: CartPoleVectorEnv, same num_envs)", vector, "x CartPole"
    )


def _print_disturbed(args: argparse.Namespace) -> None:
    single, vector = disturbed_rows(args.seconds, args.repeats, args.num_envs)
    what = " with disturbances or a fault"
    _print_pair(single, vector, what, what)


def _print_per_env(args: argparse.Namespace) -> None:
    _print(
        "vector env with a rocket per env (ratio: the nominal vector env, same num_envs)",
        per_env_rows(args.seconds, args.num_envs, args.repeats),
        "x nominal",
    )


def _print_leads(args: argparse.Namespace) -> None:
    single, vector = lead_rows(args.seconds, args.repeats, args.num_envs)
    for what, rows in (("single env", single), ("vector env", vector)):
        _print(
            f"{what}, gain mode, by lead realisation (ratio: the zoh lead, measured in turn)",
            rows,
            "x zoh",
        )


def run(args: argparse.Namespace) -> int:
    """Print the tables for the options `args` (as :func:`add_arguments` defines them)."""
    if (args.disturbed or args.leads or args.per_env) and not args.full:
        if args.disturbed:
            _print_disturbed(args)
        if args.leads:
            _print_leads(args)
        if args.per_env:
            _print_per_env(args)
        return 0
    single, vector = perf_table(args.seconds, args.repeats, args.num_envs)
    _print_pair(single, vector, ", gym.make", ", gym.make_vec vector_entry_point")
    print("controller step, nominal ramped flight (ratio: the LQR's step, measured in turn)")
    print(f"{'controller':<12} {'us/step':>10} {'x LQR':>8}")
    for name, us, ratio in controller_steps(args.seconds, args.repeats):
        print(f"{name:<12} {us:>10,.0f} {ratio:>8.2f}")
    print()
    if args.full:
        _print(
            "vector env against its actions (mode/action; ratio: CartPoleVectorEnv, same num_envs)",
            action_rows(args.seconds, args.repeats, args.num_envs),
            "x CartPole",
        )
        _print_disturbed(args)
        _print_leads(args)
        _print_per_env(args)
        _print(
            "vector env against num_envs (ratio: CartPoleVectorEnv, same num_envs)",
            scaling_rows(args.seconds, args.repeats),
            "x CartPole",
        )
        _print(
            "single env against episode length (num_envs column: steps per episode)",
            episode_length_rows(args.seconds, args.repeats),
            "x CartPole",
        )
        share, wall = ppo_env_share()
        print(f"PPO on RocketVecEnv(16), 32,768 steps: {wall:.1f} s, env share {share:.1%}")
        times = evaluation_seconds()
        print(
            "evaluate_flights on 1,000 randomized flights (s): "
            + ", ".join(f"{name} {t:.1f}" for name, t in times.items())
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
