"""The PettingZoo ParallelEnv (`sim.multiagent`): PettingZoo's own checks, and that it is the
Gymnasium env's world bit for bit. Skipped without the `pettingzoo` extra."""

import copy
import pickle
import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test, parallel_seed_test

import sim
from sim.actions import DOWN, LEFT, RIGHT, STANDBY, UP
from sim.config import DEFAULT_CONFIG
from sim.env import Snapshot
from sim.multiagent import AGENTS, PREDATORS, PREY, PredatorPreyParallelEnv, parallel_env
from sim.opponents import NOISE_PER_PREDATOR
from sim.vector import VectorPredatorPrey
from sim.worlds import WorldState

STEPS = DEFAULT_CONFIG.episode_steps


def chase(observations: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, int]:
    """Predators close the longer axis to the prey (from their own observation: position 0-1,
    the prey's 4-5), the prey moves at random: contacts come within a few steps."""
    actions = {PREY: int(rng.integers(5))}
    for a in PREDATORS:
        dx, dy = observations[a][4:6] - observations[a][0:2]
        if abs(dx) > abs(dy):
            actions[a] = RIGHT if dx > 0 else LEFT
        else:
            actions[a] = UP if dy > 0 else DOWN
    return actions


def rollout(env: PredatorPreyParallelEnv, observations: dict[str, np.ndarray],
            rng: np.random.Generator) -> list[tuple]:
    """`chase` to the episode's end; each step's (actions, obs, rewards, truncations, infos)."""
    out = []
    while env.agents:
        actions = chase(observations, rng)
        observations, rewards, _, truncations, infos = env.step(actions)
        out.append((actions, observations, rewards, truncations, infos))
    return out


def assert_same_steps(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for (act_a, obs_a, r_a, t_a, i_a), (act_b, obs_b, r_b, t_b, i_b) in zip(a, b, strict=True):
        assert act_a == act_b and r_a == r_b and t_a == t_b
        for agent in AGENTS:
            assert obs_a[agent].tobytes() == obs_b[agent].tobytes()
            assert i_a[agent].keys() == i_b[agent].keys()
            for key in i_a[agent]:
                assert np.array_equal(i_a[agent][key], i_b[agent][key])


def hand_snapshot(agent_positions: list[list[float]]) -> Snapshot:
    """A world at rest, nobody touching, obstacles at (-3, -3) and (3, -3), at step 0."""
    world = WorldState(np.array(agent_positions, dtype=float), np.zeros((4, 2)),
                       np.array([[-3.0, -3.0], [3.0, -3.0]]), np.zeros(3, dtype=bool),
                       np.zeros((STEPS, 3, NOISE_PER_PREDATOR)), "vertical", 0)
    rng_state = pickle.dumps(np.random.default_rng(0).bit_generator.state)
    return Snapshot(DEFAULT_CONFIG, world, rng_state)


def test_pettingzoo_api_test_passes_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(parallel_env(), num_cycles=1000)


def test_pettingzoo_seed_test_passes() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(parallel_env, num_cycles=500)


def test_agents_are_named_as_mpe_simple_tag_and_all_leave_at_the_episode_end() -> None:
    env = parallel_env()
    assert env.possible_agents == ["adversary_0", "adversary_1", "adversary_2", "agent_0"]
    assert env.agents == []  # before the first reset
    observations, infos = env.reset(seed=0)
    assert env.agents == env.possible_agents and env.agents is not env.possible_agents
    assert observations.keys() == infos.keys() == set(AGENTS)
    for t in range(1, STEPS + 1):
        _, rewards, terminations, truncations, _ = env.step(dict.fromkeys(env.agents, STANDBY))
        assert rewards == {PREY: 0.1, **dict.fromkeys(PREDATORS, -0.1)}  # nobody moves
        assert not any(terminations.values())
        assert set(truncations.values()) == {t == STEPS}
        assert env.agents == ([] if t == STEPS else list(AGENTS))
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(dict.fromkeys(AGENTS, STANDBY))
    env.reset()
    assert env.agents == list(AGENTS) and env.elapsed_steps == 0


def test_spaces_are_one_object_per_agent_and_hold_every_observation_and_state() -> None:
    env = parallel_env()
    for agent in AGENTS:
        assert env.action_space(agent) is env.action_space(agent)
        assert env.observation_space(agent) is env.observation_space(agent)
        assert env.action_space(agent).n == 5
        assert env.observation_space(agent).shape == (14,)
    assert env.observation_space(PREY) == sim.PredatorPreyEnv().observation_space
    assert env.state_space.shape == (56,)
    observations, _ = env.reset(seed=4)
    rng = np.random.default_rng(4)
    while True:
        for agent in AGENTS:
            assert env.observation_space(agent).contains(observations[agent])
        state = env.state()
        assert env.state_space.contains(state)
        assert state.tobytes() == np.concatenate([observations[a] for a in AGENTS]).tobytes()
        if not env.agents:
            break
        observations = env.step(chase(observations, rng))[0]


def test_given_the_opponents_actions_it_steps_bit_for_bit_as_the_gymnasium_env() -> None:
    # The Gymnasium env's scripted predators act; the same actions, given here, must give the
    # same prey observations, rewards and infos, and the predators' observations of that env.
    contacts = 0
    for opponent in sim.OPPONENT_NAMES:
        gym_env, env = sim.PredatorPreyEnv(opponent=opponent), parallel_env()
        gym_obs, gym_info = gym_env.reset(seed=7)
        observations, infos = env.reset(seed=7)
        assert observations[PREY].tobytes() == gym_obs.tobytes()
        assert np.array_equal(infos[PREY]["vision"], gym_info["vision"])
        rng = np.random.default_rng(7)
        for _ in range(STEPS):
            prey_action = int(rng.integers(5))
            gym_obs, reward, terminated, truncated, info = gym_env.step(prey_action)
            actions = {a: int(info["predator_actions"][k]) for k, a in enumerate(PREDATORS)}
            actions[PREY] = prey_action
            observations, rewards, terminations, truncations, infos = env.step(actions)
            assert observations[PREY].tobytes() == gym_obs.tobytes()
            assert rewards[PREY] == reward
            assert terminations[PREY] == terminated and truncations[PREY] == truncated
            for key in info:
                assert np.array_equal(infos[PREY][key], info[key])
            predators = gym_env.predator_observations()
            for k, a in enumerate(PREDATORS):
                assert observations[a].tobytes() == predators[k].tobytes()
            contacts += int(info["collisions"].sum())
    assert contacts > 0  # the comparison covered contact steps


def test_a_random_rollout_matches_the_vector_env_stepped_with_the_same_predator_actions() -> None:
    # Two episodes: the second reset draws from the generator where the first episode left it.
    vec, env = VectorPredatorPrey(1), parallel_env()
    vec_obs, _ = vec.reset(seed=11)
    observations, _ = env.reset(seed=11)
    rng = np.random.default_rng(11)
    for episode in range(2):
        if episode:
            vec_obs, _ = vec.reset()
            observations, _ = env.reset()
        assert observations[PREY].tobytes() == vec_obs[0].tobytes()
        for _ in range(STEPS):
            joint = rng.integers(5, size=4)
            vec_obs, vec_rewards, _, vec_truncated, _ = vec.step_joint(joint[3:], joint[None, :3])
            observations, rewards, _, truncations, _ = env.step(dict(zip(AGENTS, joint,
                                                                         strict=True)))
            assert observations[PREY].tobytes() == vec_obs[0].tobytes()
            assert rewards[PREY] == vec_rewards[0]
            assert truncations[PREY] == vec_truncated[0]
            predators = vec.predator_observations()[0]
            for k, a in enumerate(PREDATORS):
                assert observations[a].tobytes() == predators[k].tobytes()
        assert env.agents == []


def test_observations_of_a_hand_placed_world() -> None:
    # Prey at the origin; predator 0 at (0.62, 0) and 1 at (-0.62, 0), within the vision radius
    # of 2.5 m; predator 2 at (3, 3), 4.24 m away: masked (-5) for the prey, seen by the others.
    env = parallel_env()
    env.restore(hand_snapshot([[0, 0], [0.62, 0], [-0.62, 0], [3, 3]]))
    obs = env._observations()
    expected = {
        PREY: [0, 0, 0, 0, 0.62, 0, -0.62, 0, -5, -5, -3, -3, 3, -3],
        "adversary_0": [0.62, 0, 0, 0, 0, 0, -0.62, 0, 3, 3, -3, -3, 3, -3],
        "adversary_1": [-0.62, 0, 0, 0, 0, 0, 0.62, 0, 3, 3, -3, -3, 3, -3],
        "adversary_2": [3, 3, 0, 0, 0, 0, 0.62, 0, -0.62, 0, -3, -3, 3, -3],
    }
    for agent, numbers in expected.items():
        assert obs[agent].tobytes() == np.array(numbers, dtype=np.float32).tobytes()


# n predators start 0.02 m from the prey's surface (centres 0.62 m apart, radii 0.3) and move
# towards it at 0.55 m/s: they close 0.055 m in the 0.1 s step, so each touches the prey during
# it; the others stand still 3 m or more away. Prey: 0.1, -1, -5, -10; each predator the negation.
CLOSE = {"adversary_0": ([0.62, 0.0], LEFT), "adversary_1": ([-0.62, 0.0], RIGHT),
         "adversary_2": ([0.0, 0.62], DOWN)}
FAR = {"adversary_0": [3.0, 3.0], "adversary_1": [-3.0, 3.0], "adversary_2": [0.0, 3.0]}


@pytest.mark.parametrize(("n", "prey_reward"), [(0, 0.1), (1, -1.0), (2, -5.0), (3, -10.0)])
def test_contact_step_rewards_worked_by_hand(n: int, prey_reward: float) -> None:
    closing = PREDATORS[:n]
    positions = [[0.0, 0.0]] + [CLOSE[a][0] if a in closing else FAR[a] for a in PREDATORS]
    actions = {a: CLOSE[a][1] if a in closing else STANDBY for a in PREDATORS}
    actions[PREY] = STANDBY
    env = parallel_env()
    env.restore(hand_snapshot(positions))
    _, rewards, _, _, infos = env.step(actions)
    assert rewards == {PREY: prey_reward, **dict.fromkeys(PREDATORS, -prey_reward)}
    for k, a in enumerate(PREDATORS):
        assert infos[a]["collision"] == (a in closing) == infos[PREY]["collisions"][k]


def test_a_fork_mid_contact_steps_as_the_original() -> None:
    env = parallel_env()
    observations, _ = env.reset(seed=5)
    rng = np.random.default_rng(5)
    while not any(env.world.touching):  # chase until a predator is pushing against the prey
        observations = env.step(chase(observations, rng))[0]
    snapshot = env.snapshot()
    assert snapshot.step == env.elapsed_steps > 0
    forks = [snapshot.fork(), copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    rng_state = rng.bit_generator.state
    expected = rollout(env, observations, rng)
    for fork in forks:
        assert isinstance(fork, PredatorPreyParallelEnv) and fork.agents == list(AGENTS)
        rng.bit_generator.state = rng_state
        assert_same_steps(rollout(fork, observations, rng), expected)
    # The env's own generator was forked too: the next episodes start alike.
    starts = [e.reset()[0][PREY].tobytes() for e in (env, *forks)]
    assert len(set(starts)) == 1


def test_restoring_a_gymnasium_snapshot_continues_that_env() -> None:
    gym_env, env = sim.PredatorPreyEnv(opponent="horizontal"), parallel_env()
    gym_env.reset(seed=9)
    for _ in range(30):
        gym_env.step(UP)
    env.restore(gym_env.snapshot())
    assert env.elapsed_steps == 30 and env.agents == list(AGENTS)
    for _ in range(STEPS - 30):
        gym_obs, reward, _, _, info = gym_env.step(LEFT)
        actions = {a: int(info["predator_actions"][k]) for k, a in enumerate(PREDATORS)}
        observations, rewards, _, _, _ = env.step({**actions, PREY: LEFT})
        assert observations[PREY].tobytes() == gym_obs.tobytes()
        assert rewards[PREY] == reward
    assert env.agents == []


@pytest.mark.parametrize("actions", [
    dict.fromkeys(PREDATORS, STANDBY),  # the prey's is missing
    {**dict.fromkeys(AGENTS, STANDBY), "agent_1": STANDBY},
    {**dict.fromkeys(AGENTS, STANDBY), "adversary_1": 5},
    {**dict.fromkeys(AGENTS, STANDBY), PREY: 1.5},
])
def test_bad_actions_raise_and_leave_the_env_as_it_was(actions: dict) -> None:
    env = parallel_env()
    env.reset(seed=2)
    state = env.state()
    with pytest.raises(ValueError):
        env.step(actions)
    assert env.elapsed_steps == 0 and env.state().tobytes() == state.tobytes()


def test_step_before_reset_raises() -> None:
    with pytest.raises(RuntimeError, match="call reset"):
        parallel_env().step(dict.fromkeys(AGENTS, STANDBY))


def test_rgb_frames_are_the_gymnasium_envs() -> None:
    gym_env = sim.PredatorPreyEnv(render_mode="rgb_array")
    env = parallel_env(render_mode="rgb_array")
    gym_env.reset(seed=3)
    env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame, gym_env.render())


def test_a_team_on_the_predators_observations_is_an_opponent_that_plays_as_in_the_parallel_env(
        forget_plugins) -> None:
    """`register_team`: the predators of the Gymnasium env, played by a team of the predators'
    observations, move as that team's agents do in the ParallelEnv: the same prey trajectory
    bit for bit."""
    from sim.opponents import register_team

    def team(observations: np.ndarray) -> np.ndarray:  # (N, 3, 14) -> (N, 3), as `chase`
        d = observations[..., 4:6] - observations[..., 0:2]
        return np.where(np.abs(d[..., 0]) > np.abs(d[..., 1]),
                        np.where(d[..., 0] > 0, RIGHT, LEFT), np.where(d[..., 1] > 0, UP, DOWN))

    register_team("chasers", team)
    gym_env = sim.PredatorPreyEnv(opponent="chasers")
    gym_env.reset(seed=11)
    env = parallel_env()
    observations, _ = env.reset(seed=11)
    rng = np.random.default_rng(3)
    contacts = 0
    for _ in range(STEPS):
        actions = chase(observations, rng)
        observations, rewards, _, _, _ = env.step(actions)
        obs, reward, _, _, info = gym_env.step(actions[PREY])
        assert obs.tobytes() == observations[PREY].tobytes() and reward == rewards[PREY]
        assert info["predator_actions"].tolist() == [actions[a] for a in PREDATORS]
        contacts += int(info["collisions"].any())
    assert contacts > 0
