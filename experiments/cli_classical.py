"""The subcommands of the thesis's classical controllers: ``simulate`` (fly one on a flight
plan), ``profile`` (the flight profile beside Table 3.1), ``design`` (the gain schedule by
the thesis's routine) and ``reproduce`` (the thesis's figures and claims)."""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym

import rocket_env
from baselines.registry import CONTROLLERS, controller_env_kwargs, make_controller
from baselines.rollout import run_episode
from baselines.schedules import ScheduledGainPolicy
from experiments.cli_options import (
    PLAN_CHOICES,
    SEED,
    AddCommand,
    lead_option,
    out_dir,
    out_option,
)
from experiments.cli_tables import format_table, loss_line, metrics_table
from rocket_env.env import CONTROL_PERIOD_S
from rocket_env.params import RocketParams
from rocket_env.profile import TABLE_3_1, FlightProfile
from rocket_env.records import (
    flight_summary,
    package_versions,
    write_json,
    write_trajectory_csv,
)

__all__ = ["add_design", "add_profile", "add_reproduce", "add_simulate"]

ENV_ID = "RocketAttitude-v0"


def _simulate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    out = out_dir(args, parser)
    out.mkdir(parents=True, exist_ok=True)

    spec = CONTROLLERS[args.controller]
    if spec.action_mode != "gain" and args.lead != "zoh":
        parser.error(
            f"--lead {args.lead} is for the gain-mode controllers; {args.controller} flies in "
            f"{spec.action_mode} mode, without a lead network"
        )
    env_kwargs = controller_env_kwargs(args.controller, args.lead)
    env = gym.make(ENV_ID, flight_plan=args.plan, **env_kwargs)
    try:
        base = env.unwrapped
        assert isinstance(base, rocket_env.RocketAttitudeEnv)
        lead = args.lead if spec.action_mode == "gain" else None
        policy = make_controller(args.controller, base.params, lead_realization=lead)
        traj, metrics, infos = run_episode(env, policy, seed=args.seed)
        plan = base.flight_plan  # the plan flown (drawn at the reset with --plan random)
        flap_limit_deg = base.params.flap_limit_deg
        burnout_s = base.profile.burnout_time_s
        apogee_s = base.profile.apogee_time_s
        steps = base.n_steps
    finally:
        env.close()

    record: dict[str, Any] = {
        "controller": args.controller,
        "plan": args.plan,
        "seed": args.seed,
        "env": {
            "id": ENV_ID,
            "action_mode": spec.action_mode,
            **({"lead_realization": args.lead} if spec.action_mode == "gain" else {}),
            "control_period_s": CONTROL_PERIOD_S,
            "steps": steps,
            "apogee_time_s": apogee_s,
            "burnout_time_s": burnout_s,
            "flap_limit_deg": flap_limit_deg,
        },
        "description": spec.description,
        **flight_summary(plan, metrics, infos[-1]),
        "windows": {name: m.as_dict() for name, m in metrics.items()},
        # The controller's own record (the MPC's solver statuses and fallbacks), if any.
        "controller_diagnostics": infos[-1].get("controller"),
        "versions": package_versions(),
    }
    if isinstance(policy, ScheduledGainPolicy):
        schedule = policy.schedule
        record["schedule"] = {
            "name": schedule.name,
            "time_s": list(schedule.times_s),
            "roll_gain": list(schedule.roll_gain),
            "pitch_gain": list(schedule.pitch_gain),
        }
    write_json(out / "metrics.json", record)
    write_trajectory_csv(out / "trajectory.csv", traj, infos)

    from rocket_env.figures import flight_figure, save_png

    fig = flight_figure(
        traj,
        title=f"{args.controller}: {spec.description}, {args.plan} flight plan",
        flap_limit_deg=flap_limit_deg,
        windows=plan.windows,
        metrics=metrics,
        burnout_s=burnout_s,
    )
    save_png(fig, out / "flight.png")

    lead_note = f", {args.lead} lead" if spec.action_mode == "gain" else ""
    print(f"{args.controller} on the {args.plan} plan (seed {args.seed}{lead_note}), {steps} steps")
    print(metrics_table(metrics, plan.windows))
    print(loss_line(record))
    print(f"wrote {out / 'metrics.json'}, {out / 'trajectory.csv'}, {out / 'flight.png'}")
    return 0


def _profile(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    params = RocketParams()
    profile = FlightProfile.from_params(params)
    rho = params.air_density_slug_ft3
    header = (
        ("time", "altitude", "altitude", "velocity", "velocity", "qbar", "qbar"),
        (
            "(s)",
            "model (ft)",
            "Table 3.1",
            "model (ft/s)",
            "Table 3.1",
            "model (psf)",
            "Table 3.1*",
        ),
    )
    rows = []
    for t, alt, vel in TABLE_3_1:
        rows.append(
            (
                f"{t:.1f}",
                f"{float(profile.altitude(t)):.1f}",
                f"{alt:.1f}",
                f"{float(profile.velocity(t)):.1f}",
                f"{vel:.1f}",
                f"{float(profile.dynamic_pressure(t, params)):.1f}",
                f"{0.5 * rho * vel * vel:.1f}",
            )
        )
    print("Flight profile (Appendix A, RK4 at 0.01 s) beside Table 3.1 as printed")
    print(format_table([*header, *rows]))
    print(
        "* Table 3.1 prints no dynamic pressure: this column is rho U^2 / 2 of its printed "
        f"velocity, rho = {rho} slug/ft^3."
    )
    print(
        f"apogee {profile.apogee_time_s:.2f} s, burnout {profile.burnout_time_s:.2f} s, "
        f"rail exit {profile.rail_exit_time_s:.2f} s"
    )
    return 0


def _design(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    out = out_dir(args, parser)
    from baselines.design import design_schedule, write_design

    result = design_schedule(RocketParams())
    written = write_design(result, out)
    s = result.schedule
    print(f"designed schedule ({len(s.times_s)} rows, {result.elapsed_s:.1f} s to design)")
    print(
        format_table(
            [("time (s)", "K_R", "K_P")]
            + [
                (f"{t:.1f}", f"{kr:.2f}", f"{kp:.2f}")
                for t, kr, kp in zip(s.times_s, s.roll_gain, s.pitch_gain, strict=True)
            ]
        )
    )
    print(f"wrote {len(written)} files into {out}")
    return 0


def _reproduce(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    out = out_dir(args, parser)
    from experiments.reproduce import reproduce

    rows = reproduce(out, lead=args.lead)
    print(
        format_table(
            [("source", "claim", "thesis", "this code", "agrees", "rule")]
            + [
                (c.source, c.claim, c.thesis, c.ours, "yes" if c.agrees else "no", c.rule)
                for c in rows
            ]
        )
    )
    print(f"wrote the figures, claims.md and claims.json into {out} ({args.lead} lead)")
    return 0


def add_simulate(add: AddCommand) -> None:
    """Register ``simulate``: one classical controller on one flight plan."""
    sim = add(
        "simulate",
        _simulate,
        "fly a classical controller on a flight plan and write metrics, trajectory, plot",
        "Fly RocketAttitude-v0 with a named classical controller (in the action mode it "
        "needs) and write metrics.json, trajectory.csv and flight.png into --out.",
    )
    sim.add_argument(
        "--controller",
        required=True,
        choices=list(CONTROLLERS),
        help="controller: "
        + "; ".join(f"{name}: {spec.description}" for name, spec in CONTROLLERS.items()),
    )
    sim.add_argument(
        "--plan",
        required=True,
        choices=PLAN_CHOICES,
        help="flight plan: stepped (Table 3.1), ramped (Table 7.1), or random (drawn from "
        "--seed; docs/flight-plans.md)",
    )
    sim.add_argument(
        "--seed",
        type=SEED,
        default=0,
        help="seed of env.reset (the nominal flight draws nothing, so it is the same for any)",
    )
    lead_option(sim, "a gain-mode controller's env")
    out_option(sim)


def add_profile(add: AddCommand) -> None:
    """Register ``profile``: the flight profile beside Table 3.1."""
    add(
        "profile",
        _profile,
        "print the flight profile every second beside Table 3.1",
        "Print altitude, velocity and dynamic pressure every second, 0-15 s, next to Table "
        "3.1's printed values. Writes no files.",
    )


def add_design(add: AddCommand) -> None:
    """Register ``design``: the gain schedule by the thesis's routine."""
    des = add(
        "design",
        _design,
        "design the gain schedule (the thesis's routine, §5) and write it with its figures",
        "For every 0.5 s of the flight, sweep each channel's gain on the frozen loop (lead, "
        "servo, airframe) at the nominal velocity and +-10 %, pick it by the documented cost "
        "(baselines.design), and write schedule.csv, schedule.json and the figures of thesis "
        "§5 into --out.",
    )
    out_option(des)


def add_reproduce(add: AddCommand) -> None:
    """Register ``reproduce``: the thesis's figures and claims."""
    rep = add(
        "reproduce",
        _reproduce,
        "regenerate the thesis's figures and check its claims",
        "Fly the thesis's schedules and plans, write the figures of its §5 and §6 and "
        "claims.md / claims.json (each claim beside what this code gives) into --out; "
        "§6's flights with the lead network realised as --lead says.",
    )
    lead_option(rep, "§6's env")
    out_option(rep)
