r"""The thesis's gain-scheduled proportional controller (thesis §5-§7, Appendix D).

The thesis closes each channel with a lead network and a time-varying gain,
``e_a = K(t) · Lead(z) (command − angle)``; ``RocketAttitude-v0`` in ``action_mode="gain"``
runs the lead networks itself, so a controller only has to choose ``K_R(t)`` and ``K_P(t)``.
The gains are chosen every 0.5 s from 0 to 15 s (§6: "for all half-second intervals of the
flight") and linearly interpolated at the 0.1 s control samples (§6, Appendix D):

.. math::

    K(t_i + j\,\Delta) = K_i + (K_{i+1} - K_i)\,\frac{j}{5}, \qquad
    t_i = 0.5\,(i - 1)\ \mathrm{s},\ \Delta = 0.1\ \mathrm{s},\ j = 0, \dots, 4,

which is Appendix D's loop ``Kr(1+5*(i-1)+j) = Kr_i(i) + (Kr_i(i+1)-Kr_i(i))*j/5``, i.e.
``Kr(m)`` is the gain at ``t = (m - 1) · 0.1`` s for ``m = 1 .. 150`` (0 to 14.9 s: the last
control sample before apogee, about 15.07 s, is at 14.9 s). Appendix D then looks the gain up
as ``Kr(nn)`` with ``nn = floor(n/Ts)``, where its ``n`` counts 0.01 s profile steps
(``n = 300`` at 3 s), which would index ``Kr(3000)`` of a 150-entry array; the reading
implemented here is the one its comments state, the gain at each 0.1 s sample.

Three schedules are transcribed digit for digit from the thesis (docs/thesis-notes.md, §3):

===================== =========================================== =============================
name                  source                                      roll gain at 0, 0.5, 1.0 s
===================== =========================================== =============================
``thesis-6.1``        Table 6.1, "Selected Control Gain Values"   20.0, 15.3, 10.7
``thesis-7.2``        Table 7.2, "Proposed Gain Schedule"         1.0, 5.3, 10.7
``thesis-appendix-d`` Appendix D's ``Kr_i``, ``Kp_i``             1.0, 2.0, 3.7
===================== =========================================== =============================

From 1.5 s on the three agree, and all three share the pitch column (Appendix D's ``Kp_i``
equals the tables' "Pitch/Yaw Gain"). Appendix D differs from both tables in its first second;
which one the author flew is not said, so each is kept under its own name.

Examples
--------
>>> SCHEDULES["thesis-7.2"].gains(0.25)  # halfway between 1.0 (0 s) and 5.3 (0.5 s)
(3.15, 20.0)
>>> policy = ScheduledGainPolicy(SCHEDULES["thesis-7.2"])
>>> obs = np.zeros(10, dtype=np.float32)  # flight time 0: roll gain 1.0, pitch gain 20.0
>>> policy(obs)
array([-0.9,  1. ], dtype=float32)
"""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from rocket_env.env import CONTROL_PERIOD_S, MAX_GAIN
from rocket_env.fields import check_choice
from rocket_env.flights import OBS_NAMES, OBS_SCALES
from rocket_env.io import atomic_open
from rocket_env.lead import LEAD_REALIZATIONS

__all__ = [
    "CSV_COLUMNS",
    "SCHEDULES",
    "THESIS_6_1",
    "THESIS_7_2",
    "THESIS_APPENDIX_D",
    "GainSchedule",
    "ScheduledGainPolicy",
]

CSV_COLUMNS = ("time_s", "roll_gain", "pitch_gain")
"""Header of a gain-schedule CSV file, in this order."""

_FIELDS = ("times_s", "roll_gain", "pitch_gain")  # the columns as dataclass fields
_TIME_INDEX = OBS_NAMES.index("time")
_TIME_SCALE_S = OBS_SCALES["time"]
# Largest distance (s) from a 0.1 s control instant at which an observed flight time is taken
# to be that instant. The observation carries t / 15 s as float32, which is off by at most
# ~1e-6 s up to 15 s; a tenth of a millisecond absorbs that and stays far below 0.1 s.
_SNAP_TOL_S = 1e-4


@dataclass(frozen=True)
class GainSchedule:
    """Roll and pitch gains against flight time, linearly interpolated between rows.

    Parameters
    ----------
    name : str
        A non-empty label, e.g. ``"thesis-7.2"``.
    times_s : sequence of float
        Row times (s), finite and strictly increasing; at least one row.
    roll_gain, pitch_gain : sequence of float
        ``K_R`` and ``K_P`` at those times, each in ``[0, 20]`` (the thesis's cap, §6).

    Raises
    ------
    ValueError
        If `name` is empty, the columns differ in length or are empty, a value is not
        finite, the times are not strictly increasing or a gain is outside ``[0, 20]``; the
        message names the column, the row and the value.

    Notes
    -----
    The fields are stored as tuples of ``float``, so a schedule is immutable and hashable, and
    two schedules with the same rows compare equal.
    """

    name: str  # label used by reports and the CLI
    times_s: tuple[float, ...]  # row times (s), strictly increasing
    roll_gain: tuple[float, ...]  # K_R at those times, in [0, 20]
    pitch_gain: tuple[float, ...]  # K_P at those times, in [0, 20]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"gain schedule name must be a non-empty string, got {self.name!r}")
        columns = {}
        for key in _FIELDS:
            try:
                values = tuple(float(v) for v in getattr(self, key))
            except (TypeError, ValueError) as exc:
                raise ValueError(
                    f"gain schedule {self.name!r}: {key} must be a sequence of numbers ({exc})"
                ) from exc
            for i, v in enumerate(values):
                if not math.isfinite(v):
                    raise ValueError(f"gain schedule {self.name!r}: {key}[{i}]={v} is not finite")
            columns[key] = values
            object.__setattr__(self, key, values)
        lengths = {key: len(values) for key, values in columns.items()}
        if len(set(lengths.values())) != 1:
            raise ValueError(
                f"gain schedule {self.name!r}: columns differ in length: "
                + ", ".join(f"{key} has {n}" for key, n in lengths.items())
            )
        if lengths["times_s"] == 0:
            raise ValueError(f"gain schedule {self.name!r} has no rows")
        t = self.times_s
        for i in range(len(t) - 1):
            if not t[i + 1] > t[i]:
                raise ValueError(
                    f"gain schedule {self.name!r}: times_s must be strictly increasing, got "
                    f"times_s[{i}]={t[i]} then times_s[{i + 1}]={t[i + 1]}"
                )
        for key in ("roll_gain", "pitch_gain"):
            for i, k in enumerate(columns[key]):
                if not 0.0 <= k <= MAX_GAIN:
                    raise ValueError(
                        f"gain schedule {self.name!r}: {key}[{i}]={k} (at t={t[i]} s) is "
                        f"outside the allowed range [0, {MAX_GAIN:g}]"
                    )

    @classmethod
    def from_rows(cls, name: str, rows: Iterable[Sequence[float]]) -> GainSchedule:
        """Build a schedule from rows ``(time_s, roll_gain, pitch_gain)``.

        Parameters
        ----------
        name : str
            The schedule's label.
        rows : iterable of (float, float, float)
            One row per time.

        Returns
        -------
        GainSchedule

        Raises
        ------
        ValueError
            If a row does not have three entries, or as the constructor.
        """
        table = [tuple(row) for row in rows]
        for i, row in enumerate(table):
            if len(row) != 3:
                raise ValueError(
                    f"gain schedule {name!r}: row {i} has {len(row)} entries, expected 3 "
                    f"({', '.join(CSV_COLUMNS)})"
                )
        return cls(
            name,
            tuple(row[0] for row in table),
            tuple(row[1] for row in table),
            tuple(row[2] for row in table),
        )

    def sample(self, t: npt.ArrayLike) -> np.ndarray:
        r"""The gains at flight time(s) `t`, linearly interpolated.

        Between rows ``i`` and ``i + 1``, :math:`K = K_i + (K_{i+1} - K_i)\,f` with
        :math:`f = (t - t_i) / (t_{i+1} - t_i)`, Appendix D's formula written for any time.
        Before the first row and after the last the nearest row is held (the rocket is past
        apogee after 15 s, so the thesis's tables never need more).

        Parameters
        ----------
        t : array_like of float
            Flight time(s) (s), finite.

        Returns
        -------
        numpy.ndarray
            Shape ``(*np.shape(t), 2)``, float64: ``[..., 0]`` is ``K_R``, ``[..., 1]`` is
            ``K_P``.

        Raises
        ------
        ValueError
            If a time is not finite.
        """
        tt = np.asarray(t, dtype=np.float64)
        if not np.all(np.isfinite(tt)):
            raise ValueError(f"flight time t must be finite, got {tt.tolist()}")
        times = np.asarray(self.times_s)
        gains = np.stack([np.asarray(self.roll_gain), np.asarray(self.pitch_gain)], axis=-1)
        if times.size == 1:
            return np.broadcast_to(gains[0], (*tt.shape, 2)).copy()
        i = np.clip(np.searchsorted(times, tt, side="right") - 1, 0, times.size - 2)
        frac = np.clip((tt - times[i]) / (times[i + 1] - times[i]), 0.0, 1.0)[..., None]
        out: np.ndarray = gains[i] + (gains[i + 1] - gains[i]) * frac
        return out

    def gains(self, t: float) -> tuple[float, float]:
        """The gains ``(K_R, K_P)`` at flight time `t` (s); see :meth:`sample`.

        Parameters
        ----------
        t : float
            Flight time (s), finite.

        Returns
        -------
        tuple of float
            ``(K_R, K_P)``, each in ``[0, 20]``.
        """
        k = self.sample(float(t))
        return float(k[0]), float(k[1])

    @classmethod
    def from_csv(cls, path: str | os.PathLike[str], name: str | None = None) -> GainSchedule:
        """Read a schedule from a CSV file with the header ``time_s,roll_gain,pitch_gain``.

        Parameters
        ----------
        path : str or os.PathLike
            The file.
        name : str, optional
            The schedule's label; default the file name without its suffix.

        Returns
        -------
        GainSchedule

        Raises
        ------
        ValueError
            If the header is not exactly :data:`CSV_COLUMNS` (the message names the missing
            and unexpected columns), a row has the wrong number of fields or a field is not a
            number (the message names the line), or as the constructor.
        """
        path = Path(path)
        label = path.stem if name is None else name
        with path.open(newline="", encoding="utf-8") as f:
            reader = csv.reader(f)
            header = next(reader, None)
            if header is None:
                raise ValueError(f"{path}: empty file, expected the header {','.join(CSV_COLUMNS)}")
            header = [h.strip() for h in header]
            if tuple(header) != CSV_COLUMNS:
                missing = [c for c in CSV_COLUMNS if c not in header]
                unexpected = [c for c in header if c not in CSV_COLUMNS]
                detail = []
                if missing:
                    detail.append(f"missing {missing}")
                if unexpected:
                    detail.append(f"unexpected {unexpected}")
                if not detail:
                    detail.append("columns out of order")
                raise ValueError(
                    f"{path}: columns must be {','.join(CSV_COLUMNS)}, got {','.join(header)} "
                    f"({'; '.join(detail)})"
                )
            rows = []
            for row in reader:
                if not row or all(not field.strip() for field in row):
                    continue  # a blank line, e.g. a trailing one
                if len(row) != len(CSV_COLUMNS):
                    raise ValueError(
                        f"{path}, line {reader.line_num}: {len(row)} fields, expected "
                        f"{len(CSV_COLUMNS)} ({','.join(CSV_COLUMNS)})"
                    )
                try:
                    rows.append(tuple(float(field) for field in row))
                except ValueError as exc:
                    raise ValueError(f"{path}, line {reader.line_num}: {exc}") from exc
        return cls.from_rows(label, rows)

    def to_csv(self, path: str | os.PathLike[str]) -> None:
        """Write the schedule as CSV (header :data:`CSV_COLUMNS`), atomically.

        The values are written with :func:`repr`, so :meth:`from_csv` reads back exactly the
        same floats. The file appears complete or not at all (:func:`rocket_env.io.atomic_open`).

        Parameters
        ----------
        path : str or os.PathLike
            Destination; its directory must exist.
        """
        with atomic_open(path, "w", newline="") as f:
            writer = csv.writer(f, lineterminator="\n")
            writer.writerow(CSV_COLUMNS)
            for row in zip(self.times_s, self.roll_gain, self.pitch_gain, strict=True):
                writer.writerow([repr(v) for v in row])


def _from_printed_blocks(name: str, *blocks: Sequence[tuple[float, float, float]]) -> GainSchedule:
    """Join a table printed in column blocks, rows ``(time_s, roll_gain, pitch_gain)``."""
    return GainSchedule.from_rows(name, [row for block in blocks for row in block])


# Table 6.1, "Selected Control Gain Values", as printed: (flight time s, roll, pitch/yaw).
_TABLE_6_1_LEFT = (
    (0.0, 20.0, 20.0),
    (0.5, 15.3, 20.0),
    (1.0, 10.7, 17.0),
    (1.5, 4.3, 8.3),
    (2.0, 2.8, 5.2),
    (2.5, 1.8, 3.2),
    (3.0, 1.2, 2.2),
    (3.5, 1.4, 2.2),
    (4.0, 1.6, 2.6),
    (4.5, 1.9, 3.2),
    (5.0, 2.2, 3.8),
    (5.5, 2.5, 4.4),
    (6.0, 2.8, 5.1),
    (6.5, 3.3, 5.7),
    (7.0, 3.8, 6.7),
    (7.5, 4.6, 7.6),
)
_TABLE_6_1_RIGHT = (
    (8.0, 5.7, 8.8),
    (8.5, 6.8, 10.8),
    (9.0, 8.5, 12.8),
    (9.5, 10.0, 16.0),
    (10.0, 11.8, 20.0),
    (10.5, 14.0, 20.0),
    (11.0, 20.0, 20.0),
    (11.5, 20.0, 20.0),
    (12.0, 20.0, 20.0),
    (12.5, 20.0, 20.0),
    (13.0, 20.0, 20.0),
    (13.5, 20.0, 20.0),
    (14.0, 20.0, 20.0),
    (14.5, 20.0, 20.0),
    (15.0, 20.0, 20.0),
)

# Table 7.2, "Proposed Gain Schedule", differs from Table 6.1 only in the roll gain at
# 0.0 s (1.0) and 0.5 s (5.3): "the initial second of roll gains are reduced" (§7.1). Every
# other row is printed the same in both tables.
_TABLE_7_2_LEFT = ((0.0, 1.0, 20.0), (0.5, 5.3, 20.0)) + _TABLE_6_1_LEFT[2:]
_TABLE_7_2_RIGHT = _TABLE_6_1_RIGHT

# Appendix D, "GAIN SELECTION": the MATLAB arrays as printed, 31 entries at 0, 0.5, ..., 15 s.
# fmt: off
_KR_I = (
    1.0, 2.0, 3.7, 4.3, 2.8, 1.8, 1.2, 1.4, 1.6, 1.9, 2.2,
    2.5, 2.8, 3.3, 3.8, 4.6, 5.7, 6.8, 8.5, 10.0, 11.8,
    14.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0,
)
_KP_I = (
    20.0, 20.0, 17.0, 8.3, 5.2, 3.2, 2.2, 2.2, 2.6, 3.2, 3.8,
    4.4, 5.1, 5.7, 6.7, 7.6, 8.8, 10.8, 12.8, 16.0, 20.0,
    20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 20.0,
)
# fmt: on
_APPENDIX_D_TIMES_S = tuple(0.5 * i for i in range(len(_KR_I)))  # every 0.5 s, exact in binary

THESIS_6_1 = _from_printed_blocks("thesis-6.1", _TABLE_6_1_LEFT, _TABLE_6_1_RIGHT)
"""Table 6.1, the initial schedule (flown on Table 3.1's stepped plan in Figs. 6.1, 6.5)."""

THESIS_7_2 = _from_printed_blocks("thesis-7.2", _TABLE_7_2_LEFT, _TABLE_7_2_RIGHT)
"""Table 7.2, the proposed schedule (with Table 7.1's ramped plan, Fig. 6.4)."""

THESIS_APPENDIX_D = GainSchedule("thesis-appendix-d", _APPENDIX_D_TIMES_S, _KR_I, _KP_I)
"""Appendix D's ``Kr_i`` / ``Kp_i``: roll 1.0, 2.0, 3.7 in the first second, unlike both
tables (docs/thesis-notes.md, §3)."""

SCHEDULES: dict[str, GainSchedule] = {
    s.name: s for s in (THESIS_6_1, THESIS_7_2, THESIS_APPENDIX_D)
}
"""The named schedules, by name. The CLI's ``--controller`` choices come from here."""


class ScheduledGainPolicy:
    """Open-loop gain schedule as a policy for ``RocketAttitude-v0`` in ``action_mode="gain"``.

    The action for observation ``obs`` is ``a = K(t) / 10 − 1`` per channel, the inverse of
    the env's ``K = 10 (a + 1)``, with ``K(t)`` from :meth:`GainSchedule.sample` at the flight
    time ``t`` of the observation.

    Parameters
    ----------
    schedule : GainSchedule or str
        The schedule, or the name of one in :data:`SCHEDULES`.
    lead_realization : {"zoh", "tustin", "continuous"}, optional
        The lead network the schedule is meant to be flown with (the env's
        ``lead_realization``, ``rocket_env.lead``): when given, ``baselines.run_episode``
        refuses an env that realises it otherwise. Default None: any env.

    Raises
    ------
    ValueError
        If `schedule` is a name not in :data:`SCHEDULES`, or `lead_realization` is not a
        realisation.

    Notes
    -----
    **Where the time comes from.** The policy reads the flight time from the observation,
    ``t = obs[8] · 15 s`` (``OBS_SCALES["time"]``), and keeps no step counter. The counter
    (``t = k · 0.1 s``, zeroed by :meth:`reset`) was the alternative; reading the time is the
    more robust of the two because a counter is silently wrong whenever the policy does not
    see every step of one episode from its start: a forgotten ``reset()``, a vector env that
    resets a finished episode by itself (Gymnasium's autoreset), one policy object serving
    several envs, or a rollout that starts from a saved mid-flight state. The time in the
    observation is always the env's own clock. Its only cost is float32 rounding (about
    1e-6 s), removed by snapping a time within 1e-4 s of a 0.1 s control instant onto that
    instant, so the gains equal Appendix D's samples. :meth:`reset` exists for the common
    policy interface and does nothing.

    The policy also accepts a batch of observations, shape ``(n, 10)``, and then returns
    actions of shape ``(n, 2)`` (one per env of a vector env).

    Examples
    --------
    >>> policy = ScheduledGainPolicy("thesis-appendix-d")
    >>> obs = np.zeros(10, dtype=np.float32)
    >>> obs[8] = np.float32(1.0 / 15.0)  # t = 1.0 s: K_R = 3.7, K_P = 17.0
    >>> policy(obs)
    array([-0.63,  0.7 ], dtype=float32)
    """

    action_mode = "gain"
    """The env action mode the policy's actions are meant for."""

    def __init__(self, schedule: GainSchedule | str, lead_realization: str | None = None) -> None:
        if isinstance(schedule, str):
            check_choice("schedule", schedule, sorted(SCHEDULES))
            schedule = SCHEDULES[schedule]
        if lead_realization is not None:
            check_choice("lead_realization", lead_realization, LEAD_REALIZATIONS)
        self.schedule: GainSchedule = schedule
        self.lead_realization = lead_realization

    def __repr__(self) -> str:
        lead = "" if self.lead_realization is None else f", {self.lead_realization!r}"
        return f"{type(self).__name__}({self.schedule.name!r}{lead})"

    def reset(self) -> None:
        """Start a new episode. The policy is stateless (see Notes), so this does nothing."""

    @staticmethod
    def flight_time(obs: npt.ArrayLike) -> np.ndarray:
        """The flight time (s) an observation (or a batch, shape ``(n, 10)``) carries.

        Parameters
        ----------
        obs : array_like
            Observation(s) of ``RocketAttitude-v0``, last axis of length 10.

        Returns
        -------
        numpy.ndarray
            Float64 time(s), shape ``obs.shape[:-1]``, snapped onto the 0.1 s control grid
            when within 1e-4 s of it.

        Raises
        ------
        ValueError
            If the last axis is not of length 10 or the time is not finite.
        """
        o = np.asarray(obs)
        if o.ndim not in (1, 2) or o.shape[-1] != len(OBS_NAMES):
            raise ValueError(
                f"obs must have shape ({len(OBS_NAMES)},) or (n, {len(OBS_NAMES)}), got {o.shape}"
            )
        t = o[..., _TIME_INDEX].astype(np.float64) * _TIME_SCALE_S
        if not np.all(np.isfinite(t)):
            raise ValueError(f"the observation's flight time is not finite: {t.tolist()}")
        k = np.rint(t / CONTROL_PERIOD_S)
        return np.where(np.abs(t - k * CONTROL_PERIOD_S) < _SNAP_TOL_S, k * CONTROL_PERIOD_S, t)

    def __call__(self, obs: npt.ArrayLike) -> np.ndarray:
        """The gain action for an observation.

        Parameters
        ----------
        obs : array_like
            Observation of shape ``(10,)``, or a batch ``(n, 10)``.

        Returns
        -------
        numpy.ndarray
            float32 action(s) in ``[-1, 1]``, shape ``(2,)`` or ``(n, 2)``:
            ``(K_R / 10 − 1, K_P / 10 − 1)``.
        """
        gains = self.schedule.sample(self.flight_time(obs))
        return (gains / (MAX_GAIN / 2.0) - 1.0).astype(np.float32)
