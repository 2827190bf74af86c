"""Snapshots, forks and copies of the world: each steps bit for bit as the world it came from."""

import copy
import pickle

import numpy as np
import pytest

import sim
import sim.physics
from sim.opponents import OPPONENT_NAMES
from sim.vector import VectorPredatorPrey
from tests.conftest import assert_same_rollouts, rollout
from tests.worlds import env_in_contact


def test_fork_mid_episode_in_contact_is_bit_identical(rng):
    env = env_in_contact()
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
    env = env_in_contact()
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


def _reset() -> VectorPredatorPrey:
    vec = VectorPredatorPrey(1)
    vec.reset(seed=0)
    return vec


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


@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copied_env_is_independent_and_in_the_same_state(how, rng):
    env = env_in_contact(opponent="clockwise")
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
