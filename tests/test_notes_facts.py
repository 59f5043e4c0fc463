"""The computed numbers of docs/thesis-notes.md, pinned to ``experiments.notes_facts``, the
code that prints them: each is checked against an independent oracle (a hand derivation,
Appendix D's transcription in ``test_plant``) and the notes must quote what the code gives."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from test_plant import appendix_d

from experiments.notes_facts import (
    inertia_rates,
    jet_damping_shares,
    mass_histories,
    pitch_poles_3s,
    poles_text,
    sci,
    thesis_schedule_flights,
)
from rocket_env import RocketParams

NOTES = (Path(__file__).resolve().parents[1] / "docs" / "thesis-notes.md").read_text()
FLAT = " ".join(NOTES.split())  # line breaks as spaces


def test_mass_histories_differ_as_the_notes_say():
    p = RocketParams()
    worst, aligned, _ = mass_histories(p)
    # By hand: the step from 0.01 i s flies linspace sample i - 1 of 317, m - m_f (i-1)/316,
    # and the attitude model gives m - m_f i/317 there. The difference m_f (317-i)/(317*316)
    # runs from m_f/317 at lift-off to 0 at burnout: a time shift, which adds a constant
    # (the model's slope times the shift), at best centres it, at m_f/634.
    assert worst == pytest.approx(p.fuel_mass_slug / 317, rel=1e-9)
    assert aligned == pytest.approx(p.fuel_mass_slug / 634, rel=1e-4)
    assert f"differ by up to {sci(worst)} slug" in FLAT
    assert f"below {sci(aligned)} slug" in FLAT
    assert "3e-5" not in NOTES


def test_3s_pitch_poles_are_quoted_for_both_models():
    poles = pitch_poles_3s()
    no_jet = RocketParams(jet_damping_scale=0.0)
    _, _, _, pitch_den = appendix_d(3.0, no_jet)
    np.testing.assert_allclose(poles["off"], np.sort(np.roots(pitch_den).real), rtol=1e-6)
    assert not np.allclose(poles["on"], poles["off"], rtol=1e-3)  # jet damping moves them
    assert f"{poles_text(poles['on'])} (1/s) in the default model, with jet damping on" in FLAT
    assert f"{poles_text(poles['off'])} with it off (`jet_damping_scale=0`" in FLAT


def test_jet_damping_magnitudes_are_quoted_as_the_code_gives_them():
    p = RocketParams()
    j_roll, roll_share, j_pitch, pitch_share = jet_damping_shares(p)
    mdot = p.fuel_mass_slug / p.burn_time_s  # by hand: fuel over burn time
    assert j_pitch == pytest.approx(mdot * 2.5**2, rel=1e-12)
    assert j_roll == pytest.approx(mdot * 0.087**2, rel=1e-12)
    assert f"J_pitch = {j_pitch:.3f} ft lbf s, about {pitch_share:.0%}".replace("%", " %") in FLAT
    assert f"J_roll = {sci(j_roll)} ft lbf s, {roll_share:.0%}".replace("%", " %") in FLAT
    # The thesis gives no formula: the notes must not attribute one to it.
    assert "that reference's" not in FLAT and "Bengen, Caporaso and Mandell" in FLAT
    assert "project's estimate" in FLAT


def test_the_inertia_term_left_out_is_quoted_as_the_code_gives_it():
    """The variable-mass equation's dI/dt omega, which the model omits: Table 2.1's inertias
    at ignition and burnout, by hand, against the jet-damping coefficients."""
    p = RocketParams()
    ixx_rate, roll_cancel, iyy_rate, pitch_cancel = inertia_rates(p)
    assert ixx_rate == pytest.approx((0.05951 - 0.06056) / 3.17, rel=1e-12)
    assert iyy_rate == pytest.approx((10.50 - 10.66) / 3.17, rel=1e-12)
    mdot = p.fuel_mass_slug / p.burn_time_s
    assert roll_cancel == pytest.approx(-ixx_rate / (mdot * 0.087**2), rel=1e-12)
    assert pitch_cancel == pytest.approx(-iyy_rate / (mdot * 2.5**2), rel=1e-12)
    roll_text = f"dIxx/dt = \u2212{sci(-ixx_rate)} slug ft\u00b2/s, {roll_cancel:.0%} of J_roll"
    pitch_text = f"dIyy/dt = \u2212{-iyy_rate:.3f} slug ft\u00b2/s, {pitch_cancel:.0%} of J_pitch"
    assert roll_text.replace("%", " %") in FLAT
    assert pitch_text.replace("%", " %") in FLAT
    assert "the classical jet-damping moment" not in FLAT  # the model keeps the flux term only


def test_the_thesis_schedules_flights_are_quoted_as_the_env_flies_them():
    """Item 8: the env's metrics of Table 7.2 (ramped) and Table 6.1 (stepped), as the notes
    quote them, and Fig. 6.4's within the factor of two of the thesis's ~30° and ~10°."""
    flights = thesis_schedule_flights()
    roll = flights["thesis-7.2", "ramped"]["roll"]
    assert 15.0 <= roll.overshoot_deg <= 60.0 and 5.0 <= roll.steady_state_error_deg <= 20.0
    assert (
        f"{roll.overshoot_deg:.1f}° of roll overshoot and a "
        f"{roll.steady_state_error_deg:.1f}° roll steady-state error"
    ) in FLAT
    stepped = flights["thesis-6.1", "stepped"]
    assert stepped["roll"].overshoot_deg == 0.0  # never reaches 90° in the roll window
    pitch = stepped["pitch_up"]
    assert pitch.settled
    assert (
        f"overshoots by {pitch.overshoot_deg:.1f}° and settles in {pitch.settling_time_s:.1f} s"
    ) in FLAT


def test_the_sampled_lead_networks_gain_is_quoted_as_the_code_gives_it():
    """Item 10 and docs/thesis-reproduction.md: the ZOH-sampled lead's gain over the
    continuous network's between 1 and 10 rad/s, per channel (checked by hand from the
    coefficients of tests/reference.py), and how far the Tustin lead's gain is from it."""
    from reference import PERIOD, _discrete_lead

    from experiments.notes_facts import LEAD_FREQUENCIES, lead_gain_ratios
    from rocket_env import PITCH_LEAD, ROLL_LEAD

    zoh = {ch: [g for g, _ in rows] for ch, rows in lead_gain_ratios("zoh").items()}
    for channel, lead in (("roll", ROLL_LEAD), ("pitch", PITCH_LEAD)):  # by hand
        b0, b1, a1 = _discrete_lead(lead)
        for w, ratio in zip(LEAD_FREQUENCIES, zoh[channel], strict=True):
            q = np.exp(1j * w * PERIOD)
            continuous = lead.gain * (1j * w + lead.zero) / (1j * w + lead.pole)
            assert abs((b0 * q + b1) / (q + a1)) / abs(continuous) == pytest.approx(ratio)
    for channel, words in (
        ("pitch", "{:.2f} to {:.2f} times the continuous network's gain"),
        ("roll", "({:.2f} to {:.2f} in roll)"),
    ):
        quoted = words.format(min(zoh[channel]), max(zoh[channel]))
        assert quoted in FLAT, quoted
    docs = Path(__file__).resolve().parents[1] / "docs"
    reproduction = " ".join((docs / "thesis-reproduction.md").read_text().split())
    assert (
        f"{min(zoh['roll']):.2f} to {max(zoh['roll']):.2f} times the continuous one's in roll "
        f"and {min(zoh['pitch']):.2f} to {max(zoh['pitch']):.2f} times in pitch"
    ) in reproduction
    phase = max(abs(p) for rows in lead_gain_ratios("zoh").values() for _, p in rows)
    assert f"within {math.ceil(phase):.0f}° of its" in reproduction
    tustin = [g for rows in lead_gain_ratios("tustin").values() for g, _ in rows]
    off = max(abs(g - 1.0) for g in tustin)
    assert f"gain is within {math.ceil(100 * off)} % of it" in reproduction


@pytest.mark.slow
def test_the_frozen_pitch_loops_are_quoted_as_the_code_gives_them():
    """Item 10: thesis-7.2's frozen pitch loop, continuous, sampled with the ZOH lead and
    sampled with the Tustin lead, unstable where the notes say."""
    from experiments.notes_facts import _unstable_spans, spans_text

    assert spans_text(_unstable_spans("pitch", True)) == "0.85-10.70 s, 14.30-15.00 s"
    assert spans_text(_unstable_spans("pitch", True, lead_method="tustin")) == "13.90-15.00 s"
    assert spans_text(_unstable_spans("pitch", False)) == "13.90-15.00 s"
    assert "unstable from 0.85 s to 10.70 s, and from 14.30 s on" in FLAT
    assert "the frozen loop is unstable only from 13.90 s" in FLAT
