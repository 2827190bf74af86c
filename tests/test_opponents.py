"""Each scripted predator policy does what its name says; policies of your own register."""

import numpy as np
import pytest

import sim
from sim.actions import DOWN, LEFT, RIGHT, STANDBY, UP
from sim.opponents import OPPONENTS, PredatorView, one_world_actions, predator_actions

CONFIG = sim.DEFAULT_CONFIG
QUIET = np.full((1, 3, 2), 0.999)  # noise that never triggers a random action


def from_offsets(offsets) -> PredatorView:
    """A view with the prey at the origin and the predators at -offsets (the paper's four read
    the offsets only), the obstacles far away."""
    offsets = np.asarray(offsets, dtype=np.float64)
    prey = np.zeros((*offsets.shape[:-2], 1, 2))
    return PredatorView(np.concatenate([prey, -offsets], axis=-2),
                        np.full((*offsets.shape[:-2], 2, 2), 1e3))


def policy(name: str):
    """The paper's policy `name` as a function of offsets (all it reads) and noise."""
    return lambda offsets, noise, config: OPPONENTS[name].act(
        from_offsets(offsets), noise, config)


def act(name: str, offsets) -> list[int]:
    return policy(name)(np.array(offsets, dtype=float)[None], QUIET, CONFIG)[0].tolist()


def test_vertical_closes_vertical_distance_first():
    # Offsets are prey minus predator: prey above-right, below-left, then vertically aligned.
    assert act("vertical", [[2.0, 1.0], [-2.0, -1.0], [2.0, 0.1]]) == [UP, DOWN, RIGHT]
    assert act("vertical", [[-2.0, 0.1], [0.1, 2.0], [0.0, -0.5]]) == [LEFT, UP, DOWN]


def test_horizontal_closes_horizontal_distance_first():
    assert act("horizontal", [[2.0, 1.0], [-2.0, -1.0], [0.1, 2.0]]) == [RIGHT, LEFT, UP]
    assert act("horizontal", [[0.1, -2.0], [2.0, 0.1], [-0.5, 0.0]]) == [DOWN, RIGHT, LEFT]


def test_circling_policies_cycle_in_their_orders():
    # A predator north-east, south-east, south-west and north-west of the prey (offsets point
    # from it to the prey). The heading is the line to the prey turned by the circling angle,
    # so for any angle in (0, 90) degrees the diagonal's move is the axis on the turned side.
    around = [[-1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [1.0, -1.0]]
    cw = policy("clockwise")(np.array(around)[None], np.full((1, 4, 2), 0.999), CONFIG)
    ccw = policy("counterclockwise")(np.array(around)[None], np.full((1, 4, 2), 0.999), CONFIG)
    # Clockwise: north-east -> down, south-east -> left, south-west -> up, north-west -> right.
    assert cw[0].tolist() == [DOWN, LEFT, UP, RIGHT]
    # Counterclockwise: north-east -> left, south-east -> up, south-west -> right, north-west
    # -> down.
    assert ccw[0].tolist() == [LEFT, UP, RIGHT, DOWN]


def _orbit_and_randomness(name: str, episodes: int = 8) -> tuple[float, float]:
    """Mean angular momentum of predators about a standing prey, and the fraction of their
    actions that differ from the noiseless policy."""
    env = sim.PredatorPreyEnv(opponent=name)
    spin, random_moves, moves = [], 0, 0
    for seed in range(episodes):
        env.reset(seed=seed)
        for _ in range(30):
            p = env.world.positions()
            offsets = p[:1] - p[1:4]
            _, _, _, _, info = env.step(4)
            quiet = policy(name)(offsets[None], np.full((1, 3, 2), 0.999), CONFIG)[0]
            random_moves += int((quiet != info["predator_actions"]).sum())
            moves += 3
            r = env.world.positions()[1:4] - env.world.positions()[0]
            v = env.world.velocities()[1:4]
            spin.extend((r[:, 0] * v[:, 1] - r[:, 1] * v[:, 0]).tolist())
    return float(np.mean(spin)), random_moves / moves


def test_clockwise_orbits_clockwise_and_counterclockwise_the_other_way():
    spin_cw, _ = _orbit_and_randomness("clockwise")
    spin_ccw, _ = _orbit_and_randomness("counterclockwise")
    assert spin_cw < -0.05 < 0.05 < spin_ccw


def test_circling_policies_are_more_random_than_greedy_ones():
    rates = {name: _orbit_and_randomness(name, episodes=4)[1] for name in OPPONENTS}
    assert min(rates["clockwise"], rates["counterclockwise"]) > 2 * max(
        rates["vertical"], rates["horizontal"])


@pytest.mark.parametrize("name", ["vertical", "horizontal"])
def test_greedy_pursuit_closes_its_priority_axis_first(name):
    env = sim.PredatorPreyEnv(opponent=name)
    axis = 1 if name == "vertical" else 0
    closed_first = 0
    for seed in range(6):
        env.reset(seed=seed)
        start = np.abs(env.world.positions()[1:4] - env.world.positions()[0])
        for _ in range(8):
            env.step(4)
        now = np.abs(env.world.positions()[1:4] - env.world.positions()[0])
        # The priority axis shrinks; the other barely moves while it is still open.
        still_open = start[:, axis] > CONFIG.align_threshold + 8 * CONFIG.dt * CONFIG.predator_speed
        closed_first += int((now[still_open, axis] < start[still_open, axis]).sum())
        drift = np.abs(now[still_open, 1 - axis] - start[still_open, 1 - axis])
        assert (drift < 0.5).all()
    assert closed_first > 0


def test_mixed_opponents_in_one_batch_match_separate_batches(rng):
    offsets = rng.normal(size=(8, 3, 2))
    noise = rng.random((8, 3, 2))
    opponent = np.array([0, 1, 2, 3, 3, 2, 1, 0])
    view = from_offsets(offsets)
    mixed = predator_actions(opponent, view, noise, CONFIG)
    for i in range(8):
        alone = predator_actions(opponent[i : i + 1], view[i : i + 1], noise[i : i + 1], CONFIG)
        assert np.array_equal(mixed[i], alone[0])


def test_random_move_probability_is_the_one_each_policy_uses():
    """Just below the stated probability a predator moves at random, just above it follows
    its policy (the ideal observer's move model reads this number)."""
    config = CONFIG
    offsets = np.array([[[0.0, 2.0]]])  # the prey straight above: every policy moves up or
    for name in OPPONENTS:  # turns from up; the random draw picks standby
        p = OPPONENTS[name].random_move_probability(config)
        chosen = policy(name)(offsets, np.array([[[p + 1e-9, 0.99]]]), config)[0, 0]
        random = policy(name)(offsets, np.array([[[p - 1e-9, 0.99]]]), config)[0, 0]
        assert random == STANDBY != chosen, name


def _states_with_ties(rng, n: int) -> tuple[PredatorView, np.ndarray]:
    """n worlds whose positions lie on a 0.1 m grid (so offsets hit the align threshold and
    |dx| == |dy| exactly) or anywhere, and noise at, around and away from each policy's eps."""
    grid = rng.integers(-38, 39, size=(n, 4, 2)) / 10
    positions = np.where(rng.random((n, 1, 1)) < 0.5, grid, rng.uniform(-3.8, 3.8, (n, 4, 2)))
    noise = rng.random((n, 3, 2))
    edges = [CONFIG.greedy_noise, CONFIG.circling_noise, np.nextafter(CONFIG.circling_noise, 0),
             np.nextafter(1.0, 0)]
    at_edge = rng.random((n, 3, 2)) < 0.2
    noise[at_edge] = rng.choice(edges, size=at_edge.sum())
    return PredatorView(positions, np.full((n, 2, 2), 1e3)), noise


def test_one_world_actions_are_the_batch_actions_bit_for_bit(rng):
    """The paper's four play one world in Python floats (`one_world_actions`): exactly the moves
    of the NumPy batch, ties included."""
    view, noise = _states_with_ties(rng, 4000)
    for k, name in enumerate(OPPONENTS):
        batch = predator_actions(k, view, noise, CONFIG).tolist()
        alone = [one_world_actions(k, view[i : i + 1], noise[i : i + 1], CONFIG)
                 for i in range(len(noise))]
        assert alone == batch, name
