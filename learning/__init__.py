"""Offline stage of Bayes-Lab: response policies pi_i (A2C) and opponent models x_i (VAE).

* `train(TrainConfig(opponent=...))` trains one pair against one predator policy tau_i;
  `train_library(config)` trains one pair per policy and returns a `Library`.
* `Library.save(path)` / `load_library(path)` store it as a folder (manifest.json + safetensors).
* `library[name].agent()` plays a pair online (`Agent.act`) and reconstructs the predators'
  actions and observations from a prey episode (`Agent.reconstruct`).
"""

from learning.agent import Agent, Reconstruction
from learning.config import TrainConfig
from learning.evaluate import episode_returns, random_prey
from learning.library import FORMAT_VERSION, Library, TrainedPair, load_library, save_library
from learning.networks import ActorCritic, ModelConfig, OpponentModel, build_models
from learning.train import Observer, Trainer, train, train_library

__all__ = [
    "FORMAT_VERSION",
    "ActorCritic",
    "Agent",
    "Library",
    "ModelConfig",
    "Observer",
    "OpponentModel",
    "Reconstruction",
    "TrainConfig",
    "TrainedPair",
    "Trainer",
    "build_models",
    "episode_returns",
    "load_library",
    "random_prey",
    "save_library",
    "train",
    "train_library",
]
