"""Print the numbers computed from the model that ``docs/thesis-notes.md`` quotes.

::

    python -m experiments.notes_facts

The env's accuracy against the test suite's reference integrator (``tests/reference.py``),
which the notes quote too, is printed by ``python tests/accuracy_facts.py``: the reference
stays with the tests.
"""

from __future__ import annotations

import sys

import control
import gymnasium as gym
import numpy as np
from scipy.optimize import minimize_scalar

import rocket_env
from baselines import ScheduledGainPolicy, run_episode
from rocket_env import FlightProfile, RocketParams, plant, transfer_functions
from rocket_env.metrics import WindowMetrics
from rocket_env.profile import PROFILE_DT_S, profile_constants


def sci(x: float) -> str:
    """``x`` with two significant digits as the notes write it: ``4.5e-4``."""
    mantissa, exponent = f"{x:.1e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def poles_text(poles: np.ndarray) -> str:
    """Pole values as the notes write them: ``−3.652, +0.069 and +0.728``."""
    signed = [f"{v:+.3f}".replace("-", "\u2212") for v in poles]
    return ", ".join(signed[:-1]) + " and " + signed[-1]


def jet_damping_shares(p: RocketParams) -> tuple[float, float, float, float]:
    """``(J_roll, its share of the roll damping, J_pitch, its share of the pitch damping)``
    just before burnout (3.169 s): the jet-damping coefficients (ft lbf s) against the
    aerodynamic plus jet damping moments per unit rate there."""
    prof = FlightProfile.from_params(p)
    c = plant.coefficients(p, prof, np.array([3.169]))
    ixx, iyy = (float(v[0]) for v in plant.inertias(p, np.array([3.169])))
    return (
        p.jet_damping_roll,
        p.jet_damping_roll / (-c.l_p[0] * ixx),
        p.jet_damping_pitch,
        p.jet_damping_pitch / (-c.m_q[0] * iyy),
    )


def inertia_rates(p: RocketParams) -> tuple[float, float, float, float]:
    """``(dIxx/dt, its share of J_roll, dIyy/dt, its share of J_pitch)`` during the burn: the
    term ``dI/dt * omega`` of the variable-mass equation ``d(I omega)/dt = M - mdot l^2
    omega`` that the model, writing ``I(t) domega/dt`` as the thesis's §4.2-4.4 do, leaves out.
    The rates (slug ft^2/s) are negative; the shares are their sizes against the
    jet-damping coefficients (``RocketParams.jet_damping_roll``, ``jet_damping_pitch``)."""
    t = np.array([0.0, p.burn_time_s])
    ixx, iyy = (float(np.diff(v)[0]) / p.burn_time_s for v in plant.inertias(p, t))
    return ixx, -ixx / p.jet_damping_roll, iyy, -iyy / p.jet_damping_pitch


def mass_histories(p: RocketParams) -> tuple[float, float, float]:
    """The flight profile's mass against the attitude model's, during the burn (slug).

    The profile (Appendix A) integrates step ``i``, from ``0.01 i`` s, with sample ``i - 1``
    of ``linspace(m, m - m_fuel, n)`` (``n`` = 317 steps); the attitude model's mass
    (``rocket_env.plant.mass``) falls linearly over ``burn_time_s``. Returns the largest
    difference with the model read at each step's start, and the smallest largest difference
    over a constant time shift of the model, with that shift (s).
    """
    n = int(profile_constants(p)[-1])  # the burn's steps, as the profile integrates them
    steps = np.linspace(p.total_mass_slug, p.burnout_mass_slug, n)
    start = PROFILE_DT_S * np.arange(1, n + 1)

    def worst(shift: float) -> float:
        return float(np.abs(steps - plant.mass(p, start + shift)).max())

    best = minimize_scalar(worst, bounds=(-0.05, 0.05), method="bounded", options={"xatol": 1e-7})
    return worst(0.0), float(best.fun), float(best.x)


def pitch_poles_3s() -> dict[str, np.ndarray]:
    """The 3 s pitch airframe's poles (1/s, real parts, ascending), with jet damping on (the
    default model) and off (``jet_damping_scale=0``: Appendix D's plant)."""
    out = {}
    for label, scale in (("on", 1.0), ("off", 0.0)):
        _, pitch = transfer_functions(3.0, RocketParams(jet_damping_scale=scale))
        out[label] = np.sort(pitch.poles().real)
    return out


def thesis_schedule_flights() -> dict[tuple[str, str], dict[str, WindowMetrics]]:
    """Each maneuver window's metrics (``rocket_env.metrics``) of the flights that item 8 of
    the notes quotes: Table 7.2 on the ramped plan and Table 6.1 on the stepped plan, in gain
    mode, keyed by ``(schedule, plan)``."""
    flights = {}
    for name, plan in (("thesis-7.2", "ramped"), ("thesis-6.1", "stepped")):
        env = gym.make("RocketAttitude-v0", action_mode="gain", flight_plan=plan)
        _, flights[name, plan], _ = run_episode(env, ScheduledGainPolicy(name), seed=0)
    return flights


def _unstable_spans(
    channel: str, sampled: bool, step_s: float = 0.05, lead_method: str = "zoh"
) -> list[tuple[float, float]]:
    """The flight times (s) at which thesis-7.2's loop, frozen there, is unstable: the thesis's
    continuous loop (root locus, its §5 analysis; also the env's with
    ``lead_realization="continuous"``), or the one the env flies by default, sampled at the
    0.1 s control period (ZOH servo and airframe, the lead network discretised by
    ``lead_method``, ZOH or Tustin, as ``rocket_env.lead`` does)."""
    import control

    from baselines.design import airframe_models, closed_loop_poles, open_loop
    from baselines.schedules import THESIS_7_2

    lead = {"roll": rocket_env.ROLL_LEAD, "pitch": rocket_env.PITCH_LEAD}[channel]
    index = ("roll", "pitch").index(channel)
    period = rocket_env.CONTROL_PERIOD_S
    spans: list[tuple[float, float]] = []
    for t in np.round(np.arange(0.5, 15.0 + 1e-9, step_s), 2):
        gain = THESIS_7_2.gains(float(t))[index]
        if sampled:
            servo_airframe = airframe_models(float(t))[index] * control.ss(rocket_env.servo_tf())
            g = control.sample_system(servo_airframe, period, method="zoh")
            d = control.sample_system(lead.tf(), period, method=lead_method)
            unstable = np.abs(control.poles(control.feedback(gain * g * d, 1))).max() > 1.0
        else:
            unstable = closed_loop_poles(open_loop(channel, float(t)), [gain])[0].real.max() > 0
        if unstable and spans and abs(spans[-1][1] - (t - step_s)) < 1e-6:
            spans[-1] = (spans[-1][0], float(t))
        elif unstable:
            spans.append((float(t), float(t)))
    return spans


LEAD_FREQUENCIES = (1.0, 3.0, 6.0, 10.0)
"""Frequencies (rad/s) at which :func:`lead_gain_ratios` compares the lead's forms: the
loops' band, below the 31.4 rad/s Nyquist frequency of the 0.1 s period."""


def lead_gain_ratios(method: str = "zoh") -> dict[str, list[tuple[float, float]]]:
    """Per channel, the lead network discretised by ``method`` at the control period against
    the continuous network, at :data:`LEAD_FREQUENCIES`: ``(gain ratio, phase difference in
    degrees)``, the discrete one's over the continuous one's."""
    import control

    period = rocket_env.CONTROL_PERIOD_S
    out: dict[str, list[tuple[float, float]]] = {}
    for channel, lead in (("roll", rocket_env.ROLL_LEAD), ("pitch", rocket_env.PITCH_LEAD)):
        c = lead.tf()
        d = control.sample_system(c, period, method=method)
        rows = []
        for w in LEAD_FREQUENCIES:
            ratio = complex(d(np.exp(1j * w * period))) / complex(c(1j * w))
            rows.append((abs(ratio), float(np.degrees(np.angle(ratio)))))
        out[channel] = rows
    return out


def spans_text(spans: list[tuple[float, float]]) -> str:
    """Spans of flight time as the notes quote them: ``"0.85-10.70 s, ..."`` or ``"never"``."""
    return ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in spans) or "never"


def main() -> None:
    """Print the facts, section by section of the notes."""
    p = RocketParams()
    prof = FlightProfile.from_params(p)
    print(f"reference area S = {p.reference_area_ft2:.4f} ft^2")
    print(f"v(1.0 s) = {float(prof.velocity(1.0)):.3f} ft/s (Table 3.1 prints 184.7)")
    print(
        f"apogee {prof.apogee_time_s:.3f} s; velocity peaks at "
        f"{prof.time_s[np.argmax(prof.velocity_fps)]:.2f} s"
    )
    print(
        f"rail exit {prof.rail_exit_time_s:.3f} s at "
        f"{float(prof.velocity(prof.rail_exit_time_s)):.1f} ft/s"
    )
    print(f"Izz / Ixx = {p.iyy_initial_slug_ft2 / p.ixx_initial_slug_ft2:.0f}")

    no_jet = RocketParams(jet_damping_scale=0.0)
    roll, pitch = transfer_functions(3.0, no_jet)
    ixx = float(plant.inertias(p, 3.0)[0])
    qsd = float(prof.dynamic_pressure(3.0, p)) * p.reference_area_ft2 * p.diameter_ft
    u = float(prof.velocity(3.0))
    print(f"3 s: U = {u:.1f} ft/s, qbar = {float(prof.dynamic_pressure(3.0, p)):.1f} lbf/ft^2")
    print(
        f"3 s roll plant: {p.cl_delta} / ({ixx / qsd:.3g} s^2 + "
        f"{-p.diameter_ft * p.cl_p / (2 * u):.3g} s); monic {roll.num[0][0][-1]:.1f} / "
        f"(s^2 + {roll.den[0][0][1]:.4f} s); poles {np.round(roll.poles().real, 4)}"
    )
    poles = pitch_poles_3s()
    print(
        f"3 s pitch poles, jet damping on (default): {poles_text(poles['on'])}; "
        f"off (Appendix D): {poles_text(poles['off'])}"
    )
    worst, aligned, shift = mass_histories(p)
    print(
        f"mass histories during the burn: profile against attitude model differ by up to "
        f"{sci(worst)} slug; at best ({shift * 1e3:+.1f} ms shift) {sci(aligned)} slug"
    )

    j_roll, roll_share, j_pitch, pitch_share = jet_damping_shares(p)
    print(
        f"mdot = {p.mass_flow_slug_s:.4f} slug/s; J_roll = {sci(j_roll)}, "
        f"{roll_share:.0%} of roll damping before burnout; "
        f"J_pitch = {j_pitch:.3f}, {pitch_share:.0%} of pitch damping"
    )

    ixx_rate, roll_cancel, iyy_rate, pitch_cancel = inertia_rates(p)
    print(
        f"inertia rates in the burn: dIxx/dt = {sci(ixx_rate)} slug ft^2/s, "
        f"{roll_cancel:.0%} of J_roll; dIyy/dt = {iyy_rate:.3f}, {pitch_cancel:.0%} of J_pitch"
    )

    for (name, plan), metrics in thesis_schedule_flights().items():
        for window, m in metrics.items():
            settle = f"{m.settling_time_s:.1f} s" if m.settled else "not settled"
            print(
                f"{name} {plan} {window}: overshoot {m.overshoot_deg:.1f} deg, {settle}, "
                f"ss error {m.steady_state_error_deg:.1f} deg"
            )

    for method in ("zoh", "tustin"):
        for channel, rows in lead_gain_ratios(method).items():
            text = ", ".join(
                f"{w:g} rad/s {g:.2f}x {ph:+.1f} deg"
                for w, (g, ph) in zip(LEAD_FREQUENCIES, rows, strict=True)
            )
            print(f"{channel} lead, {method} against continuous: {text}")

    for channel in ("roll", "pitch"):
        for sampled, method, label in (
            (False, "zoh", "continuous"),
            (True, "zoh", "sampled at 0.1 s"),
            (True, "tustin", "sampled at 0.1 s, Tustin lead"),
        ):
            spans = _unstable_spans(channel, sampled, lead_method=method)
            print(
                f"thesis-7.2 {channel} loop frozen in time, {label}: unstable {spans_text(spans)}"
            )

    c0 = p.servo_stiffness_per_s2
    t = np.linspace(0.0, 5.0, 50001)
    h = np.squeeze(control.impulse_response(c0 * rocket_env.servo_tf(), t).outputs)
    print(f"servo impulse response L1 norm (unit DC gain): {np.trapezoid(np.abs(h), t):.3f}")
    print(
        f"(rocket-attitude {rocket_env.__version__}, numpy {np.__version__}, "
        f"python {sys.version.split()[0]})"
    )


if __name__ == "__main__":
    main()
