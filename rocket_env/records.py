"""The files every run writes, in one format: ``metrics.json``, ``trajectory.csv``, and the
package versions recorded beside every result.

``rocket-attitude simulate`` (classical controllers), ``rocket-attitude evaluate`` (trained
agents) and the benchmark all write through these functions, atomically
(:func:`rocket_env.io.atomic_open`).
"""

from __future__ import annotations

import csv
import importlib.metadata
import json
import platform
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rocket_env.io import atomic_open
from rocket_env.metrics import Trajectory, WindowMetrics
from rocket_env.plans import FlightPlan

__all__ = [
    "TRAJECTORY_COLUMNS",
    "flight_summary",
    "package_versions",
    "write_json",
    "write_trajectory_csv",
]

TRAJECTORY_COLUMNS = (
    "time_s",
    "roll_deg",
    "roll_cmd_deg",
    "pitch_deg",
    "pitch_cmd_deg",
    "roll_flap_deg",
    "pitch_flap_deg",
    "altitude_ft",
    "velocity_fps",
    "qbar_psf",
)
"""Columns of ``trajectory.csv``: degrees, feet, seconds, lbf/ft^2."""


def flight_summary(
    plan: FlightPlan, metrics: Mapping[str, WindowMetrics], final_info: Mapping[str, Any]
) -> dict[str, Any]:
    """The entries of ``metrics.json`` that describe one flight beside its ``windows``: the
    plan flown (``flight_plan``, ``FlightPlan.as_dict()``), whether and when it lost control
    (``lost_control``, ``lost_control_time_s``, from its last step's info) and the spans of
    the windows scored (``window_definitions``)."""
    return {
        "flight_plan": plan.as_dict(),
        "lost_control": bool(final_info["lost_control"]),
        "lost_control_time_s": final_info["lost_control_time_s"],
        "window_definitions": {
            w.name: {"channel": w.channel, "start_s": w.start_s, "end_s": w.end_s}
            for w in plan.windows
            if w.name in metrics
        },
    }


# Distributions whose versions a run records beside its results (None when not installed).
VERSIONED = (
    "rocket-attitude",
    "gymnasium",
    "numpy",
    "scipy",
    "control",
    "matplotlib",
    "stable-baselines3",
    "sb3-contrib",
    "torch",
    "tensorboard",
)


def package_versions() -> dict[str, str | None]:
    """Python's version and those of the distributions a result depends on (None if absent)."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for dist in VERSIONED:
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


def write_json(path: Path, data: Mapping[str, Any]) -> None:
    """Write ``data`` as strict JSON (no NaN) at ``path``, atomically."""
    with atomic_open(path) as f:
        # allow_nan=False: a NaN would make the file invalid JSON; WindowMetrics.as_dict
        # already turns a missing settling time into null.
        json.dump(data, f, indent=2, allow_nan=False)
        f.write("\n")


def write_trajectory_csv(path: Path, traj: Trajectory, infos: Sequence[Mapping[str, Any]]) -> None:
    """Write ``trajectory.csv``: the trajectory and, from the info dicts, altitude, velocity
    and dynamic pressure, one row per control sample (``repr`` floats, exact round trip)."""
    if len(infos) != traj.time_s.size:
        raise RuntimeError(
            f"{len(infos)} info dicts for {traj.time_s.size} trajectory samples: "
            "the rollout and the env's record disagree"
        )
    info_times = np.array([info["time_s"] for info in infos])
    if not np.allclose(info_times, traj.time_s, rtol=0.0, atol=1e-9):
        raise RuntimeError("the info dicts' times differ from the trajectory's")
    columns = {
        "time_s": traj.time_s,
        "roll_deg": traj.roll_deg,
        "roll_cmd_deg": traj.roll_cmd_deg,
        "pitch_deg": traj.pitch_deg,
        "pitch_cmd_deg": traj.pitch_cmd_deg,
        "roll_flap_deg": traj.roll_flap_deg,
        "pitch_flap_deg": traj.pitch_flap_deg,
        "altitude_ft": np.array([info["altitude_ft"] for info in infos]),
        "velocity_fps": np.array([info["velocity_fps"] for info in infos]),
        "qbar_psf": np.array([info["qbar_psf"] for info in infos]),
    }
    with atomic_open(path, "w", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(TRAJECTORY_COLUMNS)
        for i in range(traj.time_s.size):
            # repr: the shortest text that reads back as the same float.
            writer.writerow([repr(float(columns[c][i])) for c in TRAJECTORY_COLUMNS])
