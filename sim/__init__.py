"""The physical predator-prey world of Bayes-Lab; importing it registers the Gymnasium env."""

from gymnasium.envs.registration import register, registry

from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.env import PredatorPreyEnv, Snapshot
from sim.opponents import OPPONENT_NAMES, OPPONENTS

ENV_ID = "BayesLab/PredatorPrey-v1"

if ENV_ID not in registry:
    # `gym.make_vec(ENV_ID, num_envs=N)` builds the native batch, not N envs in a SyncVectorEnv.
    # No `max_episode_steps`: the env truncates itself at its config's `episode_steps`, so
    # `gym.make(ENV_ID, config=...)` and `gym.make_vec` follow the config, with no TimeLimit.
    register(id=ENV_ID, entry_point="sim.env:PredatorPreyEnv",
             vector_entry_point="sim.vector:VectorPredatorPrey")

__all__ = ["DEFAULT_CONFIG", "ENV_ID", "OPPONENTS", "OPPONENT_NAMES", "PredatorPreyEnv",
           "Snapshot", "WorldConfig"]
