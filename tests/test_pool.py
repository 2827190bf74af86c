"""The pool's parametric scripted teams (`sim.pool`) and its seeded split."""

import numpy as np
import pytest

import sim
from sim import diversity
from sim.actions import DOWN, LEFT
from sim.opponents import OPPONENTS, PredatorView
from sim.plugins import load_plugins
from sim.worlds import check_opponents


@pytest.fixture
def pool(forget_plugins):
    load_plugins(["sim.pool"])
    from sim import pool

    pool.register_families()  # after another test forgot them
    return pool


def test_every_family_member_plays_and_states_its_move_probabilities(pool):
    names = list(pool.FAMILIES)
    assert len(names) == 10 and all(name in OPPONENTS for name in names)
    check_opponents(names, sim.DEFAULT_CONFIG)
    states = diversity.shared_states(names, sim.DEFAULT_CONFIG, episodes=1, seed=2)
    probabilities = diversity.move_distributions(names, states, sim.DEFAULT_CONFIG)
    np.testing.assert_allclose(probabilities.sum(axis=-1), 1.0)
    matrix = diversity.divergence_matrix(probabilities)
    assert (matrix[~np.eye(len(names), dtype=bool)] > 0).all()  # no two teams alike


def test_surround_and_roles_by_hand(pool):
    # The prey at the origin; predator 0 at (0, 3), predator 1 at (3, 0), predator 2 at (-3, 0).
    view = PredatorView(np.array([[[0.0, 0.0], [0.0, 3.0], [3.0, 0.0], [-3.0, 0.0]]]),
                        np.array([[[5.0, 5.0], [-5.0, -5.0]]]))
    config = sim.DEFAULT_CONFIG
    # Predator 0 aims at the point 1 m above the prey: (0, 1) - (0, 3) is straight down.
    assert OPPONENTS["pool-surround-1m"].choose(view, config)[0, 0] == DOWN
    roles = OPPONENTS["pool-roles-vhc"].choose(view, config)[0]
    assert roles[0] == OPPONENTS["vertical"].choose(view, config)[0, 0]
    assert roles[1] == OPPONENTS["horizontal"].choose(view, config)[0, 1] == LEFT
    assert roles[2] == OPPONENTS["clockwise"].choose(view, config)[0, 2]
    noisy = OPPONENTS["pool-vertical-noisy"].move_probabilities(view, config)
    assert noisy.min() == pytest.approx(pool.NOISY / 5)


def test_a_trained_team_states_the_probabilities_it_moves_by(pool):
    assert len(pool.TRAINED) == 4 and len(pool.POOL) == 20 and len(set(pool.POOL)) == 20
    states = diversity.shared_states(["vertical"], sim.DEFAULT_CONFIG, episodes=1, seed=6)
    noise = np.random.default_rng(6).random((len(states.positions), 3, 2))
    for name in pool.TRAINED:
        team = OPPONENTS[name]
        p = team.move_probabilities(states, sim.DEFAULT_CONFIG)
        assert p.shape == (len(states.positions), 3, 5) and (p > 0).all()
        np.testing.assert_allclose(p.sum(axis=-1), 1.0)
        moves = team.act(states, noise, sim.DEFAULT_CONFIG)
        cdf = np.cumsum(p, axis=-1)  # each move lies where its uniform falls in the CDF
        below = np.take_along_axis(cdf, moves[..., None], -1)[..., 0]
        assert (noise[..., 0] * cdf[..., -1] < below).all()
        # a world's probabilities are its own, whatever the batch
        one = team.move_probabilities(states[np.arange(3, 4)], sim.DEFAULT_CONFIG)
        assert one.tobytes() == p[3:4].tobytes()


def test_the_split_is_seeded_and_cuts_the_pool_in_halves(pool):
    seen, unseen = pool.split(pool.POOL, seed=0)
    assert sorted(seen + unseen) == sorted(pool.POOL) and len(seen) == len(unseen)
    assert pool.split(pool.POOL, seed=0) == (seen, unseen)
    assert pool.split(pool.POOL, seed=1) != (seen, unseen)
    assert [n for n in pool.POOL if n in seen] == seen  # each half in the pool's order
