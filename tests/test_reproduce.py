"""The thesis reproduction: figures and claims written, each claim computed from the env."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import rocket_env  # noqa: F401
from baselines import ScheduledGainPolicy, run_episode
from experiments.cli import main
from experiments.reproduce import (
    WITHIN_2X,
    _roll_ramp_plan,
    section6_figures,
    section6_flights,
)

DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    assert main(["reproduce", "--out", str(out)]) == 0
    return out


def test_every_section_5_and_6_figure_and_the_claims_are_written(reproduced):
    for section, count in ((5, 7), (6, 6)):
        for n in range(1, count + 1):
            pngs = list(reproduced.glob(f"fig{section}_{n}_*.png"))
            assert len(pngs) == 1 and pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (reproduced / "schedule.csv").exists()
    claims = json.loads((reproduced / "claims.json").read_text())
    figures = {f"Fig. 6.{n}" for n in range(1, 7)} | {f"Fig. 5.{n}" for n in (1, 2, 3, 5, 6, 7)}
    assert {c["source"] for c in claims} >= figures
    md = (reproduced / "claims.md").read_text()
    assert md.count("\n") == len(claims) + 2  # header, rule, one row a claim


def test_fig_6_4_claims_are_the_envs_metrics(reproduced):
    env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan="ramped")
    _, metrics, _ = run_episode(env, ScheduledGainPolicy("thesis-7.2"))
    claims = json.loads((reproduced / "claims.json").read_text())
    overshoot = next(
        c
        for c in claims
        if c["source"] == "Fig. 6.4" and "overshoot" in c["claim"] and "reduction" not in c["claim"]
    )
    assert overshoot["ours"] == f"{metrics['roll'].overshoot_deg:.1f}°"
    assert overshoot["agrees"] == (15.0 <= metrics["roll"].overshoot_deg <= 60.0)
    assert overshoot["rule"] == WITHIN_2X  # the rule stands beside the verdict
    prose = " ".join((DOCS / "thesis-reproduction.md").read_text().split())
    assert f"{overshoot['ours']} against about 30°" in prose
    error = next(c for c in claims if c["source"] == "Fig. 6.4" and "steady" in c["claim"])
    assert error["ours"] == f"{metrics['roll'].steady_state_error_deg:.1f}°"
    assert f"{error['ours']} against about 10°" in prose
    assert "final design, and it reproduces" not in prose


def test_every_claim_states_its_rule(reproduced):
    claims = json.loads((reproduced / "claims.json").read_text())
    assert all(c["rule"] for c in claims)
    header = (reproduced / "claims.md").read_text().splitlines()[0]
    assert "| agrees | rule |" in header


def test_the_roll_gain_story_is_the_design_routines(reproduced):
    """§5.1 raised the nominal 1.0 to 1.2 for the slow case; the routine's nominal choice and
    its ±10 % worst case are read from the design record and must be what the docs say."""
    record = json.loads((reproduced / "schedule.json").read_text())
    row = next(r for r in record["times"] if r["time_s"] == 3.0)["roll"]
    nominal, chosen = row["per_velocity_gain"]["1"], row["chosen_gain"]
    prose = " ".join((DOCS / "thesis-reproduction.md").read_text().split())
    assert f"picks {nominal:g} at nominal velocity" in prose
    direction = "down" if chosen < nominal else "up"
    assert f"brings it {direction} to {chosen:g}" in prose
    assert "for the thesis's reason" not in prose


def test_the_schedule_rises_as_the_dynamic_pressure_falls_after_burnout(reproduced):
    """After burnout the mass and inertias are constant and jet damping is gone, so the only
    change from one row to the next is the falling dynamic pressure (and velocity): the
    flaps' control power, qbar S d C_delta / I, falls with it, and the gain that restores the
    loop gain can only rise. A dip means the design jumped between two cost basins."""
    record = json.loads((reproduced / "schedule.json").read_text())
    rows = [r for r in record["times"] if r["time_s"] >= 3.17]
    for before, after in itertools.pairwise(rows):
        assert after["dynamic_pressure_psf"] < before["dynamic_pressure_psf"]
        for channel in ("roll", "pitch"):
            assert after[channel]["chosen_gain"] >= before[channel]["chosen_gain"], (
                channel,
                after["time_s"],
            )


@pytest.fixture(scope="module")
def figures():
    return section6_figures(section6_flights())


def test_every_figure_text_lies_inside_its_axes(figures):
    for name, fig in figures.items():
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        for ax in fig.axes:
            box = ax.get_window_extent(renderer)
            for text in ax.texts:
                extent = text.get_window_extent(renderer)
                inside = (
                    box.x0 - 0.5 <= extent.x0
                    and extent.x1 <= box.x1 + 0.5
                    and box.y0 - 0.5 <= extent.y0
                    and extent.y1 <= box.y1 + 0.5
                )
                assert inside, (name, text.get_text())
    for name in ("fig6_5_pitch_stepped.png", "fig6_6_pitch_ramped.png"):  # from 4 s on
        assert not figures[name].axes[0].texts


def test_the_legend_lists_the_flights_then_one_command(figures):
    for name, fig in figures.items():
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        commands = [i for i, label in enumerate(labels) if label.startswith("command")]
        assert commands == [len(labels) - 1], (name, labels)
    # Fig. 6.2's three flights share the stepped command: one dashed line, not three.
    ax = figures["fig6_2_roll_gain_schemes.png"].axes[0]
    dashed = [line for line in ax.lines if line.get_linestyle() == "--"]
    assert len(dashed) == 1


def test_roll_ramp_plan_ramps_roll_and_steps_pitch():
    plan = _roll_ramp_plan(2.0)
    roll, pitch = plan.commands(np.array([0.0, 1.0, 2.0, 3.0, 4.9, 5.0, 9.9, 10.0]))
    np.testing.assert_allclose(roll, [0, 45, 90, 90, 90, 90, 90, 90])
    np.testing.assert_allclose(pitch, [0, 0, 0, 0, 0, 10, 10, 0])


def test_the_committed_reproduction_is_what_the_code_gives(reproduced):
    """docs/ holds the command's output: rerun `rocket-attitude reproduce --out docs/figures`
    when this fails."""
    fresh = (reproduced / "claims.md").read_text()
    assert (DOCS / "figures" / "claims.md").read_text() == fresh
    assert fresh in (DOCS / "thesis-reproduction.md").read_text()
    schedule = (reproduced / "schedule.csv").read_text()
    assert (DOCS / "figures" / "schedule.csv").read_text() == schedule


def test_the_realisations_side_by_side_are_what_the_code_gives(reproduced):
    """docs/thesis-reproduction.md's table of §6 under each lead realisation, and the claims
    files of docs/figures/tustin and docs/figures/continuous, are what the code gives: rerun
    `rocket-attitude reproduce --lead L --out docs/figures/L` when this fails. §5's rows are
    the same under every realisation (the default run's)."""
    from dataclasses import asdict

    from experiments.reproduce import Claim, _claims_markdown, claims, realization_table

    section5 = [
        Claim(**c)
        for c in json.loads((reproduced / "claims.json").read_text())
        if not c["source"].startswith("Fig. 6")
    ]
    by_lead = {lead: claims(section6_flights(lead)) for lead in ("zoh", "tustin", "continuous")}
    prose = (DOCS / "thesis-reproduction.md").read_text()
    assert realization_table(by_lead) in prose
    for lead in ("tustin", "continuous"):
        rows = section5 + by_lead[lead]
        folder = DOCS / "figures" / lead
        assert (folder / "claims.md").read_text() == _claims_markdown(rows)
        assert json.loads((folder / "claims.json").read_text()) == [asdict(c) for c in rows]
        assert sorted(p.name for p in folder.glob("fig6_*.png")) == sorted(
            p.name for p in reproduced.glob("fig6_*.png")
        )
    counts = {lead: sum(c.agrees for c in rows) for lead, rows in by_lead.items()}
    flat = " ".join(prose.split())
    assert (
        f"{counts['zoh']} of the {len(by_lead['zoh'])} claims agree under it, "
        f"{counts['continuous']} under `continuous` and {counts['tustin']} under `tustin`"
    ) in flat
    assert max(counts, key=counts.__getitem__) == "zoh"  # "reproduces the thesis best"


def test_reproduce_refuses_an_unknown_lead(tmp_path):
    from experiments.reproduce import reproduce

    with pytest.raises(ValueError, match="lead='sampled' is not one of"):
        reproduce(tmp_path, lead="sampled")
