"""The prey's 14-number observation layout (the named slices of `sim.scenario`), checked against
the world it is read from, not against itself."""

from dataclasses import replace

import numpy as np

import sim
from sim.actions import RIGHT
from sim.scenario import (
    OBS_DIM,
    OBSTACLES,
    PREDATORS,
    PREY_POSITION,
    PREY_VELOCITY,
    obstacle_positions,
    predator_positions,
)
from sim.worlds import WorldState


def test_the_named_slices_cover_the_observation_once_in_order():
    slices = [PREY_POSITION, PREY_VELOCITY, PREDATORS, OBSTACLES]
    covered = np.concatenate([np.arange(OBS_DIM)[s] for s in slices])
    assert covered.tolist() == list(range(OBS_DIM))


def test_each_named_slice_reads_its_quantity_from_the_world():
    env = sim.PredatorPreyEnv(opponent="vertical")
    config = env.config
    env.reset(seed=0)
    # Predators 0 and 2 within the prey's sight, predator 1 far out of it.
    agents = np.array([[0.5, -0.25], [1.5, -0.25], [-3.2, 3.3], [0.5, 1.1]])
    obstacles = np.array([[-2.0, -2.5], [2.6, 2.4]])
    noise = np.zeros((config.episode_steps, 3, 2))
    state = WorldState(agents, np.zeros((4, 2)), obstacles, np.zeros(3, dtype=bool), noise,
                       "vertical", 0)
    env.restore(replace(env.snapshot(), world=state))
    obs, _, _, _, info = env.step(RIGHT)  # the prey moves, so its velocity is not zero

    assert obs.shape == (OBS_DIM,) and obs.dtype == np.float32
    positions = env.world.positions()  # (6, 2): prey, predators 0-2, obstacles 0-1
    velocity = env.world.velocities()[0]
    assert velocity[0] > 0.5 and velocity[1] == 0.0
    assert np.array_equal(obs[PREY_POSITION], positions[0].astype(np.float32))
    assert np.array_equal(obs[PREY_VELOCITY], velocity.astype(np.float32))
    assert info["vision"].tolist() == [True, False, True]
    predators = predator_positions(obs)
    assert predators.shape == (3, 2)
    for k in (0, 2):
        assert np.array_equal(predators[k], positions[1 + k].astype(np.float32))
    assert (predators[1] == np.float32(config.mask_value)).all()
    assert np.array_equal(obs[PREDATORS], predators.reshape(-1))
    assert np.array_equal(obstacle_positions(obs), obstacles.astype(np.float32))
    assert np.array_equal(obs[OBSTACLES], positions[4:6].reshape(-1).astype(np.float32))


def test_the_helpers_read_batches_and_tensors_alike():
    import torch

    obs = np.arange(2 * 5 * OBS_DIM, dtype=np.float32).reshape(2, 5, OBS_DIM)
    assert predator_positions(obs).shape == (2, 5, 3, 2)
    assert obstacle_positions(obs).shape == (2, 5, 2, 2)
    assert np.array_equal(predator_positions(obs)[1, 3, 2], obs[1, 3, 8:10])
    assert np.array_equal(obstacle_positions(obs)[0, 4, 1], obs[0, 4, 12:14])
    tensor = torch.from_numpy(obs)
    assert np.array_equal(predator_positions(tensor).numpy(), predator_positions(obs))
    assert np.array_equal(obstacle_positions(tensor).numpy(), obstacle_positions(obs))
