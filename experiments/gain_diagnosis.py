"""Print the measurements of ``docs/learners.md``, "Gain mode: why it did not learn".

::

    python -m experiments.gain_diagnosis
    python -m experiments.gain_diagnosis --runs RUN_DIR [RUN_DIR ...]

Without ``--runs`` every number comes from flying policies in ``RocketAttitude-v0``'s gain
mode, without training: Table 7.2's schedule as actions, the gain-mode agents' initial and
trained (pretrained) policies, and the same policies with the Gaussian action noise that PPO
explores with (``PPOParams.log_std_init``), on the nominal flights and on validation flights
drawn like the benchmark's training distribution (``agents.flightsets.training_env``). With
``--runs`` it flies each training run's ``best_model.zip`` (in its own action mode and
observation, flap-mode runs included) on the same flights and on ``randomized`` test rockets
instead, beside thesis-7.2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.config import EnvConfig
from agents.flightsets import Flight, held_out_set, training_env, validation_set
from baselines import Policy, ScheduledGainPolicy, run_episode
from baselines.schedules import THESIS_7_2, GainSchedule
from experiments.stats import iqm
from rocket_env.env import CONTROL_PERIOD_S, action_to_gain, gain_to_action
from rocket_env.metrics import WindowMetrics, beats

GAIN_MODE = EnvConfig(action_mode="gain")
EDGE = 0.95  # an action this close to the box's bound is "at the edge"


@dataclass(frozen=True)
class FlightScore:
    """One flight of one policy: its return, summed window IAE (deg s), whether it lost
    control, and its window metrics (for ``rocket_env.metrics.beats``)."""

    episode_return: float
    iae_deg_s: float
    lost_control: bool
    windows: Mapping[str, WindowMetrics]


class ConstantGains:
    """The policy that flies the same gains ``(K_R, K_P)`` at every step."""

    action_mode = "gain"

    def __init__(self, gains: Sequence[float]) -> None:
        self.action = gain_to_action(list(gains)).astype(np.float32)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The constant action."""
        return self.action.copy()


class NoisyPolicy:
    """`base` plus independent Gaussian noise of standard deviation `std` on each action,
    clipped to the box: what PPO's Gaussian policy flies while it explores (SB3 samples
    ``mean + std * N(0, 1)`` and clips the sample to the action space before stepping)."""

    def __init__(self, base: Policy, std: float, seed: int) -> None:
        self.base, self.std = base, std
        self.action_mode = getattr(base, "action_mode", "gain")
        self.rng = np.random.default_rng(seed)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The base action with noise, clipped to ``[-1, 1]``."""
        a = np.asarray(self.base(obs), dtype=np.float64)
        return np.clip(a + self.rng.normal(0.0, self.std, a.shape), -1.0, 1.0).astype(np.float32)


def fly(policy: Policy, flight: Flight, interface: EnvConfig = GAIN_MODE) -> FlightScore:
    """Fly `policy` once on `flight` in `interface` (default gain mode with the env's reward
    weights); its return and summed window IAE."""
    env = flight.make_env(interface)
    obs, _ = env.reset()
    total, done, info = 0.0, False, dict[str, Any]()
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += float(reward)
        done = terminated or truncated
    iae = sum(m["iae_deg_s"] for m in info["metrics"].values())
    return FlightScore(total, float(iae), bool(info["lost_control"]), info["metrics"].windows())


def schedule_edge_shares(schedule: GainSchedule, n_steps: int = 150) -> tuple[float, float]:
    """Per channel, the share of the control samples 0 to ``n_steps - 1`` where the
    schedule's action ``a = K / 10 - 1`` is within ``1 - EDGE`` of the box's bound."""
    k = np.array([schedule.gains(i * CONTROL_PERIOD_S) for i in range(n_steps)])
    at_edge = np.abs(gain_to_action(k)) >= EDGE
    roll, pitch = at_edge.mean(axis=0)
    return float(roll), float(pitch)


def mean_scores(
    policies: dict[str, Policy],
    flights: Sequence[Flight],
    interfaces: Mapping[str, EnvConfig] | None = None,
) -> dict[str, list[FlightScore]]:
    """Every policy's score on every flight, by policy name, each in its interface
    (`interfaces`, by name; default gain mode)."""
    own = interfaces or {}
    return {
        name: [fly(p, f, own.get(name, GAIN_MODE)) for f in flights] for name, p in policies.items()
    }


def _report(title: str, scores: dict[str, list[FlightScore]], ref: list[FlightScore]) -> None:
    print(f"\n{title}")
    # "beats" scores the plan's windows only, so a flight can beat thesis-7.2 and still lose
    # control (outside the windows, or on the channel a window does not score): the last
    # column counts those.
    print(
        "| policy | mean return | IQM IAE ratio to thesis-7.2 | lost | beats thesis-7.2 "
        "| beats and lost |"
    )
    print("|---|---|---|---|---|---|")
    for name, s in scores.items():
        pairs = list(zip(s, ref, strict=True))
        ratio = iqm([a.iae_deg_s / b.iae_deg_s for a, b in pairs])
        lost = sum(a.lost_control for a in s)
        ret = np.mean([a.episode_return for a in s])
        won = [beats(a.windows, b.windows) for a, b in pairs]
        beaten = "-" if s is ref else f"{sum(won)}/{len(s)}"
        lost_won = sum(w and a.lost_control for w, a in zip(won, s, strict=True))
        both = "-" if s is ref else str(lost_won)
        print(f"| {name} | {ret:.1f} | {ratio:.2f} | {lost}/{len(s)} | {beaten} | {both} |")


def gains_flown(policy: Policy, flight: Flight) -> np.ndarray:
    """The gains ``(K_R, K_P)`` that `policy` flies at each step of `flight`, ``(n, 2)``."""
    env = flight.make_env(GAIN_MODE)
    obs, _ = env.reset()
    actions, done = [], False
    while not done:
        action = policy(obs)
        actions.append(action)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
    return action_to_gain(np.array(actions))


def _is_ppo(model: object) -> bool:
    from stable_baselines3 import PPO

    return isinstance(model, PPO)


def exploration_std(model: object) -> np.ndarray:
    """The per-action standard deviation of a PPO model's Gaussian policy (state-free:
    SB3's ``log_std`` parameter)."""
    if not _is_ppo(model):
        raise TypeError(f"exploration_std needs a PPO model, got {type(model).__name__}")
    log_std = model.policy.log_std  # type: ignore[attr-defined]  # ActorCriticPolicy's
    return np.exp(log_std.detach().numpy())


def channel_split(policy: Policy, flight: Flight) -> tuple[float, float, float, float]:
    """``(roll return, pitch return, roll IAE, pitch IAE)`` of one flight: the reward's
    error terms one channel at a time (the other weights set to 0) and the IAE (deg s)
    summed over each channel's windows."""
    returns = [
        fly(policy, flight, GAIN_MODE.replace(**{other: 0.0, "reward_effort": 0.0})).episode_return
        for other in ("reward_pitch", "reward_roll")
    ]
    env = flight.make_env(GAIN_MODE)
    _, metrics, _ = run_episode(env, policy)
    iae = [
        sum(m.iae_deg_s for name, m in metrics.items() if name.startswith(channel))
        for channel in ("roll", "pitch")
    ]
    return returns[0], returns[1], iae[0], iae[1]


def _flight_sets(randomized: int = 0, disturbed: int = 0) -> dict[str, list[Flight]]:
    sets = {
        "nominal (2 flights)": held_out_set("nominal", 1),
        "validation, the training distribution (16 flights)": validation_set(
            training_env(GAIN_MODE), 16
        ),
    }
    if randomized:
        sets[f"randomized ({2 * randomized} flights)"] = held_out_set("randomized", randomized)
    if disturbed:
        sets[f"disturbed ({2 * disturbed} flights)"] = held_out_set("disturbed", disturbed)
    return sets


def compare_runs(run_dirs: Sequence[str], randomized: int = 4, disturbed: int = 0) -> None:
    """Print each run's ``best_model.zip`` beside thesis-7.2 on the nominal flights, the
    validation flights, `randomized` ``randomized`` and `disturbed` ``disturbed`` test
    rockets (each on both thesis plans; the disturbed set's sensor delay, noise, wind and
    servo errors included)."""
    from agents.evaluate import ModelPolicy, load_model, model_env_config

    reference = ScheduledGainPolicy(THESIS_7_2)
    policies: dict[str, Policy] = {"thesis-7.2": reference}
    interfaces: dict[str, EnvConfig] = {}
    ramped = held_out_set("nominal", 1)[0]
    k_ref = gains_flown(reference, ramped)
    print("| run | exploration std | mean abs(K - 10), roll, pitch | mean abs(K - K_7.2) |")
    print("|---|---|---|---|")
    k_const = gains_flown(ConstantGains((10.0, 10.0)), ramped)
    apart = np.abs(k_const - k_ref).mean(axis=0)
    print(f"| K = (10, 10) | - | 0.0, 0.0 | {apart[0]:.1f}, {apart[1]:.1f} |")
    for run in run_dirs:
        name = run.rstrip("/").rsplit("/", 1)[-1]
        model = load_model(f"{run}/best_model.zip")
        policies[name] = ModelPolicy(model)
        interfaces[name] = model_env_config(model)
        std = ", ".join(f"{v:.2f}" for v in exploration_std(model)) if _is_ppo(model) else "-"
        if interfaces[name].action_mode != "gain":  # a flap-mode run flies no gains
            print(f"| {name} | {std} | - | - |")
            continue
        k = gains_flown(policies[name], ramped)
        off, apart = np.abs(k - 10.0).mean(axis=0), np.abs(k - k_ref).mean(axis=0)
        print(f"| {name} | {std} | {off[0]:.1f}, {off[1]:.1f} | {apart[0]:.1f}, {apart[1]:.1f} |")
    for title, flights in _flight_sets(randomized=randomized, disturbed=disturbed).items():
        scores = mean_scores(policies, flights, interfaces)
        _report(title, scores, scores["thesis-7.2"])


def diagnose() -> None:
    """Print the measurements made without training."""
    from agents.evaluate import ModelPolicy, load_model
    from agents.pretrained import model_path

    roll, pitch = schedule_edge_shares(THESIS_7_2)
    print(
        f"thesis-7.2 actions within {1 - EDGE:g} of the box's bound: roll {roll:.0%}, "
        f"pitch {pitch:.0%} of the 150 control samples"
    )
    ref_policy = ScheduledGainPolicy(THESIS_7_2)
    models = {name: load_model(model_path(name)) for name in ("ppo-gain", "sac-gain")}
    ppo_std = exploration_std(models["ppo-gain"])
    print(
        f"pretrained ppo-gain's exploration std after training: "
        f"{', '.join(f'{v:.2f}' for v in ppo_std)} (initial {math.exp(-0.5):.2f}, "
        "PPOParams.log_std_init = -0.5)"
    )
    policies: dict[str, Policy] = {
        "thesis-7.2": ref_policy,
        "K = (10, 10), the initial policy's mean": ConstantGains((10.0, 10.0)),
        "pretrained ppo-gain": ModelPolicy(models["ppo-gain"]),
        "pretrained sac-gain": ModelPolicy(models["sac-gain"]),
    }
    for title, flights in _flight_sets().items():
        scores = mean_scores(policies, flights)
        _report(f"deterministic, {title}", scores, scores["thesis-7.2"])
        noisy: dict[str, Policy] = {}
        for std in (math.exp(-0.5), math.exp(-1.5)):
            for name in ("thesis-7.2", "pretrained ppo-gain"):
                for seed in range(3):
                    noisy[f"{name} + N(0, {std:.2f}), seed {seed}"] = NoisyPolicy(
                        policies[name], std, seed
                    )
        noisy_scores = mean_scores(noisy, flights)
        merged: dict[str, list[FlightScore]] = {}
        for name, s in noisy_scores.items():  # the three noise seeds as one row
            merged.setdefault(name.rsplit(", seed", 1)[0], []).extend(s)
        ref3 = scores["thesis-7.2"] * 3
        _report(f"with PPO's exploration noise (3 seeds each), {title}", merged, ref3)
    flights = _flight_sets()["validation, the training distribution (16 flights)"]
    print("\nper channel, deterministic, mean over the 16 validation flights")
    print("| policy | roll return | pitch return | roll IAE (deg s) | pitch IAE (deg s) |")
    print("|---|---|---|---|---|")
    for name in ("thesis-7.2", "pretrained ppo-gain", "pretrained sac-gain"):
        split = np.mean([channel_split(policies[name], f) for f in flights], axis=0)
        print(f"| {name} | {split[0]:.1f} | {split[1]:.1f} | {split[2]:.0f} | {split[3]:.0f} |")


def main(argv: Sequence[str] | None = None) -> None:
    """The command: :func:`diagnose`, or :func:`compare_runs` with ``--runs``."""
    import torch

    parser = argparse.ArgumentParser(prog="python -m experiments.gain_diagnosis")
    parser.add_argument("--runs", nargs="+", metavar="RUN_DIR", help="training runs to fly")
    parser.add_argument(
        "--randomized",
        type=int,
        default=4,
        metavar="N",
        help="with --runs: randomized test rockets to fly, each on both thesis plans (default 4)",
    )
    parser.add_argument(
        "--disturbed",
        type=int,
        default=0,
        metavar="N",
        help="with --runs: also fly N rockets of the disturbed test set, both plans (default 0)",
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    if args.runs:
        compare_runs(args.runs, args.randomized, args.disturbed)
    else:
        diagnose()


if __name__ == "__main__":
    main()
