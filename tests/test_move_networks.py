"""The synced planning world's move models P_tau(a | o): what they learn, from what, and that
they save and load to the same numbers."""

from dataclasses import replace

import numpy as np

from detection.move_networks import MoveModels, fit_move_models, offsets
from detection.signal_models import OfflineModels
from sim.actions import DOWN, LEFT, RIGHT, UP
from sim.scenario import OBS_DIM, PREDATORS, PREY_POSITION
from tests.test_detectors import models  # noqa: F401  (the fixture)


def _episodes(rng, steps=60, worlds=8):
    """(T, N, 14) observations with the prey and three predators anywhere in the arena, and the
    moves of two hand-made types: tau_0 goes right or left towards the prey, tau_1 up or
    down."""
    obs = np.zeros((steps, worlds, OBS_DIM), dtype=np.float32)
    obs[..., PREY_POSITION] = rng.uniform(-4, 4, size=(steps, worlds, 2))
    obs[..., PREDATORS] = rng.uniform(-4, 4, size=(steps, worlds, 6))
    d = offsets(obs)
    moves = [np.where(d[..., 0] > 0, RIGHT, LEFT), np.where(d[..., 1] > 0, UP, DOWN)]
    return obs, moves


def test_offsets_are_the_prey_minus_each_predator():
    obs = np.zeros(14)
    obs[0:2] = [1.0, 2.0]
    obs[4:10] = [0.0, 0.0, 3.0, 2.0, 1.0, -1.0]
    assert offsets(obs).tolist() == [[1.0, 2.0], [-2.0, 0.0], [0.0, 3.0]]


def test_move_models_learn_each_type_from_the_seen_moves_only():
    rng = np.random.default_rng(0)
    obs, moves = _episodes(rng)
    seen = rng.random((*obs.shape[:2], 3)) < 0.5
    fitted, losses = fit_move_models([obs, obs], [seen, seen], moves, 4.0, seed=0)
    assert max(losses) < 0.3
    # The moves of predators that were not seen do not count: garbage there changes nothing.
    garbage = [np.where(seen, m, rng.integers(5, size=m.shape)) for m in moves]
    again, _ = fit_move_models([obs, obs], [seen, seen], garbage, 4.0, seed=0)
    test, truth = _episodes(np.random.default_rng(1), steps=20)
    p = fitted.move_probabilities(test)  # (2, T, N, 3, 5)
    assert p.shape == (2, 20, 8, 3, 5)
    assert np.allclose(p.sum(axis=-1), 1.0)
    assert again.move_probabilities(test).tobytes() == p.tobytes()
    for tau in range(2):
        chosen = np.take_along_axis(p[tau], truth[tau][..., None], axis=-1)[..., 0]
        assert np.median(chosen) > 0.9
    # Each type's model explains its own moves better than the other's.
    own = np.log(np.take_along_axis(p[0], truth[0][..., None], axis=-1)).sum()
    other = np.log(np.take_along_axis(p[1], truth[0][..., None], axis=-1)).sum()
    assert own > other + 100


def test_move_models_save_and_load_to_the_same_numbers(models):  # noqa: F811
    move_models = MoveModels(4, 10.0, seed=3)
    obs = _episodes(np.random.default_rng(2), steps=5)[0]
    loaded = MoveModels.from_dict(move_models.to_dict())
    assert loaded.move_probabilities(obs).tobytes() == move_models.move_probabilities(obs).tobytes()
    offline = OfflineModels.from_dict(replace(models, move_models=move_models).to_dict())
    assert offline.move_models.move_probabilities(obs).tobytes() \
        == move_models.move_probabilities(obs).tobytes()
    assert OfflineModels.from_dict(models.to_dict()).move_models is None  # an older library
