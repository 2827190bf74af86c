"""Recording the online experiment (viz.experiment_recording) and the `record` command's policies.

One small untrained library plays one interval of every detector; two recorders observe it (one
keeps run 0 only, one both runs) beside an observer that keeps the `EpisodeRecord`s. Whatever
the files hold must equal the records exactly: positions through the float64 `P/state` entity
(and the float32 cast in `P/agents`), rewards and beliefs as float64 scalars.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest
import torch

import bayeslab
import sim
from bayeslab import arguments
from detection.detectors import DETECTORS, StepDetector
from detection.experiment import EpisodeRecord, ExperimentConfig, run_interval
from learning.library import Library
from viz import policy_recording
from viz.experiment_recording import ExperimentRecorder
from viz.replay import read_component, read_detection, read_episodes, summarize

torch.set_num_threads(1)

INTERVAL = 3
EPISODES = 4
RUNS = 2
STEPS = 100
EPISODE_LEVEL = tuple(d for d, cls in DETECTORS.items() if not issubclass(cls, StepDetector))


@pytest.fixture(scope="module")
def library(untrained_library):
    return untrained_library


@pytest.fixture(scope="module")
def experiment(library: tuple[Library, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    lib, _ = library
    folder = tmp_path_factory.mktemp("exp")
    # Recordings hold the worlds played by episodes (step-level detectors play worlds of
    # their own, not recorded yet).
    config = ExperimentConfig(runs=RUNS, intervals=(INTERVAL,), episodes=EPISODES,
                              detectors=EPISODE_LEVEL)
    records: list[EpisodeRecord] = []
    one = ExperimentRecorder(folder / "one.rrd")  # record_runs=1 by default
    both = ExperimentRecorder(folder / "both.rrd", record_runs=RUNS, batch_episodes=3)
    with one, both:
        results, _, _ = run_interval(lib, config, INTERVAL,
                                  observers=[records.append, one, both], progress=False)
        assert not one.path.exists()  # atomic: the file appears on close only
    return {"config": config, "records": records, "results": results, "one": one.path,
            "both": both.path}


def _world(record: EpisodeRecord, detector: str, run: int) -> int:
    rows = [w for w, d in enumerate(record.detectors) if d == detector and record.runs[w] == run]
    assert len(rows) == 1
    return rows[0]


def _prefix(detector: str, run: int) -> str:
    return f"evaluate/interval_{INTERVAL}/{detector}/run_{run}"


def test_only_record_runs_are_recorded(experiment: dict) -> None:
    detectors = experiment["config"].detectors
    for key, runs in (("one", 1), ("both", RUNS)):
        summary = summarize(experiment[key])
        want = {"/" + _prefix(d, r): {"steps": EPISODES * STEPS, "episodes": EPISODES}
                for d in detectors for r in range(runs)}
        assert summary["runs"] == want
    planning = {e.rsplit("/", 2)[0] for e in summarize(experiment["one"])["entities"]
                if e.endswith("/planning/predicted")}
    assert planning == {"/" + _prefix("bayes-lab", 0)}  # the planning method's worlds only
    entities = summarize(experiment["one"])["entities"]
    # A signal a detector never computes leaves no (empty, styled) entity behind.
    assert "/" + _prefix("bayes-lab-a", 0) + "/signals/w" in entities
    assert "/" + _prefix("oracle", 0) + "/signals/w" not in entities
    assert "/" + _prefix("oracle", 0) + "/signals/q" not in entities


@pytest.mark.parametrize("key", ["one", "both"])
def test_file_equals_the_episode_records(experiment: dict, key: str) -> None:
    path, records = experiment[key], experiment["records"]
    runs = 1 if key == "one" else RUNS
    for detector in experiment["config"].detectors:
        for run in range(runs):
            prefix = _prefix(detector, run)
            episodes = read_episodes(path, prefix)
            outcomes = read_detection(path, prefix)
            assert len(episodes) == EPISODES and np.array_equal(outcomes["episode"],
                                                                np.arange(EPISODES))
            _, belief_series = read_component(path, prefix + "/belief", "Scalars:scalars")
            _, drawn = read_component(path, prefix + "/agents", "Points2D:positions")
            for e, (episode, record) in enumerate(zip(episodes, records, strict=True)):
                w, played = _world(record, detector, run), record.played
                assert np.array_equal(episode.positions, played.positions[1:, w])
                assert np.array_equal(outcomes["start"][e], played.positions[0, w])
                assert np.array_equal(drawn[e * STEPS:(e + 1) * STEPS],
                                      played.positions[1:, w, :4].astype(np.float32))
                assert np.array_equal(episode.rewards, played.rewards[:, w])
                assert np.array_equal(episode.prey_actions, played.actions[:, w])
                assert np.array_equal(episode.predator_actions, played.predator_actions[:, w])
                assert np.array_equal(episode.vision, played.vision[1:, w])
                assert np.array_equal(episode.collisions, played.collisions[:, w])
                assert episode.opponent == sim.OPPONENT_NAMES[record.true_types[w]]
                assert np.array_equal(outcomes["belief"][e], record.beliefs[w])
                assert np.array_equal(belief_series[e], record.beliefs[w])
                assert outcomes["true"][e] == record.true_types[w]
                assert outcomes["played"][e] == record.policies[w]
                assert outcomes["detected"][e] == record.beliefs[w].argmax()
                for name in ("reward", "caught", "accuracy", "similarity"):
                    assert np.array_equal(outcomes[name][e], record.signals[name][w],
                                          equal_nan=name not in ("caught",))
            if detector == "bayes-lab":
                m = [_world(r, detector, run) for r in records]
                want = np.stack([r.signals["planning_prey_positions"][
                    :, list(r.played.start_worlds).index(w)] for r, w in zip(records, m,
                                                                            strict=True)])
                assert np.array_equal(outcomes["predicted_prey"], want)
            else:
                assert "predicted_prey" not in outcomes


def test_signals_skip_nan_and_match_the_results(experiment: dict) -> None:
    path, results = experiment["both"], experiment["results"]
    for detector in experiment["config"].detectors:
        u = []
        for run in range(RUNS):
            prefix = _prefix(detector, run)
            steps, values = read_component(path, prefix + "/signals/u", "Scalars:scalars")
            assert np.array_equal(steps, np.arange(EPISODES) * STEPS + STEPS - 1)  # at the end
            u.append(values[:, 0])
            rewards = np.array([e.rewards.sum() for e in read_episodes(path, prefix)])
            assert np.allclose(rewards, values[:, 0], rtol=0, atol=1e-9)
            accuracy = read_detection(path, prefix)["accuracy"]
            if np.isnan(accuracy).all():
                with pytest.raises(ValueError, match="has no"):
                    read_component(path, prefix + "/signals/w", "Scalars:scalars")
            else:
                _, w = read_component(path, prefix + "/signals/w", "Scalars:scalars")
                assert np.array_equal(w[:, 0], accuracy)
        u = np.array(u)
        assert np.array_equal(u.mean(axis=0), results[detector]["episodic_reward"])
        accumulated = u.sum(axis=1)
        assert accumulated.mean() == results[detector]["accumulated_reward"]["mean"]


def test_bad_arguments_and_failed_runs(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="record_runs"):
        ExperimentRecorder(tmp_path / "x.rrd", record_runs=0)
    with pytest.raises(RuntimeError, match="crash"), ExperimentRecorder(tmp_path / "x.rrd"):
        raise RuntimeError("crash mid-run")
    assert list(tmp_path.iterdir()) == []


def test_evaluate_arguments_give_observers(tmp_path: Path) -> None:
    parser = argparse.ArgumentParser()
    arguments.add_evaluate_record_arguments(parser)
    assert arguments.experiment_observers(parser.parse_args([])) == []
    out = tmp_path / "e.rrd"
    args = parser.parse_args(["--record", str(out), "--record-runs", "2"])
    (observer,) = arguments.experiment_observers(args)
    assert isinstance(observer, ExperimentRecorder) and observer.record_runs == 2
    observer.close()
    assert out.is_file()
    with pytest.raises(ValueError, match=r"\.rrd"):
        arguments.experiment_observers(parser.parse_args(["--record", str(tmp_path / "e.txt")]))


def test_record_plays_a_library_policy(library: tuple[Library, Path], tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    lib, path = library
    out = tmp_path / "policy.rrd"
    argv = ["record", "--opponent", "clockwise", "--policy", "vertical", "--library", str(path),
            "--episodes", "2", "--seed", "4", "--out", str(out)]
    assert bayeslab.main(argv) == 0
    assert str(out) in capsys.readouterr().out
    episodes = read_episodes(out)
    assert [e.seed for e in episodes] == [4, 5]
    # The greedy agent is a function of its observations: replaying it gives the same actions.
    env = sim.PredatorPreyEnv(opponent="clockwise")
    agent = lib["vertical"].agent()
    for episode in episodes:
        obs, _ = env.reset(seed=episode.seed)
        agent.reset(1)
        for t in range(episode.steps):
            action = int(agent.act(obs[None])[0])
            assert action == episode.prey_actions[t]
            obs, reward, *_ = env.step(action)
            assert reward == episode.rewards[t]


def test_record_library_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none"
    with pytest.raises(FileNotFoundError, match="no policy library"):
        policy_recording.record("vertical", 1, 0, tmp_path / "a.rrd", policy="vertical",
                                library=missing)
    assert bayeslab.main(["record", "--policy", "vertical", "--library", str(missing),
                     "--out", str(tmp_path / "a.rrd")]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_runs_have_a_timeline_of_their_own(experiment: dict) -> None:
    from rerun.chunk import RrdReader

    seen: dict[int, set[str]] = {}
    for chunk in RrdReader(experiment["both"]).stream():
        if chunk.is_static or not chunk.entity_path.startswith("/evaluate/"):
            continue
        assert "run" in chunk.timeline_names, chunk.entity_path
        run = int(chunk.entity_path.split("/run_")[1].split("/")[0])
        batch = chunk.to_record_batch()
        assert set(batch.column("run").to_pylist()) == {run}
        seen.setdefault(run, set()).add(chunk.entity_path)
    assert set(seen) == set(range(RUNS))


def test_step_level_worlds_record_their_belief_at_every_step(library, tmp_path: Path) -> None:
    lib, _ = library
    config = ExperimentConfig(runs=1, intervals=(INTERVAL,), episodes=2,
                              detectors=("bayes-lab-sync-step", "bayes-okr"))
    records: list[EpisodeRecord] = []
    with ExperimentRecorder(tmp_path / "steps.rrd") as recorder:
        run_interval(lib, config, INTERVAL, observers=[records.append, recorder],
                     progress=False)
    assert [r.detectors for r in records] == [["bayes-lab-sync-step", "bayes-okr"]] * 2
    for w, detector in enumerate(records[0].detectors):
        prefix = recorder.world_prefix(INTERVAL, detector, 0)
        steps, beliefs = read_component(recorder.path, prefix + "/belief_step",
                                        "Scalars:scalars")
        assert np.array_equal(steps, np.arange(2 * STEPS))
        want = np.concatenate([r.step_beliefs[w] for r in records])
        assert np.array_equal(beliefs.reshape(want.shape), want)
        assert len(read_episodes(recorder.path, prefix)) == 2
    synced = records[0].synced[0]  # bayes-lab-sync-step plans; bayes-okr does not
    assert np.isfinite(synced).any() and np.isnan(records[0].synced[1]).all()
    entities = summarize(recorder.path)["entities"]
    assert recorder.world_prefix(INTERVAL, "bayes-lab-sync-step", 0) + "/planning/synced" \
        in entities
    assert recorder.world_prefix(INTERVAL, "bayes-okr", 0) + "/planning/synced" not in entities


def test_a_search_records_its_rollouts_beside_the_real_world(library, tmp_path: Path) -> None:
    from detection.search import SearchConfig

    lib, _ = library
    config = ExperimentConfig(runs=1, intervals=(INTERVAL,), episodes=1,
                              detectors=("bayes-lab-sync-step", "oracle"),
                              search=SearchConfig(2, 2))
    records: list[EpisodeRecord] = []
    with ExperimentRecorder(tmp_path / "search.rrd") as recorder:
        run_interval(lib, config, INTERVAL, observers=[records.append, recorder],
                     progress=False)
    # an episode-level detector's search is recorded too
    (oracle,) = [r for r in records if r.detectors == ["oracle"]]
    steps, values = read_component(recorder.path, recorder.world_prefix(
        INTERVAL, "oracle", 0) + "/search/values", "Scalars:scalars")
    assert np.array_equal(values.reshape(STEPS, 5), oracle.search.values[0])
    (stepped,) = [r for r in records if r.detectors == ["bayes-lab-sync-step"]]
    prefix = recorder.world_prefix(INTERVAL, "bayes-lab-sync-step", 0)
    search = stepped.search
    steps, values = read_component(recorder.path, prefix + "/search/values", "Scalars:scalars")
    assert np.array_equal(steps, np.arange(STEPS))
    assert np.array_equal(values.reshape(STEPS, 5), search.values[0])
    assert np.isfinite(search.values).all()
    _, paths = read_component(recorder.path, prefix + "/search/rollouts",
                              "LineStrips2D:strips")
    # every step's 10 rollouts of 3 positions, each starting where the real prey stood
    assert paths.size == STEPS * 10 and all(len(strip) == 3 for strip in paths.ravel())
    real = stepped.played.positions[:-1, 0, 0]
    assert np.allclose(search.paths[0, :, :, 0], real[:, None], atol=1e-5)
    assert prefix + "/search/trusted" in summarize(recorder.path)["entities"]
