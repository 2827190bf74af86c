"""Physics-fidelity and API tests of the predator-prey world."""

import copy
import pickle
import sys
import types
import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import rerun as rr
from gymnasium.utils.env_checker import check_env
from rerun.chunk import RrdReader

import sim
import sim.physics
from sim import rendering, scenario
from sim.actions import DIRECTIONS
from sim.opponents import OPPONENT_NAMES, opponent_names, register_team
from sim.physics import PhysicsWorld, PlanningWorld, plan_steps
from sim.scenario import (
    OBSTACLES,
    PREY_POSITION,
    REWARD_TABLE,
    predator_positions,
    rewards,
    sample_layout,
)
from sim.vector import VectorPredatorPrey
from sim.worlds import WorldBatch
from tests.conftest import assert_same_rollouts, rollout
from viz.replay import read_component, read_static


def test_check_env_passes_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Made through its spec, so that the checker renders every declared render mode.
        check_env(gym.make(sim.ENV_ID).unwrapped)


def test_make_registers_env_and_opponent_changes_between_episodes():
    env = gym.make(sim.ENV_ID, opponent="vertical")
    _, info = env.reset(seed=0)
    assert info["opponent"] == "vertical"
    _, info = env.reset(options={"opponent": "clockwise"})
    assert info["opponent"] == "clockwise" and env.unwrapped.opponent == "clockwise"
    _, _, _, _, info = env.step(0)
    assert set(info) == {"predator_actions", "collisions", "vision"}
    assert info["predator_actions"].shape == (3,) and info["collisions"].dtype == bool
    world = env.unwrapped.world
    assert world.positions().shape == (6, 2) and world.positions().dtype == np.float64
    assert world.velocities().shape == (6, 2) and world.velocities().dtype == np.float64
    assert world.radii().shape == (6,)


def test_unknown_opponent_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown opponent policy 'diagonal'"):
        sim.PredatorPreyEnv(opponent="diagonal")
    env = sim.PredatorPreyEnv()
    with pytest.raises(ValueError, match="known: vertical"):
        env.reset(seed=0, options={"opponent": "diagonal"})


@pytest.mark.parametrize(("action", "match"), [
    (5, "0..4"), (-1, "0..4"), (1.5, "integers"), (True, "integers"), ([1, 2], "shape"),
])
def test_an_invalid_action_is_a_clear_error_and_changes_nothing(action, match):
    env, fresh = sim.PredatorPreyEnv(), sim.PredatorPreyEnv()
    env.reset(seed=0)
    fresh.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    assert env.snapshot().step == 0
    assert np.array_equal(env.step(np.int64(4))[0], fresh.step(4)[0])


def test_vector_step_checks_actions():
    envs = VectorPredatorPrey(2, opponent="vertical")
    envs.reset(seed=[1, 2])
    for actions, match in (([0, 1, 2], "shape"), ([0, 9], "0..4"), ([0.0, 1.0], "integers")):
        with pytest.raises(ValueError, match=match):
            envs.step(np.array(actions))
    with pytest.raises(ValueError, match="shape"):
        envs.step_joint(np.array([0, 1]), np.zeros((2, 2), dtype=np.int64))
    assert envs.batch.t == 0


def test_episode_truncates_after_100_steps(rng):
    env = sim.PredatorPreyEnv()
    env.reset(seed=3)
    steps = rollout(env, rng.integers(5, size=100))
    assert [s[2] for s in steps] == [False] * 99 + [True]


@pytest.mark.parametrize("opponent", OPPONENT_NAMES)
def test_seeded_reset_and_rollout_are_deterministic(opponent, rng):
    actions = rng.integers(5, size=100)
    runs = []
    for _ in range(2):
        env = sim.PredatorPreyEnv(opponent=opponent)
        obs, _ = env.reset(seed=7)
        runs.append((obs, rollout(env, actions)))
    assert runs[0][0].tobytes() == runs[1][0].tobytes()
    assert_same_rollouts(runs[0][1], runs[1][1])
    other = sim.PredatorPreyEnv(opponent=opponent)
    assert other.reset(seed=8)[0].tobytes() != runs[0][0].tobytes()


def _env_in_contact(opponent: str = "vertical") -> sim.PredatorPreyEnv:
    """An env mid-episode with a predator touching the prey (a standing prey gets caught)."""
    env = sim.PredatorPreyEnv(opponent=opponent)
    for seed in range(50):
        env.reset(seed=seed)
        for _ in range(90):
            env.step(4)
            if any(env.world.touching):
                return env
    raise AssertionError("no contact found")


def test_fork_mid_episode_in_contact_is_bit_identical(rng):
    env = _env_in_contact()
    snap = env.snapshot()
    assert snap.step > 0 and snap.world.touching.any()
    forks = [snap.fork(), snap.fork()]
    actions = rng.integers(5, size=100 - snap.step)
    reference = rollout(env, actions)
    assert any(step[3]["collisions"].any() for step in reference)
    for fork in forks:
        assert_same_rollouts(reference, rollout(fork, actions))
    # The generator travels with the snapshot: the next episodes agree too.
    next_obs = [e.reset()[0].tobytes() for e in (env, *forks)]
    assert len(set(next_obs)) == 1


def test_snapshots_leave_the_real_episode_as_it_was(rng):
    """Snapshots every 10 steps, forked at once, change nothing of the env's own trajectory,
    mid-contact too, and each fork follows the env bit for bit to the episode's end."""
    in_contact = 0
    for seed in range(40):
        actions = np.random.default_rng(seed).integers(5, size=100)
        plain = sim.PredatorPreyEnv(opponent=OPPONENT_NAMES[seed % 4])
        plain.reset(seed=seed)
        reference = rollout(plain, actions)
        env = sim.PredatorPreyEnv(opponent=OPPONENT_NAMES[seed % 4])
        env.reset(seed=seed)
        steps, forks = [], []
        for t, a in enumerate(actions):
            if t % 10 == 5:
                snap = env.snapshot()
                in_contact += bool(snap.world.touching.any())
                forks.append((t, snap.fork()))
            steps += rollout(env, [a])
        assert_same_rollouts(reference, steps)
        for t, fork in forks:
            assert_same_rollouts(reference[t:], rollout(fork, actions[t:]))
    assert in_contact >= 5  # the random prey is caught often enough to test contacts


def test_a_snapshot_before_reset_is_a_clear_error():
    with pytest.raises(RuntimeError, match="reset"):
        sim.PredatorPreyEnv().snapshot()


def test_snapshot_is_immutable_and_forks_are_independent(rng):
    env = _env_in_contact()
    snap = env.snapshot()
    before = snap.world.agent_positions.copy(), snap.world.noise.copy()
    with pytest.raises(ValueError):
        snap.world.agent_positions[0, 0] = 0.0
    with pytest.raises(AttributeError):
        snap.world = None  # type: ignore[misc]
    a, b = snap.fork(), snap.fork()
    positions_b = b.world.positions()
    rollout(a, rng.integers(5, size=10))
    rollout(env, rng.integers(5, size=10))
    assert np.array_equal(b.world.positions(), positions_b)
    assert np.array_equal(snap.world.agent_positions, before[0])
    assert np.array_equal(snap.world.noise, before[1])
    # A fork of the same snapshot, taken after all that stepping, is still the same start.
    assert np.array_equal(snap.fork().world.positions(), positions_b)


def test_vector_matches_single_envs(rng):
    opponents = list(OPPONENT_NAMES) * 2
    seeds = list(range(40, 48))
    vec = VectorPredatorPrey(8, opponent=opponents)
    obs, _ = vec.reset(seed=seeds)
    actions = rng.integers(5, size=(100, 8))
    vec_steps = [vec.step(a) for a in actions]
    for i in range(8):
        env = sim.PredatorPreyEnv(opponent=opponents[i])
        assert env.reset(seed=seeds[i])[0].tobytes() == obs[i].tobytes()
        for (o, r, tr, info), (vo, vr, _, vtr, vinfo) in zip(
            rollout(env, actions[:, i]), vec_steps, strict=True
        ):
            assert o.tobytes() == vo[i].tobytes() and r == vr[i] and tr == vtr[i]
            assert np.array_equal(info["predator_actions"], vinfo["predator_actions"][i])
            assert np.array_equal(info["collisions"], vinfo["collisions"][i])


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
    together = plan_steps([world] * len(cases), np.array([p.reshape(-1) for p, _ in cases]),
                          np.array([t for _, t in cases]))  # in one C loop, where it is built
    assert together.tolist() == fresh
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
    env = _env_in_contact()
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


def test_vector_fork_replaying_the_real_predator_actions_is_the_real_episode(rng):
    """The parallel planning world with a perfect reconstruction reproduces the episode."""
    vec = VectorPredatorPrey(6, opponent=[*OPPONENT_NAMES, "vertical", "clockwise"])
    vec.reset(seed=77)
    for a in rng.integers(5, size=(30, 6)):  # mid-episode, with contacts in some worlds
        vec.step(a)
    parallel = vec.fork()
    wrong = vec.fork()
    prey_actions = rng.integers(5, size=(70, 6))
    diverged = False
    for a in prey_actions:
        obs, reward, _, _, info = vec.step(a)
        p_obs, p_reward, _, _, _ = parallel.step_joint(a, info["predator_actions"])
        w_obs, _, _, _, _ = wrong.step_joint(a, (info["predator_actions"] + 1) % 5)
        assert obs.tobytes() == p_obs.tobytes() and np.array_equal(reward, p_reward)
        diverged |= not np.array_equal(obs, w_obs)
    assert diverged
    assert vec.reset()[0].tobytes() == parallel.reset()[0].tobytes()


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


def test_forks_appended_to_a_vector_step_as_the_worlds_they_fork(rng):
    """`append_forks` adds forks mid-episode, mid-contact, from another vector and from the
    vector itself: each steps bit for bit as its world, to the episode's end."""
    vec = VectorPredatorPrey(4, opponent=list(OPPONENT_NAMES))
    vec.reset(seed=5)
    for a in rng.integers(5, size=(20, 4)):
        vec.step(a)
    forks = vec.fork([2])
    vec.step(actions := rng.integers(5, size=4))
    forks.step(actions[[2]])
    forks.append_forks(vec, [0, 3])  # at step 21, as `forks`
    forks.append_forks(forks, [0])  # world 2 of `vec` again
    assert forks.num_envs == 4 and forks.action_space.shape == (4,)
    with pytest.raises(ValueError, match="at step 21"):
        forks.append_forks(_reset(), [0])  # at step 0
    touched = False
    for a in rng.integers(5, size=(79, 4)):
        obs, reward, _, _, info = vec.step(a)
        f_obs, f_reward, _, _, _ = forks.step(a[[2, 0, 3, 2]])
        assert f_obs.tobytes() == obs[[2, 0, 3, 2]].tobytes()
        assert np.array_equal(f_reward, reward[[2, 0, 3, 2]])
        touched |= bool(info["collisions"].any())
    assert touched


def _reset() -> VectorPredatorPrey:
    vec = VectorPredatorPrey(1)
    vec.reset(seed=0)
    return vec


@pytest.mark.parametrize(("changes", "match"), [
    ({"half_size": 0.0}, "WorldConfig.half_size must be positive, got 0.0"),
    ({"agent_radius": -0.3}, "WorldConfig.agent_radius must be positive"),
    ({"obstacle_radius": 0}, "WorldConfig.obstacle_radius must be positive"),
    ({"agent_mass": 0.0}, "WorldConfig.agent_mass must be positive"),
    ({"prey_speed": -1.2}, "WorldConfig.prey_speed must be positive"),
    ({"predator_speed": 0.0}, "WorldConfig.predator_speed must be positive"),
    ({"dt": -0.1}, "WorldConfig.dt must be positive"),
    ({"dt": float("nan")}, "WorldConfig.dt must be a finite number, got nan"),
    ({"vision_radius": float("inf")}, "WorldConfig.vision_radius must be a finite number"),
    ({"episode_steps": 0}, "WorldConfig.episode_steps must be a positive integer, got 0"),
    ({"episode_steps": 100.0}, "WorldConfig.episode_steps must be a positive integer"),
    ({"substeps": True}, "WorldConfig.substeps must be a positive integer"),
    ({"solver_iterations": -5}, "WorldConfig.solver_iterations must be a positive integer"),
    ({"spawn_gap": -0.1}, "WorldConfig.spawn_gap must not be negative"),
    ({"collision_slop": -0.002}, "WorldConfig.collision_slop must not be negative"),
    ({"greedy_noise": -0.05}, r"WorldConfig.greedy_noise is a probability in \[0, 1\]"),
    ({"circling_noise": 1.5}, r"WorldConfig.circling_noise is a probability in \[0, 1\]"),
    ({"circling_angle_deg": 120.0}, r"WorldConfig.circling_angle_deg must lie in \[0, 90\]"),
    ({"half_size": "4"}, "WorldConfig.half_size must be a finite number, got '4'"),
    ({"mask_value": -3.0}, r"WorldConfig.mask_value must lie outside the arena"),
    ({"max_speed": 1.0}, r"WorldConfig.max_speed must be at least the agents' speeds \(1.2\)"),
    ({"half_size": 0.5}, "WorldConfig.obstacle_radius plus spawn_gap must be below half_size"),
])
def test_a_non_physical_config_is_refused_with_one_line_naming_the_field(changes, match):
    with pytest.raises(ValueError, match=match) as caught:
        replace(sim.DEFAULT_CONFIG, **changes)
    assert "\n" not in str(caught.value)


def test_physical_configs_still_construct():
    assert replace(sim.DEFAULT_CONFIG) == sim.WorldConfig()
    # The boundaries are physical: noiseless predators, straight pursuit, touching spawns,
    # a cap at exactly the prey's speed, and the tests' smaller arena.
    replace(sim.DEFAULT_CONFIG, greedy_noise=0.0, circling_noise=1.0, circling_angle_deg=0.0,
            spawn_gap=0.0, max_speed=1.2, episode_steps=1)
    replace(sim.DEFAULT_CONFIG, half_size=3.0, mask_value=-4.0)


@pytest.mark.parametrize(("changes", "match"), [
    # Each obstacle fits alone (0.5 + 0.1 < 0.9), but two need centres 1.1 apart inside a
    # square of side 2 * (0.9 - 0.6) = 0.6, whose diagonal is 0.85.
    ({"half_size": 0.9}, "no room for obstacle 1 after 10000 draws"),
    # No point of the arena lies 10 m from the prey.
    ({"spawn_prey_clearance": 10.0}, "no room for predator 0 after 10000 draws"),
])
def test_an_impossible_layout_is_a_clear_error_not_an_endless_loop(changes, match):
    env = sim.PredatorPreyEnv(config=replace(sim.DEFAULT_CONFIG, **changes))
    with pytest.raises(ValueError, match=match) as caught:
        env.reset(seed=0)
    assert "\n" not in str(caught.value)


def test_the_default_layout_is_drawn_as_before_the_bound():
    """Seed 0's layout, as the unbounded rejection loop drew it: the first obstacle is the very
    first uniform draw in [-3.4, 3.4]^2 (half_size - obstacle_radius - spawn_gap = 3.4)."""
    agents, obstacles = sample_layout(np.random.default_rng(0), sim.DEFAULT_CONFIG)
    assert obstacles.tolist() == [[0.9313394737858895, -1.565450346405682],
                                  [-3.121380037233876, -3.287612078406002]]
    assert obstacles[0].tolist() == np.random.default_rng(0).uniform(-3.4, 3.4, 2).tolist()
    assert agents.tolist() == [[2.2555457222419615, 2.971840156399596],
                               [0.7677775855236955, 1.6523752390847881],
                               [0.31409993855104457, 3.132521451271931],
                               [2.2741455896750318, -3.5802827987749337]]


def test_render_modes_are_declared_with_the_frame_rate_of_dt():
    env = sim.PredatorPreyEnv()
    assert env.metadata == {"render_modes": ["rgb_array", "rerun"], "render_fps": 10.0}
    slow = sim.PredatorPreyEnv(config=replace(sim.DEFAULT_CONFIG, dt=0.25))
    assert slow.metadata["render_fps"] == 4.0 and env.metadata["render_fps"] == 10.0
    with pytest.raises(ValueError, match="unknown render_mode 'human'; known: rgb_array, rerun"):
        sim.PredatorPreyEnv(render_mode="human")


def test_rgb_array_frame_draws_the_arena_at_30_pixels_per_metre():
    """Seed 0's layout (see the layout test): 8 m of arena in 256 - 2 * 8 pixels, so the point
    (x, y) lies in pixel row floor(8 + (4 - y) * 30), column floor(8 + (x + 4) * 30)."""
    env = sim.PredatorPreyEnv(render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    pixel = {  # (row, col): colour
        (0, 0): rendering.WALL_COLOR, (7, 128): rendering.WALL_COLOR,
        (23, 23): rendering.FLOOR_COLOR,                 # (-3.5, 3.5): nothing there
        (38, 195): rendering.PREY_COLOR,                 # the prey at (2.256, 2.972)
        (38, 206): rendering.FLOOR_COLOR,                # 0.36 m right of it: outside 0.3 m
        (78, 151): rendering.PREDATOR_COLOR,             # predator 0 at (0.768, 1.652), seen
        (235, 196): rendering.HIDDEN_PREDATOR_COLOR,     # predator 2 at (2.274, -3.580), unseen
        (174, 155): rendering.OBSTACLE_COLOR,            # obstacle 0 at (0.931, -1.565)
    }
    for (row, col), color in pixel.items():
        assert tuple(frame[row, col]) == color, (row, col)
    for action in (1, 1, 4):
        env.step(action)
        assert env.render().shape == (256, 256, 3)
    small = sim.PredatorPreyEnv(config=replace(sim.DEFAULT_CONFIG, half_size=3.0, mask_value=-4.0),
                                render_mode="rgb_array")
    small.reset(seed=0)
    assert small.render().shape == (256, 256, 3)


def test_record_video_accepts_the_rgb_array_frames(tmp_path, monkeypatch):
    # RecordVideo needs moviepy only to encode; without it, a stub lets the wrapper be built.
    try:
        import moviepy  # noqa: F401
    except ImportError:
        monkeypatch.setitem(sys.modules, "moviepy", types.ModuleType("moviepy"))
    env = gym.make(sim.ENV_ID, render_mode="rgb_array")
    video = gym.wrappers.RecordVideo(env, str(tmp_path / "videos"),
                                     episode_trigger=lambda _: True, disable_logger=True)
    video.reset(seed=0)
    for _ in range(5):
        video.step(4)
    frames = video.recorded_frames
    assert len(frames) == 6  # the reset's frame and one per step
    assert {(f.shape, f.dtype.name) for f in frames} == {((256, 256, 3), "uint8")}
    assert video.frames_per_sec == 10.0
    video.recording, video.recorded_frames = False, []  # nothing to encode
    video.close()


def test_rerun_mode_logs_the_positions_to_the_active_recording(tmp_path):
    path = tmp_path / "env.rrd"
    stream = rr.RecordingStream("bayes-lab-test")
    stream.save(path)
    env = sim.PredatorPreyEnv(render_mode="rerun")
    logged = []
    with stream:
        for seed in (0, 1):
            env.reset(seed=seed)
            for action in (None, 1, 0):
                if action is not None:
                    env.step(action)
                assert env.render() is None
                logged.append(env.world.positions())
    stream.flush()
    stream.disconnect()
    steps, agents = read_component(path, "env/agents", "Points2D:positions")
    _, obstacles = read_component(path, "env/arena/obstacles", "Points2D:positions")
    assert steps.tolist() == [0, 1, 2, 2, 3, 4]  # this env's steps so far, over both episodes
    times = sorted(t for chunk in RrdReader(path).stream() if chunk.entity_path == "/env/agents"
                   for t in zip(chunk.to_record_batch().column("step").to_pylist(),
                                chunk.to_record_batch().column("episode").to_pylist(),
                                strict=True))
    assert times == [(0, 0), (1, 0), (2, 0), (2, 1), (3, 1), (4, 1)]  # (step, episode)
    logged = np.array(logged, dtype=np.float32)
    assert np.array_equal(agents, logged[:, :4]) and np.array_equal(obstacles, logged[:, 4:])
    assert read_static(path, "env/arena/walls", "LineStrips2D:strips").size > 0


def test_make_vec_builds_the_native_vector():
    config = replace(sim.DEFAULT_CONFIG, episode_steps=20)
    envs = gym.make_vec(sim.ENV_ID, num_envs=3, vectorization_mode="vector_entry_point",
                        opponent="clockwise", config=config)
    assert type(envs) is VectorPredatorPrey and envs.num_envs == 3
    assert envs.opponents == ["clockwise"] * 3 and envs.config == config
    assert envs.spec.id == sim.ENV_ID
    direct = VectorPredatorPrey(3, opponent="clockwise", config=config)
    assert envs.reset(seed=5)[0].tobytes() == direct.reset(seed=5)[0].tobytes()
    # Without a mode, Gymnasium prefers the registered vector entry point.
    assert type(gym.make_vec(sim.ENV_ID, num_envs=2)) is VectorPredatorPrey
    with pytest.raises(ValueError, match=r"set WorldConfig\.episode_steps instead of max_episode"):
        gym.make_vec(sim.ENV_ID, num_envs=2, max_episode_steps=50)


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_env_is_independent_and_in_the_same_state(how, rng):
    env = _env_in_contact(opponent="clockwise")
    t = env.elapsed_steps
    copy_of = copy.deepcopy if how == "deepcopy" else lambda e: pickle.loads(pickle.dumps(e))
    other = copy_of(env)
    assert other is not env and other.world is not env.world
    assert other.opponent == "clockwise" and other.elapsed_steps == t
    assert other.world.touching == env.world.touching and any(env.world.touching)
    positions = env.world.positions()
    actions = rng.integers(5, size=100 - t)
    copied = rollout(other, actions)
    assert np.array_equal(env.world.positions(), positions)  # stepping the copy left env alone
    assert_same_rollouts(rollout(env, actions), copied)
    assert env.reset()[0].tobytes() == other.reset()[0].tobytes()  # the generator was copied
    switched = sim.PredatorPreyEnv(render_mode="rgb_array")
    switched.reset(seed=4, options={"opponent": "horizontal"})
    assert copy_of(switched).opponent == "horizontal"
    assert np.array_equal(copy_of(switched).render(), switched.render())
    fresh = copy_of(sim.PredatorPreyEnv(opponent="horizontal", render_mode="rgb_array"))
    assert fresh.opponent == "horizontal" and fresh.render_mode == "rgb_array"
    assert fresh.reset(seed=2)[0].tobytes() == sim.PredatorPreyEnv().reset(seed=2)[0].tobytes()


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_vector_is_independent_and_in_the_same_state(how, rng):
    vec = VectorPredatorPrey(4, opponent=list(OPPONENT_NAMES))
    vec.reset(seed=11)
    for a in rng.integers(5, size=(20, 4)):
        vec.step(a)
    vec.switch_opponents("vertical")
    copy_of = copy.deepcopy if how == "deepcopy" else lambda e: pickle.loads(pickle.dumps(e))
    other = copy_of(vec)
    assert other.opponents == ["vertical"] * 4 and other.batch.t == 20
    positions = vec.batch.agent_positions.copy()
    actions = rng.integers(5, size=(80, 4))
    copied = [other.step(a) for a in actions]
    assert np.array_equal(vec.batch.agent_positions, positions)
    for a, (obs, reward, _, truncated, info) in zip(actions, copied, strict=True):
        v_obs, v_reward, _, v_truncated, v_info = vec.step(a)
        assert obs.tobytes() == v_obs.tobytes() and np.array_equal(reward, v_reward)
        assert np.array_equal(truncated, v_truncated)
        assert np.array_equal(info["collisions"], v_info["collisions"])
    assert vec.reset()[0].tobytes() == other.reset()[0].tobytes()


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
