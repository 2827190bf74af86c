"""Step-level detection: the measures by hand, the schedules, the step-level detectors' beliefs
and the experiment's step-level path."""

import json
from dataclasses import replace

import numpy as np
import pytest

from detection.detectors import DETECTORS, STEP_FLOOR, BayesOKR, StepDetector, make_detector
from detection.experiment import MEASURES, ExperimentConfig, play_runs, run_experiment
from detection.kernels import KERNELS, DetectorBatch, StepColumns
from detection.move_networks import MoveModels
from detection.planning import MoveNoise
from detection.report import table1
from detection.schedule import step_schedule
from detection.signals import EpisodeSignals, MoveEvidence, StepSignals
from detection.step_metrics import (
    detection_after_switch,
    step_summary,
    switch_latencies,
)
from tests.test_detectors import models  # noqa: F401  (the fixture)

STEP_LEVEL = sorted(d for d, cls in DETECTORS.items() if issubclass(cls, StepDetector))


def test_switch_latency_by_hand():
    true = np.array([[0, 0, 1, 1, 1, 1, 2, 2, 2],
                     [3, 3, 3, 0, 0, 0, 0, 0, 0]])
    detected = np.array([[0, 0, 0, 1, 0, 1, 1, 1, 1],   # lost at 4, back at 5: 3; 2 never
                         [3, 3, 3, 0, 0, 0, 0, 0, 0]])  # at once: 0
    assert switch_latencies(detected, true).tolist() == [3.0, np.inf, 0.0]
    after = detection_after_switch(detected, true, 4)
    # Switches at steps 2 and 6 of run 0 and 3 of run 1; at d = 3 the segment from step 6
    # (3 steps long) no longer counts.
    assert after.tolist() == pytest.approx([1 / 3, 2 / 3, 1 / 3, 1.0])
    summary = step_summary(detected, true, 4)
    assert summary["step_detection_accuracy"]["mean"] == pytest.approx((4 / 9 + 1) / 2)
    assert summary["switch_latency"] == {"median": 3.0, "p90": None, "never": 1 / 3,
                                         "switches": 3}
    json.dumps(summary)  # JSON-ready: no inf, no NaN


def test_step_schedule_switches_across_episode_boundaries():
    rng = np.random.default_rng(0)
    types = step_schedule(4, 100, 150, 4, rng)
    flat = types.reshape(-1)
    changes = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    assert changes.tolist() == [150, 300]  # mid-episode, then at an episode's start
    assert (np.diff(flat[[0, 150, 300]]) != 0).all()
    assert step_schedule(4, 100, 150, 4, np.random.default_rng(0)).tobytes() == types.tobytes()
    with pytest.raises(ValueError, match="at least 1"):
        step_schedule(4, 100, 0, 4, rng)


def _with_noise(offline):
    return replace(offline, move_noise=MoveNoise(1e-4, 0.01, 0.055),
                   move_models=MoveModels(4, 10.0))


def _step(t: int, favoured: int, nats: float = 2.0) -> StepSignals:
    evidence = np.zeros(4)
    evidence[favoured] = nats
    moves = MoveEvidence(evidence, float("nan"))
    return StepSignals(t, 0, 0.1, moves=moves, ideal=moves,
                       sightings=np.log(np.full((1, 4), 0.1) + 0.6 * np.eye(4)[favoured]))


@pytest.mark.parametrize("name", ["ideal-observer-step", "bayes-lab-sync-step"])
def test_a_switch_at_step_30_is_detected_at_a_known_step(models, name):  # noqa: F811
    """Each step favours the true type by 2 nats. Before the switch the belief saturates at
    the floor: the new type's odds against the old are about f = STEP_FLOOR = 1e-4. They then
    grow by e^2 a step and pass 1 after k steps with e^(2k) > 1 / f = 1e4: k = 5,
    e^10 / 1e4 = 2.2 against e^8 / 1e4 = 0.30 one step earlier. The argmax is the new type
    from step 30 + k - 1 = 34 on."""
    first = 34
    detector = make_detector(name, _with_noise(models))
    detector.choose()
    argmax = []
    for t in range(60):
        detector.choose_step()
        detector.update_step(_step(t, 0 if t < 30 else 1))
        argmax.append(int(detector.belief().argmax()))
    assert argmax[:first] == [0] * first and argmax[first:] == [1] * (60 - first)
    # saturated again: about 1 / (1 + 3f)
    assert detector.belief()[1] == pytest.approx(1 / (1 + 3 * STEP_FLOOR), abs=1e-5)


def test_step_level_beliefs_never_nan(models):  # noqa: F811
    rng = np.random.default_rng(3)
    extremes = [0.0, -1e308, -np.inf, 1e3, -1e3]
    for name in STEP_LEVEL:
        detector = make_detector(name, _with_noise(models))
        for _ in range(3):
            policy = detector.choose()
            for t in range(40):
                policy = detector.choose_step()
                assert 0 <= policy < 4
                values = rng.choice(extremes, size=4)
                values[rng.integers(4)] = 0.0  # never all -inf
                sightings = rng.choice([-1e308, -50.0, -0.1], size=(int(rng.integers(3)), 4))
                moves = MoveEvidence(values, float(rng.normal(-5.0, 3.0)))
                detector.update_step(StepSignals(t, policy, -1.0, moves=moves, ideal=moves,
                                                 sightings=sightings))
                belief = detector.belief()
                assert np.isfinite(belief).all() and belief.sum() == pytest.approx(1.0)
                assert not np.isnan(getattr(detector, "cusum", np.zeros(1))).any()
            detector.update(EpisodeSignals(policy=policy, reward=-30.0, caught=True))
            assert np.isfinite(detector.belief()).all()


def test_detectors_of_a_class_stepped_together_get_the_bits_each_gets_alone(models):  # noqa: F811
    """The batch kernel of every step-level class (`DetectorBatch`): every detector's choices,
    beliefs and flags are the bits of its plain methods, the same detector stepped alone."""
    rng = np.random.default_rng(5)
    assert all(DETECTORS[name] in KERNELS for name in STEP_LEVEL)
    for name in STEP_LEVEL:
        together = DetectorBatch([make_detector(name, _with_noise(models)) for _ in range(6)])
        alone = [make_detector(name, _with_noise(models)) for _ in range(6)]
        for d in together.detectors + alone:
            d.choose()
        for t in range(60):
            signals = []
            for _ in alone:
                values = rng.normal(0.0, 3.0, 4) * (rng.random() < 0.7)  # some steps see nothing
                sightings = rng.normal(-1.0, 1.0, (int(rng.integers(3)), 4))
                if rng.random() < 0.1:  # a product that underflows, or overflows to -inf
                    sightings[:, rng.integers(4)] = rng.choice([-1e308, -np.inf, -800.0])
                moves = MoveEvidence(values, float(values.mean()))
                signals.append(StepSignals(t, 0, 0.1, moves=moves, ideal=moves,
                                           sightings=sightings))
            choices = together.choices(per_step=True).tolist()
            assert choices == [d.choose_step() for d in alone]
            together.update_step(StepColumns.of(signals))
            for d, step in zip(alone, signals, strict=True):
                d.update_step(step)
            alone_beliefs = np.array([d.belief() for d in alone])
            assert together.beliefs().tobytes() == alone_beliefs.tobytes()
            assert together.novel().tolist() == [d.novel() for d in alone]


def test_bayes_okr_by_hand(models):  # noqa: F811
    """One sighting favouring type 2 (rho = 0.7 against 0.1): P(Q | tau) = rho / sum rho, xi
    takes it, zeta = rho^1 beta + (1 - rho^1) xi with rho = 0.1; at the episode's end
    beta <- xi."""
    okr: BayesOKR = make_detector("bayes-okr", models)
    okr.choose()
    okr.update_step(_step(0, 2))
    q = np.array([0.1, 0.1, 0.7, 0.1]) / 1.0
    xi = q / q.sum()  # the uniform prior cancels; eps 1e-7 is below the tolerance
    zeta = 0.1 * np.full(4, 0.25) + 0.9 * xi
    assert okr.belief() == pytest.approx(zeta, abs=1e-6)
    okr.update_step(StepSignals(1, 0, 0.1, sightings=np.zeros((0, 4))))
    assert okr.belief() == pytest.approx(0.01 * np.full(4, 0.25) + 0.99 * zeta, abs=1e-6)
    # No catch: the episode's reward multiplies xi by the win probabilities of the policy.
    policy = okr.choose_step()
    before = okr.belief()
    okr.update(EpisodeSignals(policy=policy, reward=10.0, caught=False))
    expected = before * models.win_probability[:, policy]
    assert okr.belief() == pytest.approx(expected / expected.sum(), abs=1e-6)


def test_the_experiment_plays_step_level_detectors_and_measures_every_step(untrained_library):
    lib, _ = untrained_library
    base = {"runs": 2, "episodes": 3, "seed": 8}
    config = ExperimentConfig(**base, intervals=(2,),
                              detectors=("bayes-lab", "oracle", *STEP_LEVEL))
    a = run_experiment(lib, config, progress=False)
    assert a.to_json() == run_experiment(lib, config, progress=False).to_json()
    assert a.runs == run_experiment(lib, config, progress=False).runs
    steps = a.steps["2"]
    assert set(steps) == set(config.detectors)
    assert steps["oracle"]["step_detection_accuracy"]["mean"] == 1.0
    assert steps["oracle"]["switch_latency"]["median"] == 0.0
    for d in STEP_LEVEL:
        r = a.results["2"][d]
        assert len(r["episodic_reward"]) == 3 and 0 <= r["response_accuracy"]["mean"] <= 1
    # The episode-level detectors' results do not depend on the step-level ones beside them.
    alone = run_experiment(lib, replace(config, detectors=("bayes-lab", "oracle")),
                           progress=False)
    assert alone.results["2"] == {d: a.results["2"][d] for d in ("bayes-lab", "oracle")}
    text = table1(a.to_dict())
    assert "Detection step by step" in text
    assert "the other intervals a seeded draw" in text and "issue" not in text


def test_predators_switching_every_k_steps(untrained_library):
    lib, _ = untrained_library
    config = ExperimentConfig(runs=2, episodes=3, seed=8, switch_steps=150,
                              detectors=("bayes-lab", "oracle", "bayes-lab-sync-step"))
    a = run_experiment(lib, config, progress=False)
    assert list(a.results) == ["150 steps"] and a.config["switch_steps"] == 150
    oracle = a.steps["150 steps"]["oracle"]
    # The oracle is told the type that ends each episode: right at every step but in the
    # first half of the episodes the predators leave mid-way (episode 1, of 0-2).
    assert oracle["step_detection_accuracy"]["mean"] == pytest.approx(250 / 300)
    assert a.steps["150 steps"]["oracle"]["switch_latency"]["switches"] == 2 * 1
    assert "switch every 150 steps" in table1(a.to_dict())
    assert "switch every 150 steps, in a seeded draw" in table1(a.to_dict())


@pytest.mark.parametrize("switch_steps", [None, 150])
def test_step_level_detectors_that_follow_shared_worlds_and_fork_them_get_their_bits_alone(
        untrained_library, switch_steps):
    """A step-level detector follows the world that others of its run play while it chooses
    as they do, and forks it where it switches: each detector's measures are those it gets
    played alone, and the episode-level ones' are as without it."""
    lib, _ = untrained_library
    runs = range(3)
    config = ExperimentConfig(runs=3, episodes=4, seed=5, intervals=(2,),
                              switch_steps=switch_steps,
                              detectors=("bayes-lab-sync", "bpr-plus", *STEP_LEVEL))
    interval = switch_steps or 2
    together = play_runs(lib, config, interval, runs, progress=False)
    for i, d in enumerate(config.detectors):
        alone = play_runs(lib, replace(config, detectors=(d,)), interval, runs, progress=False)
        for m in MEASURES:
            assert np.array_equal(together[m][i], alone[m][0]), (d, m)
    # Some step-level detectors did switch mid-episode, so forks were taken.
    step_rows = [config.detectors.index(d) for d in STEP_LEVEL]
    right = together["right_policy"][step_rows]
    assert ((right > 0) & (right < 1)).any()


def test_a_forked_agent_acts_as_the_world_it_was_forked_from(untrained_library):
    lib, _ = untrained_library
    agent = lib[lib.names[0]].agent()
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(6, 3, 14)).astype(np.float32)
    agent.reset(3)
    agent.act_in(np.arange(3), obs[0], np.full(3, -1))
    agent.fork(np.array([2, 0]))  # worlds 3 and 4 are copies of worlds 2 and 0
    prev = np.array([4, 0, 2, 2, 4])  # the actions another policy took in them
    for t in range(1, 6):
        prev = agent.act_in(np.arange(5), np.concatenate([obs[t], obs[t][[2, 0]]]), prev)
        assert np.array_equal(prev[3:], prev[[2, 0]])
