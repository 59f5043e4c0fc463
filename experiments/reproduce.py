"""The thesis reproduced: the design of §5 and the flights of §6 rerun, each claim checked.

``rocket-attitude reproduce --out DIR`` calls :func:`reproduce`: it flies the thesis's
schedules on the thesis's plans through ``RocketAttitude-v0``, draws each figure of §6 as the
thesis does (angle against command), and writes ``claims.md`` and ``claims.json``, one row a
claim: what the thesis says, the number it gives, what this code gives, and whether they agree.

Two figures need an interpretation, as the thesis describes them only in words:

* Fig. 6.2, "ramping gain values from zero until burnout and inputting a constant gain value
  until burnout": the roll gain ramps from 0 at launch to Table 6.1's 3.0 s value (1.2) at
  3.0 s, or is held at that value from launch; Table 6.1 applies from 3.0 s on.
* Fig. 6.3, "various ramped solutions": the roll command ramps from 0 to 90 deg over 1, 2, 3 and
  4 s, with Table 6.1's gains.

§6's flights run the thesis's loop in gain mode, its lead network realised as ``lead`` says
(``rocket_env.lead``: ``"zoh"``, the default and Appendix D's ``c2d``, ``"tustin"`` or
``"continuous"``; the thesis never says which its Simulink model flew);
:func:`realization_table` sets the claims of §6 under each side by side. §5's design is the
frozen-time continuous loop's and the same under every realisation.

A numeric claim "agrees" when its quantity is within half to twice the thesis's number (the
thesis reads its numbers off plots: "approximately"), a yes/no claim when the answer is the
same; a few claims have a rule of their own. Each row states its rule (:attr:`Claim.rule`)
beside its verdict: a loose rule, so "agrees" says the two are of a size, not that the
number is reproduced.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import rocket_env  # noqa: F401  (registers RocketAttitude-v0)
from baselines import SCHEDULES, GainSchedule, ScheduledGainPolicy, run_episode
from baselines.design import (
    DesignResult,
    StepMetrics,
    closed_loop_poles,
    design_schedule,
    evaluate_gains,
    open_loop,
    write_design,
)
from experiments.notes_facts import jet_damping_shares
from rocket_env import RocketParams
from rocket_env.fields import check_choice
from rocket_env.figures import new_figure, save_png
from rocket_env.io import atomic_open
from rocket_env.lead import LEAD_REALIZATIONS
from rocket_env.metrics import Trajectory, WindowMetrics
from rocket_env.plans import RAMPED, STEPPED, FlightPlan

__all__ = [
    "Claim",
    "Flight",
    "claims",
    "fly",
    "realization_table",
    "reproduce",
    "section5_claims",
    "section6_figures",
    "section6_flights",
]

BURNOUT_S = 3.17
WITHIN_2X = "within ½× to 2× of the thesis's value"
SAME_ANSWER = "the same answer"


@dataclass(frozen=True)
class Flight:
    """One simulated flight: its label, trajectory and per-window metrics."""

    label: str
    trajectory: Trajectory
    metrics: dict[str, WindowMetrics]


@dataclass(frozen=True)
class Claim:
    """A claim of the thesis beside what this code gives."""

    source: str  # e.g. "Fig. 6.1"
    claim: str  # the thesis's words, shortened
    thesis: str  # the thesis's number or answer
    ours: str  # this code's
    agrees: bool
    rule: str  # what "agrees" means for this claim (WITHIN_2X, SAME_ANSWER or its own)
    note: str = ""


def fly(schedule: GainSchedule, plan: FlightPlan, label: str, lead: str = "zoh") -> Flight:
    """Fly ``schedule`` on ``plan`` in gain mode (the thesis's loop, its lead network realised
    as ``lead``) and score it."""
    env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan=plan, lead_realization=lead)
    traj, metrics, _ = run_episode(env, ScheduledGainPolicy(schedule, lead), seed=0)
    return Flight(label, traj, metrics)


def _with_first_seconds(
    name: str, base: GainSchedule, roll: Callable[[float], float]
) -> GainSchedule:
    """``base`` with its roll gains before 3.0 s replaced by ``roll(t)``."""
    rows = [
        (t, roll(t) if t < 3.0 else kr, kp)
        for t, kr, kp in zip(base.times_s, base.roll_gain, base.pitch_gain, strict=True)
    ]
    return GainSchedule.from_rows(name, rows)


def _roll_ramp_plan(seconds: float) -> FlightPlan:
    """Roll commanded 0 to 90 deg over ``seconds``, pitch stepped as Table 3.1.

    The rows are the env's control instants, where it samples a plan, so the ramp and the
    steps are both exact there.
    """
    t = np.round(np.arange(0.0, 15.0 + 1e-9, 0.1), 10)
    roll = np.interp(t, [0.0, seconds], [0.0, 90.0])
    pitch = STEPPED.commands(t)[1]
    return FlightPlan(tuple(t), tuple(roll), tuple(pitch), "previous", f"roll ramp {seconds:g} s")


def section6_flights(lead: str = "zoh") -> dict[str, Flight]:
    """Every flight §6 shows, keyed by a short name, the lead network realised as ``lead``."""
    t61, t72 = SCHEDULES["thesis-6.1"], SCHEDULES["thesis-7.2"]
    k3 = t61.gains(3.0)[0]
    flights = {
        "6.1": fly(t61, STEPPED, "Table 6.1, stepped", lead),
        "6.2-ramped-gain": fly(
            _with_first_seconds("ramped gain", t61, lambda t: k3 * t / 3.0),
            STEPPED,
            f"gain ramped 0 to {k3:g} until 3 s",
            lead,
        ),
        "6.2-constant-gain": fly(
            _with_first_seconds("constant gain", t61, lambda t: k3),
            STEPPED,
            f"gain {k3:g} until 3 s",
            lead,
        ),
        "6.4": fly(t72, RAMPED, "Table 7.2, ramped (Table 7.1)", lead),
        "6.6": fly(t61, RAMPED, "Table 6.1 gains, ramped pitch (Table 7.1)", lead),
    }
    for seconds in (1.0, 2.0, 3.0, 4.0):
        flights[f"6.3-{seconds:g}s"] = fly(
            t61, _roll_ramp_plan(seconds), f"roll ramped over {seconds:g} s", lead
        )
    return flights


def _overlay(
    flights: Sequence[Flight], channel: str, t_range: tuple[float, float], title: str
) -> Any:
    """Angle against command for several flights, as the thesis's §6 figures."""
    fig = new_figure((8.0, 4.5))
    ax = fig.add_subplot()

    def command(f: Flight) -> np.ndarray:
        return f.trajectory.roll_cmd_deg if channel == "roll" else f.trajectory.pitch_cmd_deg

    shared = all(
        np.array_equal(command(f), command(flights[0]))
        and np.array_equal(f.trajectory.time_s, flights[0].trajectory.time_s)
        for f in flights
    )
    for f in flights:
        tr = f.trajectory
        y = tr.roll_deg if channel == "roll" else tr.pitch_deg
        (line,) = ax.plot(tr.time_s, y, label=f.label, lw=1.6)
        if not shared:
            ax.plot(tr.time_s, command(f), ls="--", lw=1.0, color=line.get_color(), ds="steps-post")
    # The command last, so that the legend lists it after the flights; drawn once when the
    # flights share it (their dashed copies would lie on top of each other).
    if shared:
        ax.plot(
            flights[0].trajectory.time_s,
            command(flights[0]),
            ls="--",
            lw=1.0,
            color="0.2",
            ds="steps-post",
            label="command",
        )
    else:  # an empty line: the legend's entry for the dashed commands
        ax.plot(
            [], [], ls="--", lw=1.0, color="0.2", label="command (dashed, each flight's colour)"
        )
    ax.set_xlim(*t_range)
    if t_range[0] <= BURNOUT_S <= t_range[1]:
        ax.axvline(BURNOUT_S, color="0.4", ls="-.", lw=0.8)
        # x in data, y in axes coordinates: inside the axes whatever the data's range.
        ax.text(
            BURNOUT_S,
            0.02,
            " burnout",
            transform=ax.get_xaxis_transform(),
            fontsize=8,
            color="0.3",
            va="bottom",
        )
    ax.set_xlabel("flight time (s)")
    ax.set_ylabel(f"{channel} angle (deg)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def _within(ours: float, thesis: float) -> bool:
    return thesis / 2.0 <= ours <= thesis * 2.0


def _deg(x: float) -> str:
    return f"{x:.1f}°"


def _settle(m: WindowMetrics) -> str:
    return f"settles in {m.settling_time_s:.1f} s" if m.settled else "does not settle"


def _burnout_jump(traj: Trajectory) -> tuple[float, float]:
    """Largest one-step change of roll rate (deg/s per 0.1 s) within 0.3 s of burnout, and
    the largest elsewhere in the roll window (0.5-5 s)."""
    rate = np.gradient(traj.roll_deg, traj.time_s)
    jump = np.abs(np.diff(rate))
    t = traj.time_s[1:]
    near = np.abs(t - BURNOUT_S) <= 0.3
    window = (t >= 0.5) & (t <= 5.0) & ~near
    return float(jump[near].max()), float(jump[window].max())


def claims(flights: dict[str, Flight]) -> list[Claim]:
    """The thesis's claims about §6's flights beside this code's."""
    f61, f64, f66 = flights["6.1"].metrics, flights["6.4"].metrics, flights["6.6"].metrics
    const = flights["6.2-constant-gain"].metrics["roll"]
    ramp = flights["6.2-ramped-gain"].metrics["roll"]
    ramps = [flights[f"6.3-{s:g}s"].metrics["roll"] for s in (1.0, 2.0, 3.0, 4.0)]
    near, elsewhere = _burnout_jump(flights["6.4"].trajectory)
    roll_jet_share = jet_damping_shares(RocketParams())[1]  # the flights' rocket
    reduction = 1.0 - f64["roll"].overshoot_deg / max(f61["roll"].overshoot_deg, 1e-9)
    out = [
        Claim(
            "Fig. 6.1",
            "roll overshoot with Table 6.1 and a stepped command",
            "~150°",
            _deg(f61["roll"].overshoot_deg),
            _within(f61["roll"].overshoot_deg, 150.0),
            WITHIN_2X,
            "this roll plant has no right-half-plane pole (thesis-notes item 2)",
        ),
        Claim(
            "Fig. 6.1",
            "the roll does not settle within the 5 s window",
            "does not settle",
            _settle(f61["roll"]),
            not f61["roll"].settled,
            SAME_ANSWER,
        ),
        Claim(
            "Fig. 6.2",
            "constant gain until burnout: roll overshoot",
            "~80°",
            _deg(const.overshoot_deg),
            _within(const.overshoot_deg, 80.0),
            WITHIN_2X,
        ),
        Claim(
            "Fig. 6.2",
            "ramped gain until burnout: settling insufficient for 5 s",
            "does not settle",
            _settle(ramp),
            not ramp.settled,
            SAME_ANSWER,
        ),
        Claim(
            "Fig. 6.3",
            "no ramped roll command (1-4 s) settles within 5 s",
            "none settles",
            ", ".join(f"{s:g} s: {_settle(m)}" for s, m in zip((1, 2, 3, 4), ramps, strict=True)),
            not any(m.settled for m in ramps),
            SAME_ANSWER,
        ),
        Claim(
            "Fig. 6.4",
            "roll overshoot with Table 7.2 and the ramped plan",
            "~30°",
            _deg(f64["roll"].overshoot_deg),
            _within(f64["roll"].overshoot_deg, 30.0),
            WITHIN_2X,
        ),
        Claim(
            "Fig. 6.4",
            "an 80 % reduction of overshoot from Fig. 6.1",
            "80 %",
            f"{reduction:.0%}" if f61["roll"].overshoot_deg > 0 else "n/a (no overshoot in 6.1)",
            f61["roll"].overshoot_deg > 0 and _within(reduction, 0.8),
            WITHIN_2X,
        ),
        Claim(
            "Fig. 6.4",
            "roll steady-state error",
            "~10°",
            _deg(f64["roll"].steady_state_error_deg),
            _within(f64["roll"].steady_state_error_deg, 10.0),
            WITHIN_2X,
        ),
        Claim(
            "Fig. 6.4",
            "a sharp change of roll at burnout (lost jet damping)",
            "sharp change",
            f"largest roll-rate change near burnout {near:.1f}°/s per step, "
            f"elsewhere {elsewhere:.1f}°/s",
            near > elsewhere,
            "larger near burnout than anywhere else in 0.5-5 s",
            f"jet damping is {roll_jet_share:.0%} of the roll damping here (thesis-notes, "
            "jet damping)".replace("%", " %"),
        ),
        Claim(
            "Fig. 6.5",
            "pitch overshoot with Table 6.1 and the stepped plan",
            "~4°",
            _deg(f61["pitch_up"].overshoot_deg),
            _within(f61["pitch_up"].overshoot_deg, 4.0),
            WITHIN_2X,
        ),
        Claim(
            "Fig. 6.5",
            "pitch settles near 9° (a 1° error)",
            "~1° error",
            _deg(f61["pitch_up"].steady_state_error_deg),
            _within(f61["pitch_up"].steady_state_error_deg, 1.0),
            WITHIN_2X,
        ),
        Claim(
            "Fig. 6.5",
            "both pitch commands met within the allotted time",
            "both settle",
            f"pitch-up {_settle(f61['pitch_up'])}, return {_settle(f61['pitch_return'])}",
            f61["pitch_up"].settled and f61["pitch_return"].settled,
            SAME_ANSWER,
        ),
        Claim(
            "Fig. 6.6",
            "ramped pitch commands reduce the overshoot of Fig. 6.5",
            "reduced",
            f"{_deg(f61['pitch_up'].overshoot_deg)} -> {_deg(f66['pitch_up'].overshoot_deg)}",
            f66["pitch_up"].overshoot_deg < f61["pitch_up"].overshoot_deg,
            SAME_ANSWER,
        ),
        Claim(
            "Fig. 6.6",
            "the error in pitch angle still exists",
            "error remains",
            _deg(f66["pitch_up"].steady_state_error_deg),
            f66["pitch_up"].steady_state_error_deg > 0.1,
            "more than 0.1°",
        ),
    ]
    return out


def section5_claims(result: DesignResult) -> list[Claim]:
    """The claims of §5 (the frozen-time design at 3.0 s) beside the design routine's."""
    config = result.config
    d = result.at(3.0)
    roll_loops = [open_loop("roll", 3.0, result.params, f) for f in config.velocity_factors]
    pitch_loops = [open_loop("pitch", 3.0, result.params, f) for f in config.velocity_factors]
    (roll_k1,) = evaluate_gains(roll_loops, [1.0], config.step_rad("roll"), config)
    (pitch_k22,) = evaluate_gains(pitch_loops, [2.2], config.step_rad("pitch"), config)
    slow, nominal, fast = roll_k1.per_velocity  # velocity factors 0.9, 1.0, 1.1
    no_lead = closed_loop_poles(open_loop("roll", 3.0, result.params, lead=False), [0.1])
    with_lead = closed_loop_poles(open_loop("roll", 3.0, result.params), [1.0])
    pitch_lead = closed_loop_poles(open_loop("pitch", 3.0, result.params), [2.2])
    roll_per_v = ", ".join(
        f"{f:g} U: {k:g}"
        for f, k in zip(config.velocity_factors, d.roll.per_velocity_gain, strict=True)
    )
    final_pitch = 10.0 - pitch_k22.per_velocity[1].final_error_pct / 10.0
    nominal_gain = dict(zip(config.velocity_factors, d.roll.per_velocity_gain, strict=True))[1.0]
    return [
        Claim(
            "Fig. 5.1",
            "without a lead network the 3 s roll loop is unstable",
            "unstable",
            "unstable"
            if no_lead.real.max() > 0
            else f"stable (largest pole real part {no_lead.real.max():.3f}/s at K = 0.1)",
            bool(no_lead.real.max() > 0),
            SAME_ANSWER,
            "the thesis's roll plant has a right-half-plane "
            "pole; this one a pole at -0.028/s (thesis-notes item 2)",
        ),
        Claim(
            "Fig. 5.2",
            "with the lead 4(s+0.2)/(s+10), small gains stabilise the roll loop",
            "stable at small K",
            "stable at K = 1" if with_lead.real.max() < 0 else "unstable at K = 1",
            bool(with_lead.real.max() < 0),
            SAME_ANSWER,
        ),
        Claim(
            "Fig. 5.3",
            "K = 1: the 90° roll step settles within 3 s",
            "within 3 s",
            _settle_step(nominal),
            nominal.settled and nominal.settling_time_s <= 3.0,
            SAME_ANSWER,
        ),
        Claim(
            "Fig. 5.5",
            "lower velocity: longer settling and larger roll error",
            "both grow",
            f"settling {_settle_step(slow)} / {_settle_step(nominal)} / {_settle_step(fast)}"
            f" at 0.9 / 1 / 1.1 U",
            slow.settling_time_s > fast.settling_time_s
            and slow.final_error_pct > fast.final_error_pct,
            SAME_ANSWER,
        ),
        Claim(
            "§5.1",
            "the 3 s roll gain: 1.0, raised to 1.2 after the ±10 % check",
            "1.2",
            f"{d.roll.chosen_gain:g}: {nominal_gain:g} at nominal velocity alone, "
            f"{'lowered' if d.roll.chosen_gain < nominal_gain else 'raised'} to "
            f"{d.roll.chosen_gain:g} by the ±10 % worst case (each velocity alone: {roll_per_v})",
            abs(d.roll.chosen_gain - 1.2) <= 0.3,
            "within ±0.3 of 1.2",
            "the thesis raised its nominal 1.0 for the slow case"
            if d.roll.chosen_gain < nominal_gain
            else "",
        ),
        Claim(
            "Fig. 5.6",
            "the pitch lead 27(s+0.4)/(s+20) stabilises the pitch loop",
            "stable",
            "stable at K = 2.2" if pitch_lead.real.max() < 0 else "unstable at K = 2.2",
            bool(pitch_lead.real.max() < 0),
            SAME_ANSWER,
        ),
        Claim(
            "§5.2",
            "the 3 s pitch gain",
            "2.2",
            f"{d.pitch.chosen_gain:g}",
            abs(d.pitch.chosen_gain - 2.2) <= 0.5,
            "within ±0.5 of 2.2",
        ),
        Claim(
            "Fig. 5.7",
            "K = 2.2: the 10° pitch step settles near 9°",
            "~9°",
            f"within {final_pitch:.1f}° to "
            f"{10.0 + pitch_k22.per_velocity[1].final_error_pct / 10.0:.1f}° over the last "
            f"second",
            pitch_k22.per_velocity[1].final_error_pct / 10.0 <= 2.0,
            "the last second within 2° of 10°",
        ),
    ]


def _settle_step(m: StepMetrics) -> str:
    return f"{m.settling_time_s:.1f} s" if m.settled else "not settled"


def _claims_markdown(rows: Sequence[Claim]) -> str:
    lines = [
        "| source | claim | thesis | this code | agrees | rule | note |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in rows:
        lines.append(
            f"| {c.source} | {c.claim} | {c.thesis} | {c.ours} | "
            f"{'yes' if c.agrees else 'no'} | {c.rule} | {c.note} |"
        )
    return "\n".join(lines) + "\n"


def realization_table(by_lead: Mapping[str, Sequence[Claim]]) -> str:
    """The claims of §6 under each lead realisation side by side, as markdown: per claim the
    thesis's value, then this code's and its verdict under each realisation of ``by_lead``
    (its keys, in order: the rows of :func:`claims` of ``section6_flights(lead)``)."""
    leads = list(by_lead)
    first = list(by_lead[leads[0]])
    for lead in leads[1:]:
        if [(c.source, c.claim) for c in by_lead[lead]] != [(c.source, c.claim) for c in first]:
            raise ValueError(f"the claims under {lead!r} are not those under {leads[0]!r}")
    lines = [
        "| source | claim | thesis | " + " | ".join(leads) + " |",
        "|---|---|---|" + "---|" * len(leads),
    ]
    for i, c in enumerate(first):
        cells = [
            f"{by_lead[lead][i].ours} ({'agrees' if by_lead[lead][i].agrees else 'differs'})"
            for lead in leads
        ]
        lines.append(f"| {c.source} | {c.claim} | {c.thesis} | " + " | ".join(cells) + " |")
    agree = [str(sum(c.agrees for c in by_lead[lead])) for lead in leads]
    lines.append(f"| | claims that agree | {len(first)} | " + " | ".join(agree) + " |")
    return "\n".join(lines) + "\n"


def section6_figures(f: dict[str, Flight], lead: str = "zoh") -> dict[str, Any]:
    """Figs. 6.1-6.6 drawn from :func:`section6_flights`'s flights, keyed by file name; the
    lead's realisation named in the titles unless it is the default (``"zoh"``)."""
    figures = {
        "fig6_1_roll_stepped.png": (
            [f["6.1"]],
            "roll",
            (0.0, 10.0),
            "Fig. 6.1: roll maneuver, Table 6.1, stepped command",
        ),
        "fig6_2_roll_gain_schemes.png": (
            [f["6.2-ramped-gain"], f["6.2-constant-gain"], f["6.1"]],
            "roll",
            (0.0, 10.0),
            "Fig. 6.2: modified gain schedules, stepped command",
        ),
        "fig6_3_roll_ramped_commands.png": (
            [f[f"6.3-{s:g}s"] for s in (1.0, 2.0, 3.0, 4.0)],
            "roll",
            (0.0, 10.0),
            "Fig. 6.3: ramped roll commands, Table 6.1 gains",
        ),
        "fig6_4_roll_ramped_table_7_2.png": (
            [f["6.4"]],
            "roll",
            (0.0, 10.0),
            "Fig. 6.4: Table 7.2 and the ramped command",
        ),
        "fig6_5_pitch_stepped.png": (
            [f["6.1"]],
            "pitch",
            (4.0, 15.0),
            "Fig. 6.5: pitch maneuver, Table 6.1, stepped commands",
        ),
        "fig6_6_pitch_ramped.png": (
            [f["6.6"]],
            "pitch",
            (4.0, 15.0),
            "Fig. 6.6: ramped pitch maneuver, same gains",
        ),
    }
    suffix = "" if lead == "zoh" else f" ({lead} lead)"
    return {
        name: _overlay(flights, channel, t_range, title + suffix)
        for name, (flights, channel, t_range, title) in figures.items()
    }


def reproduce(out_dir: str | os.PathLike[str], lead: str = "zoh") -> list[Claim]:
    """Run the design routine (§5: its schedule and Figs. 5.1-5.7, by
    :func:`baselines.design.write_design`), fly §6 with the lead network realised as
    ``lead`` and draw Figs. 6.1-6.6, and write ``claims.md`` and ``claims.json``, to
    ``out_dir``."""
    check_choice("lead", lead, LEAD_REALIZATIONS)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    f = section6_flights(lead)
    for name, fig in section6_figures(f, lead).items():
        save_png(fig, out / name)
    design = design_schedule()
    write_design(design, out)
    rows = section5_claims(design) + claims(f)
    with atomic_open(out / "claims.md", "w") as fh:
        fh.write(_claims_markdown(rows))
    with atomic_open(out / "claims.json", "w") as fh:
        json.dump([asdict(c) for c in rows], fh, indent=2)
    return rows
