"""Flight plans: the roll and pitch commands as tables of times, held or ramped between rows,
with the maneuver windows they are scored on.

``"stepped"`` is Table 3.1 (roll 90 deg from launch; pitch 10 deg from 5 s to 10 s, steps);
``"ramped"`` is Table 7.1 (roll ramped 0 to 90 deg over 0-3 s; pitch ramped up over 5-7 s and
down over 10-12 s). A user's plan is a :class:`FlightPlan` built from any table.
:func:`random_plan` draws a plan of steps and ramps from the ranges of a
:class:`RandomPlanConfig` (the env's ``flight_plan="random"``, a new plan at every reset);
``docs/flight-plans.md`` gives the ranges and their reasons.

Examples
--------
>>> plan = random_plan(np.random.default_rng(3))
>>> plan == random_plan(np.random.default_rng(3))
True
>>> all(w.end_s - w.start_s >= 4.0 - 1e-9 for w in plan.windows)
True
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import pairwise
from typing import Any

import numpy as np

from rocket_env.fields import check_choice, check_int, check_number, ranged, validate_ranges
from rocket_env.metrics import THESIS_WINDOWS, Window
from rocket_env.params import CONTROL_PERIOD_S

__all__ = [
    "PLANS",
    "RAMPED",
    "RANDOM_REWARD_SIZES_DEG",
    "STEPPED",
    "FlightPlan",
    "RandomPlanConfig",
    "get_plan",
    "random_plan",
]

_TIMES = tuple(float(t) for t in range(16))

# Every window of a drawn plan holds its final command for at least its last second, the span
# of the steady-state error (rocket_env.metrics): a ramp ends that long before the window does.
_HOLD_S = 1.0

# A plan time within this of a multiple of the control period is taken as on the grid (s).
_GRID_TOL_S = 1e-9

RANDOM_REWARD_SIZES_DEG = (90.0, 10.0)
"""The reward's normalisers ``(S_roll, S_pitch)`` (deg) of every drawn plan: the thesis plans'
maneuver sizes, fixed so that a reward means the same error whatever plan is drawn (as the
observation's scales do)."""


def _window(value: Window | Mapping[str, Any]) -> Window:
    """A window given as a :class:`~rocket_env.metrics.Window` or a mapping of its fields."""
    if isinstance(value, Window):
        return value
    if isinstance(value, Mapping):
        return Window(**value)
    raise ValueError(f"a flight plan window must be a Window or a mapping, got {value!r}")


@dataclass(frozen=True)
class FlightPlan:
    """Commanded roll and pitch angles (deg) against flight time (s), and the maneuver windows
    a flight of the plan is scored on.

    Parameters
    ----------
    times_s : sequence of float
        Strictly increasing table times (s).
    roll_deg, pitch_deg : sequence of float
        Commands at those times (deg). A zero is held as +0.0 (-0.0 too, so that equal plans
        hold the same bits: their commands are computed once, ``flights.control_samples``).
    interpolation : {"linear", "previous"}
        ``"linear"`` ramps between rows; ``"previous"`` holds each row until the next (steps).
        Before the first row and after the last, the nearest row is held.
    name : str
        A label for reports.
    windows : sequence of Window or mapping
        The maneuver windows (``rocket_env.metrics.Window``: name, channel, start and end;
        the target is the window's final command), with distinct names. Default the thesis's
        (``THESIS_WINDOWS``: roll 0-5 s, pitch-up 5-10 s, pitch-return 10-15 s), on which the
        thesis's two plans are scored.
    reward_sizes_deg : (float, float), optional
        The reward's normalisers ``(S_roll, S_pitch)`` (deg, > 0); default None: the largest
        |command| of each channel (:attr:`maneuver_sizes_deg`).

    Raises
    ------
    ValueError
        For a malformed table, window or size.

    Examples
    --------
    >>> plan = FlightPlan((0.0, 2.0), (0.0, 45.0), (0.0, 0.0), "linear", "half-roll")
    >>> plan.commands(np.array([1.0, 3.0]))[0]
    array([22.5, 45. ])
    >>> FlightPlan(**plan.as_dict()) == plan
    True
    """

    times_s: tuple[float, ...]
    roll_deg: tuple[float, ...]
    pitch_deg: tuple[float, ...]
    interpolation: str = "linear"
    name: str = "custom"
    windows: tuple[Window, ...] = THESIS_WINDOWS
    reward_sizes_deg: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        for key in ("times_s", "roll_deg", "pitch_deg"):
            raw = getattr(self, key)
            if type(raw) is tuple and raw and all(type(v) is float for v in raw):
                values = raw  # a tuple of floats already (random_plan's, a vector env's resets)
            else:
                array = np.asarray(raw, dtype=float)
                if array.ndim != 1 or array.size == 0:
                    raise ValueError(f"flight plan {key} must be a non-empty 1-D sequence")
                values = tuple(float(v) for v in array)
            if not all(math.isfinite(v) for v in values):
                raise ValueError(f"flight plan {key} holds a non-finite value: {list(values)}")
            if 0.0 in values:  # (-0.0 == 0.0) a -0.0 held as +0.0
                values = tuple(v + 0.0 for v in values)
            object.__setattr__(self, key, values)
        if not len(self.times_s) == len(self.roll_deg) == len(self.pitch_deg):
            raise ValueError(
                "flight plan columns differ in length: "
                f"times_s {len(self.times_s)}, roll_deg {len(self.roll_deg)}, "
                f"pitch_deg {len(self.pitch_deg)}"
            )
        if any(b <= a for a, b in pairwise(self.times_s)):
            raise ValueError(f"flight plan times_s must be strictly increasing: {self.times_s}")
        check_choice("interpolation", self.interpolation, ("linear", "previous"))
        windows = tuple(_window(w) for w in self.windows)
        if not windows:
            raise ValueError("flight plan windows must hold at least one window")
        names = [w.name for w in windows]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"flight plan window names must be distinct, got {duplicates}")
        object.__setattr__(self, "windows", windows)
        if self.reward_sizes_deg is not None:
            sizes = tuple(self.reward_sizes_deg)
            if len(sizes) != 2:
                raise ValueError(
                    f"flight plan reward_sizes_deg={self.reward_sizes_deg!r} must be "
                    "(S_roll, S_pitch)"
                )
            for name, v in zip(("reward_sizes_deg[0]", "reward_sizes_deg[1]"), sizes, strict=True):
                check_number(name, v, 0.0, math.inf, low_open=True, unit="deg", owner="FlightPlan")
            object.__setattr__(self, "reward_sizes_deg", (float(sizes[0]), float(sizes[1])))

    def commands(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(roll, pitch) commands in degrees at flight time(s) ``t`` (s)."""
        t = np.asarray(t, dtype=float)
        times = np.asarray(self.times_s)
        if self.interpolation == "linear":
            return (np.interp(t, times, self.roll_deg), np.interp(t, times, self.pitch_deg))
        row = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)
        return np.asarray(self.roll_deg)[row], np.asarray(self.pitch_deg)[row]

    @property
    def maneuver_sizes_deg(self) -> tuple[float, float]:
        """The reward's normalisers ``(S_roll, S_pitch)`` (deg): :attr:`reward_sizes_deg` if
        given, else the largest |command| of each channel, at least 1 deg."""
        if self.reward_sizes_deg is not None:
            return self.reward_sizes_deg
        return (
            max(max(map(abs, self.roll_deg)), 1.0),
            max(max(map(abs, self.pitch_deg)), 1.0),
        )

    def as_dict(self) -> dict[str, Any]:
        """The plan as plain JSON types (lists, floats, strings); ``FlightPlan(**d)`` and
        ``get_plan(d)`` give it back."""
        out: dict[str, Any] = {f.name: getattr(self, f.name) for f in _PLAN_FIELDS}
        for key in ("times_s", "roll_deg", "pitch_deg"):
            out[key] = list(out[key])
        out["windows"] = [
            {f.name: getattr(w, f.name) for f in _WINDOW_FIELDS} for w in self.windows
        ]
        if self.reward_sizes_deg is not None:
            out["reward_sizes_deg"] = list(self.reward_sizes_deg)
        return out


# The fields as_dict writes, in their order (its values are plain already: no deep copies).
_PLAN_FIELDS = dataclasses.fields(FlightPlan)
_WINDOW_FIELDS = dataclasses.fields(Window)

STEPPED = FlightPlan(
    _TIMES,
    (90.0,) * 16,
    (0.0,) * 5 + (10.0,) * 5 + (0.0,) * 6,
    "previous",
    "stepped",
)
"""Table 3.1: roll 90 deg from launch; pitch 10 deg from 5 s to 10 s; steps."""

RAMPED = FlightPlan(
    _TIMES,
    (0.0, 30.0, 60.0) + (90.0,) * 13,
    (0.0,) * 6 + (5.0,) + (10.0,) * 4 + (5.0,) + (0.0,) * 4,
    "linear",
    "ramped",
)
"""Table 7.1: roll ramped 0 to 90 deg over 0-3 s; pitch ramped 0-10 deg over 5-7 s, back over
10-12 s."""

PLANS: dict[str, FlightPlan] = {"stepped": STEPPED, "ramped": RAMPED}


def get_plan(plan: str | FlightPlan | Mapping[str, Any] | Sequence[Sequence[float]]) -> FlightPlan:
    """Resolve a plan given by name, as a :class:`FlightPlan`, as a mapping of its fields, or
    as rows ``(time_s, roll_deg, pitch_deg)`` (ramped between rows).

    ``"random"`` is not a plan but a generator: the env draws one at each reset
    (:func:`random_plan`).

    Raises
    ------
    ValueError
        For an unknown name or a malformed table.
    """
    if isinstance(plan, FlightPlan):
        return plan
    if isinstance(plan, str):
        if plan not in PLANS:
            raise ValueError(
                f"flight_plan={plan!r} is not one of {sorted(PLANS)}, 'random' (the env's) "
                "or a table"
            )
        return PLANS[plan]
    if isinstance(plan, Mapping):
        return FlightPlan(**plan)
    rows = np.asarray(plan, dtype=float)
    if rows.ndim != 2 or rows.shape[1] != 3:
        raise ValueError(
            f"a flight plan table needs rows of (time_s, roll_deg, pitch_deg), got shape "
            f"{rows.shape}"
        )
    return FlightPlan(tuple(rows[:, 0]), tuple(rows[:, 1]), tuple(rows[:, 2]))


# --- random plans ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RandomPlanConfig:
    """The ranges :func:`random_plan` draws a flight plan from (``docs/flight-plans.md`` gives
    the reasons for each default).

    A plan is a sequence of ``n`` maneuvers, each a step or a ramp of one channel, roll or
    pitch, to a new command held until the next maneuver. Maneuver ``i`` starts at ``s_i``
    and its window runs to the next maneuver's start (the last one's to ``end_s``), so the
    windows tile ``[s_1, end_s]`` without overlapping, each at least ``min_window_s`` long.
    Every time is a multiple of the 0.1 s control period, so a step falls on a control sample.

    Parameters
    ----------
    min_maneuvers, max_maneuvers : int
        Range of ``n`` (uniform), 1 to 8. Defaults 2 and 3. A plan of 2 or more holds both
        channels.
    earliest_start_s, latest_start_s : float
        Range of the maneuvers' starts (s). Defaults 0.5 s (after the thesis rocket leaves its
        rail at 0.30 s: a command on the rail is held unanswered) and 8.5 s (later the dynamic
        pressure, and with it the flaps' authority, is too low for the classical controllers
        to settle a large roll maneuver before apogee).
    end_s : float
        End of the last window (s), default 15 s (the thesis's windows' end, the last control
        sample before apogee).
    min_window_s : float
        Shortest window (s), default 4 s: long enough for a good controller to settle a
        maneuver and hold it for the steady-state error's last second.
    roll_min_deg, roll_max_deg : float
        Range of a roll maneuver's size |change of command| (deg), uniform; defaults 30 and
        120 (the thesis's 90 deg and beyond, as far as a good controller settles in a
        window). The sign is drawn too.
    roll_limit_deg : float
        Largest |roll command| (deg), default 360: a maneuver that would pass it turns the
        other way.
    pitch_min_deg, pitch_max_deg : float
        Range of a pitch maneuver's size (deg); defaults 2 and 10 (the thesis's 10 deg).
    pitch_limit_deg : float
        Largest |pitch command| (deg), at most 15; default 10: the short-period model's small
        angles (``docs/flight-plans.md``).
    ramp_probability : float
        Chance that a maneuver is a ramp rather than a step; default 0.5.
    ramp_min_s, ramp_max_s : float
        Range of a ramp's duration (s), on the 0.1 s grid; defaults 1 s and 2 s (the thesis
        ramps pitch over 2 s). ``ramp_max_s + 1 s <= min_window_s``.

    Raises
    ------
    ValueError
        If a value is outside its range, not on the 0.1 s grid, or the ranges are
        inconsistent (``min > max``; no room for ``max_maneuvers`` windows of
        ``min_window_s`` between the starts; a last window shorter than ``min_window_s``; a
        size larger than its channel's limit); the message names the field(s).

    Examples
    --------
    >>> RandomPlanConfig(pitch_max_deg=12.0)
    Traceback (most recent call last):
    ...
    ValueError: RandomPlanConfig.pitch_max_deg=12.0 is larger than pitch_limit_deg=10.0
    """

    min_maneuvers: int = 2
    max_maneuvers: int = 3
    earliest_start_s: float = ranged(0.5, "s", 0.0, 20.0, "earliest maneuver start")
    latest_start_s: float = ranged(8.5, "s", 0.0, 20.0, "latest maneuver start")
    end_s: float = ranged(15.0, "s", 0.1, 30.0, "end of the last window")
    min_window_s: float = ranged(4.0, "s", 1.1, 30.0, "shortest window")
    roll_min_deg: float = ranged(30.0, "deg", 1.0, 360.0, "smallest roll maneuver")
    roll_max_deg: float = ranged(120.0, "deg", 1.0, 360.0, "largest roll maneuver")
    roll_limit_deg: float = ranged(360.0, "deg", 1.0, 720.0, "largest |roll command|")
    pitch_min_deg: float = ranged(2.0, "deg", 0.1, 15.0, "smallest pitch maneuver")
    pitch_max_deg: float = ranged(10.0, "deg", 0.1, 15.0, "largest pitch maneuver")
    pitch_limit_deg: float = ranged(10.0, "deg", 0.1, 15.0, "largest |pitch command|")
    ramp_probability: float = ranged(0.5, "-", 0.0, 1.0, "chance that a maneuver is a ramp")
    ramp_min_s: float = ranged(1.0, "s", 0.1, 29.0, "shortest ramp")
    ramp_max_s: float = ranged(2.0, "s", 0.1, 29.0, "longest ramp")

    def __post_init__(self) -> None:
        owner = type(self).__name__
        for name in ("min_maneuvers", "max_maneuvers"):
            check_int(name, getattr(self, name), 1, 8, owner=owner)
        try:
            validate_ranges(self)
        except ValueError as exc:
            raise ValueError(f"{owner}.{exc}") from None
        for name in (
            "earliest_start_s",
            "latest_start_s",
            "end_s",
            "min_window_s",
            "ramp_min_s",
            "ramp_max_s",
        ):
            _grid_steps(name, getattr(self, name))
        for low, high in (
            ("min_maneuvers", "max_maneuvers"),
            ("earliest_start_s", "latest_start_s"),
            ("roll_min_deg", "roll_max_deg"),
            ("pitch_min_deg", "pitch_max_deg"),
            ("ramp_min_s", "ramp_max_s"),
            ("roll_max_deg", "roll_limit_deg"),
            ("pitch_max_deg", "pitch_limit_deg"),
        ):
            if getattr(self, low) > getattr(self, high):
                raise ValueError(
                    f"{owner}.{low}={getattr(self, low)!r} is larger than "
                    f"{high}={getattr(self, high)!r}"
                )
        span = self.latest_start_s - self.earliest_start_s
        needed = (self.max_maneuvers - 1) * self.min_window_s
        if needed > span + _GRID_TOL_S:
            raise ValueError(
                f"{owner}: max_maneuvers={self.max_maneuvers} windows of "
                f"min_window_s={self.min_window_s!r} need starts {needed:g} s apart, more than "
                f"latest_start_s - earliest_start_s = {span:g} s"
            )
        if self.end_s - self.latest_start_s < self.min_window_s - _GRID_TOL_S:
            raise ValueError(
                f"{owner}.end_s={self.end_s!r} leaves the last window less than "
                f"min_window_s={self.min_window_s!r} after latest_start_s={self.latest_start_s!r}"
            )
        if self.ramp_max_s + _HOLD_S > self.min_window_s + _GRID_TOL_S:
            raise ValueError(
                f"{owner}.ramp_max_s={self.ramp_max_s!r} must leave the shortest window "
                f"(min_window_s={self.min_window_s!r}) its last {_HOLD_S:g} s held: at most "
                f"{self.min_window_s - _HOLD_S:g} s"
            )


def _grid_steps(name: str, value: float) -> int:
    """``value`` (s) in control periods, which it must be a whole number of."""
    steps = round(value / CONTROL_PERIOD_S)
    if abs(steps * CONTROL_PERIOD_S - value) > _GRID_TOL_S:
        raise ValueError(
            f"RandomPlanConfig.{name}={value!r} must be a multiple of the "
            f"{CONTROL_PERIOD_S:g} s control period"
        )
    return steps


def _channels(rng: np.random.Generator, n: int) -> list[str]:
    """The maneuvers' channels, each roll or pitch with even chances; a plan of two or more
    holds both (a draw of one channel only is drawn again)."""
    while True:
        roll = rng.random(n) < 0.5
        if n == 1 or 0 < int(roll.sum()) < n:
            return ["roll" if r else "pitch" for r in roll]


def random_plan(rng: np.random.Generator, config: RandomPlanConfig | None = None) -> FlightPlan:
    """Draw a flight plan of roll and pitch maneuvers from the ranges of ``config``.

    The draws, in this order, all from ``rng``: the number of maneuvers ``n``; their starts,
    uniform over the 0.1 s grid points of ``[earliest_start_s, latest_start_s]`` that keep
    consecutive starts ``min_window_s`` apart; their channels; then per maneuver its size
    (uniform), its direction (a pitch or roll command that would pass its limit turns the
    other way), whether it is a ramp, and a ramp's duration (uniform over the grid). The same
    generator state gives the same plan on any machine.

    The plan's table is linear: a step at ``s`` is the rows ``(s - 0.1, old)`` and
    ``(s, new)`` (the env samples the commands every 0.1 s, so the command is the old one up
    to the sample before ``s`` and the new one from ``s``); a ramp over ``d`` is ``(s, old)``
    and ``(s + d, new)``. Its windows are the maneuvers', named ``roll_1``, ``pitch_1``,
    ``pitch_2``, ... in order per channel; its reward sizes are
    :data:`RANDOM_REWARD_SIZES_DEG`.

    Parameters
    ----------
    rng : numpy.random.Generator
        The generator (the env passes its ``np_random``).
    config : RandomPlanConfig, optional
        The ranges; default ``RandomPlanConfig()``.

    Returns
    -------
    FlightPlan
        The plan, named ``"random"``.

    Raises
    ------
    TypeError
        If ``rng`` is not a ``numpy.random.Generator`` or ``config`` not a
        ``RandomPlanConfig``.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    c = RandomPlanConfig() if config is None else config
    if not isinstance(c, RandomPlanConfig):
        raise TypeError(f"config must be a RandomPlanConfig, got {type(c).__name__}")
    period = CONTROL_PERIOD_S
    n = int(rng.integers(c.min_maneuvers, c.max_maneuvers + 1))
    first = _grid_steps("earliest_start_s", c.earliest_start_s)
    gap = _grid_steps("min_window_s", c.min_window_s)
    slack = _grid_steps("latest_start_s", c.latest_start_s) - first - (n - 1) * gap
    # n sorted distinct picks of slack + n points, minus their rank, are n non-decreasing
    # offsets in [0, slack], each such tuple equally likely: the starts, gap apart.
    picks = np.sort(rng.choice(slack + n, size=n, replace=False))
    starts = [first + int(p) - i + i * gap for i, p in enumerate(picks)]
    channels = _channels(rng, n)
    level = {"roll": 0.0, "pitch": 0.0}
    limits = {"roll": c.roll_limit_deg, "pitch": c.pitch_limit_deg}
    sizes = {"roll": (c.roll_min_deg, c.roll_max_deg), "pitch": (c.pitch_min_deg, c.pitch_max_deg)}
    ramp = (_grid_steps("ramp_min_s", c.ramp_min_s), _grid_steps("ramp_max_s", c.ramp_max_s))
    rows: list[tuple[int, float, float]] = []  # (grid step, roll, pitch)
    windows = []
    count = {"roll": 0, "pitch": 0}
    end = _grid_steps("end_s", c.end_s)
    for i, (k, channel) in enumerate(zip(starts, channels, strict=True)):
        size = float(rng.uniform(*sizes[channel]))
        sign = 1.0 if rng.random() < 0.5 else -1.0
        if abs(level[channel] + sign * size) > limits[channel]:
            sign = -sign
        steps = int(rng.integers(ramp[0], ramp[1] + 1)) if rng.random() < c.ramp_probability else 0
        hold = k if steps else k - 1  # the last grid point at the old command
        if hold >= 0 and (not rows or hold > rows[-1][0]):
            rows.append((hold, level["roll"], level["pitch"]))
        level[channel] += sign * size
        rows.append((k + steps, level["roll"], level["pitch"]))
        count[channel] += 1
        stop = starts[i + 1] if i + 1 < n else end
        windows.append(Window(f"{channel}_{count[channel]}", channel, k * period, stop * period))
    return FlightPlan(
        tuple(r[0] * period for r in rows),
        tuple(r[1] for r in rows),
        tuple(r[2] for r in rows),
        "linear",
        "random",
        tuple(windows),
        RANDOM_REWARD_SIZES_DEG,
    )
