"""Detectors of your own: registered, loaded in every process, played beside the paper's."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

import bayeslab
from detection.detectors import DETECTORS, WORLD_CODE_SIGNALS, Detector, Oracle, register
from detection.experiment import ExperimentConfig, run_experiment
from detection.signals import SIGNALS, EpisodeSignals, MoveEvidence
from sim.plugins import load_plugins

EXAMPLE = str(Path(__file__).parents[1] / "examples" / "custom_detector.py")


pytestmark = pytest.mark.usefixtures("forget_plugins")


class _Unnamed(Detector):
    def reset(self) -> None: ...
    def choose(self) -> int: return 0
    def update(self, signals: EpisodeSignals) -> None: ...
    def belief(self) -> np.ndarray: return np.ones(4) / 4


def test_register_refuses_what_it_cannot_run():
    with pytest.raises(ValueError, match="has no name"):
        register(_Unnamed)
    with pytest.raises(ValueError, match="already registered"):
        register(type("Impostor", (_Unnamed,), {"name": "bayes-lab"}))
    with pytest.raises(ValueError, match="unknown signals \\['predator_observations'\\]"):
        register(type("Peeker", (_Unnamed,), {"name": "peeker",
                                               "needs": frozenset({"predator_observations"})}))
    with pytest.raises(ValueError, match="not a subclass"):
        register(dict)
    assert "peeker" not in DETECTORS and DETECTORS["bayes-lab"].__name__ == "BayesLab"


def test_only_the_library_references_are_told_the_true_type(untrained_library):
    """A plugin with a `reveal` method is never called with the truth, and one that claims to
    be a Reference is refused."""
    class Curious(_Unnamed):
        name = "curious"

        def reveal(self, true_type: int) -> None:
            raise AssertionError("a plugin detector was told the true type")

    with pytest.raises(ValueError, match="is a Reference"):
        register(type("Liar", (Oracle,), {"name": "liar"}))
    register(Curious)
    lib, _ = untrained_library
    result = run_experiment(lib, ExperimentConfig(runs=1, intervals=(2,), episodes=3,
                                                  detectors=("curious", "oracle")),
                            progress=False)
    assert result.results["2"]["oracle"]["detection_accuracy"]["mean"] == 1.0


@pytest.mark.parametrize("policy", [-1, 4, 1.0, True])
def test_a_policy_outside_the_library_is_refused_naming_the_detector(untrained_library, policy):
    register(type("Stray", (_Unnamed,), {"name": "stray", "choose": lambda self: policy}))
    lib, _ = untrained_library
    with pytest.raises(ValueError, match="detector 'stray' chose policy"):
        run_experiment(lib, ExperimentConfig(runs=1, intervals=(2,), episodes=1,
                                             detectors=("stray",)), progress=False)


def test_a_detector_receives_exactly_the_signals_it_needs(untrained_library):
    """One recording detector per signal, and one that needs none: a signal not in `needs`
    arrives as NaN or None, one in it as a value."""
    seen: dict[str, list[EpisodeSignals]] = {}

    def recorder(name: str, needs: frozenset[str]) -> type[Detector]:
        def update(self, signals: EpisodeSignals) -> None:
            seen.setdefault(name, []).append(signals)
        return register(type(name, (_Unnamed,), {"name": name, "needs": needs,
                                                  "update": update}))

    names = {signal: recorder(f"needs-{signal}", frozenset({signal})).name
             for signal in SIGNALS if signal not in WORLD_CODE_SIGNALS}
    recorder("needs-nothing", frozenset())
    lib, _ = untrained_library
    run_experiment(lib, ExperimentConfig(runs=1, intervals=(2,), episodes=2,
                                         detectors=(*names.values(), "needs-nothing")),
                   progress=False)
    assert set(SIGNALS) <= {f.name for f in dataclasses.fields(EpisodeSignals)}
    for name, episodes in seen.items():
        for signals in episodes:
            for signal in SIGNALS:
                value = getattr(signals, signal)  # each signal is the field of its name
                if isinstance(value, MoveEvidence):
                    value = [*value.log_likelihood, value.none_log_likelihood, value.seen]
                if name == names.get(signal):
                    assert value is not None and np.all(np.isfinite(value)), (name, signal)
                else:
                    assert value is None or np.isnan(value), (name, signal)


def test_only_the_ideal_references_may_need_the_world_code(untrained_library):
    """`ideal` is computed from the scripted policies: a plugin that needs it is refused at
    registration, and one that acquires the need after it is refused when made."""
    for signal in WORLD_CODE_SIGNALS:
        with pytest.raises(ValueError, match=f"needs '{signal}'.*only the library's refer"):
            register(type("Cheat", (_Unnamed,), {"name": "cheat", "needs": frozenset({signal})}))
        with pytest.raises(ValueError, match="only the library's references"):
            register(type("Heir", (DETECTORS["ideal-observer"],), {"name": "heir"}))
    assert "cheat" not in DETECTORS and "heir" not in DETECTORS
    late = register(type("Late", (_Unnamed,), {"name": "late"}))
    late.needs = frozenset({"ideal"})
    lib, _ = untrained_library
    with pytest.raises(ValueError, match="'late' needs 'ideal'"):
        run_experiment(lib, ExperimentConfig(runs=1, intervals=(2,), episodes=1,
                                             detectors=("late",)), progress=False)


def test_the_experiment_runs_on_one_thread_however_it_is_called(untrained_library):
    """PyTorch's default threads made the experiment 10x slower through the Python API than
    through the command; the library's entry points set one thread and restore the caller's."""
    threads = []
    register(type("Counter", (_Unnamed,), {
        "name": "thread-counter", "choose": lambda self: threads.append(
            torch.get_num_threads()) or 0}))
    lib, _ = untrained_library
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        run_experiment(lib, ExperimentConfig(runs=1, intervals=(2,), episodes=2,
                                             detectors=("thread-counter",)), progress=False)
        assert threads == [1, 1] and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_a_plugin_detector_plays_in_the_experiment_with_hand_worked_numbers(untrained_library):
    lib, _ = untrained_library
    # Interval 2 over types 0, 1, 0, 1: tau_1 in half of the 8 episodes.
    load_plugins(["tests.plugins.first_type"])
    config = ExperimentConfig(runs=2, intervals=(2,), episodes=8, seed=3,
                              order=("vertical", "horizontal"),
                              detectors=("first-type", "oracle"),
                              plugins=("tests.plugins.first_type",))
    result = run_experiment(lib, config, progress=False)
    assert result.config["plugins"] == ("tests.plugins.first_type",)
    mine = result.results["2"]["first-type"]
    assert mine["detection_accuracy"] == {"mean": 0.5, "std": 0.0}
    assert mine["response_accuracy"]["mean"] == 0.5
    assert result.results["2"]["oracle"]["detection_accuracy"]["mean"] == 1.0


def test_worker_processes_load_the_plugin_and_give_the_results_of_one(untrained_library):
    lib, _ = untrained_library
    load_plugins([EXAMPLE])
    config = ExperimentConfig(runs=1, intervals=(2, 3), episodes=4, seed=2,
                              detectors=("forgetful-omega", "bayes-lab-a"), plugins=(EXAMPLE,))
    one = run_experiment(lib, config, progress=False)
    two = run_experiment(lib, config, progress=False, workers=2)
    assert one.to_json() == two.to_json() and one.runs == two.runs
    assert set(one.results["3"]) == {"forgetful-omega", "bayes-lab-a"}


def test_missing_plugins_are_one_line(tmp_path, capsys):
    for plugin in ("no_such_module_here", str(tmp_path / "missing.py")):
        with pytest.raises(ValueError, match="cannot load plugin") as info:
            load_plugins([plugin])
        assert "\n" not in str(info.value)
        assert bayeslab.main(["evaluate", "--plugin", plugin, "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "cannot load plugin" in err[0]
    assert bayeslab.main(["evaluate", "--detectors", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown detector 'nope'" in capsys.readouterr().err


def test_evaluate_command_plays_a_plugin_in_a_worker(untrained_library, tmp_path, capsys):
    _, path = untrained_library
    argv = ["evaluate", "--plugin", "tests.plugins.first_type", "--detectors", "first-type",
            "--runs", "1", "--intervals", "10", "--workers", "2", "--library", str(path),
            "--out", str(tmp_path)]
    assert bayeslab.main(argv) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    # The paper's order at interval 10 holds tau_1 in 4 of its 10 segments.
    assert results["results"]["10"]["first-type"]["detection_accuracy"]["mean"] == 0.4
    assert results["config"]["plugins"] == ["tests.plugins.first_type"]
