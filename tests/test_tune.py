"""Hyperparameter tuning (agents.tune): the study, its resumption, pruning, bad input."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("stable_baselines3")
optuna = pytest.importorskip("optuna")

from agents.config import default_config  # noqa: E402
from agents.train import train  # noqa: E402
from agents.tune import SEARCH_SPACES, tune  # noqa: E402
from experiments.cli import main  # noqa: E402

# SAC before learning_starts (1 500 steps) only flies: a trial costs about a second.
_FAST = {"timesteps": 300, "validation_flights": 1}


def test_a_study_scores_trials_on_the_validation_set_and_resumes(tmp_path):
    first = tune("sac", "flap", 2, tmp_path, **_FAST)
    assert first.complete + first.pruned == 2 and first.failed == 0
    assert (tmp_path / "study.db").exists()
    best = json.loads((tmp_path / "best.json").read_text())
    assert best["best_trial"] == first.best_trial and best["algo"] == "sac"
    # the score is the best validation mean return of that trial's own evaluations
    history = json.loads(
        (tmp_path / "trials" / str(first.best_trial) / "evaluations.json").read_text()
    )["evaluations"]
    assert first.best_value == pytest.approx(max(h["mean_reward"] for h in history))
    # every tuned name is a field the trial's config set
    config = best["config"]
    assert set(first.best_params) <= set(config["hyperparams"])
    for name, value in first.best_params.items():
        assert config["hyperparams"][name] == pytest.approx(value)
    # it trained on the training distribution, never a test set
    assert config["env"]["randomize"] and config["env"]["plan"] == "random"

    again = tune("sac", "flap", 3, tmp_path, **_FAST)  # resumes: one more trial
    assert again.complete + again.pruned == 3
    assert sorted(p.name for p in (tmp_path / "trials").iterdir()) == ["0", "1", "2"]
    tune("sac", "flap", 3, tmp_path, **_FAST)  # nothing missing: no new trial
    assert len(list((tmp_path / "trials").iterdir())) == 3


def test_a_cma_es_study_scores_each_trial_by_its_runs_own_rule(tmp_path, capsys):
    """A CMA-ES trial searches one generation here; its score is the kept model's validation
    by the run's select_on: flights beaten (flap mode's default) or minus the objective (gain
    mode's), read back from the trial's own files; trial 0 is the defaults'."""
    from agents.tune import cma_score, default_trial

    generation = default_config("cma", "flap").rollout_steps  # the defaults' generation
    result = tune("cma", "flap", 2, tmp_path / "flap", timesteps=1, validation_flights=2)
    assert result.complete == 2 and result.pruned == 0
    for n in (0, 1):
        run = tmp_path / "flap" / "trials" / str(n)
        history = json.loads((run / "evaluations.json").read_text())["evaluations"]
        config = json.loads((run / "config.json").read_text())["config"]
        assert config["hyperparams"]["validation_rockets"] == 2
        assert config["env"]["randomize"] and config["env"]["plan"] == "random"
        assert cma_score(run) == [h["beaten"] for h in history if h["new_best"]][-1]
    first = json.loads((tmp_path / "flap" / "trials" / "0" / "config.json").read_text())
    for name, value in default_trial("cma", "flap").items():
        assert first["config"]["hyperparams"][name] == pytest.approx(value)
    assert first["config"]["total_timesteps"] == generation  # one whole generation
    best = json.loads((tmp_path / "flap" / "best.json").read_text())
    assert best["best_value"] == max(
        cma_score(tmp_path / "flap" / "trials" / str(n)) for n in (0, 1)
    )

    assert (
        main(
            [
                "tune",
                "--algo",
                "cma",
                "--mode",
                "gain",
                "--trials",
                "1",
                "--timesteps",
                "1",
                "--validation-flights",
                "2",
                "--out",
                str(tmp_path / "gain"),
            ]
        )
        == 0
    )
    assert "score (agents.tune.cma_score)" in capsys.readouterr().out
    run = tmp_path / "gain" / "trials" / "0"
    history = json.loads((run / "evaluations.json").read_text())["evaluations"]
    assert cma_score(run) == -[h["objective"] for h in history if h["new_best"]][-1]
    (run / "evaluations.json").write_text(json.dumps({"evaluations": []}))
    with pytest.raises(ValueError, match="kept no validated model"):
        cma_score(run)
    from agents.config import save_config

    save_config(default_config("ppo", "gain"), run / "config.json")
    with pytest.raises(ValueError, match="not a CMA-ES run"):
        cma_score(run)


def test_the_search_spaces_name_fields_of_each_algorithm():
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for algo, space in SEARCH_SPACES.items():
        hp = default_config(algo, "gain").hyperparams
        drawn = space(study.ask())
        assert set(drawn) <= set(hp.to_dict()), algo
        hp.replace(**drawn)  # valid values of those fields


def test_after_eval_returning_false_stops_training_there(tmp_path):
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def _on_step(self) -> bool:
            return False

    config = default_config("sac", "gain", total_timesteps=900, eval={"freq": 150, "flights": 1})
    out = train(config, tmp_path / "run", after_eval=Stop())
    info = json.loads((out / "train_info.json").read_text())
    assert 150 <= info["env_steps"] < 300 and not info["finished"]
    assert (out / "model.zip").exists() and (out / "best_model.zip").exists()


def test_bad_input_is_named(tmp_path, capsys):
    with pytest.raises(ValueError, match="algo"):
        tune("dqn", "flap", 1, tmp_path)
    with pytest.raises(ValueError, match="trials"):
        tune("ppo", "gain", 0, tmp_path)
    with pytest.raises(SystemExit):
        main(["tune", "--trials", "0", "--out", str(tmp_path)])
    assert "--trials" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())  # nothing was written


def test_a_trial_the_pruner_stops_is_pruned_and_trains_no_further(tmp_path, monkeypatch):
    # A pruner that prunes at the first report: every trial stops at its first evaluation.
    monkeypatch.setattr(
        optuna.pruners, "MedianPruner", lambda **_: optuna.pruners.ThresholdPruner(lower=1e9)
    )
    with pytest.raises(ValueError, match="no complete trial"):
        tune("sac", "gain", 2, tmp_path, timesteps=750, validation_flights=1)
    study = optuna.load_study(study_name="sac-gain", storage=f"sqlite:///{tmp_path}/study.db")
    assert [t.state for t in study.trials] == [optuna.trial.TrialState.PRUNED] * 2
    for t in study.trials:
        info = json.loads((tmp_path / "trials" / str(t.number) / "train_info.json").read_text())
        assert info["env_steps"] < 750 and not info["finished"]
        assert list(t.intermediate_values) == [150]  # the first evaluation, one fifth in


@pytest.mark.parametrize("algo", sorted(SEARCH_SPACES))
def test_a_new_study_runs_the_defaults_first(algo, tmp_path):
    """Trial 0 of a new study is the default config (its values moved into the space where a
    default lies outside), so the study always scores the defaults it may replace."""
    from agents.tune import default_trial

    params = default_trial(algo, "flap")
    hp = default_config(algo, "flap").hyperparams
    assert params
    for name, value in params.items():
        default = getattr(hp, name)
        assert value == default or (name == "ent_coef" and default == 0.0 and value == 1e-8)
    if algo != "sac":
        return
    tune(algo, "flap", 1, tmp_path, **_FAST)
    config = json.loads((tmp_path / "trials" / "0" / "config.json").read_text())["config"]
    for name, value in params.items():
        assert config["hyperparams"][name] == pytest.approx(value)


def test_a_study_resumes_only_with_the_settings_it_was_started_with(tmp_path):
    """Its trials' scores depend on the budget, the validation flights and the seed: a
    resumed study with others is refused, naming them, and runs no trial."""
    tune("sac", "flap", 1, tmp_path, **_FAST)
    with pytest.raises(ValueError, match=r"timesteps 300 \(now 600\)"):
        tune("sac", "flap", 2, tmp_path, timesteps=600, validation_flights=1)
    with pytest.raises(ValueError, match=r"seed 0 \(now 1\), validation_flights 1 \(now 2\)"):
        tune("sac", "flap", 2, tmp_path, timesteps=300, validation_flights=2, seed=1)
    assert [p.name for p in (tmp_path / "trials").iterdir()] == ["0"]
    assert tune("sac", "flap", 2, tmp_path, **_FAST).complete == 2  # the same: it goes on


def test_a_study_run_with_the_defaults_resumes_with_them_named(tmp_path, monkeypatch):
    """A default is recorded as the value it stands for: a study started without
    ``timesteps`` and ``validation_flights`` resumes with them named (and one recorded as
    None before, by an older version, too); another value is still refused."""
    import agents.tune as tune_module

    monkeypatch.setattr(tune_module, "_SB3_TIMESTEPS", 300)
    monkeypatch.setattr(tune_module, "_SB3_FLIGHTS", 1)
    tune("sac", "flap", 1, tmp_path)
    assert tune("sac", "flap", 2, tmp_path, **_FAST).complete == 2
    import optuna

    study = optuna.load_study(study_name="sac-flap", storage=f"sqlite:///{tmp_path / 'study.db'}")
    recorded = dict(study.user_attrs["settings"])
    assert recorded["timesteps"] == 300 and recorded["validation_flights"] == 1
    study.set_user_attr("settings", {**recorded, "timesteps": None, "validation_flights": None})
    assert tune("sac", "flap", 3, tmp_path, **_FAST).complete == 3
    with pytest.raises(ValueError, match=r"validation_flights 1 \(now 2\)"):
        tune("sac", "flap", 4, tmp_path, timesteps=300, validation_flights=2)


def test_a_cma_studys_default_budget_stays_default_and_its_flights_resolve():
    """CMA-ES: None budget is each trial's default generations (kept None); None validation
    flights are the default config's validation rockets; given values are kept."""
    from agents.tune import _resolved_settings, default_trial, trial_config

    defaults = trial_config("cma", "flap", default_trial("cma", "flap"))
    rockets = defaults.hyperparams.validation_rockets
    got = _resolved_settings({"timesteps": None, "validation_flights": None}, defaults)
    assert got == {"timesteps": None, "validation_flights": rockets}
    given = {"timesteps": 1000, "validation_flights": 3}
    assert _resolved_settings(given, defaults) == given


def test_a_budget_that_rounds_past_the_limit_is_refused_before_a_study(tmp_path):
    with pytest.raises(ValueError, match="rounds up to .* past 1,000,000,000"):
        tune("ppo", "flap", 1, tmp_path, timesteps=10**9 - 1)
    assert not list(tmp_path.iterdir())
