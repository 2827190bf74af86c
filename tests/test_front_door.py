"""`import bayeslab`: the public API in one namespace, and configs without side effects."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

import bayeslab
from detection.detectors import DETECTORS


def test_every_public_name_resolves_to_its_definition():
    assert sorted(bayeslab.__all__) == sorted([*bayeslab._WHERE, "load_library", "main"])
    for name, module in bayeslab._WHERE.items():
        assert getattr(bayeslab, name) is getattr(sys.modules[module], name), name
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        _ = bayeslab.nope


def test_importing_the_front_door_imports_no_heavy_module():
    code = "import sys, bayeslab; print(sorted(m for m in ('torch', 'rerun', 'detection') " \
           "if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "[]"


def test_the_main_job_in_python(untrained_library):
    _, path = untrained_library
    library = bayeslab.load_library(path)
    config = bayeslab.ExperimentConfig(runs=1, intervals=(2,), episodes=2,
                                       detectors=("oracle", "bayes-lab"))
    results = bayeslab.run_experiment(library, config, progress=False)
    assert isinstance(results, bayeslab.ExperimentResults)
    assert results.blocks == ["2"] and results.detectors == ["oracle", "bayes-lab"]
    assert set(results.results["2"]) == set(results.steps["2"]) == {"oracle", "bayes-lab"}
    assert len(results.runs["2"]["oracle"]["accumulated_reward"]) == 1
    text = results.to_json()
    assert list(json.loads(text)) == ["config", "opponents", "results", "steps"]
    back = bayeslab.ExperimentResults.from_json(text)
    assert back.to_json() == text and back.runs == {}
    assert bayeslab.load_library().names == ["vertical", "horizontal", "clockwise",
                                             "counterclockwise"]


@pytest.mark.usefixtures("forget_plugins")
def test_a_config_imports_nothing_and_its_default_is_read_when_it_is_made():
    assert "tests.plugins.first_type" not in sys.modules
    config = bayeslab.ExperimentConfig(plugins=("tests.plugins.first_type",),
                                       detectors=("oracle",))
    assert config.plugins and "tests.plugins.first_type" not in sys.modules
    body = {"name": "late-arrival", "reset": lambda self: None, "choose": lambda self: 0,
            "update": lambda self, signals: None, "belief": lambda self: None}
    bayeslab.register(type("Late", (bayeslab.Detector,), body))
    assert "late-arrival" in bayeslab.ExperimentConfig().detectors
    assert tuple(DETECTORS) == bayeslab.ExperimentConfig().detectors
