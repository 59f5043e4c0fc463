"""The measurements of ``experiments.gain_diagnosis`` (docs/learners.md, "Gain mode: why it
did not learn") against hand counts from Table 7.2 and the env's own rollouts."""

from __future__ import annotations

import numpy as np
import pytest

from agents.flightsets import held_out_set, training_env, validation_set
from baselines import ScheduledGainPolicy, run_episode
from baselines.schedules import THESIS_7_2
from experiments.gain_diagnosis import (
    GAIN_MODE,
    ConstantGains,
    NoisyPolicy,
    channel_split,
    fly,
    schedule_edge_shares,
)


def test_table_7_2_edge_shares_match_a_hand_count() -> None:
    # Table 7.2, counted by hand at the 150 samples 0.0-14.9 s: K_R = 20 (a = 1) from 11.0 s
    # on, 40 samples (10.9 s interpolates to 18.8, a = 0.88; 0 s has K_R = 1, a = -0.9);
    # K_P = 20 over 0.0-0.5 s and from 10.0 s on, 6 + 50 samples (0.6 s: 19.4, a = 0.94).
    assert schedule_edge_shares(THESIS_7_2) == pytest.approx((40 / 150, 56 / 150))


def test_noisy_policy_is_the_base_plus_clipped_gaussian_noise() -> None:
    base = ConstantGains((10.0, 10.0))  # a = 0: no clipping for small noise
    obs = np.zeros(10, dtype=np.float32)
    assert np.array_equal(NoisyPolicy(base, 0.0, seed=1)(obs), base(obs))
    noisy = NoisyPolicy(base, 0.2, seed=1)
    draws = np.array([noisy(obs) for _ in range(4000)])
    assert draws.std(axis=0) == pytest.approx([0.2, 0.2], rel=0.05)
    wide = NoisyPolicy(base, 5.0, seed=1)
    draws = np.array([wide(obs) for _ in range(200)])
    assert draws.min() == -1.0 and draws.max() == 1.0  # clipped to the box, as SB3 clips


def test_fly_scores_the_flight_run_episode_flies() -> None:
    flight = held_out_set("nominal", 1)[0]
    policy = ScheduledGainPolicy(THESIS_7_2)
    score = fly(policy, flight)
    _, metrics, infos = run_episode(flight.make_env(GAIN_MODE), policy)
    assert score.iae_deg_s == pytest.approx(sum(m.iae_deg_s for m in metrics.values()))
    assert score.lost_control is infos[-1]["lost_control"] is False
    assert score.episode_return < 0.0
    assert score.windows == metrics  # what the beats column compares


def test_the_report_counts_the_flights_a_policy_beats_thesis_7_2_on(capsys) -> None:
    """A policy that is thesis-7.2 ties it everywhere (beats needs no better, only no worse);
    K = 0 (flaps never move) beats it nowhere. On the validation flights thesis-7.2 loses
    control on some (docs/learners.md), so its twin beats it on flights it loses: the last
    column counts them, as many as the reference's own losses."""
    from experiments.gain_diagnosis import ConstantGains, _report, mean_scores

    flights = held_out_set("nominal", 1)
    scores = mean_scores(
        {
            "thesis-7.2": ScheduledGainPolicy(THESIS_7_2),
            "itself": ScheduledGainPolicy(THESIS_7_2),
            "K = 0": ConstantGains((0.0, 0.0)),
        },
        flights,
    )
    _report("t", scores, scores["thesis-7.2"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[-3].endswith("| - | - |") and lines[-2].endswith("| 2/2 | 0 |")
    assert lines[-1].endswith("| 0/2 | 0 |")

    valid = validation_set(training_env(GAIN_MODE), 8)
    twins = {
        "thesis-7.2": ScheduledGainPolicy(THESIS_7_2),
        "itself": ScheduledGainPolicy(THESIS_7_2),
    }
    scores = mean_scores(twins, valid)
    lost = sum(s.lost_control for s in scores["thesis-7.2"])
    assert lost > 0
    _report("t", scores, scores["thesis-7.2"])
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.endswith(f"| {lost}/8 | 8/8 | {lost} |")


def test_channel_split_adds_up_to_the_flight() -> None:
    flight = held_out_set("nominal", 1)[1]  # the stepped plan
    policy = ScheduledGainPolicy(THESIS_7_2)
    roll, pitch, roll_iae, pitch_iae = channel_split(policy, flight)
    whole = fly(policy, flight)
    no_effort = fly(policy, flight, GAIN_MODE.replace(reward_effort=0.0))
    assert roll + pitch == pytest.approx(no_effort.episode_return, rel=1e-9)
    assert whole.episode_return < no_effort.episode_return  # the effort term costs
    assert roll_iae + pitch_iae == pytest.approx(whole.iae_deg_s)
    assert roll_iae > pitch_iae > 0.0  # a 90 deg roll step against 10 deg of pitch


def test_compare_runs_flies_a_flap_mode_run_in_its_own_interface(tmp_path, capsys) -> None:
    from agents.config import default_config
    from agents.train import train
    from experiments.gain_diagnosis import compare_runs

    config = default_config("ppo", "flap", eval={"freq": 10**6}).with_timesteps(1)
    run = train(config, tmp_path / "flap-run")
    compare_runs([str(run)], randomized=1, disturbed=1)
    out = capsys.readouterr().out
    assert "| flap-run | " in out and "| - | - |" in out  # no gains to show
    assert out.count("| flap-run |") == 5  # the gains table and the four flight sets
    assert "disturbed (2 flights)" in out
