"""The plant against the thesis: Appendix D's transfer functions, the servo's ZOH form, the
flap stop, jet damping at burnout, and finiteness at launch and apogee."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from rocket_env import (
    FlightProfile,
    RocketParams,
    linearize,
    periods,
    plant,
    servo_tf,
    transfer_functions,
)

NO_JET = RocketParams(jet_damping_scale=0.0)
TIMES = np.arange(0.5, 15.01, 0.5)


def appendix_d(t: float, p: RocketParams) -> tuple[list, list, list, list]:
    """Appendix D's roll_NUM/roll_DEN and pitch_NUM/pitch_DEN, transcribed line by line."""
    prof = FlightProfile.from_params(p)
    m = float(plant.mass(p, t))
    ix, iy = (float(v) for v in plant.inertias(p, t))  # Ix: Ixx, see thesis-notes (Iz)
    d = 7.675 / 12
    u = float(prof.velocity(t))
    rho, g, s = 0.002377, 32.2, ((7.675 / 12) / 2) ** 2 * math.pi
    qdyn = 0.5 * rho * u**2
    th0 = 90.0
    cma, cmad, cza, cmq, cmdel, czdel = 0.46, -0.10, -13.73, -11.56, 6.55, -3.33
    cw = -m * g / (s * qdyn)
    cldel, clp = 0.173, -0.04
    roll_num = [0, 0, cldel]
    roll_den = [ix / (s * qdyn * d), -d * clp / (2 * u), 0]
    pitch_num = [
        0,
        0,
        d * cmad * czdel / (2 * u) + m * u * cmdel / (s * qdyn),
        cma * czdel - cmdel * cza,
    ]
    pitch_den = [
        m * u * iy / (s**2 * qdyn**2 * d),
        -d * m * cmad / (2 * s * qdyn) - d * m * cmq / (2 * s * qdyn) - cza * iy / (s * qdyn * d),
        d * cmq * cza / (2 * u)
        - d * cmad * cw * math.sin(math.radians(th0)) / (2 * u)
        - m * u * cma / (s * qdyn),
        -cma * cw * math.sin(math.radians(th0)),
    ]
    return roll_num, roll_den, pitch_num, pitch_den


def _monic(num, den):
    num, den = np.trim_zeros(np.asarray(num, float), "f"), np.asarray(den, float)
    return num / den[0], den / den[0]


@pytest.mark.parametrize("t", TIMES)
def test_transfer_functions_equal_appendix_d(t):
    roll, pitch = transfer_functions(float(t), NO_JET)
    rn, rd, pn, pd = appendix_d(float(t), NO_JET)
    for tf, (num, den) in ((roll, _monic(rn, rd)), (pitch, _monic(pn, pd))):
        got_num, got_den = _monic(tf.num[0][0], tf.den[0][0])
        np.testing.assert_allclose(got_den, den, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got_num, num, rtol=1e-9)


def test_jet_damping_enters_the_s_terms_during_the_burn():
    roll_on, pitch_on = transfer_functions(2.0)
    roll_off, pitch_off = transfer_functions(2.0, NO_JET)
    p = RocketParams()
    ixx, _ = plant.inertias(p, 2.0)
    extra = roll_on.den[0][0][1] - roll_off.den[0][0][1]
    assert extra == pytest.approx(p.jet_damping_roll / float(ixx), rel=1e-9)
    assert pitch_on.den[0][0][1] > pitch_off.den[0][0][1]
    # After burnout the motor's damping is gone: the two models coincide.
    roll_on, _ = transfer_functions(5.0)
    roll_off, _ = transfer_functions(5.0, NO_JET)
    np.testing.assert_allclose(roll_on.den[0][0], roll_off.den[0][0], rtol=1e-12)


def test_servo_zoh_is_the_thesis_form():
    """§2: (0.003566 z + 0.00255) / (z^2 - 1.123 z + 0.3679) at 0.1 s."""
    d = control.sample_system(servo_tf(), 0.1, method="zoh")
    num = np.squeeze(d.num[0][0])
    den = np.squeeze(d.den[0][0])
    np.testing.assert_allclose(num / den[0], [0.003566, 0.00255], atol=5e-6)
    np.testing.assert_allclose(den / den[0], [1.0, -1.123, 0.3679], atol=5e-4)
    assert float(control.dcgain(servo_tf())) == pytest.approx(1 / 40)


def test_linearize_is_servo_times_airframe():
    """The state-space plant from e_a to the angles equals servo x airframe (python-control)."""
    sys = linearize(3.0, NO_JET)
    roll, pitch = transfer_functions(3.0, NO_JET)
    w = np.logspace(-1, 1.5, 9)
    for out, inp, tf in ((0, 0, roll), (1, 1, pitch)):
        siso = sys[out, inp]
        expected = servo_tf(NO_JET) * tf
        np.testing.assert_allclose(
            siso.frequency_response(w).complex.squeeze(),
            expected.frequency_response(w).complex.squeeze(),
            rtol=1e-8,
        )
    # The channels do not couple.
    assert np.allclose(sys[0, 1].frequency_response(w).magnitude, 0.0)
    assert sys.state_labels[plant.ROLL] == "phi"


def test_jet_damping_drops_at_burnout_and_shows_in_a_roll_response():
    """Coast with the flaps at zero from a roll rate: the decay rate falls across 3.17 s."""
    p = RocketParams()
    prof = FlightProfile.from_params(p)
    c = plant.coefficients(p, prof, np.array([3.169, 3.171]))
    assert c.l_p[0] < c.l_p[1] < 0  # damping (negative) is weaker just after burnout
    jet_share = p.jet_damping_roll / (-c.l_p[0] * float(plant.inertias(p, 3.169)[0]))
    assert jet_share > 0.1  # the motor gives more than a tenth of the roll damping

    def decay(params: RocketParams) -> tuple[float, float]:
        profile = FlightProfile.from_params(params)
        table = periods.step_table(params, profile, 0.1, 40, 10)
        x = np.zeros(plant.N_STATES)
        rates = []
        for k in range(28, 36):  # 2.8 s to 3.6 s, released with a roll rate at 2.8 s
            if k == 28:
                x[3] = 1.0
            x = periods.advance(x, np.zeros(2), table, k, params.flap_limit_rad)
            rates.append(x[3])
        log = np.log(rates)
        return log[2] - log[1], log[6] - log[5]  # per-0.1 s decay before and after 3.17 s

    before, after = decay(p)
    assert before < after < 0 and (after - before) > 0.1 * abs(before)
    before_off, after_off = decay(NO_JET)
    assert abs(after_off - before_off) < 0.05 * abs(before_off)  # no jump without the motor


def test_flap_stop_holds_the_servo_state():
    p = RocketParams()
    prof = FlightProfile.from_params(p)
    table = periods.step_table(p, prof, 0.1, 30, 10)
    x = np.zeros(plant.N_STATES)
    drive = np.array([1e3, -1e3])  # far past the limit
    for k in range(30):
        x = periods.advance(x, drive, table, k, p.flap_limit_rad)
        assert abs(x[0]) <= p.flap_limit_rad and abs(x[4]) <= p.flap_limit_rad
    assert x[0] == p.flap_limit_rad and x[4] == -p.flap_limit_rad
    assert x[1] == 0.0 and x[5] == 0.0


@pytest.mark.parametrize("rail", [0.0, 8.0])
def test_finite_from_launch_to_apogee(rail):
    p = RocketParams(rail_length_ft=rail)
    prof = FlightProfile.from_params(p)
    t = np.linspace(0.0, prof.apogee_time_s, 5001)
    c = plant.coefficients(p, prof, t)
    for name, values in c.__dict__.items():
        assert np.all(np.isfinite(values)), name
    a, _ = plant.system_matrices(p, c)
    assert np.all(np.isfinite(a))
    roll, pitch = transfer_functions(0.0, p)
    assert np.all(np.isfinite(pitch.den[0][0]))


def test_period_maps_with_disturbance_inputs_are_the_rk4_pieces():
    """step_table's composed maps, built channel by channel with each disturbance input in
    the block of the channel it enters, against rk4_step itself piece by piece, away from the
    stops; period 31 holds burnout (split pieces)."""
    p = RocketParams(burn_time_s=3.175)
    table = periods.step_table(p, FlightProfile.cached(p), 0.1, 150, 10, disturbance_inputs=True)
    assert table.gamma_w is not None and not table.uniform[31]
    lim = p.flap_limit_rad
    rng = np.random.default_rng(3)
    for k in (0, 5, 31, 120):
        x = rng.normal(0.0, 1e-3, plant.N_STATES)
        drive, w = rng.normal(0.0, 1e-3, 2), rng.normal(0.0, 1e-2, 2)
        want = x.copy()
        for j in range(table.first[k], table.first[k + 1]):
            a = table.a[j]
            want = plant.rk4_step(want, drive, a[0], a[1], a[2], float(table.h[j]), lim, w)
        got = table.phi[k] @ x + table.gamma[k] @ drive + table.gamma_w[k] @ w
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-16)
    # the fin bias (input 1) acts on roll's states only, the wind (input 0) on pitch's
    assert not table.gamma_w[:, 4:, 1].any() and not table.gamma_w[:, :4, 0].any()
    assert table.gamma_w[120, 3, 1] != 0.0 and table.gamma_w[120, 8, 0] != 0.0


def test_block_maps_take_the_whole_plant_when_an_input_enters_both_channels():
    p = RocketParams()
    table = periods.step_table(p, FlightProfile.cached(p), 0.1, 5, 10)
    a, h = table.a[:3], table.h[:3]
    b = np.zeros((plant.N_STATES, 1))
    b[3, 0] = b[8, 0] = 1.0
    (block,) = periods._block_maps(a, b, h)
    assert block[0].size == plant.N_STATES
    np.testing.assert_array_equal(block[2], periods._rk4_maps(a, b, h))


def test_slowed_servo_holds_its_flap_on_the_stop_with_its_own_stiffness():
    """A slowed pitch servo (the "slow" fault) on its stop, pushed outward: advance (the
    pieces' maps with the holding drive ``c0 delta``, the composed map being off) against
    rk4_step itself, one state and a batch; the holding drive must be the slowed servo's own,
    or the airframe sees the map's servo move within each piece."""
    p = RocketParams()
    table = periods.step_table(p, FlightProfile.cached(p), 0.1, 60, 10, servo_speed=(1.0, 0.5))
    assert not table.uniform.any()
    lim, c0 = p.flap_limit_rad, p.servo_stiffness_per_s2
    x = np.zeros(plant.N_STATES)
    x[0], x[4], x[6], x[8] = 0.3 * lim, lim, 0.01, -0.05
    drive = np.array([0.0, 2.0 * c0 * lim])  # past what holds either servo on the stop
    k = 40
    want = x.copy()
    for j in range(table.first[k], table.first[k + 1]):
        a = table.a[j]
        want = plant.rk4_step(want, drive, a[0], a[1], a[2], float(table.h[j]), lim)
    got = periods.advance(x, drive, table, k, lim)
    assert got[4] == lim and got[5] == 0.0
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
    batch = periods.advance(np.stack([x, x]), np.stack([drive, drive]), table, k, lim)
    np.testing.assert_allclose(batch, np.stack([want, want]), rtol=1e-12, atol=1e-15)
