"""Physics fidelity: contacts, penetration, rewards, the observation mask, the planning world,
and the C loops against the Python ones."""


import numpy as np
import pytest

import sim
import sim.physics
from sim import scenario
from sim.actions import DIRECTIONS
from sim.opponents import OPPONENT_NAMES, opponent_names, register_team
from sim.physics import PhysicsWorld, PlanningWorld, plan_steps
from sim.scenario import (
    OBSTACLES,
    PREY_POSITION,
    REWARD_TABLE,
    predator_positions,
    rewards,
)
from sim.vector import VectorPredatorPrey
from sim.worlds import WorldBatch
from tests.conftest import rollout
from tests.worlds import env_in_contact


def _random_vector_steps(rng, n_worlds=64, episodes=1):
    """Yield (batch, step result) over random-prey episodes of every opponent."""
    vec = VectorPredatorPrey(n_worlds, opponent=[OPPONENT_NAMES[i % 4] for i in range(n_worlds)])
    for episode in range(episodes):
        vec.reset(seed=1000 * episode)
        for _ in range(vec.config.episode_steps):
            _, _, _, _, info = vec.step(rng.integers(5, size=n_worlds))
            yield vec, info


MAX_PENETRATION = 0.15
"""Largest overlap of two bodies, as a fraction of the agent radius, ever allowed (8 substeps)."""


def test_a_planning_world_steps_as_a_world_built_afresh_whatever_came_before():
    """`PlanningWorld.step_from` gives the bits of a new `PhysicsWorld` at the same positions,
    at rest, stepped once, in crowded placements full of contacts, asked in any order."""
    config = sim.DEFAULT_CONFIG
    rng = np.random.default_rng(3)
    obstacles = np.array([[1.0, 0.5], [-1.5, -1.0]])
    velocities = DIRECTIONS * config.predator_speed
    cases = []
    for _ in range(300):
        centre = rng.uniform(-3.3, 3.3, 2)
        positions = np.clip(centre + rng.normal(0.0, 0.35, (4, 2)), -3.69, 3.69)
        targets = [rng.uniform(-1.2, 1.2, 2).tolist(),
                   *velocities[rng.integers(5, size=3)].tolist()]
        cases.append((positions, targets))
    fresh = [PhysicsWorld(config, p, np.zeros((4, 2)), obstacles, np.zeros(3, dtype=bool))
             .step(t)[1][:8] for p, t in cases]
    world = PlanningWorld(config, obstacles)
    forward = [world.step_from(p.reshape(-1).tolist(), t) for p, t in cases]
    backward = [world.step_from(p.reshape(-1).tolist(), t) for p, t in cases[::-1]][::-1]
    assert forward == fresh
    assert backward == fresh
    positions = np.array([p.reshape(-1) for p, _ in cases])
    targets = np.array([t for _, t in cases])
    together = plan_steps([world] * len(cases), positions, targets)  # one C loop, where built
    assert together.tolist() == fresh
    # the C loop's space, emptied after each row, carries nothing from call to call or from
    # another layout's rows
    other = PlanningWorld(config, np.array([[-0.5, 2.0], [2.5, -2.0]]))
    mixed = plan_steps([world, other] * len(cases), np.repeat(positions[::-1], 2, axis=0),
                       np.repeat(targets[::-1], 2, axis=0))
    assert mixed[::2].tolist() == fresh[::-1]
    assert mixed[1::2].tolist() == [other.step_from(p.reshape(-1).tolist(), t)
                                    for p, t in cases[::-1]]
    moved_apart = sum(not np.allclose(np.array(f).reshape(4, 2), p + 0.1 * np.array(t))
                      for f, (p, t) in zip(fresh, cases, strict=True))
    assert moved_apart > 100  # most of these steps have contacts
    with pytest.raises(ValueError):  # three targets for four bodies: nothing is left behind
        world.step_from(cases[0][0].reshape(-1).tolist(), cases[0][1][:3])
    assert world.step_from(cases[0][0].reshape(-1).tolist(), cases[0][1]) == fresh[0]


def test_penetration_bounds_and_speed_over_thousands_of_steps(rng):
    config = sim.DEFAULT_CONFIG
    radii = np.array([config.agent_radius] * 4 + [config.obstacle_radius] * 2)
    worst_overlap, worst_speed, steps = 0.0, 0.0, 0
    for vec, _ in _random_vector_steps(rng, episodes=2):
        for world in vec.batch.worlds:
            p, v = world.positions(), world.velocities()
            d = np.linalg.norm(p[:, None] - p[None], axis=2)
            overlap = radii[:, None] + radii[None] - d
            np.fill_diagonal(overlap, -np.inf)
            overlap[4:, 4:] = -np.inf  # two static obstacles may not be placed touching anyway
            worst_overlap = max(worst_overlap, overlap.max())
            # Inside the arena: the agents' edges never cross a wall's inner face by more than
            # the same tolerance.
            assert (np.abs(p[:4]) + config.agent_radius <= config.half_size
                    + MAX_PENETRATION * config.agent_radius).all()
            worst_speed = max(worst_speed, np.linalg.norm(v, axis=1).max())
            steps += 1
    assert steps >= 10_000
    assert worst_overlap < MAX_PENETRATION * config.agent_radius, worst_overlap
    assert worst_speed <= config.max_speed + 1e-12


def test_collisions_agree_with_geometric_contact(rng):
    config = sim.DEFAULT_CONFIG
    touch = 2 * config.agent_radius
    counted = 0
    for vec, info in _random_vector_steps(rng):
        offsets = vec.batch.agent_positions[:, 1:] - vec.batch.agent_positions[:, :1]
        d = np.linalg.norm(offsets, axis=2)
        overlapping = d < touch - 1e-9
        assert (info["collisions"] | ~overlapping).all(), "an overlap was not counted"
        # A counted contact happened during this step: the bodies cannot be far apart now.
        assert (d[info["collisions"]] < touch + 2 * config.max_speed * config.dt).all()
        counted += info["collisions"].sum()
    assert counted > 100


def test_reward_table():
    collisions = np.array([[0, 0, 0], [0, 1, 0], [1, 0, 1], [1, 1, 1]], dtype=bool)
    assert rewards(collisions).tolist() == [0.1, -1.0, -5.0, -10.0]
    assert REWARD_TABLE.tolist() == [0.1, -1.0, -5.0, -10.0]


def test_rewards_in_rollouts_follow_the_collisions(rng):
    env = env_in_contact()
    for _, reward, _, info in rollout(env, rng.integers(5, size=100 - env.elapsed_steps)):
        assert reward == REWARD_TABLE[info["collisions"].sum()]


def test_observation_masks_unseen_predators():
    env = sim.PredatorPreyEnv()
    config = env.config
    seen_and_masked = [0, 0]
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        p = env.world.positions()
        assert np.array_equal(obs[PREY_POSITION], p[0].astype(np.float32))
        assert np.array_equal(obs[OBSTACLES], p[4:6].reshape(-1).astype(np.float32))
        for k in range(3):
            near = np.linalg.norm(p[1 + k] - p[0]) <= config.vision_radius
            assert info["vision"][k] == near
            expected = p[1 + k] if near else [config.mask_value] * 2
            assert np.array_equal(predator_positions(obs)[k], np.float32(expected))
            seen_and_masked[0 if near else 1] += 1
    assert min(seen_and_masked) > 0


@pytest.mark.skipif(sim.physics._chipmunk_loops is None,
                    reason="sim._chipmunk_loops was not built (no C compiler at install)")
def test_the_c_loops_step_with_the_bits_of_the_python_loops(rng, monkeypatch):
    """`step_worlds` and `plan_steps` in C and in Python: the same bits, contacts and all; a
    world stepped in C keeps the history of one stepped in Python, and forks mid-episode."""
    opponents = [OPPONENT_NAMES[i % 4] for i in range(64)]
    actions = rng.integers(5, size=(100, 64))
    world = PlanningWorld(sim.DEFAULT_CONFIG, np.array([[1.0, 0.5], [-1.5, -1.0]]))
    positions = np.clip(rng.normal(0.0, 0.4, (200, 8)) + rng.uniform(-3, 3, (200, 1)),
                        -3.69, 3.69)
    targets = (DIRECTIONS * sim.DEFAULT_CONFIG.predator_speed)[rng.integers(5, size=(200, 4))]

    def play(vec):
        vec.reset(seed=7)
        return [vec.step(a) for a in actions[:50]]

    vec_c = VectorPredatorPrey(64, opponent=opponents)
    in_c = play(vec_c)
    with monkeypatch.context() as patch:
        patch.setattr(sim.physics, "_chipmunk_loops", None)
        vec_py = VectorPredatorPrey(64, opponent=opponents)
        in_python = play(vec_py)
        planned_python = plan_steps([world] * 200, positions, targets)
        history_python = [w.history().targets for w in vec_py.batch.worlds]
    assert plan_steps([world] * 200, positions, targets).tobytes() == planned_python.tobytes()
    contacts = 0
    for (o, r, _, _, info), (o_py, r_py, _, _, info_py) in zip(in_c, in_python, strict=True):
        assert o.tobytes() == o_py.tobytes() and r.tobytes() == r_py.tobytes()
        assert np.array_equal(info["collisions"], info_py["collisions"])
        contacts += int(info["collisions"].sum())
    assert contacts > 20
    for w, history in zip(vec_c.batch.worlds, history_python, strict=True):
        assert w.history().targets.tobytes() == history.tobytes()
    forked = vec_c.fork([3, 9])  # replayed in Python, then stepped in C beside its world
    for a in actions[50:]:
        assert forked.step(a[[3, 9]])[0].tobytes() == vec_c.step(a)[0][[3, 9]].tobytes()


def _states_with_ties(rng, n: int) -> np.ndarray:
    """(n, 4, 2) positions: anywhere, on a 0.25 m grid (predators exactly on the vision radius:
    1.5^2 + 2^2 = 2.5^2), or halfway between two float32 numbers (rounding ties)."""
    anywhere = rng.uniform(-3.8, 3.8, (n, 4, 2))
    grid = rng.integers(-15, 16, size=(n, 4, 2)) / 4
    below = anywhere.astype(np.float32)
    halfway = (below.astype(np.float64) + np.nextafter(below, np.float32(np.inf))) / 2
    kind = rng.integers(3, size=(n, 1, 1))
    return np.choose(kind, [anywhere, grid, halfway])


def test_the_rules_of_one_world_in_floats_are_the_batch_rules_bit_for_bit(rng):
    """The single env's rules in Python floats (`scenario.*_one`) against the NumPy batch."""
    config = sim.DEFAULT_CONFIG
    n = 3000
    agents = _states_with_ties(rng, n)
    velocity = _states_with_ties(rng, n)[:, 0] / 4  # a power of two keeps the ties
    obstacles = _states_with_ties(rng, n)[:, :2]
    seen = scenario.vision(agents, config)
    obs = scenario.observe(agents, velocity, obstacles, seen, config)
    prey_actions, predator_actions = rng.integers(5, size=n), rng.integers(5, size=(n, 3))
    targets = scenario.target_velocities(prey_actions, predator_actions, config)
    collisions = rng.random((n, 3)) < 0.5
    assert seen.any() and not seen.all()
    for i in range(n):
        flat = agents[i].ravel().tolist()
        seen_i = scenario.vision_one(flat, config)
        assert seen_i == seen[i].tolist()
        alone = scenario.observe_one(flat + velocity[i].tolist(), obstacles[i].ravel().tolist(),
                                     seen_i, config)
        assert alone.dtype == np.float32 and alone.tobytes() == obs[i].tobytes()
        targets_i = scenario.target_velocities_one(int(prey_actions[i]),
                                                   predator_actions[i].tolist(), config)
        assert np.array(targets_i).tobytes() == targets[i].tobytes()
        reward = scenario.reward_one(collisions[i].tolist())
        assert reward == rewards(collisions[i : i + 1])[0] and type(reward) is float


def test_a_world_stepped_alone_is_a_batch_of_one_bit_for_bit(rng, forget_plugins):
    """`WorldBatch.step_one` (the single env's step) gives the bits of `step` on a batch of one,
    for every opponent (a plugin's too, played as a batch) and for given predator actions; and
    `predator_observations_one` (the ParallelEnv's) those of `predator_observations`."""
    register_team("sidestep", lambda observations: (observations[..., 0] > 0).astype(np.int64))
    config = sim.DEFAULT_CONFIG
    for k, name in enumerate(opponent_names()):
        alone, batch = WorldBatch(config, 1), WorldBatch(config, 1)
        for episode in range(2):
            alone.reset_world(0, np.random.default_rng(episode), k)
            batch.reset_world(0, np.random.default_rng(episode), k)
            for t in range(config.episode_steps):
                prey = int(rng.integers(5))
                given = rng.integers(5, size=3).tolist() if t % 3 == 0 else None
                one = alone.step_one(prey, given)
                wide = batch.step(np.array([prey]), None if given is None else np.array([given]))
                assert one.obs.tobytes() == wide.obs[0].tobytes(), name
                assert one.reward == float(wide.rewards[0]) and type(one.reward) is float
                assert one.truncated == wide.truncated
                for field in ("predator_actions", "collisions", "vision"):
                    mine, theirs = getattr(one, field), getattr(wide, field)[0]
                    assert mine.dtype == theirs.dtype and mine.tobytes() == theirs.tobytes()
                watched = alone.predator_observations_one()
                assert watched.dtype == np.float32 and watched.shape == (3, 14)
                assert watched.tobytes() == batch.predator_observations()[0].tobytes()
            assert alone.agent_positions.tobytes() == batch.agent_positions.tobytes()
            assert alone.prey_velocity.tobytes() == batch.prey_velocity.tobytes()
