"""Bayes-Lab: detect which policy switching predators play from the prey's own senses, and
reuse the response to it.

The public API, one import away::

    import bayeslab

    library = bayeslab.load_library()  # the shipped trained library
    config = bayeslab.ExperimentConfig(runs=1, intervals=(10,), episodes=10)
    results = bayeslab.run_experiment(library, config, progress=False)

Names are imported on first use, so `import bayeslab` (and the `bayeslab` command's
`--help`) stays quick.
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING, Any

_WHERE = {
    # the world
    "ENV_ID": "sim", "PredatorPreyEnv": "sim", "WorldConfig": "sim", "DEFAULT_CONFIG": "sim",
    "parallel_env": "sim.multiagent", "Opponent": "sim.opponents",
    "register_opponent": "sim.opponents", "register_team": "sim.opponents",
    "opponent_names": "sim.opponents", "load_plugins": "sim.plugins",
    # the offline stage
    "DEFAULT_LIBRARY": "learning.library", "Library": "learning.library",
    "TrainConfig": "learning.config", "train": "learning.train",
    "train_library": "learning.train", "OfflineConfig": "detection.offline",
    "fit_offline": "detection.offline",
    # the online experiment and its detectors
    "ExperimentConfig": "detection.experiment", "run_experiment": "detection.experiment",
    "ExperimentResults": "detection.results",
    "Detector": "detection.detectors", "StepDetector": "detection.detectors",
    "EpisodeSignals": "detection.signals", "StepSignals": "detection.signals",
    "MoveEvidence": "detection.signals", "SIGNALS": "detection.signals",
    "register": "detection.detectors", "DETECTORS": "detection.detectors",
}
"""Each public name and the module that defines it."""

__all__ = [
    "DEFAULT_CONFIG",
    "DEFAULT_LIBRARY",
    "DETECTORS",
    "ENV_ID",
    "SIGNALS",
    "Detector",
    "EpisodeSignals",
    "ExperimentConfig",
    "ExperimentResults",
    "Library",
    "MoveEvidence",
    "OfflineConfig",
    "Opponent",
    "PredatorPreyEnv",
    "StepDetector",
    "StepSignals",
    "TrainConfig",
    "WorldConfig",
    "fit_offline",
    "load_library",
    "load_plugins",
    "main",
    "opponent_names",
    "parallel_env",
    "register",
    "register_opponent",
    "register_team",
    "run_experiment",
    "train",
    "train_library",
]
"""The public API (checked against `_WHERE` by the tests)."""


def load_library(path: str | Path | None = None) -> Any:
    """The policy library at `path`, or the shipped one (`DEFAULT_LIBRARY`) without one; its
    networks in eval mode (`learning.library.load_library`)."""
    from learning.library import DEFAULT_LIBRARY
    from learning.library import load_library as load

    return load(DEFAULT_LIBRARY if path is None else path)


def main(argv: list[str] | None = None) -> int:
    """The `bayeslab` command (`bayeslab.cli.main`): its exit status."""
    from bayeslab.cli import main as command

    return command(argv)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'bayeslab' has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return __all__


if TYPE_CHECKING:
    from detection.detectors import DETECTORS, Detector, StepDetector, register
    from detection.experiment import ExperimentConfig, run_experiment
    from detection.offline import OfflineConfig, fit_offline
    from detection.results import ExperimentResults
    from detection.signals import SIGNALS, EpisodeSignals, MoveEvidence, StepSignals
    from learning.config import TrainConfig
    from learning.library import DEFAULT_LIBRARY, Library
    from learning.train import train, train_library
    from sim import DEFAULT_CONFIG, ENV_ID, PredatorPreyEnv, WorldConfig
    from sim.multiagent import parallel_env
    from sim.opponents import Opponent, opponent_names, register_opponent, register_team
    from sim.plugins import load_plugins
