"""Hyperparameter tuning with Optuna, scored and pruned on the validation set (docs/tuning.md).

:func:`tune` runs an Optuna study over an agent's hyperparameters. Each trial trains the
agent's default config (:func:`agents.config.default_config`) with the trial's
hyperparameters on the training distribution (:func:`agents.flightsets.training_env`:
randomized rockets and random plans), as the benchmark trains it. The evaluations during
training fly the validation set (``agents.flightsets.validation_set``). For an SB3 or
sb3-contrib agent each is reported to Optuna, whose pruner stops a trial that falls behind
the others at the same step, and a trial's score is its best validation mean return. A
CMA-ES trial (its search's own validations, not pruned) scores what its run chose its best
model by (:func:`cma_score`). No test set of the benchmark is ever flown.

The study lives in Optuna's storage (a database URL, default ``sqlite:///<out>/study.db``),
so an interrupted study resumes: a rerun with the same storage and study name runs only the
trials still missing from `trials`.

Example
-------
>>> from agents.tune import SEARCH_SPACES
>>> sorted(SEARCH_SPACES)
['ars', 'cma', 'ppo', 'rppo', 'sac', 'td3']
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from agents.config import TrainConfig, default_config, load_config
from agents.flightsets import training_env
from agents.hyperparams import CMAParams
from rocket_env.fields import check_choice, check_int
from rocket_env.io import atomic_open

if TYPE_CHECKING:
    import optuna

__all__ = [
    "SEARCH_SPACES",
    "TuneResult",
    "cma_score",
    "default_trial",
    "sample_hyperparams",
    "trial_config",
    "tune",
]


def _ppo(trial: optuna.Trial) -> dict[str, Any]:
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.95, 0.98, 0.99, 0.995]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
        "log_std_init": trial.suggest_float("log_std_init", -2.0, 0.0),
    }


def _off_policy(trial: optuna.Trial) -> dict[str, Any]:
    return {
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "gamma": trial.suggest_categorical("gamma", [0.95, 0.98, 0.99, 0.995]),
        "tau": trial.suggest_categorical("tau", [0.001, 0.005, 0.01, 0.02]),
        "batch_size": trial.suggest_categorical("batch_size", [64, 128, 256, 512]),
    }


def _rppo(trial: optuna.Trial) -> dict[str, Any]:
    # The Zoo's recurrent PPO sampler is its PPO sampler; the LSTM's two draws are the ones
    # it keeps commented out, without its 256 and 512 units (too slow on two cores).
    return {
        **_ppo(trial),
        "lstm_hidden_size": trial.suggest_categorical("lstm_hidden_size", [16, 32, 64, 128]),
        "enable_critic_lstm": trial.suggest_categorical("enable_critic_lstm", [False, True]),
    }


def _ars(trial: optuna.Trial) -> dict[str, Any]:
    n_delta = trial.suggest_categorical("n_delta", [4, 6, 8, 32, 64])
    return {
        "n_delta": n_delta,
        # The Zoo draws a fraction of n_delta (0.1 to 1); drawing n_top itself keeps every
        # tuned name a field.
        "n_top": trial.suggest_int("n_top", 1, n_delta),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1.0, log=True),
        "delta_std": trial.suggest_categorical(
            "delta_std", [0.01, 0.02, 0.025, 0.03, 0.05, 0.1, 0.2, 0.3]
        ),
        "zero_policy": trial.suggest_categorical("zero_policy", [True, False]),
    }


def _cma(trial: optuna.Trial) -> dict[str, Any]:
    # The search's own settings only: the objective's terms (iae_weight, lost_penalty), the
    # policy's base and the selection rule stay the defaults', so that every trial's score
    # (cma_score) is the same measure.
    return {
        "sigma": trial.suggest_float("sigma", 0.05, 2.0, log=True),
        "population": trial.suggest_categorical("population", [12, 24, 48]),
        "knots": trial.suggest_int("knots", 2, 8),
        "train_rockets": trial.suggest_categorical("train_rockets", [15, 31, 63]),
    }


SEARCH_SPACES: dict[str, Callable[[optuna.Trial], dict[str, Any]]] = {
    "ppo": _ppo,
    "sac": _off_policy,
    "td3": _off_policy,
    "ars": _ars,
    "rppo": _rppo,
    "cma": _cma,
}
"""Per algorithm, the function that draws a trial's hyperparameters (fields of its
``PPOParams``, ``SACParams``, ``TD3Params``, ``ARSParams``, ``RecurrentPPOParams`` or
``CMAParams``). The SB3 and sb3-contrib ranges follow the RL Baselines3 Zoo's samplers, cut
to the fields that matter for a 150-step episode: the discount factor is kept where a 15 s
flight's horizon lies (0.95 to 0.995). CMA-ES's are its search's settings (initial step,
candidates, the schedule's knots, training rockets); what its objective weighs and how it
chooses its best model stay the defaults'."""


def sample_hyperparams(trial: optuna.Trial, algo: str) -> dict[str, Any]:
    """The hyperparameters `trial` suggests for `algo`, from :data:`SEARCH_SPACES`.

    Raises
    ------
    ValueError
        If `algo` has no search space.
    """
    check_choice("algo", algo, sorted(SEARCH_SPACES), owner="tune")
    return SEARCH_SPACES[algo](trial)


def default_trial(algo: str, mode: str) -> dict[str, Any]:
    """The default config's hyperparameters as a trial of `algo`'s search space: each
    tuned name's default value, a float or an int moved onto the range's nearest end when
    it lies outside (PPO's ``ent_coef`` 0 becomes the log range's 1e-8); a categorical
    default that is not a choice, or a None (ARS's ``n_top``), is left out (the sampler
    draws it). :func:`tune` runs it as
    a new study's trial 0, so the study always holds the defaults' own score.

    Examples
    --------
    >>> default_trial("ppo", "flap")["ent_coef"], default_trial("ppo", "flap")["gamma"]
    (1e-08, 0.99)
    """
    import optuna

    check_choice("algo", algo, sorted(SEARCH_SPACES), owner="tune")
    probe = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0)).ask()
    SEARCH_SPACES[algo](probe)
    defaults = default_config(algo, mode).hyperparams
    params: dict[str, Any] = {}
    for name, dist in probe.distributions.items():
        value = getattr(defaults, name)
        if value is None:
            continue
        if isinstance(dist, optuna.distributions.CategoricalDistribution):
            if value in dist.choices:
                params[name] = value
        elif isinstance(
            dist, (optuna.distributions.FloatDistribution, optuna.distributions.IntDistribution)
        ):
            params[name] = min(max(value, dist.low), dist.high)
    return params


_SB3_TIMESTEPS = 30_000  # an SB3 or sb3-contrib trial's default training steps
_SB3_FLIGHTS = 8  # and validation flights per evaluation


def trial_config(
    algo: str,
    mode: str,
    hyperparams: dict[str, Any],
    timesteps: int | None = None,
    seed: int = 0,
    validation_flights: int | None = None,
) -> TrainConfig:
    """The training run of one trial: the default config of `algo` in `mode` on the training
    distribution, with `hyperparams` and `timesteps` steps (rounded up to whole rollouts).

    An SB3 or sb3-contrib trial evaluates five times, one every fifth of the run (each a
    report to the pruner), on `validation_flights` validation flights; by default 30,000
    steps and 8 flights. A CMA-ES trial validates as its default config does (every 5
    generations, on ``CMAParams.validation_rockets`` rockets per plan: `validation_flights`
    sets them); by default it searches the default config's generations."""
    if algo == "cma":
        hp = dict(hyperparams)
        if validation_flights is not None:
            hp["validation_rockets"] = validation_flights
        base = default_config(algo, mode, seed=seed, hyperparams=hp)
        config = base.replace(env=training_env(base.env))
        return config if timesteps is None else config.with_timesteps(timesteps)
    timesteps = _SB3_TIMESTEPS if timesteps is None else timesteps
    flights = _SB3_FLIGHTS if validation_flights is None else validation_flights
    evaluations = {"flights": flights, "freq": max(1, timesteps // 5)}
    base = default_config(algo, mode, seed=seed, hyperparams=hyperparams, eval=evaluations)
    return base.replace(env=training_env(base.env)).with_timesteps(timesteps)


def _resolved_settings(settings: dict[str, Any], defaults: TrainConfig) -> dict[str, Any]:
    """A study's settings with ``timesteps`` and ``validation_flights`` of None replaced by
    the value they stand for in every trial (:func:`trial_config`'s default, the defaults'
    trial config `defaults`'s validation rockets for CMA-ES). A CMA-ES study's default budget
    stays None: it is each trial's default generations of its own population, not one
    number of steps."""
    out = dict(settings)
    if out.get("timesteps") is None and defaults.algo != "cma":
        out["timesteps"] = _SB3_TIMESTEPS
    if out.get("validation_flights") is None:
        hp = defaults.hyperparams
        out["validation_flights"] = (
            hp.validation_rockets if isinstance(hp, CMAParams) else _SB3_FLIGHTS
        )
    return out


def cma_score(run_dir: str | os.PathLike[str]) -> float:
    """A CMA-ES trial's score: the validation of the model its run kept (``best_model.zip``,
    the newest validation marked ``new_best`` in ``evaluations.json``) by the rule the run
    chose it by (``CMAParams.select_on``): the validation flights it beats with control kept
    (``"beaten"``), or minus its validation objective (``"objective"``). Higher is better.

    Raises
    ------
    ValueError
        If the run is not a CMA-ES run or kept no validated model.
    """
    run = Path(run_dir)
    hp = load_config(run / "config.json").hyperparams
    if not isinstance(hp, CMAParams):
        raise ValueError(f"the run in {run} is not a CMA-ES run")
    history = json.loads((run / "evaluations.json").read_text())["evaluations"]
    kept = [h for h in history if h.get("new_best")]
    if not kept:
        raise ValueError(f"the CMA-ES run in {run} kept no validated model")
    if hp.select_on == "beaten":
        return float(kept[-1]["beaten"])
    return -float(kept[-1]["objective"])


class _ReportToTrial(BaseCallback):
    """Called by :class:`agents.callbacks.FlightEvalCallback` after each evaluation: reports
    the validation mean return to the trial and stops training when the pruner says so."""

    def __init__(self, trial: optuna.Trial) -> None:
        super().__init__()
        self.trial = trial
        self.pruned = False

    def _on_step(self) -> bool:
        parent = self.parent
        assert isinstance(parent, EvalCallback)
        self.trial.report(float(parent.last_mean_reward), step=int(self.num_timesteps))
        if self.trial.should_prune():
            self.pruned = True
            return False
        return True


@dataclass(frozen=True)
class TuneResult:
    """What :func:`tune` found: also written to ``best.json`` in the study's directory.

    Attributes
    ----------
    study_name, storage : str
        Where the study lives (rerun with both to resume or extend it).
    best_value : float
        The best trial's score: its best validation mean return, or for CMA-ES
        :func:`cma_score`.
    best_params : dict
        Its hyperparameters (fields of the algorithm's params section).
    best_trial : int
        Its number; its run directory is ``trials/<number>``.
    complete, pruned, failed : int
        Trials of the study in each state.
    """

    study_name: str
    storage: str
    best_value: float
    best_params: dict[str, Any]
    best_trial: int
    complete: int
    pruned: int
    failed: int


def tune(
    algo: str,
    mode: str,
    trials: int,
    out_dir: str | os.PathLike[str],
    *,
    timesteps: int | None = None,
    storage: str | None = None,
    study_name: str | None = None,
    seed: int = 0,
    validation_flights: int | None = None,
) -> TuneResult:
    """Tune `algo` in `mode` with `trials` Optuna trials; return and write the best.

    Parameters
    ----------
    algo : {"ppo", "sac", "td3", "ars", "rppo", "cma"}
        The SB3 or sb3-contrib algorithm, or CMA-ES.
    mode : {"gain", "flap"}
        The action mode.
    trials : int
        Finished trials (complete or pruned) the study should hold, in [1, 10 000]; a
        resumed study runs only the missing ones, and only with the `algo`, `mode`,
        `timesteps`, `seed` and `validation_flights` it was started with (the study
        records them).
    out_dir : str or os.PathLike
        The study's directory: ``trials/<number>`` (each trial's run), ``best.json`` and,
        by default, the storage ``study.db``.
    timesteps : int, optional
        Training steps of each trial, in [1, 1e9]. Default 30 000; for CMA-ES the default
        config's generations.
    storage : str, optional
        Optuna's storage URL (``sqlite:///path.db``, ``postgresql://...``). Default
        ``sqlite:///<out_dir>/study.db``.
    study_name : str, optional
        Default ``"<algo>-<mode>"``.
    seed : int, optional
        Seed of the sampler and of every trial's training. Default 0.
    validation_flights : int, optional
        Validation flights per evaluation, in [1, 1000]. Default 8; for CMA-ES, rockets per
        plan (``CMAParams.validation_rockets``), by default the default config's.

    Returns
    -------
    TuneResult

    Raises
    ------
    ValueError
        If an argument is out of range or unknown, a resumed study was started with other
        settings, or no trial of the study finished.
    gymnasium.error.DependencyNotInstalled
        If Optuna is not installed (the ``train`` extra has it).
    """
    try:
        import optuna
    except ImportError:
        from gymnasium.error import DependencyNotInstalled

        raise DependencyNotInstalled(
            'tuning needs Optuna: pip install -e ".[train]" (or pip install optuna)'
        ) from None
    from agents.train import train

    check_choice("algo", algo, sorted(SEARCH_SPACES), owner="tune")
    check_choice("mode", mode, ("flap", "gain"), owner="tune")
    check_int("trials", trials, 1, 10_000, owner="tune")
    if timesteps is not None:
        check_int("timesteps", timesteps, 1, 10**9, owner="tune")
    if validation_flights is not None:
        check_int("validation_flights", validation_flights, 1, 1000, owner="tune")
    # the defaults' trial with these settings: what cannot train (a budget that rounds up
    # past the limit) is refused before anything is written
    defaults = trial_config(algo, mode, default_trial(algo, mode), None, seed, None)
    trial_config(algo, mode, default_trial(algo, mode), timesteps, seed, validation_flights)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    storage = storage or f"sqlite:///{(out / 'study.db').resolve()}"
    study_name = study_name or f"{algo}-{mode}"
    study = optuna.create_study(
        storage=storage,
        study_name=study_name,
        direction="maximize",
        load_if_exists=True,
        sampler=optuna.samplers.TPESampler(seed=seed),
        # No pruning before two trials finished and the first fifth of a run is trained (a
        # CMA-ES trial reports nothing: it is not pruned).
        pruner=optuna.pruners.MedianPruner(
            n_startup_trials=2, n_warmup_steps=(timesteps or _SB3_TIMESTEPS) // 5
        ),
    )

    # What the trials' scores depend on, beside the sampled hyperparameters: a resumed study
    # goes on only with the same, so that its trials stay comparable.
    # (a default is recorded as its value, so that naming it resumes a study run without it)
    settings = _resolved_settings(
        {
            "algo": algo,
            "mode": mode,
            "timesteps": timesteps,
            "seed": seed,
            "validation_flights": validation_flights,
        },
        defaults,
    )
    recorded = study.user_attrs.get("settings")
    # a study recorded before defaults were resolved holds None (resolved as this algo's and
    # mode's only when the study's are these: else the refusal names the algo or mode)
    if recorded is not None and (recorded.get("algo"), recorded.get("mode")) == (algo, mode):
        recorded = _resolved_settings(recorded, defaults)
    if recorded is not None and recorded != settings:
        changed = ", ".join(
            f"{name} {recorded.get(name)!r} (now {value!r})"
            for name, value in settings.items()
            if recorded.get(name) != value
        )
        raise ValueError(
            f"study {study_name!r} in {storage} was run with {changed}: resume it with the "
            "same settings, or name a new study (study_name; --study-name)"
        )
    if recorded is None:
        study.set_user_attr("settings", settings)

    def objective(trial: optuna.Trial) -> float:
        config = trial_config(
            algo, mode, sample_hyperparams(trial, algo), timesteps, seed, validation_flights
        )
        if algo == "cma":  # its own validations; the score of the model it kept
            return cma_score(train(config, out / "trials" / str(trial.number)))
        report = _ReportToTrial(trial)
        run = train(config, out / "trials" / str(trial.number), after_eval=report)
        history = json.loads((run / "evaluations.json").read_text())["evaluations"]
        if report.pruned:
            raise optuna.TrialPruned()
        return max(float(h["mean_reward"]) for h in history)

    if not study.get_trials(deepcopy=False):  # a new study: the defaults first, trial 0
        study.enqueue_trial(default_trial(algo, mode))
    finished = (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)
    remaining = trials - len(study.get_trials(deepcopy=False, states=finished))
    if remaining > 0:
        study.optimize(objective, n_trials=remaining)
    states = [t.state for t in study.get_trials(deepcopy=False)]
    complete = states.count(optuna.trial.TrialState.COMPLETE)
    if not complete:
        raise ValueError(f"study {study_name!r} in {storage} has no complete trial")
    best = study.best_trial
    result = TuneResult(
        study_name=study_name,
        storage=storage,
        best_value=float(study.best_value),
        best_params=dict(best.params),
        best_trial=best.number,
        complete=complete,
        pruned=states.count(optuna.trial.TrialState.PRUNED),
        failed=states.count(optuna.trial.TrialState.FAIL),
    )
    # The best trial's run recorded the config it trained: best.json quotes it.
    record = json.loads((out / "trials" / str(best.number) / "config.json").read_text())
    summary = {
        **asdict(result),
        "algo": algo,
        "mode": mode,
        # as asked; by default the trials' own (CMA-ES: the best trial's generations)
        "timesteps": timesteps if timesteps is not None else record["config"]["total_timesteps"],
    }
    with atomic_open(out / "best.json") as fh:
        json.dump({**summary, "config": record["config"]}, fh, indent=1)
    return result
