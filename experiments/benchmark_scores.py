"""The benchmark's scores and statistics: each flight's scores against thesis-7.2's on the
same flight (:func:`unit_metrics`, ``docs/metrics.md``), and every controller's statistics
on every test set (:func:`summarize`, with :mod:`experiments.stats`)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from experiments import stats
from experiments.benchmark_flying import Episode
from rocket_env.metrics import SCORED_METRICS, beats, worse_metrics

__all__ = ["REFERENCE", "summarize", "unit_metrics", "worse_fractions"]

REFERENCE = "thesis-7.2"  # the thesis's final design, the one to beat


def _iae(metrics: Mapping[str, Mapping[str, Any]]) -> float:
    return float(sum(m["iae_deg_s"] for m in metrics.values()))


def unit_metrics(
    episode: Episode,
    reference: Mapping[str, Mapping[str, Any]],
    by_channel: bool = False,
) -> dict[str, float]:
    """The scores of one flight of one run (``docs/metrics.md``).

    Per window ``w``: ``"w.overshoot_deg"``, ``"w.settling_time_s"`` (the window's length
    when it does not settle), ``"w.steady_state_error_deg"`` and ``"w.settled"`` (1 or 0).
    With `by_channel` (a set whose flights have different windows, as random plans do),
    ``w`` is a channel, ``"roll"`` or ``"pitch"``, and each score the mean over the flight's
    windows of that channel. For the flight: ``iae_deg_s`` (the windows' sum),
    ``time_at_flap_limit_s`` (the windows' sum) and ``iae_ratio``, its IAE over the
    `reference`'s (the same flight's metrics by window).
    """
    groups: dict[str, list[dict[str, float]]] = {}
    for w, m in episode.metrics.items():
        key = episode.windows[w]["channel"] if by_channel else w
        settled = bool(m["settled"])
        groups.setdefault(key, []).append(
            {
                "overshoot_deg": float(m["overshoot_deg"]),
                "settling_time_s": (
                    float(m["settling_time_s"]) if settled else episode.windows[w]["length_s"]
                ),
                "steady_state_error_deg": float(m["steady_state_error_deg"]),
                "settled": float(settled),
            }
        )
    out = {
        f"{key}.{score}": float(np.mean([s[score] for s in scores]))
        for key, scores in groups.items()
        for score in (*SCORED_METRICS, "settled")
    }
    out["iae_deg_s"] = _iae(episode.metrics)
    out["time_at_flap_limit_s"] = float(
        sum(m["time_at_flap_limit_s"] for m in episode.metrics.values())
    )
    out["iae_ratio"] = out["iae_deg_s"] / _iae(reference)
    return out


def summarize(
    episodes: Sequence[Episode], *, n_resamples: int = stats.N_RESAMPLES
) -> dict[str, dict[str, Any]]:
    """The statistics of every controller on every test set, against thesis-7.2
    (``docs/metrics.md``).

    For each controller and set: ``runs`` and ``flights`` (the units are runs × flights),
    ``beats_fraction`` (the share of units that beat thesis-7.2's flight),
    ``worse_fraction`` (:func:`worse_fractions`: what keeps the others from it), ``p_improvement``
    (P(IAE < thesis-7.2's IAE), :func:`experiments.stats.probability_of_improvement`),
    ``lost_flights`` (units that lost control; None while the env does not say),
    ``settled_fraction`` per window, and ``metrics``: for every score of
    :func:`unit_metrics` (``iae_ratio``, ``iae_deg_s``, ``time_at_flap_limit_s`` and the
    per-window ones) its ``iqm`` with the 95 % stratified bootstrap interval ``ci_low``,
    ``ci_high`` (:func:`experiments.stats.iqm_interval`). Keyed ``[controller][set]``.

    Raises
    ------
    ValueError
        If thesis-7.2 did not fly a set, or a run of a controller misses one of its flights.
    """
    by_set: dict[str, list[Episode]] = {}
    for e in episodes:
        by_set.setdefault(e.set, []).append(e)
    out: dict[str, dict[str, Any]] = {}
    for set_name, eps in by_set.items():
        ref_eps = [e for e in eps if e.controller == REFERENCE]
        if not ref_eps:
            raise ValueError(f"{REFERENCE} did not fly the {set_name} set")
        reference = {e.flight: e.metrics for e in ref_eps}
        flights = list(reference)
        # Flights with different windows (random plans) are compared channel by channel.
        by_channel = len({tuple(e.windows) for e in ref_eps}) > 1
        cells: dict[str, dict[tuple[int | None, str], Episode]] = {}
        for e in eps:
            cells.setdefault(e.controller, {})[e.seed, e.flight] = e
        ref_iae = np.array([[_iae(reference[f]) for f in flights]])
        for controller, flown in cells.items():
            runs = sorted({seed for seed, _ in flown}, key=lambda s: -1 if s is None else s)
            missing = [(s, f) for s in runs for f in flights if (s, f) not in flown]
            if missing:
                raise ValueError(f"{controller} misses flights of the {set_name} set: {missing}")
            grid = [[flown[s, f] for f in flights] for s in runs]  # runs × flights
            units = [
                [unit_metrics(e, reference[e.flight], by_channel) for e in row] for row in grid
            ]
            matrix = _score_matrices(units)
            lost = [e.lost_control for row in grid for e in row]
            beat = [beats(e.metrics, reference[e.flight]) for row in grid for e in row]
            worse = worse_fractions([e for row in grid for e in row], reference, by_channel)
            windows = [k.split(".")[0] for k in matrix if k.endswith(".settled")]
            out.setdefault(controller, {})[set_name] = {
                "runs": len(runs),
                "flights": len(flights),
                "windows": windows,
                "windows_are": "channels" if by_channel else "windows",
                "beats_fraction": float(np.mean(beat)),
                "worse_fraction": worse,
                "p_improvement": stats.probability_of_improvement(matrix["iae_deg_s"], ref_iae),
                "lost_flights": None if None in lost else sum(bool(x) for x in lost),
                "settled_fraction": {w: float(matrix[f"{w}.settled"].mean()) for w in windows},
                "metrics": {
                    k: dict(
                        zip(
                            ("iqm", "ci_low", "ci_high"),
                            stats.iqm_interval(v, n_resamples=n_resamples),
                            strict=True,
                        )
                    )
                    for k, v in matrix.items()
                    if not k.endswith(".settled")
                },
                "iae_ratios": matrix["iae_ratio"].tolist(),  # runs × flights, for the profiles
            }
    return out


def worse_fractions(
    episodes: Sequence[Episode],
    reference: Mapping[str, Mapping[str, Mapping[str, Any]]],
    by_channel: bool = False,
) -> dict[str, float]:
    """For each window and metric of the rule that :func:`rocket_env.metrics.beats` applies,
    the share of `episodes` that are worse there than `reference`'s flight (its metrics by
    window, keyed by flight name): ``{"w.metric": share}`` for every window ``w`` of the
    reference's flights (a channel, ``"roll"`` or ``"pitch"``, with `by_channel`: a flight
    counts once when any of its windows of that channel is worse), metrics as
    :data:`rocket_env.metrics.SCORED_METRICS`, in that order, and ``"w.missed"`` where some
    flight did not cover the window (:func:`rocket_env.metrics.worse_metrics`). A flight
    that beats the reference counts nowhere; one that does not counts in at least one key.
    This is what keeps a controller's ``beats_fraction`` down (``docs/metrics.md``).
    """

    def key(e: Episode, w: str) -> str:
        return str(e.windows[w]["channel"]) if by_channel else w

    counts = {
        f"{key(e, w)}.{m}": 0 for e in episodes for w in reference[e.flight] for m in SCORED_METRICS
    }
    for e in episodes:
        for k in {f"{key(e, w)}.{m}" for w, m in worse_metrics(e.metrics, reference[e.flight])}:
            counts[k] = counts.get(k, 0) + 1
    return {k: c / len(episodes) for k, c in counts.items()}


def _score_matrices(units: Sequence[Sequence[Mapping[str, float]]]) -> dict[str, np.ndarray]:
    """Each score's ``(runs, flights)`` matrix over the flights that have it: a window (or
    channel) a flight does not have, because its plan has no such maneuver or it reaches
    apogee first, leaves that flight out of that window's scores, in every run alike (the
    windows are the plan's and the rocket's, not the controller's)."""
    keys = list(dict.fromkeys(k for row in units for u in row for k in u))
    out = {}
    for k in keys:
        cols = [j for j in range(len(units[0])) if all(k in row[j] for row in units)]
        if cols:
            out[k] = np.array([[row[j][k] for j in cols] for row in units])
    return out
