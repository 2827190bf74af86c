"""Opponents the library has never met: the novelty test by hand, the detectors' flags, and the
experiment's accounting of novel segments."""

import warnings
from pathlib import Path

import numpy as np
import pytest

from detection.detectors import UNKNOWN, BayesLabSync, BPRPlus, Oracle, make_detector
from detection.experiment import ExperimentConfig, run_experiment
from detection.novelty import cusum_update, novelty_flag, saw_any_log_likelihoods
from detection.planning import none_of_these
from detection.signals import EpisodeSignals, MoveEvidence
from detection.step_metrics import novelty_delays, novelty_summary
from learning.library import Library
from sim.plugins import load_plugins

AMBUSH = str(Path(__file__).resolve().parents[1] / "examples" / "ambush.py")


def test_the_cusum_by_hand():
    s = cusum_update(np.array([0.0, 5.0]), -1.0, np.array([-3.0, -0.5]), threshold=2.0)
    # 0 - 1 + 3 = 2; 5 - 1 + 0.5 = 4.5, capped at 2h = 4.
    assert s.tolist() == [2.0, 4.0]
    assert novelty_flag(s, 1.9) and not novelty_flag(s, 2.0)
    assert cusum_update(s, 0.0, np.array([10.0, 1.0]), threshold=2.0).tolist() == [0.0, 3.0]


def test_none_of_these_is_half_uniform_half_the_types_mixed():
    probs = np.zeros((2, 1, 5))
    probs[0, 0, 0] = probs[1, 0, 1] = 1.0
    assert np.allclose(none_of_these(probs), [[[0.35, 0.35, 0.1, 0.1, 0.1]]])


def test_novelty_delays_and_false_alarms_by_hand():
    types = np.array([[0, 0, 4, 4, 4], [4, 4, 1, 1, 5]])
    flagged = np.array([[0, 1, 0, 1, 1], [0, 0, 0, 0, 0]], dtype=bool)
    # Run 0: the novel segment is flagged at its second unit; run 1: one segment (type 4)
    # never flagged, and type 5 (another novel opponent) neither.
    assert novelty_delays(flagged, types, n_types=4).tolist() == [2.0, np.inf, np.inf]
    summary = novelty_summary(flagged, types, flagged, types, 4, step_level=True)
    assert summary["false_alarm_rate"] == 1 / 4  # 1 of the 4 library-type units
    assert summary["delay_episodes"] == {"median": None, "p90": None, "never": 2 / 3,
                                         "segments": 3, "delays": [2.0, None, None]}
    assert summary["false_alarm_steps"] == 1 / 4


def _signals(log_types, log_none) -> EpisodeSignals:
    return EpisodeSignals(policy=0, reward=9.5, caught=False,
                          moves=MoveEvidence(np.array(log_types, dtype=float), log_none))


def test_the_sync_detector_flags_when_every_type_explains_the_moves_worse(untrained_library):
    lib, _ = untrained_library
    detector = make_detector("bayes-lab-sync", _models(lib))
    assert isinstance(detector, BayesLabSync) and not detector.novel()
    detector.update(_signals([-20.0, -30.0, -30.0, -30.0], -25.0))  # type 0 explains best
    assert not detector.novel()
    h = detector.novelty_nats
    detector.update(_signals([-40.0, -40.0, -40.0, -40.0], -40.0 + h / 2))
    assert not detector.novel()  # beaten by h/2 only
    detector.update(_signals([-40.0, -40.0, -40.0, -40.0], -40.0 + h / 2 + 1.0))
    assert detector.novel()  # by h + 1 over the last two episodes
    detector.update(_signals([-20.0, -60.0, -60.0, -60.0], -20.0 - 2 * h))
    assert not detector.novel()  # type 0 is back


def test_whether_any_move_was_seen_by_hand():
    unseen = np.array([0.1, 0.3])  # P(no move seen | tau, pi)
    # "none of these": 1/4 + 1/2 * mean(0.1, 0.3) = 0.35.
    log_types, log_none = saw_any_log_likelihoods(unseen, saw_none=True)
    assert np.allclose(np.exp(log_types), [0.1, 0.3]) and np.isclose(np.exp(log_none), 0.35)
    log_types, log_none = saw_any_log_likelihoods(unseen, saw_none=False)
    assert np.allclose(np.exp(log_types), [0.9, 0.7]) and np.isclose(np.exp(log_none), 0.65)


def test_an_episode_without_a_seen_move_is_evidence_of_none_of_these(untrained_library):
    from dataclasses import replace as _replace

    lib, _ = untrained_library
    models = _replace(_models(lib), unseen_probability=np.full((4, 4), 0.05))
    detector = make_detector("bayes-lab-sync", models)
    h = detector.novelty_nats
    unseen = EpisodeSignals(policy=1, reward=10.0, caught=False,
                            moves=MoveEvidence(np.zeros(4), 0.0, seen=0))
    detector.update(unseen)
    # Each type's statistic gains log(0.275 / 0.05) = 1.70 nats: below h = 3 once, above twice.
    assert np.allclose(detector.cusum, np.log(0.275 / 0.05))
    assert not detector.novel()
    detector.update(unseen)
    assert detector.novel() and 2 * np.log(0.275 / 0.05) > h
    # no move evidence, but some were seen
    seen = _replace(unseen, moves=_replace(unseen.moves, seen=12))
    detector.update(seen)
    assert np.allclose(detector.cusum, 2 * np.log(0.275 / 0.05) + np.log(0.725 / 0.95))
    # A library without the rates, or a step form, reads the moves alone.
    old = make_detector("bayes-lab-sync", _replace(models, unseen_probability=None))
    old.update(unseen)
    assert not old.cusum.any()
    step = make_detector("bayes-lab-sync-step", models)
    step.update(unseen)
    assert not step.cusum.any() and step.novelty_nats == 10.0


def _models(lib):
    from detection.offline import load_offline

    return load_offline(lib)[0]


def test_bpr_plus_flags_three_poorly_explained_rewards_in_a_row(untrained_library):
    lib, _ = untrained_library
    detector = BPRPlus(_models(lib))
    for _ in range(3):
        assert not detector.novel()
        detector.update(EpisodeSignals(policy=0, reward=200.0, caught=False))
    assert detector.novel() and detector.novelty_events == 1
    detector.update(EpisodeSignals(policy=0, reward=200.0, caught=False))
    assert detector.novel() and detector.novelty_events == 1
    p = detector.models.performance
    detector.update(EpisodeSignals(policy=0, reward=float(p.mean[0, 0]), caught=True))
    assert not detector.novel()


def test_the_oracle_told_unknown_flags_at_once(untrained_library):
    lib, _ = untrained_library
    oracle = Oracle(_models(lib))
    oracle.reveal(UNKNOWN)
    assert oracle.novel() and 0 <= oracle.choose() < 4
    oracle.reveal(2)
    assert not oracle.novel() and oracle.choose() == 2


@pytest.mark.usefixtures("forget_plugins")
def test_novel_segments_count_as_unknown_in_the_experiment(untrained_library):
    lib, _ = untrained_library
    load_plugins([AMBUSH])
    config = ExperimentConfig(runs=2, intervals=(2,), episodes=8, seed=3, novel=("ambush",),
                              order=("vertical", "ambush"),
                              detectors=("oracle", "bayes-lab-a", "bpr-plus"))
    results = run_experiment(lib, config, progress=False).results["2"]
    # The oracle is told: it flags every novel episode at once and never a library type's.
    assert results["oracle"]["novelty"]["false_alarm_rate"] == 0.0
    assert results["oracle"]["novelty"]["delay_episodes"] == {
        "median": 1.0, "p90": 1.0, "never": 0.0, "segments": 4, "delays": [1.0] * 4}
    assert results["oracle"]["detection_accuracy"]["mean"] == 1.0
    # A detector that never flags detects no novel episode: at most the library's half.
    assert results["bayes-lab-a"]["detection_accuracy"]["mean"] <= 0.5
    assert results["bayes-lab-a"]["novelty"]["delay_episodes"]["never"] == 1.0


@pytest.mark.usefixtures("forget_plugins")
def test_novel_opponents_must_be_registered_and_new_to_the_library(untrained_library):
    lib, _ = untrained_library
    with pytest.raises(ValueError, match="'ambush' is not a registered opponent"):
        run_experiment(lib, ExperimentConfig(runs=1, intervals=(2,), episodes=2,
                                             novel=("ambush",)), progress=False)
    with pytest.raises(ValueError, match="holds a pair for it"):
        run_experiment(lib, ExperimentConfig(runs=1, intervals=(2,), episodes=2,
                                             novel=("vertical",)), progress=False)


@pytest.mark.usefixtures("forget_plugins")
def test_the_recording_shows_the_flag_beside_the_belief(untrained_library, tmp_path):
    from detection.experiment import run_interval
    from viz.experiment_recording import ExperimentRecorder
    from viz.replay import read_component, read_detection

    lib, _ = untrained_library
    load_plugins([AMBUSH])
    config = ExperimentConfig(runs=1, intervals=(2,), episodes=4, seed=3, novel=("ambush",),
                              order=("ambush", "vertical"), detectors=("oracle",))
    records = []
    with ExperimentRecorder(tmp_path / "novel.rrd", names=lib.names) as recorder:
        run_interval(lib, config, 2, observers=[records.append, recorder], progress=False)
    prefix = "evaluate/interval_2/oracle/run_0"
    outcomes = read_detection(recorder.path, prefix)
    assert outcomes["true"].tolist() == [UNKNOWN, UNKNOWN, 0, 0]
    assert outcomes["novel"].tolist() == [True, True, False, False]
    assert outcomes["correct"].all()
    _, series = read_component(recorder.path, prefix + "/novel", "Scalars:scalars")
    assert series[:, 0].tolist() == [1.0, 1.0, 0.0, 0.0]


def test_a_warm_start_begins_as_the_chosen_pair(untrained_library):
    from dataclasses import replace as _replace

    import torch

    from learning.train import Trainer

    lib, _ = untrained_library
    start = lib["clockwise"]
    trainer = Trainer(_replace(start.config, opponent="vertical", total_timesteps=1),
                      progress=False, start=start)
    for a, b in ((trainer.policy, start.policy), (trainer.model, start.model)):
        sa, sb = a.state_dict(), b.state_dict()
        assert sa.keys() == sb.keys() and all(torch.equal(sa[k], sb[k]) for k in sa)


def test_steps_to_reach_a_reward_over_a_window_by_hand():
    from learning.train import BatchRecord, steps_to_reach

    def record(k: int, r: float) -> BatchRecord:
        return BatchRecord(k, 100 * (k + 1), r, *([0.0] * 8))

    history = [record(k, r) for k, r in enumerate([0.0, 10.0, 9.0, 9.5, 8.0])]
    # Windows of 2 end at batches 1, 2, ...: 5.0, 9.5 (reached at batch 2: 300 steps).
    assert steps_to_reach(history, 9.0, window=2) == 300
    assert steps_to_reach(history, 9.0, window=3) == 400  # (10 + 9 + 9.5) / 3
    assert steps_to_reach(history, 9.9, window=2) is None
    assert steps_to_reach(history[:1], 0.0) == 100  # fewer batches than the window
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no mean of an empty slice
        assert steps_to_reach([], -1e9) is None


@pytest.mark.usefixtures("forget_plugins")
def test_extend_adds_a_warm_started_pair_and_fits_the_bigger_library(untrained_library):
    from dataclasses import replace as _replace

    from detection.offline import OfflineConfig, fit_offline, load_offline
    from learning.evaluate import episode_returns
    from learning.extend import ExtendConfig, extend_library, warm_start_scores

    lib, _ = untrained_library
    load_plugins([AMBUSH])
    small = Library({n: _replace(p, config=_replace(p.config, num_envs=4, rollout_steps=50))
                     for n, p in lib.pairs.items()}, lib.world, lib.extras)
    config = ExtendConfig("ambush", total_timesteps=400, warm_episodes=8, seed=1, cold=True)
    bigger, report = extend_library(small, config, plugins=[AMBUSH])
    assert "offline" not in bigger.extras  # the old library's models do not fit the new one
    fit_offline(bigger, OfflineConfig(episodes=2, seed=1), progress=False)
    assert bigger.names == [*lib.names, "ambush"]
    assert report["warm_start"] == max(report["warm_start_scores"],
                                       key=report["warm_start_scores"].get)
    assert set(report["runs"]) == {"warm", "cold"}
    assert bigger["ambush"].training["warm_start"] == report["warm_start"]
    # Each score's standard error, s / sqrt(n), from the same 8 episodes by hand.
    r = episode_returns(small[report["warm_start"]].agent(), "ambush", episodes=8, seed=1)
    assert report["warm_start_scores"][report["warm_start"]] == r.mean()
    assert report["warm_start_errors"][report["warm_start"]] == pytest.approx(
        np.sqrt(((r - r.mean()) ** 2).sum() / 7 / 8), rel=1e-12)
    models, _ = load_offline(bigger)
    assert models.performance.mean.shape == (5, 5)
    with pytest.raises(ValueError, match="already holds a pair"):
        extend_library(bigger, config)
    with pytest.raises(ValueError, match="a standard error needs at least 2 episodes, got 1"):
        warm_start_scores(small, "ambush", episodes=1)


def test_extend_refuses_bad_input_in_one_line_before_writing(tmp_path, capsys):
    import bayeslab

    out = tmp_path / "lib2"
    for opponent, message in (("diagonal", "unknown opponent policy 'diagonal'"),
                              ("vertical", "already holds a pair for 'vertical'")):
        assert bayeslab.main(["extend", "--opponent", opponent, "--out", str(out),
                              "--report", str(tmp_path / "report")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert not any(tmp_path.iterdir())


@pytest.mark.usefixtures("forget_plugins")
def test_a_schedule_of_novel_teams_alone_has_a_table_without_false_alarms(untrained_library):
    from detection.report import table1

    lib, _ = untrained_library
    load_plugins([AMBUSH])
    config = ExperimentConfig(runs=1, intervals=(2,), episodes=2, seed=3, novel=("ambush",),
                              order=("ambush",), detectors=("oracle", "bayes-lab-sync-step"))
    results = run_experiment(lib, config, progress=False)
    assert results.results["2"]["oracle"]["novelty"]["false_alarm_rate"] is None
    rows = [line for line in table1(results.to_dict()).splitlines()
            if line.startswith("| bayes-lab-sync-step |")]
    assert rows and "—" in rows[-1]
