"""The flights of a CMA-ES generation and how they are scored (:mod:`agents.es`): the
training and validation rockets and their reset seeds, a population's flights of one plan as
one native vector env (every candidate flying each rocket with the same seed, so the same
turbulence, gyro noise and random plan), the plan windows' metrics of a whole batch at once
(:func:`batch_window_metrics`), whether and when each flight lost control
(:func:`batch_lost_share`) and the objective, how far each flight is from beating thesis-7.2
without losing control (``docs/learners.md``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.config import TRAINING_SEEDS, EnvConfig
from agents.flightsets import validation_set
from agents.hyperparams import CMAParams
from rocket_env.env import window_metrics
from rocket_env.metrics import (
    BEATS_TOLERANCE,
    LossBounds,
    Trajectory,
    Window,
    WindowMetrics,
)
from rocket_env.params import RocketParams
from rocket_env.randomization import FlightSampler
from rocket_env.vector import RocketAttitudeVectorEnv

__all__ = [
    "TRAINING_STREAM",
    "batch_lost_share",
    "batch_window_metrics",
    "fault_groups",
    "training_rockets",
    "training_seeds",
    "validation_rockets",
    "validation_seeds",
]

TRAINING_STREAM = 7
"""Spawn key of the training rockets' stream: ``SeedSequence(seed, spawn_key=(7,))``."""

# The objective's margins (fractions of the maneuver's size; seconds) and weights.
_MARGIN_OVERSHOOT = 0.02
_MARGIN_ERROR = 0.01
_MARGIN_SETTLING_S = 0.1
_NOT_SETTLED_EXTRA_S = 1.0  # a window that does not settle counts as its length plus this
_VIOLATION_CAP = 10.0  # per term: a lost flight costs a bounded amount
_IAE_WEIGHT = CMAParams().iae_weight  # CMAParams' default, the objective's default
_SCALE = 1.0  # violations in units of the maneuver's size
_TOL = 1e-9


def training_rockets(n: int, seed: int) -> list[RocketParams]:
    """The nominal rocket and `n` randomized ones of a run of seed `seed` (the env's default
    ranges; stream ``SeedSequence(seed, spawn_key=(TRAINING_STREAM,))``)."""
    return [RocketParams(), *_draw(n, np.random.SeedSequence(seed, spawn_key=(TRAINING_STREAM,)))]


def training_seeds(n: int, seed: int) -> list[int]:
    """The reset seeds of a run's `n` training rockets (:func:`training_rockets`, the nominal
    one first): what each draws at its reset, its turbulence and gyro noise and, on the
    ``"random"`` plan, its plan. Drawn from the training seeds (disjoint from the validation
    and test seeds, ``agents.flightsets.SEED_RANGES``) by the stream
    ``SeedSequence(seed, spawn_key=(TRAINING_STREAM, 1))``, fixed for the run."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(TRAINING_STREAM, 1)))
    drawn = rng.integers(TRAINING_SEEDS.start, TRAINING_SEEDS.stop, n)
    return [int(s) for s in drawn]


def validation_seeds(n: int) -> list[int]:
    """The reset seeds of :func:`validation_rockets`: those of the validation set's flights."""
    return [f.seed for f in validation_set(EnvConfig(randomize=True), n)]


def validation_rockets(n: int) -> list[RocketParams]:
    """The validation set's rockets: those of the first `n` flights of the SB3 agents'
    validation set (:func:`agents.flightsets.validation_set` of a randomized env), drawn from
    the validation seeds, the same for every run and disjoint from every training run's
    rockets and from the benchmark's test sets (``agents.flightsets.SEED_RANGES``)."""
    return [f.params for f in validation_set(EnvConfig(randomize=True), n)]


def _draw(n: int, seq: np.random.SeedSequence) -> list[RocketParams]:
    sampler = FlightSampler()
    rng = np.random.Generator(np.random.PCG64(seq))
    return [sampler.sample(rng).params for _ in range(n)]


_KEYS = ("time_s", "roll_deg", "pitch_deg", "roll_cmd_deg", "pitch_cmd_deg")
_FLAPS = ("roll_flap_deg", "pitch_flap_deg")


@dataclass
class _Flown:
    """A batch's flights: samples ``(N, K + 1)`` of each recorded key, steps ``(N,)``, and
    the windows of each flight's plan."""

    data: dict[str, np.ndarray]
    steps: np.ndarray
    windows: list[tuple[Window, ...]]

    def trajectory(self, i: int) -> Trajectory:
        n = int(self.steps[i]) + 1
        return Trajectory(*(self.data[k][i, :n] for k in (*_KEYS, *_FLAPS)))


def fault_groups(n: int, faults: Sequence[str]) -> list[tuple[list[int], str | None]]:
    """The rockets ``0..n-1`` dealt in turn to healthy flight and to each of `faults`
    (``CMAParams.faults``): rocket ``i`` to ``(None, *faults)[i % (1 + len(faults))]``, so
    rocket 0 (a search's nominal rocket) flies healthy. Each non-empty group as its rockets
    (ascending) and its fault (None: healthy), healthy first, then in the order of
    `faults`."""
    kinds: tuple[str | None, ...] = (None, *faults)
    groups = [([i for i in range(n) if i % len(kinds) == g], kind) for g, kind in enumerate(kinds)]
    return [(members, kind) for members, kind in groups if members]


class _Batch:
    """``copies × len(rockets)`` flights of one plan as one native vector env. Env
    ``r · C + c`` flies copy ``c`` of rocket ``r``, reset with ``seeds[r]`` (None: 0 for every
    rocket), so every copy of a rocket flies the same draws (disturbances, a random plan); a
    rocket's copies sit side by side and share its tables, so the compiled step runs them
    together. :meth:`fly` gives the flights copy-major: flight ``c · R + r``."""

    def __init__(
        self,
        rockets: Sequence[RocketParams],
        plan: str,
        copies: int,
        env: Mapping[str, Any],
        seeds: Sequence[int] | None = None,
    ) -> None:
        self.rockets = list(rockets)
        self.seeds = [0] * len(self.rockets) if seeds is None else [int(s) for s in seeds]
        if len(self.seeds) != len(self.rockets):
            raise ValueError(f"{len(self.seeds)} seeds for {len(self.rockets)} rockets")
        self.copies = copies
        self.env = RocketAttitudeVectorEnv(
            copies * len(self.rockets),
            params=[p for p in self.rockets for _ in range(copies)],
            flight_plan=plan,
            max_episode_steps=None,
            **env,
        )
        # flight c · R + r is env order[c · R + r] = r · C + c
        self.order = np.arange(copies * len(self.rockets)).reshape(-1, copies).T.ravel()

    def fly(self, policy: Callable[[np.ndarray], np.ndarray]) -> _Flown:
        """Fly every env to apogee; ``policy`` maps ``(copies, rockets, d)`` observations to
        ``(copies, rockets, 2)`` actions."""
        env, n, order = self.env, self.env.num_envs, self.order
        by_rocket = (len(self.rockets), self.copies)  # the envs' order
        seeds: list[int | None] = [s for s in self.seeds for _ in range(self.copies)]
        obs, info = env.reset(seed=seeds)
        windows = [env.flight_plan(i).windows for i in range(n)]
        steps = np.array([len(env.flight_schedule(i)[0]) - 1 for i in range(n)])
        top = int(steps.max())
        data = {k: np.zeros((n, top + 1)) for k in (*_KEYS, *_FLAPS)}
        for k in data:
            data[k][:, 0] = info[k]
        for step in range(1, top + 1):
            copy_major = obs.astype(np.float64).reshape(*by_rocket, -1).swapaxes(0, 1)
            actions = np.asarray(policy(copy_major)).swapaxes(0, 1).reshape(n, 2)
            obs, _, _, _, info = env.step(actions.astype(np.float32))
            flying = steps >= step
            for k in data:
                data[k][flying, step] = np.asarray(info[k])[flying]
        return _Flown(
            {k: v[order] for k, v in data.items()}, steps[order], [windows[e] for e in order]
        )


# --- metrics and objective ----------------------------------------------------------------


def batch_window_metrics(
    time_s: np.ndarray,
    angle: np.ndarray,
    cmd: np.ndarray,
    steps: np.ndarray,
    start_s: float | np.ndarray,
    end_s: float | np.ndarray,
) -> dict[str, np.ndarray]:
    """A window's metrics for a batch of flights at once, by the definitions of
    ``rocket_env.metrics.window_metrics`` (with the window ended at apogee for a flight that
    ends inside it, as ``RocketAttitudeEnv.flight_metrics`` does).

    Parameters
    ----------
    time_s : numpy.ndarray
        ``(K + 1,)`` control times (s), shared by the flights.
    angle, cmd : numpy.ndarray
        ``(N, K + 1)`` the window channel's angle and command (deg).
    steps : numpy.ndarray
        ``(N,)`` each flight's last sample index (samples after it are ignored).
    start_s, end_s : float or numpy.ndarray
        The window's start and end (s): one window for every flight, or each flight's own
        ``(N,)`` (flights of different plans).

    Returns
    -------
    dict of str to numpy.ndarray
        ``(N,)`` each: ``overshoot_deg``, ``settling_time_s`` (``inf`` when not settled),
        ``steady_state_error_deg``, ``iae_deg_s``, ``size_deg`` and ``present`` (whether the
        flight covers the window: at least its last second is flown).
    """
    n = angle.shape[0]
    rows = np.arange(n)
    start = np.broadcast_to(np.asarray(start_s, dtype=float), (n,))
    t_end = time_s[steps]
    end = np.minimum(end_s, t_end)
    present = (end_s <= t_end + _TOL) | (start + 1.0 <= t_end - _TOL)
    first = np.searchsorted(time_s, start - _TOL)
    stop = np.searchsorted(time_s, end - _TOL)  # exclusive
    stop = np.maximum(stop, first + 2)
    k = np.arange(time_s.size)
    mask = (k >= first[:, None]) & (k < stop[:, None])
    last = stop - 1
    target = cmd[rows, last]
    c0 = np.where(first > 0, cmd[rows, np.maximum(first - 1, 0)], 0.0)
    size = np.abs(target - c0)
    direction = np.sign(target - c0)
    err = angle - target[:, None]
    past = np.where(mask, direction[:, None] * err, -np.inf)
    overshoot = np.where(size < _TOL, 0.0, np.maximum(0.0, past.max(axis=1)))
    band = np.where(size < _TOL, 0.5, 0.05 * size)
    outside = mask & (np.abs(err) >= band[:, None])
    last_out = np.where(outside.any(axis=1), np.where(outside, k, -1).max(axis=1), first - 1)
    settled = last_out < last
    after = np.minimum(last_out + 1, time_s.size - 1)
    settling = np.where(settled, time_s[after] - start, np.inf)
    tail = mask & (time_s >= end[:, None] - 1.0 - _TOL)
    gap = np.where(tail, cmd - angle, 0.0)
    ss = np.abs(gap.sum(axis=1) / np.maximum(tail.sum(axis=1), 1))
    absolute = np.where(mask, np.abs(cmd - angle), 0.0)
    dt = np.diff(time_s)
    pair = mask[:, 1:] & mask[:, :-1]
    iae = np.sum(np.where(pair, 0.5 * (absolute[:, 1:] + absolute[:, :-1]) * dt, 0.0), axis=1)
    return {
        "overshoot_deg": overshoot,
        "settling_time_s": settling,
        "steady_state_error_deg": ss,
        "iae_deg_s": iae,
        "size_deg": size,
        "present": present,
    }


def _window_arrays(flown: _Flown) -> dict[str, np.ndarray]:
    """Every window's batch metrics, stacked ``(N, W)``: window ``j`` of each flight's plan
    (``W`` the most windows of a plan; a flight with fewer has the rest absent), with each
    window's length ``length_s``."""
    time_s = flown.data["time_s"][int(np.argmax(flown.steps))]
    per = []
    for j in range(max(len(w) for w in flown.windows)):
        has = np.array([j < len(w) for w in flown.windows])
        # An absent window is scored as a 1 s window at the start, then marked absent.
        start = np.array([w[j].start_s if j < len(w) else 0.0 for w in flown.windows])
        end = np.array([w[j].end_s if j < len(w) else 1.0 for w in flown.windows])
        roll = np.array([j < len(w) and w[j].channel == "roll" for w in flown.windows])
        angle = np.where(roll[:, None], flown.data["roll_deg"], flown.data["pitch_deg"])
        cmd = np.where(roll[:, None], flown.data["roll_cmd_deg"], flown.data["pitch_cmd_deg"])
        m = batch_window_metrics(time_s, angle, cmd, flown.steps, start, end)
        m["present"] = m["present"] & has
        m["length_s"] = end - start
        per.append(m)
    return {key: np.stack([m[key] for m in per], axis=1) for key in per[0]}


def batch_lost_share(
    data: Mapping[str, np.ndarray], steps: np.ndarray, bounds: LossBounds
) -> np.ndarray:
    """Per flight, the share of its control steps flown after it lost control.

    A flight loses control at the first sample after ignition where ``|command - angle|``
    exceeds a bound of `bounds` in roll or pitch: the rule of
    ``rocket_env.metrics.lost_control_time``, applied to a whole batch at once.

    Parameters
    ----------
    data : mapping of str to numpy.ndarray
        ``(N, K + 1)`` each: ``roll_deg``, ``pitch_deg``, ``roll_cmd_deg`` and
        ``pitch_cmd_deg`` at the control samples (deg).
    steps : numpy.ndarray
        ``(N,)`` each flight's last sample index (samples after it are ignored).
    bounds : rocket_env.metrics.LossBounds
        The flights' loss bounds.

    Returns
    -------
    numpy.ndarray
        ``(N,)``: ``(steps + 1 - k) / steps`` for a flight that lost control at sample ``k``
        (in (0, 1]: 1 when lost at the first step, ``1 / steps`` at apogee's sample), 0 for
        a flight that kept it.
    """
    out = (np.abs(data["roll_cmd_deg"] - data["roll_deg"]) > bounds.roll_deg) | (
        np.abs(data["pitch_cmd_deg"] - data["pitch_deg"]) > bounds.pitch_deg
    )
    k = np.arange(out.shape[1])
    out &= (k >= 1) & (k <= steps[:, None])  # not on the pad at ignition; flown
    first = np.where(out.any(axis=1), out.argmax(axis=1), steps + 1)
    share: np.ndarray = (steps + 1 - first) / np.maximum(steps, 1)
    return share


def _objective(
    cand: Mapping[str, np.ndarray],
    ref: Mapping[str, np.ndarray],
    lost: np.ndarray | None = None,
    lost_penalty: float = 0.0,
    iae_weight: float = _IAE_WEIGHT,
) -> np.ndarray:
    """Per flight ``(..., F)``: how far each flight is from beating the reference, plus
    `iae_weight` times its IAE (``CMAParams.iae_weight``; see ``docs/learners.md``). With
    `lost_penalty` > 0 a flight that lost control (`lost`, ``(..., F)`` shares of
    :func:`batch_lost_share`) counts as not beaten, whatever its windows, and adds
    `lost_penalty` times its share."""
    size = _SCALE * np.maximum(ref["size_deg"], 1.0)
    length = ref["length_s"]
    ts = np.where(
        np.isinf(cand["settling_time_s"]), length + _NOT_SETTLED_EXTRA_S, cand["settling_time_s"]
    )
    terms = (
        (cand["overshoot_deg"] - ref["overshoot_deg"] + _MARGIN_OVERSHOOT * size) / size,
        (ts - ref["settling_time_s"] + _MARGIN_SETTLING_S) / length,
        (cand["steady_state_error_deg"] - ref["steady_state_error_deg"] + _MARGIN_ERROR * size)
        / size,
    )
    hinge = sum(np.minimum(np.maximum(t, 0.0), _VIOLATION_CAP) for t in terms)
    iae = np.minimum(cand["iae_deg_s"] / (size * length), _VIOLATION_CAP)
    total = np.where(ref["present"], hinge + iae_weight * iae, 0.0)
    # CMA-ES ranks candidates, so the count of flights not beaten (with the margins) may
    # lead: the hinges only order candidates that fail as many flights.
    failed = np.any(ref["present"] & (hinge > 0.0), axis=-1)
    if lost is None or lost_penalty == 0.0:
        out: np.ndarray = failed + total.sum(axis=-1)
        return out
    # The windows do not see a loss outside them (pitch before the pitch window, roll after
    # the roll one): without this a flight that beats the windows and then loses control
    # would cost nothing. The later it loses control, the less it costs.
    lost_out: np.ndarray = (failed | (lost > 0.0)) + total.sum(axis=-1) + lost_penalty * lost
    return lost_out


def _beaten(
    cand: Mapping[str, np.ndarray], ref: Mapping[str, np.ndarray], lost: np.ndarray
) -> np.ndarray:
    """Per flight: :func:`rocket_env.metrics.beats` on the batched window metrics (no
    margin), and control kept (`lost`, :func:`batch_lost_share`, is 0)."""
    tol = BEATS_TOLERANCE
    ok = (
        (cand["overshoot_deg"] <= ref["overshoot_deg"] + tol)
        & (cand["settling_time_s"] <= ref["settling_time_s"] + tol)
        & (cand["steady_state_error_deg"] <= ref["steady_state_error_deg"] + tol)
    )
    out: np.ndarray = np.all(ok | ~ref["present"], axis=-1) & (lost == 0.0)
    return out


def _exact(flown: _Flown, i: int, limit: float) -> dict[str, WindowMetrics]:
    return window_metrics(flown.trajectory(i), True, limit, flown.windows[i])
