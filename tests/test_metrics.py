"""Tests of rocket_env.metrics against independent oracles.

The main oracle is :func:`oracle`, a direct transcription of docs/metrics.md's definitions in plain
Python loops that shares no code with the module (in particular it does not use
``control.step_info``). Where ``step_info`` applies directly (a step from 0 to a nonzero
target) the module is also cross-checked against python-control's own step response, and
the simplest cases are checked against values worked out by hand.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rocket_env.metrics import (
    BEATS_TOLERANCE,
    THESIS_WINDOWS,
    Trajectory,
    Window,
    WindowMetrics,
    beats,
    flight_metrics,
    window_metrics,
    worse_metrics,
)

Array = np.ndarray

DT = 0.1
# 0, 0.1, ..., 15.0 computed as i * 0.1: 5.000000000000001 and friends exercise the
# module's tolerance on window edges.
FLIGHT_T = np.arange(151) * DT
ROLL, PITCH_UP, PITCH_RETURN = THESIS_WINDOWS


def make_traj(
    t: Array,
    *,
    roll: Array | None = None,
    pitch: Array | None = None,
    roll_cmd: Array | None = None,
    pitch_cmd: Array | None = None,
    roll_flap: Array | None = None,
    pitch_flap: Array | None = None,
) -> Trajectory:
    """A trajectory with zeros for every signal not given."""

    def sig(a: Array | None) -> Array:
        return np.zeros_like(t) if a is None else a

    return Trajectory(
        t,
        sig(roll),
        sig(pitch),
        sig(roll_cmd),
        sig(pitch_cmd),
        sig(roll_flap),
        sig(pitch_flap),
    )


def oracle(
    t: Array,
    y: Array,
    cmd: Array,
    flap: Array,
    start: float,
    end: float,
    *,
    flap_limit: float = 10.0,
    frac: float = 0.05,
) -> dict[str, float | bool]:
    """docs/metrics.md's definitions, written out sample by sample."""
    n = len(t)
    idx = [i for i in range(n) if start - 1e-9 <= t[i] < end - 1e-9]
    before = [i for i in range(n) if t[i] < start - 1e-9]
    target = float(cmd[idx[-1]])
    c0 = float(cmd[before[-1]]) if before else 0.0
    size = abs(target - c0)

    if size < 1e-9:
        band = 0.5
        overshoot = 0.0
    else:
        band = frac * size
        direction = 1.0 if target > c0 else -1.0
        overshoot = 0.0
        for i in idx:
            overshoot = max(overshoot, direction * (y[i] - target))

    last_outside = None
    for k, i in enumerate(idx):
        if abs(y[i] - target) >= band:
            last_outside = k
    if last_outside is None:
        settling = 0.0
    elif last_outside == len(idx) - 1:
        settling = math.nan
    else:
        settling = float(t[idx[last_outside + 1]] - start)

    tail = [i for i in idx if t[i] >= end - 1.0 - 1e-9]
    sse = abs(sum(cmd[i] - y[i] for i in tail) / len(tail))

    iae = 0.0
    at_limit = 0.0
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        iae += 0.5 * (abs(cmd[a] - y[a]) + abs(cmd[b] - y[b])) * (t[b] - t[a])
        if abs(flap[a]) >= flap_limit - 1e-6:
            at_limit += t[b] - t[a]
    rms = math.sqrt(sum(flap[i] ** 2 for i in idx) / len(idx))

    return {
        "target_deg": target,
        "size_deg": size,
        "overshoot_deg": overshoot,
        "settled": not math.isnan(settling),
        "settling_time_s": settling,
        "steady_state_error_deg": sse,
        "iae_deg_s": iae,
        "time_at_flap_limit_s": at_limit,
        "effort_rms_deg": rms,
    }


def assert_matches(m: WindowMetrics, expected: dict[str, float | bool]) -> None:
    assert m.settled is expected["settled"]
    for name, value in expected.items():
        got = getattr(m, name)
        if isinstance(value, bool):
            assert got is value, name
        elif math.isnan(value):
            assert math.isnan(got), f"{name}: expected nan, got {got}"
        else:
            assert got == pytest.approx(value, rel=1e-9, abs=1e-9), name


def check_window(
    traj: Trajectory, window: Window, **kwargs: float
) -> tuple[WindowMetrics, dict[str, float | bool]]:
    """Compare window_metrics with the oracle on one window; return both."""
    c = window.channel
    expected = oracle(
        traj.time_s,
        getattr(traj, f"{c}_deg"),
        getattr(traj, f"{c}_cmd_deg"),
        getattr(traj, f"{c}_flap_deg"),
        window.start_s,
        window.end_s,
        **{("flap_limit" if k == "flap_limit_deg" else "frac"): v for k, v in kwargs.items()},
    )
    m = window_metrics(traj, window, **kwargs)
    assert_matches(m, expected)
    return m, expected


def second_order_step(t: Array, zeta: float, omega: float) -> Array:
    """Unit step response of omega^2 / (s^2 + 2 zeta omega s + omega^2), 0 for t < 0."""
    tt = np.maximum(t, 0.0)
    if zeta < 1.0:
        wd = omega * math.sqrt(1.0 - zeta**2)
        s = 1.0 - np.exp(-zeta * omega * tt) * (
            np.cos(wd * tt) + zeta / math.sqrt(1.0 - zeta**2) * np.sin(wd * tt)
        )
    else:  # critically damped
        s = 1.0 - np.exp(-omega * tt) * (1.0 + omega * tt)
    return np.where(t >= 0.0, s, 0.0)


def stepped_pitch_cmd(t: Array) -> Array:
    """Table 3.1's pitch plan, switching on half-open intervals: 10 deg on [5, 10)."""
    return np.where((t >= 5.0 - 1e-9) & (t < 10.0 - 1e-9), 10.0, 0.0)


def pitch_flight(zeta: float, omega: float = 3.0) -> Trajectory:
    """A linear second-order pitch loop flying the stepped plan (superposed steps)."""
    t = FLIGHT_T
    pitch = 10.0 * second_order_step(t - 5.0, zeta, omega) - 10.0 * second_order_step(
        t - 10.0, zeta, omega
    )
    flap = np.clip(40.0 * (stepped_pitch_cmd(t) - pitch), -10.0, 10.0)
    return make_traj(t, pitch=pitch, pitch_cmd=stepped_pitch_cmd(t), pitch_flap=flap)


# --- 1. the oracle ----------------------------------------------------------------------


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.5, 0.7, 0.9, 1.0])
def test_second_order_roll_step_matches_oracle(zeta: float) -> None:
    t = FLIGHT_T
    roll = 90.0 * second_order_step(t, zeta, 3.0)
    flap = np.clip(0.5 * (90.0 - roll), -10.0, 10.0)
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0), roll_flap=flap)
    m, expected = check_window(traj, ROLL)
    # The cases cover what they claim: zeta = 0.1 (envelope time constant 3.3 s) is still
    # ringing outside the 4.5 deg band at 4.9 s, the others have settled.
    assert expected["settled"] is (zeta > 0.2)
    assert m.size_deg == 90.0
    assert m.time_at_flap_limit_s > 0.0
    if zeta < 1.0:
        # Sampling at 0.1 s can only miss some of the continuous-time peak, not add to it.
        peak = 90.0 * math.exp(-zeta * math.pi / math.sqrt(1.0 - zeta**2))
        assert 0.98 * peak <= m.overshoot_deg <= peak
    else:
        assert m.overshoot_deg == 0.0


@pytest.mark.parametrize("zeta", [0.1, 0.3, 0.6, 1.0])
def test_pitch_up_and_return_match_oracle(zeta: float) -> None:
    traj = pitch_flight(zeta)
    up, _ = check_window(traj, PITCH_UP)
    back, _ = check_window(traj, PITCH_RETURN)
    # Pitch-up steers to 10 deg even though the plan already commands 0 at t = 10 s.
    assert (up.target_deg, up.size_deg) == (10.0, 10.0)
    # Pitch-return is a maneuver of size 10 in the negative direction.
    assert (back.target_deg, back.size_deg) == (0.0, 10.0)
    if zeta < 1.0:
        # Its overshoot is the deepest excursion below zero over samples 10.0 .. 14.9 s.
        assert back.overshoot_deg > 0.5
        assert back.overshoot_deg == pytest.approx(-traj.pitch_deg[100:150].min(), rel=1e-12)


def test_stepped_roll_from_launch_is_a_90_degree_maneuver() -> None:
    # Table 3.1: the roll command is 90 deg from t = 0, so no sample precedes the window
    # and the maneuver starts from the rocket's zero attitude.
    t = FLIGHT_T
    roll = 90.0 * second_order_step(t, 0.5, 3.0)
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0))
    m, _ = check_window(traj, ROLL)
    assert (m.target_deg, m.size_deg) == (90.0, 90.0)
    assert m.settled


def test_ramped_roll_plan_matches_oracle() -> None:
    # Table 7.1: roll 0 -> 90 deg over 0-3 s; the response lags the ramp.
    t = FLIGHT_T
    cmd = np.clip(30.0 * t, 0.0, 90.0)
    roll = np.clip(30.0 * (t - 0.4), 0.0, 90.0) + 3.0 * np.exp(-((t - 3.5) ** 2))
    traj = make_traj(t, roll=roll, roll_cmd=cmd)
    m, _ = check_window(traj, ROLL)
    assert (m.target_deg, m.size_deg) == (90.0, 90.0)
    assert m.overshoot_deg > 2.0


def test_nonminimum_phase_response_goes_the_wrong_way_first() -> None:
    # (1 - s) / (s^2 + 2 s + 1): dips below 0 before rising to the target.
    t = np.arange(50) * DT
    resp = control.step_response(control.tf([-1.0, 1.0], [1.0, 2.0, 1.0]), t)
    roll = 90.0 * np.asarray(resp.outputs)
    assert roll.min() < -10.0
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0))
    check_window(traj, ROLL)


@pytest.mark.parametrize("final", [-20.0, -200.0])
def test_response_that_only_goes_the_wrong_way(final: float) -> None:
    # Never reaches the rise-time limit (step_info would raise IndexError). With
    # final = -200 the response is further from 0 than the target, where step_info's
    # |max| - |final| overshoot formula would report a spurious 122 % overshoot.
    t = np.arange(50) * DT
    roll = final * (1.0 - np.exp(-2.0 * t))
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0))
    m, _ = check_window(traj, ROLL)
    assert m.overshoot_deg == 0.0
    assert not m.settled


def test_pitch_return_that_goes_the_wrong_way() -> None:
    t = FLIGHT_T
    pitch = np.where(t < 10.0, 10.0, 10.0 + 10.0 * (1.0 - np.exp(-(t - 10.0))))
    traj = make_traj(t, pitch=pitch, pitch_cmd=stepped_pitch_cmd(t))
    m, _ = check_window(traj, PITCH_RETURN)
    assert (m.overshoot_deg, m.settled) == (0.0, False)


def test_band_wider_than_rise_time_limit_matches_oracle() -> None:
    # With a 20 % band, a response that creeps up to 85 % of the target has settled
    # without ever reaching step_info's default 90 % rise-time limit.
    t = np.arange(50) * DT
    roll = 76.5 * (1.0 - np.exp(-3.0 * t))
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0))
    m, _ = check_window(traj, ROLL, settling_fraction=0.2)
    assert m.settled


def test_window_without_a_maneuver_uses_half_degree_band() -> None:
    t = np.arange(50) * DT
    roll = 2.0 * np.exp(-t) * np.cos(5.0 * t)
    traj = make_traj(t, roll=roll)
    m, expected = check_window(traj, ROLL)
    assert (m.size_deg, m.overshoot_deg) == (0.0, 0.0)
    assert m.settled
    # The first sample after the last one with |roll| >= 0.5, found by hand.
    last_out = max(i for i in range(50) if abs(roll[i]) >= 0.5)
    assert m.settling_time_s == pytest.approx(t[last_out + 1])


def test_hand_computed_errors_flap_time_and_effort() -> None:
    t = np.arange(50) * DT  # 0 .. 4.9 s
    roll = np.full_like(t, 80.0)  # 10 deg short of the command throughout
    flap = np.where(t < 2.0 - 1e-9, -10.0 + 1e-7, 3.0)  # at the limit (within 1e-6) to 2 s
    flap[30] = 9.99  # close to, but not at, the limit
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0), roll_flap=flap)
    m = window_metrics(traj, ROLL)
    assert m.steady_state_error_deg == pytest.approx(10.0)
    assert m.iae_deg_s == pytest.approx(10.0 * 4.9)
    assert m.time_at_flap_limit_s == pytest.approx(2.0)
    assert m.effort_rms_deg == pytest.approx(
        math.sqrt((20 * (10.0 - 1e-7) ** 2 + 29 * 9.0 + 9.99**2) / 50)
    )
    assert (m.overshoot_deg, m.settled) == (0.0, False)


def test_steady_state_error_is_signed_mean_over_last_second() -> None:
    # Error +1 before 4 s, alternating +-3 in the last second: the mean cancels there.
    t = np.arange(50) * DT
    err = np.where(t < 4.0 - 1e-9, 1.0, np.where(np.arange(50) % 2 == 0, 3.0, -3.0))
    traj = make_traj(t, roll=90.0 - err, roll_cmd=np.full_like(t, 90.0))
    assert window_metrics(traj, ROLL).steady_state_error_deg == pytest.approx(0.0)
    traj = make_traj(t, roll=90.0 - err + 0.25, roll_cmd=np.full_like(t, 90.0))
    assert window_metrics(traj, ROLL).steady_state_error_deg == pytest.approx(0.25)


def test_flight_metrics_scores_every_window() -> None:
    t = FLIGHT_T
    traj = pitch_flight(0.5)
    traj = make_traj(
        t,
        roll=90.0 * second_order_step(t, 0.5, 3.0),
        roll_cmd=np.full_like(t, 90.0),
        pitch=traj.pitch_deg,
        pitch_cmd=traj.pitch_cmd_deg,
        pitch_flap=traj.pitch_flap_deg,
    )
    result = flight_metrics(traj)
    assert list(result) == ["roll", "pitch_up", "pitch_return"]
    for w in THESIS_WINDOWS:
        check_window(traj, w)
        assert result[w.name] == window_metrics(traj, w)
    assert [result[n].target_deg for n in result] == [90.0, 10.0, 0.0]


# --- 2. python-control's step response and step_info ------------------------------------


@pytest.mark.parametrize(("zeta", "omega"), [(0.1, 3.0), (0.3, 3.0), (0.5, 2.0), (0.8, 4.0)])
def test_cross_check_with_control_step_info(zeta: float, omega: float) -> None:
    t = np.arange(50) * DT  # the roll window's samples, [0, 5) s
    sys = control.tf([omega**2], [1.0, 2.0 * zeta * omega, omega**2])
    roll = 90.0 * np.asarray(control.step_response(sys, t).outputs)
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0))
    m = window_metrics(traj, ROLL)
    info = control.step_info(sys, t, SettlingTimeThreshold=0.05)
    assert m.overshoot_deg == pytest.approx(info["Overshoot"] * 90.0 / 100.0, rel=1e-9)
    if math.isnan(info["SettlingTime"]):
        assert not m.settled
        assert math.isnan(m.settling_time_s)
    else:
        assert m.settled
        assert m.settling_time_s == pytest.approx(info["SettlingTime"], abs=1e-12)
    # The cases include one python-control also reports as not settled.
    assert math.isnan(info["SettlingTime"]) is (zeta == 0.1)


# --- 3. not settled ---------------------------------------------------------------------


def test_leaving_the_band_at_the_end_is_not_settled() -> None:
    # Reaches 90 deg by 1 s, holds, then drifts out of the band in the last samples:
    # settled for most of the window, but not at its end, so not settled at all.
    t = np.arange(50) * DT
    roll = np.minimum(90.0 * t, 90.0) - np.where(t > 4.65, 10.0, 0.0)
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0))
    m, _ = check_window(traj, ROLL)
    assert not m.settled
    assert math.isnan(m.settling_time_s)
    d = m.as_dict()
    assert d["settled"] is False
    assert d["settling_time_s"] is None
    assert d["overshoot_deg"] == 0.0
    json.dumps(d, allow_nan=False)


def test_as_dict_of_a_settled_window() -> None:
    t = np.arange(50) * DT
    roll = 90.0 * second_order_step(t, 0.7, 3.0)
    m = window_metrics(make_traj(t, roll=roll, roll_cmd=np.full_like(t, 90.0)), ROLL)
    d = m.as_dict()
    assert list(d) == [
        "target_deg",
        "size_deg",
        "overshoot_deg",
        "settled",
        "settling_time_s",
        "steady_state_error_deg",
        "iae_deg_s",
        "time_at_flap_limit_s",
        "effort_rms_deg",
    ]
    assert d["settled"] is True
    assert d["settling_time_s"] == m.settling_time_s
    assert all(type(v) in (float, bool) for v in d.values())
    assert json.loads(json.dumps(d, allow_nan=False)) == d


@pytest.mark.parametrize(("cmd", "last"), [(90.0, 85.5), (90.0, 94.5), (0.0, 0.5), (0.0, -0.5)])
def test_last_sample_on_the_band_edge_is_not_settled(cmd: float, last: float) -> None:
    # Band 4.5 deg for the 90 deg maneuver, 0.5 deg without one; the edge is outside.
    t = np.arange(50) * DT
    roll = np.full_like(t, cmd)
    roll[-1] = last
    traj = make_traj(t, roll=roll, roll_cmd=np.full_like(t, cmd))
    m, _ = check_window(traj, ROLL)
    assert not m.settled
    roll[-1] = cmd + 0.999 * (last - cmd)
    m, _ = check_window(make_traj(t, roll=roll, roll_cmd=np.full_like(t, cmd)), ROLL)
    assert (m.settled, m.settling_time_s) == (True, 0.0)


def test_settled_from_the_first_sample_is_zero() -> None:
    t = np.arange(50) * DT + 0.03  # first sample after the window's start
    traj = make_traj(t, roll=np.full_like(t, 89.0), roll_cmd=np.full_like(t, 90.0))
    m = window_metrics(traj, ROLL)
    assert (m.settled, m.settling_time_s) == (True, 0.0)


# --- 4. validation ----------------------------------------------------------------------


def _good() -> dict[str, Array]:
    t = np.arange(50) * DT
    return {
        name: (t if name == "time_s" else np.zeros_like(t))
        for name in (
            "time_s",
            "roll_deg",
            "pitch_deg",
            "roll_cmd_deg",
            "pitch_cmd_deg",
            "roll_flap_deg",
            "pitch_flap_deg",
        )
    }


def _with(name: str, value: Callable[[Array], Array]) -> dict[str, Array]:
    fields = _good()
    fields[name] = value(fields[name])
    return fields


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        (_with("pitch_deg", lambda a: a[:-1]), "same length.*pitch_deg has 49"),
        (_with("time_s", lambda a: np.r_[a[:10], a[9], a[11:]]), "strictly increasing"),
        (_with("time_s", lambda a: a[::-1]), "strictly increasing"),
        (_with("roll_deg", lambda a: np.r_[a[:5], np.nan, a[6:]]), "roll_deg must be finite"),
        (_with("pitch_flap_deg", lambda a: np.r_[np.inf, a[1:]]), "pitch_flap_deg.*finite"),
        (_with("time_s", lambda a: a.reshape(5, 10)), "time_s must be 1-D"),
    ],
)
def test_trajectory_validation(fields: dict[str, Array], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Trajectory(**fields)


def test_trajectory_is_an_immutable_copy() -> None:
    fields = _good()
    traj = Trajectory(**{k: list(v) for k, v in fields.items()})  # type: ignore[arg-type]
    assert traj.time_s.dtype == np.float64
    with pytest.raises(ValueError, match="read-only"):
        traj.roll_deg[0] = 1.0
    source = _good()
    traj = Trajectory(**source)
    source["roll_deg"][0] = 5.0
    assert traj.roll_deg[0] == 0.0


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (("w", "yaw", 0.0, 5.0), r"channel must be one of \('roll', 'pitch'\), got 'yaw'"),
        (("w", "roll", 5.0, 5.0), "end_s must be greater than start_s=5.0, got 5.0"),
        (("w", "roll", 5.0, 1.0), "end_s must be greater than start_s"),
        (("w", "roll", math.nan, 1.0), "start_s must be finite"),
        (("w", "roll", 0.0, math.inf), "end_s must be finite"),
    ],
)
def test_window_validation(args: tuple[str, str, float, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Window(*args)


def test_window_not_covered() -> None:
    traj = Trajectory(**_good())  # 0 .. 4.9 s
    with pytest.raises(ValueError, match="does not cover the window 'pitch_up'.*0 samples"):
        window_metrics(traj, PITCH_UP)
    with pytest.raises(ValueError, match="does not cover the window 'late'.*1 samples"):
        window_metrics(traj, Window("late", "roll", 4.85, 6.0))
    with pytest.raises(ValueError, match="does not cover the last 1.0 s of the window"):
        window_metrics(traj, Window("long", "roll", 0.0, 7.0))
    with pytest.raises(ValueError, match="pitch_up"):
        flight_metrics(traj)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"flap_limit_deg": 0.0}, "flap_limit_deg must be a finite number > 0, got 0.0"),
        ({"flap_limit_deg": math.nan}, "flap_limit_deg"),
        ({"settling_fraction": 0.0}, r"settling_fraction must be in .*\(0, 1\), got 0.0"),
        ({"settling_fraction": 1.0}, "settling_fraction"),
    ],
)
def test_option_validation(kwargs: dict[str, float], match: str) -> None:
    traj = Trajectory(**_good())
    with pytest.raises(ValueError, match=match):
        window_metrics(traj, ROLL, **kwargs)


def test_duplicate_window_names() -> None:
    with pytest.raises(ValueError, match=r"distinct.*\['roll'\]"):
        flight_metrics(Trajectory(**_good()), [ROLL, Window("roll", "pitch", 1.0, 2.0)])


# --- 5. properties ----------------------------------------------------------------------

_angle = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
_N_BEFORE, _N_WINDOW = 10, 50


@settings(max_examples=100, deadline=None)
@given(
    y=st.lists(_angle, min_size=_N_BEFORE + _N_WINDOW, max_size=_N_BEFORE + _N_WINDOW),
    cmd=st.lists(_angle, min_size=_N_BEFORE + _N_WINDOW, max_size=_N_BEFORE + _N_WINDOW),
    flap=st.lists(
        st.floats(-10.0, 10.0), min_size=_N_BEFORE + _N_WINDOW, max_size=_N_BEFORE + _N_WINDOW
    ),
    constant_cmd=st.booleans(),
    frac=st.sampled_from([0.02, 0.05, 0.2]),
)
def test_random_responses_give_sane_metrics(
    y: list[float], cmd: list[float], flap: list[float], constant_cmd: bool, frac: float
) -> None:
    t = (np.arange(_N_BEFORE + _N_WINDOW) - _N_BEFORE) * DT  # -1.0 .. 4.9 s
    cmd_arr = np.array(cmd)
    if constant_cmd:  # a step: c0 before the window, the target throughout it
        cmd_arr[_N_BEFORE:] = cmd_arr[-1]
    traj = make_traj(t, roll=np.array(y), roll_cmd=cmd_arr, roll_flap=np.array(flap))
    m = window_metrics(traj, ROLL, settling_fraction=frac)

    for name in ("overshoot_deg", "iae_deg_s", "steady_state_error_deg", "effort_rms_deg"):
        value = getattr(m, name)
        assert math.isfinite(value) and value >= 0.0, name
    assert 0.0 <= m.time_at_flap_limit_s <= 4.9 + 1e-9
    if m.settled:
        assert 0.0 <= m.settling_time_s <= ROLL.end_s - ROLL.start_s
    else:
        assert math.isnan(m.settling_time_s)

    # Everything but the settling band's edge (where step_info's |y/size - 1| and the
    # oracle's |y - target| may round differently) agrees with the oracle.
    expected = oracle(t, np.array(y), cmd_arr, np.array(flap), 0.0, 5.0, frac=frac)
    for name in (
        "target_deg",
        "size_deg",
        "overshoot_deg",
        "steady_state_error_deg",
        "iae_deg_s",
        "time_at_flap_limit_s",
        "effort_rms_deg",
    ):
        assert getattr(m, name) == pytest.approx(expected[name], rel=1e-9, abs=1e-9), name


# --- beats -------------------------------------------------------------------------------


def _window(overshoot: float, settling: float | None, error: float) -> dict:
    return {
        "overshoot_deg": overshoot,
        "settled": settling is not None,
        "settling_time_s": settling,
        "steady_state_error_deg": error,
    }


def test_beats_is_no_worse_on_all_three_metrics_in_every_window():
    ref = {"roll": _window(18.0, None, 14.0), "pitch_up": _window(5.0, None, 1.0)}
    assert beats({"roll": _window(2.0, 4.0, 0.7), "pitch_up": _window(0.0, 3.0, 0.1)}, ref)
    # Settling where the reference does not is better; not settling where it does is worse.
    assert not beats(
        {"roll": _window(2.0, 4.0, 0.7), "pitch_up": _window(0.0, None, 0.1)},
        {"roll": ref["roll"], "pitch_up": _window(5.0, 4.9, 1.0)},
    )
    # Worse on one metric in one window is enough to lose.
    assert not beats({"roll": _window(2.0, 4.0, 0.7), "pitch_up": _window(6.0, 3.0, 0.1)}, ref)
    assert beats(ref, ref)  # no worse: a tie beats
    assert not beats({"roll": _window(2.0, 4.0, 0.7)}, ref)  # a window it does not cover loses
    assert not beats(ref, {})  # nothing to beat


def test_worse_metrics_names_each_window_and_metric_that_loses():
    ref = {"roll": _window(18.0, None, 14.0), "pitch_up": _window(5.0, 4.9, 1.0)}
    assert worse_metrics(ref, ref) == []
    a = {"roll": _window(19.0, 4.0, 14.5), "pitch_up": _window(6.0, None, 0.1)}
    assert worse_metrics(a, ref) == [
        ("roll", "overshoot_deg"),
        ("roll", "steady_state_error_deg"),
        ("pitch_up", "overshoot_deg"),
        ("pitch_up", "settling_time_s"),  # not settled where the reference settles
    ]
    # a window it does not reach is missed, whatever its metrics elsewhere
    assert worse_metrics({"roll": ref["roll"]}, ref) == [("pitch_up", "missed")]
    assert not beats({"roll": ref["roll"]}, ref)
    # beats is no missing window and nothing worse, within the same tolerance
    nudged = {
        w: _window(m["overshoot_deg"] + 5e-5, None, m["steady_state_error_deg"])
        for w, m in ref.items()
    }
    assert worse_metrics(nudged, ref) == [("pitch_up", "settling_time_s")]
    assert worse_metrics(nudged, ref, tolerance=0.0)[0] == ("roll", "overshoot_deg")


@pytest.mark.parametrize("metric", ["overshoot", "settling", "error"])
def test_beats_absorbs_float32_rounding_but_not_a_real_difference(metric):
    base = {"overshoot": 18.7, "settling": 2.35, "error": 0.41}

    def flight(shift: float) -> dict:
        m = {**base, metric: base[metric] + shift}
        return {"roll": _window(m["overshoot"], m["settling"], m["error"])}

    # float32 carries about 7 digits: 18.7 rounds by about 1e-6
    rounding = abs(float(np.float32(18.7)) - 18.7)
    assert 1e-7 < rounding < BEATS_TOLERANCE
    assert beats(flight(rounding), flight(0.0)) and beats(flight(0.0), flight(rounding))
    assert not beats(flight(1e-3), flight(0.0))
    assert not beats(flight(rounding), flight(0.0), tolerance=0.0)


def test_beats_takes_window_metrics_and_their_dicts_alike():
    t = np.arange(0.0, 5.05, 0.1)
    zeros = np.zeros_like(t)
    fast = Trajectory(t, 90.0 * (1 - np.exp(-2.0 * t)), zeros, np.full_like(t, 90.0), *[zeros] * 3)
    slow = Trajectory(t, 90.0 * (1 - np.exp(-1.0 * t)), zeros, np.full_like(t, 90.0), *[zeros] * 3)
    a = {"roll": window_metrics(fast, THESIS_WINDOWS[0])}
    b = {"roll": window_metrics(slow, THESIS_WINDOWS[0])}
    assert beats(a, b) and not beats(b, a)
    assert beats({"roll": a["roll"].as_dict()}, b) and not beats(b, {"roll": a["roll"].as_dict()})
