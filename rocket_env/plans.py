"""Flight plans: the roll and pitch commands as tables of times, held or ramped between rows.

``"stepped"`` is Table 3.1 (roll 90 deg from launch; pitch 10 deg from 5 s to 10 s, steps);
``"ramped"`` is Table 7.1 (roll ramped 0 to 90 deg over 0-3 s; pitch ramped up over 5-7 s and
down over 10-12 s). A user's plan is a :class:`FlightPlan` built from any table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rocket_env.fields import check_choice

_TIMES = tuple(float(t) for t in range(16))


@dataclass(frozen=True)
class FlightPlan:
    """Commanded roll and pitch angles (deg) against flight time (s).

    Parameters
    ----------
    times_s : sequence of float
        Strictly increasing table times (s).
    roll_deg, pitch_deg : sequence of float
        Commands at those times (deg).
    interpolation : {"linear", "previous"}
        ``"linear"`` ramps between rows; ``"previous"`` holds each row until the next (steps).
        Before the first row and after the last, the nearest row is held.
    name : str
        A label for reports.

    Examples
    --------
    >>> plan = FlightPlan((0.0, 2.0), (0.0, 45.0), (0.0, 0.0), "linear", "half-roll")
    >>> plan.commands(np.array([1.0, 3.0]))[0]
    array([22.5, 45. ])
    """

    times_s: tuple[float, ...]
    roll_deg: tuple[float, ...]
    pitch_deg: tuple[float, ...]
    interpolation: str = "linear"
    name: str = "custom"

    def __post_init__(self) -> None:
        for key in ("times_s", "roll_deg", "pitch_deg"):
            values = np.asarray(getattr(self, key), dtype=float)
            if values.ndim != 1 or values.size == 0:
                raise ValueError(f"flight plan {key} must be a non-empty 1-D sequence")
            if not np.all(np.isfinite(values)):
                raise ValueError(f"flight plan {key} holds a non-finite value: {values.tolist()}")
            object.__setattr__(self, key, tuple(float(v) for v in values))
        if not len(self.times_s) == len(self.roll_deg) == len(self.pitch_deg):
            raise ValueError(
                "flight plan columns differ in length: "
                f"times_s {len(self.times_s)}, roll_deg {len(self.roll_deg)}, "
                f"pitch_deg {len(self.pitch_deg)}"
            )
        if np.any(np.diff(self.times_s) <= 0):
            raise ValueError(f"flight plan times_s must be strictly increasing: {self.times_s}")
        check_choice("interpolation", self.interpolation, ("linear", "previous"))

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
        """Largest |command| of each channel (deg), at least 1 deg: the reward's normalisers."""
        return (
            max(float(np.max(np.abs(self.roll_deg))), 1.0),
            max(float(np.max(np.abs(self.pitch_deg))), 1.0),
        )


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

    Raises
    ------
    ValueError
        For an unknown name or a malformed table.
    """
    if isinstance(plan, FlightPlan):
        return plan
    if isinstance(plan, str):
        if plan not in PLANS:
            raise ValueError(f"flight_plan={plan!r} is not one of {sorted(PLANS)} or a table")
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
