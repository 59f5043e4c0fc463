"""The benchmark's report: ``results.md``, its figures, and the short summary the CLI prints.

:func:`write_report` writes, from ``results.json``'s content (:func:`experiments.benchmark.run`):

==============================  ==========================================================
file                            content
==============================  ==========================================================
``results.md``                  "How to read this report", the headline table (per test
                                set and controller: beats thesis-7.2, P(improvement), IQM
                                IAE ratio and its interval, lost flights), then per set the
                                window metrics' IQMs and intervals, and the training cost
``trajectories_nominal.png``    every controller on the nominal set, both plans (seed 0 of
                                each agent), on the thesis's scales; a flight that leaves
                                them is clipped, a triangle marks where, and its legend
                                entry gives how far it goes
``iae_ratio.png``               the IQM IAE ratio and its interval, per test set
``window_metrics_<set>.png``    per test set, each window metric's IQM and interval, with
                                the settled share under each settling time
``performance_profile.png``     per test set, the fraction of units with IAE ratio <= tau
==============================  ==========================================================

The definitions are in ``docs/metrics.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments import stats
from rocket_env.io import atomic_open
from rocket_env.metrics import THESIS_WINDOWS, Trajectory

__all__ = [
    "PROFILE_TAU_RANGE",
    "headline_cells",
    "overview_table",
    "results_markdown",
    "summary_lines",
    "worse_line",
    "write_report",
]

PROFILE_TAU_RANGE = (0.1, 10.0)
"""The performance profiles' IAE-ratio axis covers at least this range, and every unit."""

_SET_TEXT = {
    "nominal": "the thesis rocket on both thesis plans (Table 7.1 ramped, Table 3.1 stepped)",
    "randomized": "randomized rockets, each on both thesis plans",
    "random-plans": "random flight plans, each on a randomized rocket; its window metrics "
    "are per channel (the mean over a flight's roll or pitch maneuvers)",
    "disturbed": "randomized rockets on both plans under a gust, turbulence, gyro noise, a "
    "measurement delay, a servo rate limit and fin mixing",
    "faults": "every named actuator fault on several rockets (the thesis rocket first), both plans",
}
_WINDOW_TEXT = {"pitch_up": "pitch-up", "pitch_return": "pitch-return"}
_WINDOW_LENGTH_S = {w.name: w.end_s - w.start_s for w in THESIS_WINDOWS}


def _windows(results: Mapping[str, Any], set_name: str) -> tuple[list[str], str]:
    """The windows (or channels) a set is scored by, and their captions' names."""
    entry = results["statistics"][results["reference"]][set_name]
    names = list(entry["windows"])
    if entry["windows_are"] == "channels":
        return names, "maneuvers"
    return names, ""


def _window_caption(w: str, kind: str) -> str:
    return f"{_WINDOW_TEXT.get(w, w)} {kind}".strip()


_METRIC_TEXT = {
    "overshoot_deg": ("overshoot", "°"),
    "settling_time_s": ("settling", "s"),
    "steady_state_error_deg": ("ss error", "°"),
}


def _num(x: float | None, digits: int) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.{digits}f}"


def _interval(entry: Mapping[str, Any], digits: int) -> str:
    """``iqm [low, high]``, or the IQM alone when there is no interval."""
    text = _num(entry["iqm"], digits)
    bounds = _bounds(entry)
    if bounds is None:
        return text
    return f"{text} [{bounds[0]:.{digits}f}, {bounds[1]:.{digits}f}]"


def _lost(entry: Mapping[str, Any]) -> str:
    lost = entry["lost_flights"]
    units = entry["runs"] * entry["flights"]
    return "—" if lost is None else f"{lost}/{units}"


def _controllers(results: Mapping[str, Any]) -> list[str]:
    return list(results["statistics"])


def _set_names(results: Mapping[str, Any]) -> list[str]:
    return list(results["sets"])


def _how_to_read(results: Mapping[str, Any]) -> list[str]:
    budget = results["budget"]
    sets = results["sets"]
    reference = results["reference"]
    lines = [
        "## How to read this report",
        "",
        f"Every controller flies the same held-out flights, and each flight is compared with "
        f"**{reference}** (the thesis's Table 7.2 design) on the same flight. The agents "
        "trained on a new randomized rocket and a new random flight plan every episode and "
        "chose their best model on a validation set of their own; no test flight was ever "
        "trained on or used to choose a model. The definitions are in `docs/metrics.md`.",
        "",
        "**Test sets** (flights at this budget):",
        "",
    ]
    lines += [f"- `{name}` ({len(flights)}): {_SET_TEXT[name]}." for name, flights in sets.items()]
    lines += [
        "",
        f"**Unit**: one flight of one run. A classical controller is deterministic and has "
        f"one run; an agent has one run per training seed ({budget['seeds']} here), so a set "
        "of F flights holds F units of a classical controller and F × seeds of an agent."
        + (
            " A `pretrained-NAME` controller is a model that ships with the package "
            "(`agents/pretrained_models/NAME/README.md`, its card), flown without training: "
            "one run."
            if results.get("pretrained")
            else ""
        ),
        "",
        "**Columns and symbols**:",
        "",
        f"- **beats {reference}**: the share of units that are no worse than {reference} on "
        "the same flight on overshoot, settling time and steady-state error, in every window "
        "(a tie counts as no worse; not settling is worse than any settling time).",
        f"- **P(improvement)**: the probability that a run of the controller has a lower IAE "
        f"than {reference} on a flight of the set, ties counted 1/2, averaged over the "
        f"flights. 0.5 is no difference ({reference} against itself), 1 is better on every "
        "flight.",
        f"- **IAE ratio**: a unit's IAE (°·s, summed over the windows) over {reference}'s on "
        "the same flight; below 1 is better.",
        "- **IQM**: the interquartile mean over the units, the mean of their middle half; a "
        "few diverging flights move it less than they would move a mean.",
        "- **[low, high]**: the 95 % interval of the IQM from a stratified bootstrap that "
        "resamples the set's flights and, for an agent, its training seeds (percentile "
        "method). It stays inside the metric's range; none is given for a single unit.",
        "- **not settled**: a window whose response is not inside the 5 % band from some "
        "instant to the window's end. It is counted, not dropped: it enters the settling "
        "statistics at the window's length (5 s), and **settled** gives the share of units "
        "that did settle.",
        "- **lost flights**: units in which the env reports a loss of control "
        '(`info["lost_control"]`); — where the env does not report it.',
        "",
        "**Figures** (beside this file):",
        "",
        "- `trajectories_nominal.png`: every controller on the nominal set, both plans (an "
        "agent's seed 0), on the thesis's scales; a triangle marks where a flight leaves them "
        "and its legend entry says how far it goes.",
        "- `iae_ratio.png`: the headline's IQM IAE ratios and intervals, on a log axis.",
        "- `window_metrics_<set>.png`: each window metric's IQM and interval per set, with "
        "the settled share under each settling time.",
        f"- `performance_profile.png`: per set, the fraction of units with an IAE ratio of at "
        f"most tau; a curve above another is better, and {reference}'s is a step at tau = 1.",
        "",
    ]
    return lines


def _headline(results: Mapping[str, Any]) -> list[str]:
    reference = results["reference"]
    lines = [
        "## Headline",
        "",
        f"| test set | controller | beats {reference} | P(improvement) | "
        "IQM IAE ratio [95 % CI] | lost flights |",
        "|---|---|---|---|---|---|",
    ]
    for set_name in _set_names(results):
        first = True
        for controller in _controllers(results):
            entry = results["statistics"][controller].get(set_name)
            if entry is None:
                continue
            cells = headline_cells(controller, entry, reference)
            lines.append("| " + " | ".join([f"`{set_name}`" if first else "", *cells]) + " |")
            first = False
    return [*lines, ""]


def headline_cells(controller: str, entry: Mapping[str, Any], reference: str) -> list[str]:
    """A controller's cells of the headline on one test set, from its summary
    entry: its name, the share of flights that beat `reference`, P(improvement), the IQM IAE
    ratio with its 95 % interval, and the lost flights (of its units). The reference's own
    shares are ``—``."""
    is_ref = controller == reference
    return [
        controller,
        "—" if is_ref else f"{entry['beats_fraction']:.0%}",
        "—" if is_ref else f"{entry['p_improvement']:.2f}",
        _interval(entry["metrics"]["iae_ratio"], 2),
        _lost(entry),
    ]


def worse_line(entry: Mapping[str, Any], top: int = 3) -> str:
    """What keeps a controller from beating the reference on a set, from its summary entry's
    ``worse_fraction`` (:func:`experiments.benchmark_scores.worse_fractions`): its `top`
    window metrics by the share of flights worse there, largest first, as ``"pitch_up ss
    error 78%, pitch_return overshoot 28%"`` (a window a flight did not reach: ``"roll not
    reached 5%"``); ``"nowhere"`` when no flight is worse, ``"not counted"`` for an entry from
    before the statistics counted them."""
    if "worse_fraction" not in entry:
        return "not counted"
    worse = sorted(
        ((share, key) for key, share in entry["worse_fraction"].items() if share > 0),
        key=lambda pair: -pair[0],
    )[:top]
    parts = []
    for share, key in worse:
        window, metric = key.rsplit(".", 1)
        text = "not reached" if metric == "missed" else _METRIC_TEXT[metric][0]
        parts.append(f"{window} {text} {share:.0%}")
    return ", ".join(parts) or "nowhere"


def overview_table(results: Mapping[str, Any]) -> list[str]:
    """The headline at a glance, a Markdown table: a row per controller, a column per test
    set, each cell the share of its flights that beat the reference and its IQM IAE ratio
    to the reference (below 1 is better). The README's headline is this table of the
    published ``standard`` run."""
    sets = _set_names(results)
    reference = results["reference"]
    lines = [
        "| controller | " + " | ".join(f"`{s}`" for s in sets) + " |",
        "|---|" + "---|" * len(sets),
    ]
    for controller in _controllers(results):
        cells = []
        for s in sets:
            entry = results["statistics"][controller].get(s)
            if entry is None:
                cells.append("")
                continue
            ratio = _num(entry["metrics"]["iae_ratio"]["iqm"], 2)
            beat = "—" if controller == reference else f"{entry['beats_fraction']:.0%}"
            cells.append(f"{beat} · {ratio}")
        lines.append(f"| {controller} | " + " | ".join(cells) + " |")
    return lines


def _window_table(results: Mapping[str, Any], set_name: str) -> list[str]:
    head = ["controller"]
    windows, kind = _windows(results, set_name)
    for w in windows:
        caption = _window_caption(w, kind)
        head += [f"{caption} {text} ({unit})" for text, unit in _METRIC_TEXT.values()]
    head += ["IAE (°·s)", "at flap limit (s)"]
    note = (
        [
            "Its flights have different maneuvers (random plans): each column is the mean over "
            "a flight's maneuvers of that channel.",
            "",
        ]
        if kind
        else []
    )
    lines = [
        f"### `{set_name}`",
        "",
        *note,
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for controller in _controllers(results):
        entry = results["statistics"][controller].get(set_name)
        if entry is None:
            continue
        m = entry["metrics"]
        row = [controller]
        for w in windows:
            for metric in _METRIC_TEXT:
                key = f"{w}.{metric}"
                if key not in m:
                    row.append("n/a")
                    continue
                cell = _interval(m[key], 2 if metric == "steady_state_error_deg" else 1)
                if metric == "settling_time_s":
                    cell += f" · {entry['settled_fraction'][w]:.0%} settled"
                row.append(cell)
        row += [_interval(m["iae_deg_s"], 1), _interval(m["time_at_flap_limit_s"], 2)]
        lines.append("| " + " | ".join(row) + " |")
    return [*lines, ""]


def _training(results: Mapping[str, Any]) -> list[str]:
    cost = results["training_cost_per_seed"]
    if not cost:
        return []
    lines = [
        "## Training",
        "",
        "Each agent trained on the training distribution (a randomized rocket and a random "
        "flight plan every episode) with its default config (`agents/config.py`), one run "
        "per seed, and flew the model that did best on the validation set.",
        "",
        "| agent | seeds | env steps per seed | wall time per seed |",
        "|---|---|---|---|",
    ]
    seeds = results["budget"]["seeds"]
    for name, c in cost.items():
        lines.append(f"| {name} | {seeds} | {c['env_steps']:.0f} | {c['wall_time_s']:.0f} s |")
    return [*lines, ""]


def results_markdown(results: Mapping[str, Any]) -> str:
    """``results.md`` from ``results.json``'s content."""
    budget = results["budget"]["name"]
    lines = [f"# Benchmark results ({budget} budget)", ""]
    lines += _how_to_read(results)
    lines += _headline(results)
    lines += [
        "## Window metrics",
        "",
        "Per test set, the IQM of each metric over the units, with its 95 % interval; "
        "settling times count a window that does not settle at its length.",
        "",
    ]
    for set_name in _set_names(results):
        lines += _window_table(results, set_name)
    lines += _worse_section(results)
    lines += _training(results)
    return "\n".join(lines)


def _worse_section(results: Mapping[str, Any]) -> list[str]:
    """Per test set, what keeps each controller from beating the reference: its three window
    metrics with the most units worse (:func:`worse_line`). Empty for results from before
    the statistics counted them."""
    reference = results["reference"]
    sets = _set_names(results)
    controllers = [c for c in _controllers(results) if c != reference]
    stats = results["statistics"]
    if not all("worse_fraction" in e for c in controllers for e in stats[c].values()):
        return []
    lines = [
        f"## Where they lose to {reference}",
        "",
        f"A unit that does not beat {reference} is worse than it in at least one window "
        "metric, or does not reach a window. Per test set, each controller's three window "
        f"metrics with the largest share of units worse there than {reference}'s flight "
        '("worse" in `docs/metrics.md`; on random plans per channel); a unit may be worse in '
        "several.",
        "",
        "| controller | " + " | ".join(f"`{s}`" for s in sets) + " |",
        "|---|" + "---|" * len(sets),
    ]
    for controller in controllers:
        cells = []
        for s in sets:
            entry = stats[controller].get(s)
            cells.append("" if entry is None else worse_line(entry).replace(", ", "<br>"))
        lines.append(f"| {controller} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def summary_lines(results: Mapping[str, Any], out: Path) -> list[str]:
    """At most ~20 lines for the terminal (and one per retried attempt): the jobs and the
    failed attempts that ran again, then each controller's IQM IAE ratio on every test set,
    then where the report is."""
    jobs = results["jobs"]
    retried = results["retried"]
    return [
        f"benchmark ({results['budget']['name']}): {sum(jobs.values())} jobs, "
        f"{jobs['finished']} run, {jobs['reused']} reused, {jobs['failed']} failed; "
        f"{results['wall_time_s']:.0f} s",
        f"{len(retried)} failed attempt{'s' * (len(retried) != 1)} retried",
        *(f"  {r['name']} (attempt {r['attempt']}): {r['error']}" for r in retried),
        *_ratio_lines(results),
        f"report: {out / 'results.md'}",
    ]


def _ratio_lines(results: Mapping[str, Any]) -> list[str]:
    """Each controller's IQM IAE ratio on every test set, a table under a title."""
    sets = _set_names(results)
    lines = [f"IQM IAE ratio to {results['reference']} (below 1 is better), per test set:"]
    width = max(len(c) for c in _controllers(results))
    lines.append(" " * width + "".join(f"  {s:>12}" for s in sets))
    for controller in _controllers(results):
        cells = [
            _num(results["statistics"][controller][s]["metrics"]["iae_ratio"]["iqm"], 2)
            for s in sets
        ]
        lines.append(f"{controller:<{width}}" + "".join(f"  {c:>12}" for c in cells))
    return lines


# --- figures ------------------------------------------------------------------------------


def _figure(width: float, height: float) -> Any:
    from rocket_env.figures import new_figure

    return new_figure((width, height))


def _colors(names: Sequence[str]) -> dict[str, Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return {name: cmap(i % 10) for i, name in enumerate(names)}


# The thesis's scales (its Figs. 6.4 and 6.6): a flight that leaves them is clipped there,
# and a triangle marks where it leaves, with its extreme angle in the legend.
_TRAJECTORY_LIMITS = {"roll": (-30.0, 150.0), "pitch": (-10.0, 30.0)}


def _trajectories_figure(
    nominal: Mapping[str, Mapping[str, Trajectory]], names: Sequence[str]
) -> Any:
    flights = sorted({f for by_flight in nominal.values() for f in by_flight})
    fig = _figure(5.5 * len(flights), 7.0)
    axes = fig.subplots(2, len(flights), sharex=True, squeeze=False)
    colors = _colors(names)
    for col, flight in enumerate(flights):
        first = next(by[flight] for by in nominal.values() if flight in by)
        for row, channel in enumerate(("roll", "pitch")):
            ax = axes[row, col]
            low, high = _TRAJECTORY_LIMITS[channel]
            cmd = getattr(first, f"{channel}_cmd_deg")
            ax.plot(first.time_s, cmd, "k--", lw=1.0, label="command")
            for name in names:
                tr = nominal.get(name, {}).get(flight)
                if tr is None:
                    continue
                angle = getattr(tr, f"{channel}_deg")
                out = np.flatnonzero((angle < low) | (angle > high))
                label = name
                if out.size:
                    k = int(out[0])
                    edge = high if angle[k] > high else low
                    ax.plot(
                        [tr.time_s[k]],
                        [edge],
                        "^" if edge == high else "v",
                        color=colors[name],
                        mec="k",
                        ms=9,
                        clip_on=False,
                        zorder=5,
                    )
                    extreme = float(angle[np.argmax(np.abs(angle))])
                    label = (
                        f"{name} (off scale from {tr.time_s[k]:.1f} s, reaches {extreme:+,.0f}°)"
                    )
                ax.plot(tr.time_s, angle, lw=1.2, color=colors[name], label=label)
            ax.set_ylim(low, high)
            ax.set_ylabel(f"{channel} (deg)")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=6, ncol=2, loc="lower right" if channel == "roll" else "upper left")
            if row == 0:
                ax.set_title(flight.replace("nominal-", "nominal rocket, ") + " plan")
        axes[1, col].set_xlabel("flight time (s)")
    fig.suptitle(
        "Every controller on the nominal set (agents: seed 0), on the thesis's scales; a "
        "triangle marks where a flight leaves them",
        fontsize=10,
    )
    return fig


def _bounds(e: Mapping[str, Any]) -> tuple[float, float] | None:
    """The interval of an IQM entry, or None when it has none (a single unit)."""
    low, high = e.get("ci_low"), e.get("ci_high")
    if low is None or high is None or not (math.isfinite(low) and math.isfinite(high)):
        return None
    return float(low), float(high)


def _interval_points(
    ax: Any, entries: Sequence[Mapping[str, Any] | None], positions: Sequence[float], color: Any
) -> None:
    for y, e in zip(positions, entries, strict=True):
        if e is None or e["iqm"] is None:
            continue
        bounds = _bounds(e)
        if bounds is not None:
            ax.plot(bounds, [y, y], color=color, lw=2.0, solid_capstyle="butt")
        ax.plot([e["iqm"]], [y], "o", color=color, ms=5)


def _iae_ratio_figure(results: Mapping[str, Any]) -> Any:
    sets, names = _set_names(results), _controllers(results)
    fig = _figure(3.2 * len(sets), 0.35 * len(names) + 1.5)
    axes = fig.subplots(1, len(sets), sharey=True, squeeze=False)[0]
    colors = _colors(names)
    y = np.arange(len(names))[::-1]
    for ax, set_name in zip(axes, sets, strict=True):
        for name, pos in zip(names, y, strict=True):
            entry = results["statistics"][name].get(set_name)
            _interval_points(
                ax, [None if entry is None else entry["metrics"]["iae_ratio"]], [pos], colors[name]
            )
        ax.axvline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_title(set_name, fontsize=9)
        ax.set_xlabel("IQM IAE ratio (log)")
        ax.grid(alpha=0.3, which="both", axis="x")
    axes[0].set_yticks(y)
    axes[0].set_yticklabels(names, fontsize=8)
    fig.suptitle(
        f"IQM of the IAE ratio to {results['reference']} with its 95 % interval "
        "(dashed: equal IAE; left is better)",
        fontsize=10,
    )
    return fig


def _window_metrics_figure(results: Mapping[str, Any], set_name: str) -> Any:
    names = [n for n in _controllers(results) if set_name in results["statistics"][n]]
    windows, kind = _windows(results, set_name)
    fig = _figure(4.0 * len(windows), 8.5)
    axes = fig.subplots(len(_METRIC_TEXT), len(windows), sharex=True, squeeze=False)
    colors = _colors(_controllers(results))
    x = np.arange(len(names))
    for row, (metric, (text, unit)) in enumerate(_METRIC_TEXT.items()):
        for col, w in enumerate(windows):
            ax = axes[row, col]
            key = f"{w}.{metric}"
            for i, name in enumerate(names):
                entry = results["statistics"][name][set_name]
                e = entry["metrics"].get(key)
                if e is None:
                    continue
                low, high = _bounds(e) or (e["iqm"], e["iqm"])
                ax.errorbar(
                    [i],
                    [e["iqm"]],
                    yerr=[[e["iqm"] - low], [high - e["iqm"]]],
                    fmt="o",
                    color=colors[name],
                    capsize=3,
                    ms=5,
                )
                if metric == "settling_time_s":
                    ax.annotate(
                        f"{entry['settled_fraction'][w]:.0%}",
                        (i, 0.0),
                        xytext=(0, 2),
                        textcoords="offset points",
                        ha="center",
                        fontsize=7,
                    )
            if metric == "settling_time_s":
                length = None if kind else _WINDOW_LENGTH_S.get(w)
                if length is not None:  # a thesis window: "not settled" sits on this line
                    ax.axhline(length, color="0.4", ls="--", lw=0.8)
                    ax.text(-0.4, length, f"not settled ({length:.0f} s)", va="bottom", fontsize=7)
                    ax.set_ylim(-0.3, length * 1.15)
            else:
                # Linear up to 1 unit, logarithmic beyond: a lost channel's 500° stays in
                # view beside a good controller's 0.5°.
                ax.set_yscale("symlog", linthresh=1.0)
                ax.set_ylim(bottom=0.0)
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(_window_caption(w, kind), fontsize=9)
            if col == 0:
                ax.set_ylabel(f"{text} ({unit})")
    for ax in axes[-1]:
        ax.set_xticks(x)
        ax.set_xticklabels(names, rotation=60, fontsize=7)
    fig.suptitle(
        f"{set_name}: IQM and 95 % interval per window (symlog: linear below 1, logarithmic "
        "above); under each settling time the share of units that settled (an unsettled "
        "window counts at the window's length)",
        fontsize=10,
    )
    return fig


def _profile_taus(results: Mapping[str, Any]) -> np.ndarray:
    """Log-spaced thresholds from 0.1 (or below the smallest ratio) to past the largest
    ratio, so that every curve reaches 1 on the axes."""
    ratios = [
        r
        for by_set in results["statistics"].values()
        for entry in by_set.values()
        for row in entry["iae_ratios"]
        for r in row
    ]
    low = min(PROFILE_TAU_RANGE[0], 0.9 * min(ratios))
    high = max(PROFILE_TAU_RANGE[1], 1.1 * max(ratios))
    return np.geomspace(low, high, 400)


def _profile_figure(results: Mapping[str, Any]) -> Any:
    sets, names = _set_names(results), _controllers(results)
    taus = _profile_taus(results)
    fig = _figure(3.3 * len(sets) + 1.6, 3.6)
    axes = fig.subplots(1, len(sets), squeeze=False, sharey=True)[0]
    colors = _colors(names)
    for ax, set_name in zip(axes, sets, strict=True):
        for name in names:
            entry = results["statistics"][name].get(set_name)
            if entry is None:
                continue
            frac = stats.performance_profile(entry["iae_ratios"], taus)
            ax.step(taus, frac, where="post", color=colors[name], lw=1.3, label=name)
        ax.axvline(1.0, color="k", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_xlim(taus[0], taus[-1])
        ax.set_ylim(-0.02, 1.02)
        ax.set_title(set_name, fontsize=9)
        ax.set_xlabel(f"tau: IAE ratio to {results['reference']}")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("fraction of units with ratio ≤ tau")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", fontsize=7)
    fig.suptitle(
        "Performance profiles: the fraction of units with at most tau times the reference's "
        "IAE; higher and further left is better",
        fontsize=10,
    )
    return fig


def write_report(
    results: Mapping[str, Any],
    nominal: Mapping[str, Mapping[str, Trajectory]],
    out: Path,
) -> None:
    """Write ``results.md`` and the figures of the module's table into `out`.

    Parameters
    ----------
    results : mapping
        ``results.json``'s content.
    nominal : mapping
        Each controller's trajectories on the nominal set, by controller and flight.
    out : pathlib.Path
        The benchmark's output directory.
    """
    from rocket_env.figures import save_png

    with atomic_open(out / "results.md", "w") as fh:
        fh.write(results_markdown(results))
    names = _controllers(results)
    if nominal:
        save_png(_trajectories_figure(nominal, names), out / "trajectories_nominal.png")
    save_png(_iae_ratio_figure(results), out / "iae_ratio.png")
    for set_name in _set_names(results):
        save_png(_window_metrics_figure(results, set_name), out / f"window_metrics_{set_name}.png")
    save_png(_profile_figure(results), out / "performance_profile.png")
