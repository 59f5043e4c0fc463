"""Print the accuracy figures that ``docs/thesis-notes.md`` quotes ("Integration"): the
env's flights against the suite's independent fine-step reference integrator
(``tests/reference.py``), which stays with the tests, and the reference against itself at
finer steps.

::

    python tests/accuracy_facts.py

The other computed numbers of the notes come from ``python -m experiments.notes_facts``.
"""

from __future__ import annotations

import sys

import numpy as np
import reference  # tests/reference.py: this script's own directory is on sys.path

import rocket_env
from baselines import SCHEDULES
from rocket_env import RocketAttitudeEnv, RocketParams, plant


def _accuracy(
    mode: str,
    actions: np.ndarray,
    plan: str = "ramped",
    substeps: int = 10,
    h_ref: float = 1e-3,
    disturbances: dict[str, float] | None = None,
) -> tuple[float, float]:
    """Largest roll and pitch difference (deg) between the env and the reference; with
    ``disturbances`` (wind, misalignment, rate limit), the reference gets the env's
    per-period wind and the rate limit."""
    reference.H_REF = h_ref
    env = RocketAttitudeEnv(
        action_mode=mode, flight_plan=plan, substeps=substeps, disturbances=disturbances
    )
    env.reset(seed=0)
    for a in actions:
        env.step(a)
    tr = env.trajectory()
    cmd = np.radians(np.stack([tr.roll_cmd_deg, tr.pitch_cmd_deg], -1))
    d = env.disturbances
    rate = np.radians(d.servo_rate_limit_dps) if d and d.servo_rate_limit_dps else np.inf
    ref = reference.reference_flight(
        env.params, cmd, actions, mode, wind=env._dist.wind_of(0), rate_limit=float(rate)
    )
    err = np.degrees(np.abs(env.states - ref))
    return float(err[:, plant.ROLL].max()), float(err[:, plant.PITCH].max())


def main() -> None:
    """Print the figures, in the order of the notes' table."""
    n = 150
    rng = np.random.default_rng(7)
    flaps = rng.uniform(-1, 1, (n, 2))
    flaps[::3] = np.sign(flaps[::3])
    roll_err, pitch_err = _accuracy("flap", flaps)
    print(f"accuracy, random flap actions: roll {roll_err:.1e}, pitch {pitch_err:.1e} deg")
    for name, plan in (("thesis-7.2", "ramped"), ("thesis-6.1", "stepped")):
        acts = SCHEDULES[name].sample(np.arange(n) * 0.1) / 10.0 - 1.0
        roll_err, pitch_err = _accuracy("gain", acts, plan)
        print(f"accuracy, {name} {plan}: roll {roll_err:.1e}, pitch {pitch_err:.1e} deg")
    for seed in (0, 1):
        gains = np.repeat(np.random.default_rng(seed).uniform(-1, 1, (16, 2)), 10, axis=0)[:n]
        for sub in (10, 40):
            roll_err, pitch_err = _accuracy("gain", gains, substeps=sub)
            print(
                f"accuracy, random gains held 1 s (seed {seed}), {sub} substeps: "
                f"roll {roll_err:.2g}, pitch {pitch_err:.2g} deg"
            )
        env = RocketAttitudeEnv(action_mode="gain")
        cmd = np.radians(np.stack(env.plan.commands(np.arange(n + 1) * 0.1), -1))
        reference.H_REF = 1e-3
        r1 = reference.reference_flight(env.params, cmd, gains, "gain")
        reference.H_REF = 0.5e-3
        r2 = reference.reference_flight(env.params, cmd, gains, "gain")
        diff = float(np.degrees(np.abs(r1 - r2))[:, plant.ROLL].max())
        print(f"references at 1 ms and 0.5 ms, random gains (seed {seed}): roll {diff:.1g} deg")
    fast_servo = RocketParams(servo_damping_per_s=8.0, servo_stiffness_per_s2=100.0)
    truth = None
    for label, substeps in (("env, 10 substeps", 10), ("env, 40 substeps", 40)):
        env = RocketAttitudeEnv(substeps=substeps, params=fast_servo)
        env.reset(seed=0)
        for a in flaps:
            env.step(a)
        if truth is None:
            tr = env.trajectory()
            cmd = np.radians(np.stack([tr.roll_cmd_deg, tr.pitch_cmd_deg], -1))
            reference.H_REF = 0.125e-3
            truth = reference.reference_flight(env.params, cmd, flaps, "flap")
        err = np.degrees(np.abs(env.states - truth))
        print(
            f"fast servo (c1 8, c0 100), random flaps, {label} vs a 0.125 ms reference: "
            f"roll {err[:, plant.ROLL].max():.2g}, pitch {err[:, plant.PITCH].max():.2g} deg"
        )
    acts = SCHEDULES["thesis-7.2"].sample(np.arange(n) * 0.1) / 10.0 - 1.0
    roll_err, pitch_err = _accuracy("gain", acts, disturbances={"servo_rate_limit_dps": 20.0})
    print(f"accuracy, thesis-7.2 with a 20 deg/s servo: roll {roll_err:.1e}, pitch {pitch_err:.1e}")
    wind = {"gust_deg": 2.0, "gust_start_s": 4.0, "gust_duration_s": 2.0}
    roll_err, pitch_err = _accuracy(
        "flap", flaps, disturbances=wind | {"roll_misalignment_deg": 0.5}
    )
    print(
        f"accuracy, gust and misalignment, random flaps: roll {roll_err:.1e}, pitch {pitch_err:.1e}"
    )
    print(
        f"(rocket-attitude {rocket_env.__version__}, numpy {np.__version__}, "
        f"python {sys.version.split()[0]})"
    )


if __name__ == "__main__":
    main()
