"""The offline stage and the online experiment, end to end on a small untrained library."""


import numpy as np
import pytest

import bayeslab
from detection.experiment import ExperimentConfig, run_experiment
from detection.offline import load_offline
from detection.report import table1
from learning.library import load_library


@pytest.fixture(scope="module")
def library(untrained_library):
    return untrained_library


def test_offline_models_are_stored_and_reloaded(library):
    lib, path = library
    models, _ = load_offline(load_library(path))
    assert models.performance.mean.shape == (4, 4)
    assert (models.performance.std >= 0.1).all() and (models.similarity.std >= 1e-3).all()
    assert np.array_equal(models.accuracy.mean, load_offline(lib)[0].accuracy.mean)
    assert ((models.win_rate >= 0) & (models.win_rate <= 1)).all()
    k = lib.extras["offline"]["config"]["episodes"]
    assert models.win_probability == pytest.approx((models.win_rate * k + 1) / (k + 2))
    assert (models.caught_reward.std >= 0.1).all() and (models.caught_reward.mean < 10).all()
    # The rate of episodes without a seen predator move, by the rule of succession.
    unseen = models.unseen_probability * (k + 2) - 1
    assert np.allclose(unseen, np.round(unseen)) and ((unseen >= 0) & (unseen <= k)).all()
    assert np.array_equal(models.unseen_probability, load_offline(lib)[0].unseen_probability)
    # Omega of every model x: its x = pi slice is the paper's Omega, from the same episodes.
    assert models.library_accuracy.mean.shape == (4, 4, 4)
    for j in range(4):
        assert models.library_accuracy.mean[:, j, j] == pytest.approx(models.accuracy.mean[:, j],
                                                                      abs=1e-3)


def test_experiment_is_deterministic_and_complete(library):
    lib, _ = library
    config = ExperimentConfig(runs=2, intervals=(2, 3), episodes=6, seed=5)
    a = run_experiment(lib, config, progress=False)
    b = run_experiment(lib, config, progress=False)
    assert a.to_json() == b.to_json() and a.runs == b.runs
    assert set(a.results) == {"2", "3"}
    for per_detector in a.results.values():
        assert set(per_detector) == set(config.detectors)
        for r in per_detector.values():
            assert len(r["episodic_reward"]) == 6
            assert 0 <= r["detection_accuracy"]["mean"] <= 1
    oracle = a.results["2"]["oracle"]
    assert oracle["detection_accuracy"]["mean"] == 1.0
    assert oracle["response_accuracy"]["mean"] == 1.0
    other = run_experiment(lib, ExperimentConfig(runs=2, intervals=(2,), episodes=6, seed=6),
                           progress=False)
    assert other.results["2"]["oracle"] != a.results["2"]["oracle"]


def test_bad_experiment_inputs_are_clear_errors():
    with pytest.raises(ValueError, match="unknown detector 'nope'"):
        ExperimentConfig(detectors=("nope",))
    with pytest.raises(ValueError, match="'oracle' is named twice"):
        ExperimentConfig(detectors=("oracle", "bayes-lab", "oracle"))
    with pytest.raises(ValueError, match="at least 1"):
        ExperimentConfig(intervals=(0,))
    with pytest.raises(ValueError, match="reward likelihood 'tobit'; known: split, gaussian"):
        ExperimentConfig(reward_likelihood="tobit")


def test_cli_bad_input_is_one_line_and_nonzero(tmp_path, capsys):
    assert bayeslab.main(["evaluate", "--library", str(tmp_path / "none"),
                          "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no policy library" in err[0]
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "manifest.json").write_text("{not json")
    assert bayeslab.main(["evaluate", "--library", str(tmp_path / "bad"),
                          "--out", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    with pytest.raises(SystemExit) as exit_info:
        bayeslab.main(["evaluate", "--intervals", "0", "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    assert bayeslab.main(["evaluate", "--order", "vertical,diagonal", "--out",
                          str(tmp_path)]) == 2
    assert "the library has no pair for opponent 'diagonal'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        bayeslab.main(["evaluate", "--reward-likelihood", "tobit", "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'tobit'" in err[0]
    with pytest.raises(SystemExit) as exit_info:
        bayeslab.main(["evaluate", "--switch-steps", "0", "--out", str(tmp_path)])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--switch-steps" in err[-1]
    assert bayeslab.main(["evaluate", "--detectors", "oracle", "oracle", "--out",
                          str(tmp_path)]) == 2
    assert "'oracle' is named twice" in capsys.readouterr().err


def test_processes_give_the_results_of_one(library):
    lib, _ = library
    config = ExperimentConfig(runs=1, intervals=(2, 5), episodes=4, seed=2,
                              detectors=("bayes-lab", "bpr-plus"))
    one = run_experiment(lib, config, progress=False)
    two = run_experiment(lib, config, progress=False, workers=2)
    assert one.to_json() == two.to_json() and one.runs == two.runs


def test_a_detector_plays_alone_as_it_plays_beside_others(library):
    # Detectors that choose the same policy in a run share one played episode; a detector's
    # results must still be exactly those it gets when it is the only one playing.
    lib, _ = library
    base = {"runs": 2, "intervals": (3,), "episodes": 6, "seed": 4}
    together = run_experiment(lib, ExperimentConfig(**base), progress=False).results["3"]
    for name in ("bayes-lab", "bayes-lab-a", "deep-bpr-plus", "lag1-oracle"):
        alone = run_experiment(lib, ExperimentConfig(**base, detectors=(name,)),
                               progress=False).results["3"]
        assert alone[name] == together[name], name


def test_runs_of_k_segments_hold_k_times_the_interval(library):
    """--segments: the reading of the paper's Table 1 whose runs hold ten switches."""
    lib, _ = library
    config = ExperimentConfig(runs=2, intervals=(2, 3), segments=2, seed=5,
                              detectors=("oracle", "bpr-plus"))
    result = run_experiment(lib, config, progress=False)
    for block, episodes in (("2", 4), ("3", 6)):
        for r in result.results[block].values():
            assert len(r["episodic_reward"]) == episodes
        # the oracle earns each episode's reward: its accumulated reward sums `episodes` of them
        oracle = result.results[block]["oracle"]
        assert oracle["accumulated_reward"]["mean"] == pytest.approx(
            sum(oracle["episodic_reward"]))
    text = table1(result.to_dict())
    assert "2 switching segments a run" in text and "--segments" not in text
    with pytest.raises(ValueError, match="segments must be at least 1"):
        ExperimentConfig(segments=0)
    with pytest.raises(ValueError, match="not with switch_steps"):
        ExperimentConfig(segments=2, switch_steps=50)
