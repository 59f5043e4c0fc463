"""The subcommands of the learned controllers: ``train`` (an SB3 or CMA-ES agent),
``evaluate`` (fly a trained or pretrained one), ``pretrained`` (list the shipped agents or
show a model card) and ``tune`` (an agent's hyperparameters with Optuna)."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agents.config import ALGORITHMS
from agents.flightsets import TEST_SETS
from experiments.argtypes import int_in
from experiments.cli_options import PLAN_CHOICES, SEED, AddCommand, out_dir, out_option
from experiments.cli_tables import format_table, loss_line, metrics_table
from rocket_env.disturbances import FAULTS
from rocket_env.metrics import Window, WindowMetrics

__all__ = ["add_evaluate", "add_pretrained", "add_train", "add_tune"]


def _window_metrics(d: Mapping[str, Any]) -> WindowMetrics:
    """``WindowMetrics`` back from its ``as_dict()`` (None was NaN)."""
    fields: dict[str, Any] = {k: (math.nan if v is None else v) for k, v in d.items()}
    return WindowMetrics(**fields)


def _disturbances_arg(text: str) -> dict[str, Any]:
    """``--disturbances``: a JSON object of ``Disturbances`` fields, checked as the config
    checks it (so a bad field fails here, naming the option)."""
    from agents.config import EnvConfig

    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r} is not valid JSON: {exc}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not a JSON object of Disturbances fields, e.g. '{{\"gust_deg\": 2}}'"
        )
    try:
        EnvConfig(disturbances=value)
    except (TypeError, ValueError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return value


def _train(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from agents.config import default_config, load_config
    from agents.train import train

    try:
        if args.config is not None:
            config = load_config(args.config)
        else:
            mode = args.mode or ("flap" if args.algo == "cma" else "gain")
            config = default_config(args.algo, mode)
        changes: dict[str, Any] = {"progress_bar": args.progress_bar}
        if args.seed is not None:
            changes["seed"] = args.seed
        # The training conditions given on the command line; the config's own for the rest.
        given = {
            "randomize": True if args.randomize else None,
            "disturbances": args.disturbances,
            "fault": args.fault,
            "gain_residual_octaves": args.gain_residual,
        }
        env = {name: value for name, value in given.items() if value is not None}
        if env:
            changes["env"] = env
        config = config.replace(**changes)
        if args.timesteps is not None or args.n_envs is not None:
            timesteps = config.total_timesteps if args.timesteps is None else args.timesteps
            config = config.with_timesteps(timesteps, n_envs=args.n_envs)
            if config.requested_timesteps is not None:
                print(
                    f"{config.algo.upper()} trains whole rollouts of {config.rollout_steps:,} "
                    f"steps: {'the budget' if args.timesteps is None else '--timesteps'} "
                    f"{timesteps:,} rounded up to "
                    f"{config.total_timesteps:,} (both recorded in config.json)"
                )
        out = train(config, args.out, resume=args.resume, workers=args.workers)
    except (FileExistsError, FileNotFoundError, ValueError, TypeError) as exc:
        parser.error(str(exc))
    print(
        f"trained {config.algo.upper()} ({config.env.action_mode} mode) for "
        f"{config.total_timesteps} steps into {out}"
    )
    if config.algo == "ars":  # whole iterations: the steps flown can pass the budget
        flown = json.loads((out / "train_info.json").read_text())["env_steps"]
        print(f"ARS flies whole iterations: {flown:,} steps flown (train_info.json)")
    return 0


def _evaluate(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    if args.set is not None:
        return _evaluate_set(args, parser)
    if args.size is not None or args.against is not None:
        parser.error("--size and --against go with --set")
    from agents.evaluate import evaluate

    try:
        record = evaluate(
            args.model, args.plan, args.episodes, args.out, randomize=args.randomize, seed=args.seed
        )
    except (FileNotFoundError, ValueError, NotImplementedError) as exc:
        parser.error(str(exc))
    windows = {name: _window_metrics(m) for name, m in record["windows"].items()}
    spans = [Window(name, **w) for name, w in record["window_definitions"].items()]
    print(f"{args.model} on the {args.plan} plan")
    print(metrics_table(windows, spans))
    print(loss_line(record))
    print(f"wrote metrics.json, trajectory.csv and flight.png into {args.out}")
    return 0


def _evaluate_set(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    """``evaluate --set``: the model beside thesis-7.2 (and ``--against``) on a test set."""
    from experiments.heldout import score_model, write_scores
    from experiments.report import headline_cells, worse_line

    given = [f"--{k}" for k in ("episodes", "seed") if getattr(args, k) != parser.get_default(k)]
    if args.randomize:
        given.append("--randomize")
    if given:
        parser.error(f"{', '.join(given)} go with --plan; --set flies the set's own flights")
    out = out_dir(args, parser)
    if args.against is not None and "none" in args.against and len(args.against) > 1:
        parser.error("--against none flies thesis-7.2 alone: give it alone, or only names")
    against = ("lqr",) if args.against is None else tuple(a for a in args.against if a != "none")
    try:
        record = score_model(args.model, args.set, args.size, against)
    except (FileNotFoundError, ValueError) as exc:
        parser.error(str(exc))
    path = write_scores(record, out)
    reference = record["reference"]
    header = [
        "controller",
        f"beats {reference}",
        "P(improvement)",
        "IQM IAE ratio [95 % CI]",
        "lost",
    ]
    rows = [headline_cells(c, e, reference) for c, e in record["statistics"].items()]
    n = len(record["flights"])
    print(f"{args.model} on the {args.set} set ({n} flights)")
    print(format_table([header, *rows]))
    for controller, entry in record["statistics"].items():
        if controller != reference:
            print(f"{controller} is worse than {reference} on: {worse_line(entry)}")
    print(f"wrote {path}")
    return 0


def _pretrained(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from agents import pretrained

    try:
        if args.name is not None:
            print(pretrained.card(args.name).path.with_name("README.md").read_text(), end="")
            return 0
        for name in pretrained.names():
            print(pretrained.card(name).line())
    except ValueError as exc:
        parser.error(str(exc))
    return 0


def _tune(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from gymnasium.error import DependencyNotInstalled

    from agents.tune import tune

    try:
        result = tune(
            args.algo,
            args.mode,
            args.trials,
            args.out,
            timesteps=args.timesteps,
            storage=args.storage,
            study_name=args.study_name,
            seed=args.seed,
            validation_flights=args.validation_flights,
        )
    except (DependencyNotInstalled, ValueError) as exc:
        parser.error(str(exc))
    print(
        f"study {result.study_name} ({result.storage}): {result.complete} complete, "
        f"{result.pruned} pruned, {result.failed} failed trials"
    )
    score = "score (agents.tune.cma_score)" if args.algo == "cma" else "validation mean return"
    print(f"best: trial {result.best_trial}, {score} {result.best_value:.2f}")
    for name, value in result.best_params.items():
        print(f"  {name} = {value}")
    print(f"written to {Path(args.out) / 'best.json'}")
    return 0


def add_train(add: AddCommand) -> None:
    """Register ``train``: an agent in gain or flap mode."""
    tr = add(
        "train",
        _train,
        "train an agent (PPO, SAC, TD3, ARS, recurrent PPO or CMA-ES) in gain or flap mode",
        "Train an agent into --out: model.zip, best_model.zip, checkpoints/, TensorBoard logs "
        "in tb/, config.json and train_info.json. --resume continues an interrupted run from "
        "its last checkpoint to the same total budget. --randomize, --disturbances and --fault "
        "train under randomised rockets, disturbances or a fault (domain randomisation); the "
        "evaluations during training, `evaluate` and the benchmark fly their own flights "
        "without them. Training runs torch on one thread (config torch_threads): the networks "
        "are small, and a second thread mostly fights the env for the second core.",
    )
    tr.add_argument(
        "--algo",
        choices=ALGORITHMS,
        default="sac",
        help="the stable-baselines3 algorithm; ars (augmented random search) or rppo "
        "(recurrent PPO, an LSTM policy) of sb3-contrib; or cma: CMA-ES over a small "
        "policy's weights (docs/learners.md) (ignored with --config)",
    )
    tr.add_argument(
        "--mode",
        choices=("gain", "flap"),
        default=None,
        help="action mode: gain (the agent schedules the thesis loop's K_R, K_P) or flap (the "
        "agent commands the flaps) (default: gain, flap for cma; ignored with --config)",
    )
    tr.add_argument(
        "--timesteps",
        type=int_in(1, 10**9),
        default=None,
        metavar="N",
        help="training budget in env steps, any positive N; PPO and RPPO round it up to "
        "whole rollouts (a multiple of n_steps), say so and record both in config.json; "
        "ARS ends at the first whole iteration at or after N "
        "(default: the config's, e.g. 100,000 for sac-gain)",
    )
    tr.add_argument(
        "--seed",
        type=SEED,
        default=None,
        help="seed of the algorithm and the training env (default: the config's, 0)",
    )
    tr.add_argument(
        "--n-envs",
        type=int_in(1, 4096),
        default=None,
        metavar="N",
        help="training flights stepped together in the native vector env; PPO's rollout is "
        "n_steps × N, and the budget is rounded up to whole rollouts; ARS takes 1 only "
        "(default: the config's, 1)",
    )
    tr.add_argument(
        "--workers",
        type=int_in(1, 64),
        default=1,
        metavar="N",
        help="cma only: processes that fly each generation's training batches, 2 up to "
        "plans x fault groups (2 for the defaults' two plans: both cores), or 1: in this "
        "process; the same search for any N",
    )
    tr.add_argument(
        "--config",
        default=None,
        metavar="JSON",
        help="a config.json to train from, as a run writes it (default: the defaults of "
        "--algo and --mode)",
    )
    tr.add_argument(
        "--randomize",
        action="store_true",
        help="a new rocket each training episode, from the env's default ranges",
    )
    tr.add_argument(
        "--disturbances",
        type=_disturbances_arg,
        default=None,
        metavar="JSON",
        help="disturbances of the training env, a JSON object of Disturbances fields, e.g. "
        '\'{"turbulence_deg": 1.0, "gyro_noise_dps": 0.2}\'',
    )
    tr.add_argument(
        "--fault",
        choices=sorted(FAULTS),
        default=None,
        help="an actuator fault of the training env",
    )
    tr.add_argument(
        "--gain-residual",
        type=float,
        default=None,
        metavar="OCTAVES",
        help="gain mode: the agent corrects thesis-7.2's gains, K = K_7.2(t) 2^(OCTAVES a), "
        "instead of setting K = 10 (a + 1) (agents.residual; default: the config's, 1 for "
        "PPO, SAC and ARS, else 0)",
    )
    out_option(tr, "run directory")
    tr.add_argument("--resume", action="store_true", help="continue the run in --out")
    tr.add_argument("--progress-bar", action="store_true", help="show SB3's progress bar")


def add_evaluate(add: AddCommand) -> None:
    """Register ``evaluate``: fly a trained or pretrained agent."""
    ev = add(
        "evaluate",
        _evaluate,
        "fly a trained agent and write metrics, trajectory and plot",
        "Fly a trained model (deterministic actions) and write metrics.json, trajectory.csv "
        "and flight.png into --out, as simulate does.",
    )
    ev.add_argument(
        "--model",
        required=True,
        metavar="PATH",
        help="a model.zip or best_model.zip of a run, or pretrained:NAME (a pretrained agent: "
        "rocket-attitude pretrained lists them)",
    )
    what = ev.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--plan",
        choices=PLAN_CHOICES,
        help="flight plan: stepped (Table 3.1), ramped (Table 7.1), or random (a plan per "
        "episode, drawn from the episode's seed; docs/flight-plans.md)",
    )
    what.add_argument(
        "--set",
        choices=TEST_SETS,
        help="a held-out test set of the benchmark instead: fly all its flights beside "
        "thesis-7.2 and --against, score them as the benchmark does, print the table and "
        "write scores.json (docs/benchmark.md)",
    )
    ev.add_argument(
        "--episodes",
        type=int_in(1, 10_000),
        default=1,
        help="with --plan: flights to fly; the nominal flight is deterministic, "
        "so more than one only repeats it unless --randomize or --plan random",
    )
    ev.add_argument(
        "--randomize",
        action="store_true",
        help="with --plan: fly the benchmark's fixed set of randomized flights",
    )
    ev.add_argument("--seed", type=SEED, default=0, help="with --plan: seed of the first env.reset")
    ev.add_argument(
        "--size",
        type=int_in(1, 100_000),
        help="with --set: rockets of the set (plans of random-plans); default the standard "
        "budget's, the published benchmark's set",
    )
    ev.add_argument(
        "--against",
        nargs="+",
        metavar="NAME",
        help="with --set: classical controllers of the benchmark to fly beside it, e.g. lqr "
        "mpc pid thesis-6.1 designed (default lqr; none for thesis-7.2 alone)",
    )
    out_option(ev)


def add_pretrained(add: AddCommand) -> None:
    """Register ``pretrained``: the shipped agents and their model cards."""
    pre = add(
        "pretrained",
        _pretrained,
        "list the pretrained agents, or show one's model card",
        "Without NAME, list the pretrained agents that ship with the package, one line each, "
        "NAME first; fly one with evaluate --model pretrained:NAME (docs/pretrained.md). "
        "With NAME, print its model card.",
    )
    pre.add_argument("name", nargs="?", default=None, metavar="NAME", help="a pretrained agent")


def add_tune(add: AddCommand) -> None:
    """Register ``tune``: an agent's hyperparameters with Optuna."""
    tu = add(
        "tune",
        _tune,
        "tune an agent's hyperparameters with Optuna, on the validation set",
        "Run an Optuna study (TPE sampler, median pruner) over the hyperparameters of --algo "
        "in --mode. Each trial trains on the training distribution (randomized rockets, random "
        "plans) and is scored, and pruned, on the validation set's mean return (CMA-ES: scored "
        "by what its run chose its best model by, not pruned), never on a test set. The study "
        "lives in --storage, so a rerun resumes it and runs only the missing trials. Writes "
        "trials/<n>/ (each trial's run) and best.json into --out (docs/tuning.md).",
    )
    tu.add_argument(
        "--algo",
        choices=ALGORITHMS,
        default="ppo",
        help="the SB3 or sb3-contrib algorithm, or CMA-ES",
    )
    tu.add_argument("--mode", choices=("gain", "flap"), default="gain", help="action mode")
    tu.add_argument(
        "--trials",
        type=int_in(1, 10_000),
        default=20,
        help="finished (complete or pruned) trials the study should hold",
    )
    tu.add_argument(
        "--timesteps",
        type=int_in(1, 10**9),
        default=None,
        metavar="N",
        help="training steps of each trial, rounded up to whole rollouts (default: 30000; "
        "CMA-ES: its default config's generations)",
    )
    tu.add_argument(
        "--storage",
        default=None,
        metavar="URL",
        help="Optuna storage URL, e.g. sqlite:///study.db (default: sqlite:///OUT/study.db)",
    )
    tu.add_argument("--study-name", default=None, help="the study's name (default: ALGO-MODE)")
    tu.add_argument("--seed", type=SEED, default=0, help="seed of the sampler and of every trial")
    tu.add_argument(
        "--validation-flights",
        type=int_in(1, 1000),
        default=None,
        metavar="N",
        help="validation flights per evaluation (default: 8; CMA-ES: rockets per plan, its "
        "default config's)",
    )
    out_option(tu, "study directory")
