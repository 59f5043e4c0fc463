"""agents.es: the CMA-ES agent's batch metrics, policies, runs, files and resumption."""

from __future__ import annotations

import json
import zipfile
from collections import Counter

import numpy as np
import pytest

pytest.importorskip("cmaes")
pytest.importorskip("tensorboard")

from agents import es, es_flights, es_policies, es_workers  # noqa: E402
from agents.config import EnvConfig, default_config  # noqa: E402
from agents.evaluate import ModelPolicy, evaluate, inspect_model, load_model  # noqa: E402
from agents.hyperparams import CMAParams  # noqa: E402
from agents.train import train  # noqa: E402
from rocket_env.env import window_metrics  # noqa: E402
from rocket_env.metrics import THESIS_WINDOWS, LossBounds, lost_control_time  # noqa: E402

TINY = {"population": 6, "train_rockets": 1, "validation_rockets": 2, "sigma": 0.5}
DISTURBED = {"turbulence_deg": 1.0, "gyro_noise_dps": 0.5, "gust_deg": 1.0}


def tiny(generations: int, mode: str = "flap", **hp) -> object:
    """A search of `generations` generations of 6 candidates on 2 rockets × 2 plans,
    validated and checkpointed every generation."""
    config = default_config("cma", mode, hyperparams={**TINY, **hp})
    g = config.rollout_steps
    return config.replace(total_timesteps=generations * g, eval={"freq": g}, checkpoint_freq=g)


def _history(out):
    return json.loads((out / "evaluations.json").read_text())["evaluations"]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    config = tiny(6)
    return config, train(config, tmp_path_factory.mktemp("cma"))


@pytest.mark.parametrize("disturbed", [False, True], ids=["still-air", "turbulence-fault"])
def test_batch_window_metrics_are_rocket_env_metrics(disturbed):
    """The objective's batch metrics against rocket_env.metrics.window_metrics (python-control's
    step_info) on flights of random linear policies, randomized rockets, both thesis plans
    and random plans (each flight its own windows), in still air and with turbulence, gyro
    noise and a fault."""
    hp = CMAParams(train_rockets=0)
    family = es_policies.make_family(hp, 12)
    rng = np.random.default_rng(0)
    rockets = es_flights.validation_rockets(3)
    seeds = es_flights.validation_seeds(3)
    extra = {"disturbances": DISTURBED, "fault": "weak-pitch-flap"} if disturbed else {}
    env = EnvConfig(action_mode="flap", error_integral=True, **extra).make_kwargs()
    del env["flight_plan"]
    compared = 0
    for plan in ("ramped", "stepped", "random"):
        batch = es_flights._Batch(rockets, plan, 4, env, seeds)
        weights = rng.normal(0.0, 1.5, (4, family.n_params))
        flown = batch.fly(lambda obs, w=weights: family.act(w, obs))
        arrays = es_flights._window_arrays(flown)
        for i in range(batch.env.num_envs):
            windows = flown.windows[i]
            assert (windows == THESIS_WINDOWS) == (plan != "random")
            exact = window_metrics(flown.trajectory(i), True, 10.0, windows)
            assert arrays["present"][i].sum() == len(exact)
            for j, w in enumerate(windows):
                m = exact[w.name]
                assert arrays["overshoot_deg"][i, j] == pytest.approx(m.overshoot_deg, abs=1e-9)
                assert arrays["steady_state_error_deg"][i, j] == pytest.approx(
                    m.steady_state_error_deg, abs=1e-9
                )
                assert arrays["iae_deg_s"][i, j] == pytest.approx(m.iae_deg_s, rel=1e-9)
                ts = arrays["settling_time_s"][i, j]
                assert np.isinf(ts) == (not m.settled)
                if m.settled:
                    assert ts == pytest.approx(m.settling_time_s, abs=1e-9)
                compared += 1
    assert compared >= 2 * 12 * 3 + 12 * 2


def test_batch_lost_share_is_rocket_env_lost_control_time():
    """The objective's loss of control against rocket_env.metrics.lost_control_time, flight
    by flight, on flights of random linear policies (most lose control) and of the zero
    policy (which keeps it), and on a hand-made batch: pitch diverging at 30 deg/s crosses
    20 deg after 0.7 s, so 4 of its 10 steps are flown after the loss."""
    from rocket_env.env import CONTROL_PERIOD_S

    family = es_policies.make_family(CMAParams(train_rockets=0), 12)
    rockets = es_flights.validation_rockets(3)
    env = EnvConfig(action_mode="flap", error_integral=True).make_kwargs()
    del env["flight_plan"]
    weights = np.random.default_rng(2).normal(0.0, 1.5, (4, family.n_params))
    weights[0] = 0.0
    shares = []
    for plan in ("ramped", "stepped"):
        batch = es_flights._Batch(rockets, plan, 4, env, es_flights.validation_seeds(3))
        flown = batch.fly(lambda obs: family.act(weights, obs))
        share = es_flights.batch_lost_share(flown.data, flown.steps, LossBounds())
        for i, got in enumerate(share):
            trajectory = flown.trajectory(i)
            lost = lost_control_time(trajectory)
            end = trajectory.time_s[-1]
            expected = 0.0 if lost is None else (end - lost + CONTROL_PERIOD_S) / end
            assert got == pytest.approx(expected, abs=1e-9), (plan, i)
        shares.append(share)
    every = np.concatenate(shares)
    assert np.any(every == 0.0) and np.any(every > 0.0)
    assert np.all(np.concatenate([s[:3] for s in shares]) == 0.0)  # the zero policy's

    t = np.arange(0.0, 1.55, 0.1)
    zeros = np.zeros((2, t.size))
    data = {"roll_deg": zeros, "roll_cmd_deg": zeros, "pitch_cmd_deg": zeros}
    data["pitch_deg"] = np.vstack([30.0 * t, np.where(t > 1.05, 50.0, 0.0)])
    steps = np.array([10, 10])  # the second flight's jump comes after its apogee
    share = es_flights.batch_lost_share(data, steps, LossBounds())
    np.testing.assert_allclose(share, [0.4, 0.0])
    loose = es_flights.batch_lost_share(data, steps, LossBounds(pitch_deg=40.0))
    np.testing.assert_allclose(loose, [0.0, 0.0])


def _window(overshoot, settling, error, present=True):
    return {
        "overshoot_deg": np.array([overshoot]),
        "settling_time_s": np.array([settling]),
        "steady_state_error_deg": np.array([error]),
        "iae_deg_s": np.array([5.0]),
        "size_deg": np.array([10.0]),
        "length_s": np.array([5.0]),
        "present": np.array([present]),
    }


def test_a_flight_that_loses_control_is_never_beaten_and_costs_more():
    """Two flights with the same windows, each better than thesis-7.2's by more than the
    margins: the one that loses control is not beaten, and with a lost penalty it costs one
    failed flight plus the penalty times its share flown after the loss (hand-computed:
    the kept flight costs its IAE term only, 1e-3 * 5 / (10 * 5))."""
    two = {k: np.repeat(v[None], 2, axis=0) for k, v in _window(0.0, 1.0, 0.0).items()}
    ref = {k: np.repeat(v[None], 2, axis=0) for k, v in _window(2.0, 3.0, 0.5).items()}
    lost = np.array([0.0, 0.5])
    np.testing.assert_array_equal(es_flights._beaten(two, ref, lost), [True, False])
    np.testing.assert_array_equal(es_flights._beaten(two, ref, 0.0 * lost), [True, True])
    iae = 1e-3 * 5.0 / (10.0 * 5.0)
    np.testing.assert_allclose(es_flights._objective(two, ref, lost, 0.0), [iae, iae])
    np.testing.assert_allclose(es_flights._objective(two, ref), [iae, iae])
    cost = es_flights._objective(two, ref, lost, 2.0)
    np.testing.assert_allclose(cost, [iae, iae + 1.0 + 2.0 * 0.5])
    later = es_flights._objective(two, ref, np.array([0.0, 0.25]), 2.0)
    assert later[1] < cost[1]  # losing control later costs less


def test_validation_never_counts_a_lost_flight_as_beaten():
    """The shipped CMA-flap model on four validation rockets x both plans: the flights it
    beats with the env's loss bounds, none once every flight counts as lost (bounds far
    inside its errors), whatever their windows."""
    from agents.pretrained import model_path

    model = es.load_model(model_path("cma-flap"))
    small = {"train_rockets": 1, "population": 4, "validation_rockets": 4}
    config = default_config("cma", "flap", hyperparams=small)
    problem = es._Problem(config)
    v = problem.validate(model.weights)
    assert v["flights"] == 8 and v["beaten"] > 0 and v["lost"] < 8
    problem.bounds = LossBounds(roll_deg=1e-3, pitch_deg=1e-3)
    tight = problem.validate(model.weights)
    assert tight["lost"] == 8 and tight["beaten"] == 0
    assert tight["windows"] == v["windows"]  # the same flights, the same windows


def test_validation_beaten_counts_single_env_flights(tmp_path):
    """validation_beaten's counts (batched flights) against the same validation flights
    flown one by one in the single env beside thesis-7.2's schedule, by the env's own
    lost_control flag and rocket_env.metrics.beats: for the shipped model, which keeps
    control, and for its weights of the opposite sign, which lose it."""
    import dataclasses

    from agents.evaluate import ModelPolicy, model_env_config
    from agents.flightsets import validation_set
    from agents.pretrained import model_path
    from baselines import ScheduledGainPolicy
    from baselines.schedules import THESIS_7_2
    from experiments.gain_diagnosis import GAIN_MODE, fly
    from rocket_env.metrics import beats, worse_metrics
    from rocket_env.plans import PLANS

    shipped = load_model(model_path("cma-flap"))
    wild = es.ESModel(shipped.hyperparams, shipped.env, -shipped.weights)
    es.save_model(wild, tmp_path / "wild.zip")
    reference = ScheduledGainPolicy(THESIS_7_2)
    flights = validation_set(EnvConfig(randomize=True), 43)[40:]
    lost_any = kept_any = 0
    for path in (model_path("cma-flap"), tmp_path / "wild.zip"):
        got = es.validation_beaten(path, n=3, start=40)
        model = load_model(path)
        policy, interface = ModelPolicy(model), model_env_config(model)
        for plan in ("ramped", "stepped"):
            won = lost = kept = 0
            worse: Counter[str] = Counter()
            for f in flights:
                flight = dataclasses.replace(f, plan=PLANS[plan])
                mine, ref = fly(policy, flight, interface), fly(reference, flight, GAIN_MODE)
                w, gone = beats(mine.windows, ref.windows), mine.lost_control
                won, lost, kept = won + w, lost + gone, kept + (w and not gone)
                pairs = worse_metrics(mine.windows, ref.windows)
                assert w == (not pairs)  # beaten: worse nowhere, every window reached
                worse.update(f"{window}.{metric}" for window, metric in pairs)
            assert got[plan] == {
                "beaten": won,
                "lost": lost,
                "beaten_kept": kept,
                "flights": 3,
                "worse": dict(worse),
            }
            assert list(got[plan]["worse"].values()) == sorted(worse.values(), reverse=True)
            lost_any, kept_any = lost_any + lost, kept_any + kept
    assert lost_any > 0 and kept_any > 0


def test_beaten_flights_deal_a_faults_models_faults_and_count_single_env_flights(tmp_path):
    """beaten_flights' counts (batched flights) against the same flights flown one by one in
    the single env beside thesis-7.2's schedule: the shipped models without and with
    CMAParams.faults, the latter's randomized rockets dealt to healthy flight and each fault
    as its validation deals them (thesis-7.2 under the same fault), its nominal flight
    healthy; on these rockets it beats thesis-7.2 on fewer flights faulted than healthy."""
    from agents.evaluate import ModelPolicy, model_env_config
    from agents.flightsets import Flight
    from agents.pretrained import model_path
    from baselines import ScheduledGainPolicy
    from baselines.schedules import THESIS_7_2
    from experiments.gain_diagnosis import GAIN_MODE, fly
    from rocket_env.metrics import beats
    from rocket_env.params import RocketParams
    from rocket_env.plans import PLANS
    from rocket_env.randomization import evaluation_flights

    reference = ScheduledGainPolicy(THESIS_7_2)
    rockets = evaluation_flights(4)
    counts = {}
    for name in ("cma-flap", "cma-flap-faults"):
        model = load_model(model_path(name))
        kinds = (None, *model.hyperparams.faults)
        policy, interface = ModelPolicy(model), model_env_config(model)
        got = es.beaten_flights(model_path(name), n=4, plans=("stepped",))

        def won(params, seed, fault, policy=policy, interface=interface):
            flight = Flight("f", PLANS["stepped"], params, seed, fault=fault)
            mine, ref = fly(policy, flight, interface), fly(reference, flight, GAIN_MODE)
            return beats(mine.windows, ref.windows)

        randomized = sum(won(r, i, kinds[i % len(kinds)]) for i, r in enumerate(rockets))
        nominal = int(won(RocketParams(), 0, None))
        expected = {"nominal": nominal, "randomized": randomized, "randomized_flights": 4}
        assert got == {"stepped": expected}, name
        counts[name] = randomized
    healthy = es.ESModel(model.hyperparams.replace(faults=()), model.env, model.weights)
    es.save_model(healthy, tmp_path / "healthy.zip")
    flown = es.beaten_flights(tmp_path / "healthy.zip", n=4, plans=("stepped",))
    assert counts["cma-flap-faults"] < flown["stepped"]["randomized"]  # the faults flew


def test_validation_beaten_deals_a_faults_models_faults_as_its_validation():
    """validation_beaten of a model trained with CMAParams.faults, on the flights its run
    validates on (start 0, its validation_rockets), counts the flights beaten with control
    kept and the flights lost of the run's own validation (the rockets dealt to healthy
    flight and each fault), not of those flights flown healthy."""
    from agents.pretrained import model_path

    model = es.load_model(model_path("cma-flap-faults"))
    faults = model.hyperparams.faults
    small = {"train_rockets": 3, "population": 4, "validation_rockets": 8, "faults": faults}
    config = default_config("cma", "flap", hyperparams=small).replace(env=model.env)
    v = es._Problem(config).validate(model.weights)
    counts = es.validation_beaten(model_path("cma-flap-faults"), n=8, start=0)
    assert sum(c["beaten_kept"] for c in counts.values()) == v["beaten"]
    assert sum(c["lost"] for c in counts.values()) == v["lost"]
    assert all(c["flights"] == 8 for c in counts.values()) and v["flights"] == 16


def test_every_candidate_flies_a_rocket_with_its_draws_and_those_are_a_single_envs():
    """The copies of a rocket in a batch (one per candidate) fly the same turbulence, gyro
    noise and random plan (its reset seed), so candidates are ranked on the same flights; and
    each flight is the single env's reset with that seed, flown by the same policy."""
    from rocket_env.env import RocketAttitudeEnv

    family = es_policies.make_family(CMAParams(train_rockets=0), 12)
    rockets = es_flights.training_rockets(2, seed=3)
    seeds = es_flights.training_seeds(3, seed=3)
    assert seeds == es_flights.training_seeds(3, seed=3) != es_flights.training_seeds(3, seed=4)
    kwargs = {"disturbances": DISTURBED, "fault": "stuck-roll-flap", "action_mode": "flap"}
    env = EnvConfig(error_integral=True, **kwargs).make_kwargs()
    del env["flight_plan"]
    weights = np.random.default_rng(1).normal(0.0, 1.0, (1, family.n_params))
    batch = es_flights._Batch(rockets, "random", 3, env, seeds)
    flown = batch.fly(lambda obs: family.act(np.repeat(weights, 3, axis=0), obs))
    data = {k: v.reshape(3, len(rockets), -1) for k, v in flown.data.items()}
    for v in data.values():
        np.testing.assert_array_equal(v[0], v[1])
        np.testing.assert_array_equal(v[0], v[2])
    plans = {tuple(flown.windows[r]) for r in range(len(rockets))}
    assert len(plans) == len(rockets)  # each rocket its own random plan
    for r, (params, seed) in enumerate(zip(rockets, seeds, strict=True)):
        single = RocketAttitudeEnv(
            params=params, flight_plan="random", error_integral=True, **kwargs
        )
        obs, info = single.reset(seed=seed)
        roll = [info["roll_deg"]]
        terminated = False
        while not terminated:
            action = family.act(weights, obs.astype(np.float64)[None, None])[0, 0]
            obs, _, terminated, _, info = single.step(action.astype(np.float32))
            roll.append(info["roll_deg"])
        np.testing.assert_array_equal(data["roll_deg"][0, r, : len(roll)], roll)
        assert single.flight_plan.windows == flown.windows[r]


@pytest.mark.parametrize("policy", ["linear", "scheduled", "mlp"])
@pytest.mark.parametrize("coupling", ["decoupled", "full", "none"])
def test_policies_act_in_the_box_and_predict_like_the_batch(policy, coupling):
    hp = CMAParams(policy=policy, coupling=coupling, train_rockets=0, knots=4, hidden=(5, 3))
    family = es_policies.make_family(hp, 12)
    expected = {
        ("linear", "decoupled"): 16,
        ("linear", "full"): 26,
        ("scheduled", "decoupled"): 64,
        ("scheduled", "full"): 104,
        ("linear", "none"): 2,
        ("scheduled", "none"): 8,
    }.get((policy, coupling), 12 * 5 + 5 + 5 * 3 + 3 + 3 * 2 + 2)
    assert family.n_params == expected
    rng = np.random.default_rng(1)
    weights = rng.normal(0, 2, (3, family.n_params))
    obs = rng.normal(0, 1, (3, 5, 12))
    actions = family.act(weights, obs)
    assert actions.shape == (3, 5, 2) and np.all(np.abs(actions) <= 1.0)
    assert np.any(np.abs(actions) < 1.0)  # not every action clipped
    model = es.ESModel(hp, EnvConfig(action_mode="flap", error_integral=True), weights[1])
    batch, _ = model.predict(obs[1])
    single, _ = model.predict(obs[1, 2])
    np.testing.assert_allclose(batch, actions[1].astype(np.float32))
    np.testing.assert_array_equal(single, batch[2])


def test_scheduled_weights_interpolate_between_knots():
    """Knots at qbar/350 = 0, 0.5, 1; a roll-error weight of 0, 1, 0 gives at obs qbar 0.25
    half the error, at 0.5 all of it (a hand-computed check of the hat functions)."""
    hp = CMAParams(policy="scheduled", knots=3, train_rockets=0)
    family = es_policies.make_family(hp, 10)
    weights = np.zeros((1, family.n_params))
    per_knot = family.n_params // 3
    weights[0, per_knot + 0] = 1.0  # knot 1, roll channel, first feature (roll_error)
    obs = np.zeros((1, 3, 10))
    obs[0, :, 0] = 0.8
    obs[0, :, 9] = [0.25, 0.5, 1.0]
    np.testing.assert_allclose(family.act(weights, obs)[0, :, 0], [0.4, 0.8, 0.0])


def test_an_uncoupled_schedule_sees_its_schedule_variable_alone():
    """coupling="none": each action its knots' values interpolated over the flight time
    (obs[8]), whatever the rest of the observation; knots at 0, 7.5 and 15 s."""
    hp = CMAParams(policy="scheduled", coupling="none", schedule_on="time", knots=3)
    family = es_policies.make_family(hp, 10)
    weights = np.array([[0.2, -0.4, 0.6, 0.0, -0.2, 0.8]])  # (roll, pitch) at each knot
    obs = np.random.default_rng(0).normal(0.0, 1.0, (1, 3, 10))
    obs[0, :, 8] = [0.0, 0.25, 1.0]
    expected = [[0.2, -0.4], [0.4, -0.2], [-0.2, 0.8]]
    np.testing.assert_allclose(family.act(weights, obs)[0], expected)
    obs[0, :, :8] = 0.0
    np.testing.assert_allclose(family.act(weights, obs)[0], expected)


def test_a_short_run_improves_its_objective_and_writes_its_files(run, tmp_path):
    config, out = run
    for name in ("config.json", "model.zip", "best_model.zip", "train_info.json"):
        assert (out / name).is_file(), name
    g = config.rollout_steps
    names = sorted(p.name for p in (out / "checkpoints").iterdir())
    assert names == sorted(
        [f"model_{k * g}_steps.zip" for k in range(1, 7)]
        + [f"es_state_{k * g}_steps.pkl" for k in range(1, 7)]
    )
    history = _history(out)
    assert [h["generation"] for h in history] == list(range(7))  # the initial mean first
    # The training objective: the generation's best falls below the first generation's.
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(out / "tb" / "run_1"))
    acc.Reload()
    best_per_generation = [e.value for e in acc.Scalars("train/objective_best")]
    assert min(best_per_generation[1:]) < best_per_generation[0], best_per_generation
    best = max(history, key=lambda h: (h["beaten"], -h["objective"]))
    assert best["new_best"]
    info = json.loads((out / "train_info.json").read_text())
    assert info["finished"] and info["env_steps"] == 6 * g and info["flown_steps"] > 0
    tags = set(acc.Tags()["scalars"])
    assert {
        "train/objective_best",
        "eval/beaten_fraction",
        "eval/ramped/roll/overshoot_deg",
    } <= tags
    assert len(acc.Scalars("train/objective_best")) == 6
    assert not list(out.rglob("*.tmp"))

    # evaluate and the benchmark load it like any agent; its flight is the validation's kind
    record = evaluate(out / "best_model.zip", "stepped", 1, tmp_path / "ev")
    assert record["algo"] == "cma" and record["action_mode"] == "flap"
    assert inspect_model(out / "model.zip").algo == "cma"
    policy = ModelPolicy(load_model(out / "model.zip", action_mode="flap"))
    assert policy(np.zeros(12, np.float32)).shape == (2,)


def test_a_rerun_and_a_resumed_run_give_the_same_model(run, tmp_path):
    config, out = run
    final = es.load_model(out / "model.zip").weights
    again = train(config, tmp_path / "again")
    np.testing.assert_array_equal(es.load_model(again / "model.zip").weights, final)
    assert _history(again) == _history(out)
    # Interrupted after 4 generations, resumed to 6: the same search.
    short = config.replace(total_timesteps=4 * config.rollout_steps)
    part = train(short, tmp_path / "part")
    with pytest.raises(FileExistsError):
        train(config, part)
    with pytest.raises(ValueError, match="only total_timesteps"):
        train(config.replace(hyperparams={"sigma": 0.7}), part, resume=True)
    resumed = train(config, part, resume=True)
    np.testing.assert_array_equal(es.load_model(resumed / "model.zip").weights, final)
    assert _history(resumed) == _history(out)
    # TensorBoard keeps the scalars at the checkpoint's step and drops none after it
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    def scalars(run):
        acc = EventAccumulator(str(run / "tb" / "run_1"))
        acc.Reload()
        return {t: [e.step for e in acc.Scalars(t)] for t in ("eval/objective", "train/sigma")}

    assert scalars(resumed) == scalars(out)
    info = json.loads((resumed / "train_info.json").read_text())
    g = config.rollout_steps
    assert [s["end_timesteps"] for s in info["sessions"]] == [4 * g, 6 * g]
    other = train(config.replace(seed=1), tmp_path / "seed1")
    assert not np.array_equal(es.load_model(other / "model.zip").weights, final)


@pytest.mark.slow
def test_workers_fly_the_same_search_and_a_dead_worker_is_named(run, tmp_path):
    """Two worker processes (one plan each), and a faults search's eight batches over three
    workers, give the search of one process bit for bit; resuming with another number of
    workers continues it; a worker that dies is an error that names it."""
    from agents.es_workers import Workers

    config, out = run
    two = train(config, tmp_path / "two", workers=2)
    np.testing.assert_array_equal(
        es.load_model(two / "model.zip").weights, es.load_model(out / "model.zip").weights
    )
    assert _history(two) == _history(out)
    info = json.loads((two / "train_info.json").read_text())
    assert [s["workers"] for s in info["sessions"]] == [2]
    assert info["flown_steps"] == json.loads((out / "train_info.json").read_text())["flown_steps"]

    faults = tiny(
        2,
        train_rockets=3,
        validation_rockets=4,
        faults=("stuck-roll-flap", "weak-pitch-flap", "slow-pitch-servo"),
    )
    one = faults.replace(total_timesteps=faults.rollout_steps)
    alone = train(faults, tmp_path / "alone")
    shared = train(one, tmp_path / "shared", workers=3)  # its first generation by 3 workers
    shared = train(faults, shared, resume=True)  # and its second in this process
    np.testing.assert_array_equal(
        es.load_model(shared / "model.zip").weights, es.load_model(alone / "model.zip").weights
    )
    assert _history(shared) == _history(alone)

    workers = Workers(config, 2)
    try:
        workers.wait_ready()
        workers._procs[1].kill()
        workers._procs[1].wait()
        candidates = np.zeros((config.hyperparams.population, es._Training(config).family.n_params))
        with pytest.raises(RuntimeError, match=r"CMA-ES worker 1 has ended \(exit code -9\)"):
            workers.send(candidates)
            workers.receive()
    finally:
        workers.close()


@pytest.mark.slow
def test_a_script_without_a_main_guard_trains_with_workers_from_standard_input(tmp_path):
    """The workers import nothing of the script that starts them: a search with two workers
    runs from a here-document, which has no file and no ``__main__`` guard."""
    import subprocess
    import sys

    script = (
        "from agents.config import default_config\n"
        "from agents.train import train\n"
        "c = default_config('cma', 'flap', hyperparams={'population': 6, 'train_rockets': 1,"
        " 'validation_rockets': 2})\n"
        f"train(c.replace(total_timesteps=c.rollout_steps), {str(tmp_path / 'run')!r}, workers=2)\n"
        "print('trained')\n"
    )
    done = subprocess.run(
        [sys.executable, "-"], input=script, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "trained"
    assert (tmp_path / "run" / "model.zip").is_file()


def test_an_interrupted_search_keeps_the_validation_and_checkpoint_due(tmp_path, monkeypatch):
    """Generation g is validated and checkpointed while g + 1 flies: a search interrupted
    as it starts g + 1 still writes them, and resumes from them."""
    config = tiny(5).replace(eval={"freq": 3 * tiny(1).rollout_steps})
    config = config.replace(checkpoint_freq=3 * config.rollout_steps)
    sends = []
    real_send = es._Problem.send

    def send(self, weights):
        sends.append(1)
        if len(sends) == 4:  # generation 4 starts: generation 3's files are due
            raise KeyboardInterrupt
        real_send(self, weights)

    monkeypatch.setattr(es._Problem, "send", send)
    with pytest.raises(KeyboardInterrupt):
        train(config, tmp_path / "run")
    g = config.rollout_steps
    assert (tmp_path / "run" / "checkpoints" / f"es_state_{3 * g}_steps.pkl").is_file()
    assert [h["generation"] for h in _history(tmp_path / "run")] == [0, 3]
    monkeypatch.setattr(es._Problem, "send", real_send)
    resumed = train(config, tmp_path / "run", resume=True)
    whole = train(config, tmp_path / "whole")
    np.testing.assert_array_equal(
        es.load_model(resumed / "model.zip").weights, es.load_model(whole / "model.zip").weights
    )
    assert _history(resumed) == _history(whole)


def test_a_resumed_search_drops_the_validations_after_its_checkpoint(run, tmp_path, monkeypatch):
    """Validated every generation, checkpointed every third: a search interrupted as it
    starts generation 5 has validated generation 4 past its checkpoint at 3. Resuming drops
    that validation at once (it is flown again), and the resumed run's evaluations.json is
    the uninterrupted run's."""
    config, out = run  # six generations, validated every one
    g = config.rollout_steps
    config = config.replace(checkpoint_freq=3 * g)
    sends = []
    real_send = es._Problem.send

    def send(self, weights):
        sends.append(1)
        if len(sends) in (5, 6):  # generation 5 starts; then the resumed session's first
            raise KeyboardInterrupt
        real_send(self, weights)

    monkeypatch.setattr(es._Problem, "send", send)
    with pytest.raises(KeyboardInterrupt):
        train(config, tmp_path / "run")
    assert (tmp_path / "run" / "checkpoints" / f"es_state_{3 * g}_steps.pkl").is_file()
    assert not (tmp_path / "run" / "checkpoints" / f"es_state_{4 * g}_steps.pkl").exists()
    assert [h["generation"] for h in _history(tmp_path / "run")] == [0, 1, 2, 3, 4]
    with pytest.raises(KeyboardInterrupt):
        train(config, tmp_path / "run", resume=True)
    assert _history(tmp_path / "run") == _history(out)[:4]
    monkeypatch.setattr(es._Problem, "send", real_send)
    resumed = train(config, tmp_path / "run", resume=True)
    assert _history(resumed) == _history(out)


def test_workers_must_fit_the_search_and_are_for_cma_only(tmp_path):
    config = tiny(1)  # two plans, no faults: two training batches
    assert es_workers.check_workers(config, np.int64(2)) == 2  # any integer
    for n in (0, 3, True, 1.5):
        with pytest.raises(ValueError, match="training batches"):
            train(config, tmp_path / "run", workers=n)
        assert not (tmp_path / "run").exists()  # refused before the run directory is made
    ppo = default_config("ppo", "flap").with_timesteps(64)
    with pytest.raises(ValueError, match="workers=2 is for CMA-ES"):
        train(ppo, tmp_path / "ppo", workers=2)


def test_corrupt_and_mismatched_model_files_are_clear_errors(run, tmp_path):
    _, out = run
    data = (out / "model.zip").read_bytes()
    torn = tmp_path / "torn" / "model.zip"
    torn.parent.mkdir()
    torn.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="torn/model.zip"):
        load_model(torn, action_mode="flap")
    wrong = tmp_path / "wrong" / "model.zip"
    wrong.parent.mkdir()
    with zipfile.ZipFile(out / "model.zip") as src, zipfile.ZipFile(wrong, "w") as dst:
        meta = json.loads(src.read("model.json"))
        meta["hyperparams"]["policy"] = "mlp"  # weights of a scheduled linear policy
        dst.writestr("model.json", json.dumps(meta))
        dst.writestr("weights.npy", src.read("weights.npy"))
    with pytest.raises(ValueError, match="invalid ES model: weights must be"):
        load_model(wrong, action_mode="flap")
    with pytest.raises(ValueError, match="trained in action_mode='flap', not 'gain'"):
        load_model(out / "model.zip", action_mode="gain")
    with pytest.raises(FileNotFoundError):
        es.load_model(tmp_path / "none.zip")


def test_gain_mode_mlp_trains_and_flies(tmp_path):
    """One generation of an MLP in gain mode: the policy maps the observation to the gains."""
    config = tiny(1, "gain", policy="mlp", hidden=(4,), plans=("ramped",))
    out = train(config, tmp_path)
    model = es.load_model(out / "model.zip")
    assert model.family.n_params == 10 * 4 + 4 + 4 * 2 + 2
    record = evaluate(out / "model.zip", "ramped", 1, tmp_path / "ev")
    assert record["action_mode"] == "gain"


def test_cma_config_checks():
    with pytest.raises(ValueError, match="CMAParams.policy='tree'"):
        CMAParams(policy="tree")
    with pytest.raises(ValueError, match="CMAParams.hidden=.*1 to 4 layer widths"):
        CMAParams(hidden=(8, 8, 8, 8, 8))
    with pytest.raises(ValueError, match="train_rockets > 0"):
        default_config("cma", "flap", hyperparams={"train_rockets": 0})
    with pytest.raises(ValueError, match="a generation"):
        default_config("cma", "flap").replace(total_timesteps=1000)
    config = default_config(
        "cma", "flap", env={"randomize": False}, hyperparams={"train_rockets": 0}
    )
    assert config.hyperparams.flights == 2
    assert config.with_timesteps(1).total_timesteps == config.rollout_steps
    with pytest.raises(ValueError, match=r"CMAParams.plans='circle'"):
        CMAParams(plans=("ramped", "circle"))
    with pytest.raises(ValueError, match=r"CMAParams.select_on='iae'"):
        CMAParams(select_on="iae")
    with pytest.raises(ValueError, match=r"CMAParams.iae_weight=-1"):
        CMAParams(iae_weight=-1)


def test_the_iae_weight_scales_the_iae_and_select_on_objective_keeps_the_lowest(tmp_path):
    """CMAParams.iae_weight is the objective's IAE weight, term for term; with
    select_on="objective" best_model.zip is the validated mean of the lowest objective, and
    with the default the one beating the most flights."""
    config = tiny(1)
    problem = es._Problem(config)
    (batch,) = problem.valid["ramped"]
    ref_arrays, _ = problem.valid_ref["ramped"][0]
    flown = batch.fly(problem._policy(np.zeros((1, problem.family.n_params))))
    m = es_flights._window_arrays(flown)
    at = {w: es_flights._objective(m, ref_arrays, iae_weight=w) for w in (0.0, 1e-3, 10.0)}
    np.testing.assert_allclose(at[10.0] - at[0.0], 1e4 * (at[1e-3] - at[0.0]), rtol=1e-9)
    assert np.all(at[10.0] > at[0.0])
    for select_on in ("beaten", "objective"):
        run = tiny(6, iae_weight=10.0, select_on=select_on)
        out = train(run, tmp_path / select_on)
        history = _history(out)
        best = es.load_model(out / "best_model.zip").weights
        key = {
            "beaten": lambda h: (h["beaten"], -h["objective"]),
            "objective": lambda h: -h["objective"],
        }[select_on]
        chosen = max(history, key=key)
        gen = chosen["generation"]
        if gen == 6:
            np.testing.assert_array_equal(best, es.load_model(out / "model.zip").weights)
        else:
            ckpt = out / "checkpoints" / f"model_{gen * run.rollout_steps}_steps.zip"
            if gen == 0:
                assert not np.any(best)  # the initial mean: zero weights
            else:
                np.testing.assert_array_equal(best, es.load_model(ckpt).weights)
        assert [h["new_best"] for h in history].count(True) >= 1


def test_flap_mode_defaults_are_the_measured_two_minute_search():
    """Flap mode: 600 generations (docs/learners.md, "Longer searches") of 24 candidates of a
    time-scheduled linear law on 32 rockets x 2 plans, step 0.5 ("Two minutes"), 32
    validation rockets and a lost flight costing one failed flight plus its share after the
    loss ("Losses of control"); gain mode the same law on residual gains ("Residual gains by
    CMA-ES")."""
    flap = default_config("cma", "flap")
    hp = flap.hyperparams
    assert (hp.policy, hp.schedule_on, hp.knots, hp.coupling) == (
        "scheduled",
        "time",
        3,
        "decoupled",
    )
    assert (hp.population, hp.train_rockets, hp.plans) == (24, 31, ("ramped", "stepped"))
    assert (hp.sigma, hp.validation_rockets, hp.lost_penalty) == (0.5, 32, 1.0)
    assert flap.rollout_steps == 24 * 32 * 2 * 150
    assert flap.total_timesteps == 600 * flap.rollout_steps
    assert flap.eval.freq == 5 * flap.rollout_steps
    gain = default_config("cma", "gain")
    assert gain.hyperparams == hp.replace(  # tuned: docs/tuning.md, "CMA-ES in gain mode"
        sigma=0.27,
        population=48,
        knots=6,
        base="thesis-7.2",
        iae_weight=0.1,
        select_on="objective",
    )
    assert gain.total_timesteps == 200 * gain.rollout_steps == 400 * flap.rollout_steps
    # A changed flap field keeps the other flap defaults and the 600 generations.
    wider = default_config("cma", "flap", hyperparams={"population": 12})
    assert (wider.hyperparams.policy, wider.hyperparams.train_rockets) == ("scheduled", 31)
    assert wider.total_timesteps == 600 * wider.rollout_steps


def test_a_search_trains_on_random_plans_disturbances_and_a_fault(tmp_path):
    """The training distribution's flights: a random plan per rocket, turbulence, gyro noise
    and a fault; the run validates on the same kind of flights and its model flies them."""
    config = tiny(2, plans=("stepped", "random"))
    config = config.replace(
        env=config.env.replace(disturbances=DISTURBED, fault="slow-pitch-servo")
    )
    out = train(config, tmp_path / "run")
    history = _history(out)
    assert set(history[-1]["windows"]) == {"stepped", "random"}
    assert "roll_1" in history[-1]["windows"]["random"]  # the random plans' own windows
    assert history[-1]["flights"] == 2 * 2
    record = evaluate(out / "model.zip", "stepped", 1, tmp_path / "ev")
    assert record["algo"] == "cma"


def test_the_search_flies_its_training_envs_disturbances_and_fault():
    """A search's training and validation flights are its training env's: turbulence, gyro
    noise and the fault fly in them (each flight the single env's with its rocket and reset
    seed), and in thesis-7.2's reference flights beside them."""
    from rocket_env.env import RocketAttitudeEnv

    config = tiny(1, plans=("ramped",))
    config = config.replace(env=config.env.replace(disturbances=DISTURBED, fault="stuck-roll-flap"))
    problem = es._Problem(config)
    (batch,) = problem.train["ramped"]  # one group: no CMAParams.faults
    zero = np.zeros((batch.copies, problem.family.n_params))
    flown = batch.fly(problem._policy(zero))
    rockets = es_flights.training_rockets(config.hyperparams.train_rockets, config.seed)
    seeds = es_flights.training_seeds(len(rockets), config.seed)
    kwargs = {"disturbances": DISTURBED, "fault": "stuck-roll-flap", "error_integral": True}
    for r, (params, seed) in enumerate(zip(rockets, seeds, strict=True)):
        single = RocketAttitudeEnv(params=params, action_mode="flap", **kwargs)
        _, info = single.reset(seed=seed)
        roll, terminated = [info["roll_deg"]], False
        while not terminated:
            _, _, terminated, _, info = single.step(np.zeros(2, dtype=np.float32))
            roll.append(info["roll_deg"])
        np.testing.assert_array_equal(flown.trajectory(r).roll_deg, roll)
    assert problem.valid["ramped"][0].env.single_env.fault is not None
    reference = es_flights._Batch(rockets, "ramped", 1, es._reference(problem.env_kwargs)[0])
    assert reference.env.single_env.disturbances is not None


def test_faults_deal_the_training_and_validation_rockets_to_each_fault(tmp_path):
    """CMAParams.faults: rocket i flies (None, *faults)[i % (1 + len(faults))], one batch per
    group and plan, thesis-7.2 under the same fault; a faulted group's flight is the single
    env's with that fault; the run validates on every group's flights."""
    from rocket_env.disturbances import FAULTS
    from rocket_env.env import RocketAttitudeEnv

    assert es_flights.fault_groups(8, ("a", "b", "c")) == [
        ([0, 4], None),
        ([1, 5], "a"),
        ([2, 6], "b"),
        ([3, 7], "c"),
    ]
    assert es_flights.fault_groups(2, ("a", "b")) == [([0], None), ([1], "a")]
    assert es_flights.fault_groups(3, ()) == [([0, 1, 2], None)]
    faults = ("stuck-roll-flap", "weak-pitch-flap")
    config = tiny(1, plans=("ramped",), faults=faults, train_rockets=2, validation_rockets=3)
    problem = es._Problem(config)
    names = [b.env.single_env.fault for b in problem.train["ramped"]]
    assert [None if f is None else f.name for f in names] == [None, *faults]
    assert [len(b.rockets) for b in problem.valid["ramped"]] == [1, 1, 1]
    rockets = es_flights.training_rockets(2, config.seed)
    seeds = es_flights.training_seeds(3, config.seed)
    batch = problem.train["ramped"][2]
    assert batch.rockets == [rockets[2]]
    flown = batch.fly(problem._policy(np.zeros((batch.copies, problem.family.n_params))))
    single = RocketAttitudeEnv(
        params=rockets[2], action_mode="flap", error_integral=True, fault=faults[1]
    )
    _, info = single.reset(seed=seeds[2])
    pitch, terminated = [info["pitch_deg"]], False
    while not terminated:
        _, _, terminated, _, info = single.step(np.zeros(2, dtype=np.float32))
        pitch.append(info["pitch_deg"])
    np.testing.assert_array_equal(flown.trajectory(0).pitch_deg, pitch)
    out = train(config, tmp_path / "run")
    assert _history(out)[-1]["flights"] == 3
    with pytest.raises(ValueError, match="cannot be combined with env.fault"):
        config.replace(env=config.env.replace(fault="stuck-roll-flap"))
    with pytest.raises(ValueError, match=r"CMAParams.faults='broken-flap'"):
        CMAParams(faults=("broken-flap",))
    with pytest.raises(ValueError, match="train_rockets >= 3 and validation_rockets >= 4"):
        CMAParams(faults=tuple(FAULTS), train_rockets=2)
    with pytest.raises(ValueError, match="got 7 and 3"):
        CMAParams(faults=tuple(FAULTS), validation_rockets=3)
    # evaluate --set names a model trained on faults as the benchmark does
    from experiments.heldout import score_model

    assert score_model(out / "model.zip", "nominal", n_resamples=10)["controller"] == (
        "CMA-flap+faults"
    )


def test_each_candidate_flies_its_own_weights_on_every_rocket():
    """Candidate c's flight of rocket r (flight c * R + r of a batch, the envs side by side by
    rocket) is a single env's flight of that rocket by candidate c's weights: distinct
    weights, so a candidate given another's actions is caught."""
    from rocket_env.env import RocketAttitudeEnv

    family = es_policies.make_family(CMAParams(train_rockets=0), 12)
    rockets = es_flights.training_rockets(1, seed=5)
    env = EnvConfig(error_integral=True, action_mode="flap").make_kwargs()
    del env["flight_plan"]
    weights = np.random.default_rng(2).normal(0.0, 1.0, (3, family.n_params))
    batch = es_flights._Batch(rockets, "ramped", 3, env)
    flown = batch.fly(lambda obs: family.act(weights, obs))
    for c in range(3):
        for r, params in enumerate(rockets):
            single = RocketAttitudeEnv(
                params=params, flight_plan="ramped", error_integral=True, action_mode="flap"
            )
            obs, info = single.reset(seed=0)
            pitch, terminated = [info["pitch_deg"]], False
            while not terminated:
                action = family.act(weights[c : c + 1], obs.astype(np.float64)[None, None])[0, 0]
                obs, _, terminated, _, info = single.step(action.astype(np.float32))
                pitch.append(info["pitch_deg"])
            i = c * len(rockets) + r
            np.testing.assert_array_equal(flown.data["pitch_deg"][i, : len(pitch)], pitch)


def _residual_model(scale: float = 0.0, mode: str = "flap") -> es.ESModel:
    """A scheduled residual, on the LQR in flap mode or on thesis-7.2's gains in gain mode,
    its weights `scale` times a fixed random vector."""
    base = "lqr" if mode == "flap" else "thesis-7.2"
    config = default_config("cma", mode, hyperparams={"base": base})
    family = es_policies.make_family(config.hyperparams, 12 if mode == "flap" else 10)
    weights = scale * np.random.default_rng(3).standard_normal(family.n_params)
    return es.ESModel(config.hyperparams, config.env, weights)


@pytest.mark.parametrize("plan", ["ramped", "stepped"])
def test_a_zero_residual_on_the_lqr_flies_the_lqr_exactly(plan):
    """base="lqr" with zero weights: the flight of the benchmark's LQR (baselines'
    registry, its own env options), bit for bit, in the residual's own env (the error
    integrals appended to the observation)."""
    import gymnasium as gym

    from agents.evaluate import model_env_config
    from agents.train import make_env
    from baselines import make_controller, run_episode
    from baselines.registry import controller_env_kwargs

    lqr_env = gym.make("RocketAttitude-v0", flight_plan=plan, **controller_env_kwargs("lqr"))
    want, _, _ = run_episode(lqr_env, make_controller("lqr"), seed=0)
    model = _residual_model()
    interface = model_env_config(model).replace(plan=plan)
    got, _, _ = run_episode(make_env(interface), ModelPolicy(model), seed=0)
    for field in ("roll_deg", "pitch_deg", "roll_flap_deg", "pitch_flap_deg"):
        np.testing.assert_array_equal(getattr(got, field), getattr(want, field))


@pytest.mark.parametrize("plan", ["ramped", "stepped"])
def test_a_zero_gain_residual_flies_thesis_7_2_exactly(plan):
    """base="thesis-7.2" with zero weights: the flight of the thesis's Table 7.2 controller
    (baselines' registry, its own env), bit for bit, in the single env through ModelPolicy and
    in a batch (es_flights._Batch); a nonzero residual flies its batch as its single flights
    and differs from thesis-7.2."""
    import gymnasium as gym

    from agents.evaluate import model_env_config
    from agents.train import make_env
    from baselines import make_controller, run_episode
    from baselines.registry import controller_env_kwargs
    from rocket_env.params import RocketParams

    ref_env = gym.make("RocketAttitude-v0", flight_plan=plan, **controller_env_kwargs("thesis-7.2"))
    want, _, _ = run_episode(ref_env, make_controller("thesis-7.2"), seed=0)
    fields = ("roll_deg", "pitch_deg", "roll_flap_deg", "pitch_flap_deg")
    rockets = [RocketParams(), *es_flights.training_rockets(1, 5)[1:]]
    for scale in (0.0, 0.2):
        model = _residual_model(scale, "gain")
        interface = model_env_config(model).replace(plan=plan)
        env = model.env.flight().make_kwargs()
        del env["flight_plan"]
        flown = es_flights._Batch(rockets, plan, 1, env, [0, 1]).fly(model.batch_policy())
        for i, params in enumerate(rockets):
            single = make_env(interface, params=params)
            got, _, _ = run_episode(single, ModelPolicy(model), seed=i)
            for field in fields:
                np.testing.assert_array_equal(
                    getattr(flown.trajectory(i), field), getattr(got, field)
                )
            if i == 0:
                same = all(np.array_equal(getattr(got, f), getattr(want, f)) for f in fields)
                assert same == (scale == 0.0)


def test_a_gain_residual_is_gain_mode_only_and_names_its_base(tmp_path):
    """The base is checked against the action mode each way; heldout scoring names a CMA-ES
    gain residual as its family (residual gains are gain mode's parametrization, as PPO-gain's),
    a residual on the LQR with its base (test_a_residual_search_starts_at_the_lqr...)."""
    from experiments.heldout import score_model

    es.save_model(_residual_model(0.0, "gain"), tmp_path / "zero.zip")
    record = score_model(tmp_path / "zero.zip", "nominal", against=(), n_resamples=100)
    assert record["controller"] == "CMA-gain"
    assert record["statistics"]["CMA-gain"]["iae_ratios"] == [[1.0, 1.0]]  # thesis-7.2's
    with pytest.raises(ValueError, match="base='thesis-7.2'.*action_mode='gain'"):
        default_config("cma", "flap", hyperparams={"base": "thesis-7.2"})
    with pytest.raises(ValueError, match="base='pid' is not one of 'none', 'lqr', 'thesis-7.2'"):
        es_policies.Flier(_residual_model(0.0, "gain").family, np.zeros((1, 1)), "pid")


def test_a_residual_batch_flies_as_its_single_flights_and_feeds_the_lqr_the_sum():
    """A residual's batch (es_flights._Batch, one LQR estimator per flight) against the
    same model flown flight by flight through ModelPolicy in the single env; and the
    estimator predicts with the summed command: the LQR's next action differs when it is
    told the applied action instead of its own."""
    import dataclasses

    from agents.evaluate import model_env_config
    from agents.train import make_env
    from baselines import run_episode
    from rocket_env.params import RocketParams

    model = _residual_model(0.05)
    rockets = [RocketParams(), *es_flights.training_rockets(2, 5)[1:]]
    env = model.env.flight().make_kwargs()
    del env["flight_plan"]
    flown = es_flights._Batch(rockets, "stepped", 1, env, [0, 1, 2]).fly(model.batch_policy())
    for i, params in enumerate(rockets):
        interface = dataclasses.replace(model_env_config(model), plan="stepped")
        single = make_env(interface, params=params)
        traj, _, _ = run_episode(single, ModelPolicy(model), seed=i)
        np.testing.assert_allclose(flown.trajectory(i).roll_deg, traj.roll_deg, atol=1e-9)
        np.testing.assert_allclose(flown.trajectory(i).pitch_deg, traj.pitch_deg, atol=1e-9)

    from baselines.lqr import LQRPolicy

    obs, _ = make_env(model_env_config(model)).reset(seed=0)
    own, told = LQRPolicy(), LQRPolicy()
    obs = obs[:10].copy()
    obs[8] = 0.3  # off the rail: the estimator runs
    a = own(obs)
    told(obs)
    told.applied(np.clip(a + 0.5, -1.0, 1.0))
    assert not np.array_equal(own(obs), told(obs))
    with pytest.raises(ValueError, match="2 finite action pairs|1 finite action pairs"):
        told.applied([np.nan, 0.0])
    with pytest.raises(ValueError, match="needs a call since reset"):
        LQRPolicy().applied([0.0, 0.0])
    model.reset()
    model.predict(np.zeros(12, dtype=np.float32))
    with pytest.raises(ValueError, match=r"residual's .*batch of 1 since reset\(\).*ESModel.reset"):
        model.predict(np.zeros((3, 12), dtype=np.float32))
    model.reset()
    assert model.predict(np.zeros((3, 12), dtype=np.float32))[0].shape == (3, 2)


def test_a_residual_search_starts_at_the_lqr_and_its_model_round_trips(tmp_path):
    """A tiny search with base="lqr": its first validation is the LQR's (zero weights), its
    files load back to the same stateful model, and gain mode refuses the base."""
    config = tiny(2, base="lqr", sigma=0.05)
    out = train(config, tmp_path / "run")
    model = es.load_model(out / "model.zip")
    assert model.hyperparams.base == "lqr"
    zero = es.ESModel(model.hyperparams, model.env, np.zeros_like(model.weights))
    es.save_model(zero, tmp_path / "zero.zip")
    first = _history(out)[0]
    assert first["generation"] == 0
    counts = es.validation_beaten(tmp_path / "zero.zip", n=2, start=0)
    assert first["beaten"] == sum(c["beaten_kept"] for c in counts.values())
    # evaluate --set names it a residual, and the zero residual scores as the LQR it flies
    from experiments.heldout import score_model

    record = score_model(tmp_path / "zero.zip", "nominal", n_resamples=100)
    assert record["controller"] == "CMA-flap+lqr"
    stats = record["statistics"]
    assert stats["CMA-flap+lqr"] == stats["lqr"]
    with pytest.raises(ValueError, match="base='lqr'.*action_mode='flap'"):
        default_config("cma", "gain", hyperparams={"base": "lqr"})
    with pytest.raises(ValueError, match="CMAParams.base='pid'"):
        CMAParams(base="pid")
