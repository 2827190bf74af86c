import numpy as np

from detection.rollouts import PlayedEpisodes


def _episodes(rewards: np.ndarray) -> PlayedEpisodes:
    t, n = rewards.shape
    return PlayedEpisodes(np.zeros((t + 1, n, 14), np.float32), np.zeros((t, n), np.int64),
                          np.zeros((t, n, 3), np.int64), rewards, np.zeros((t, n, 3), bool),
                          np.zeros((t + 1, n, 3), bool), np.zeros((t + 1, n, 6, 2)), None,
                          np.zeros(0, np.int64))


def test_a_worlds_reward_does_not_depend_on_the_worlds_beside_it():
    # Detectors share episodes played in batches of any width; a world's u must be the same
    # number whether its batch holds one world or fifty.
    rng = np.random.default_rng(0)
    rewards = rng.choice([0.1, -1.0, -5.0, -10.0], size=(100, 50), p=[0.9, 0.07, 0.02, 0.01])
    wide = _episodes(rewards).episodic_rewards
    for j in range(50):
        assert _episodes(rewards[:, [j]]).episodic_rewards[0] == wide[j]
    np.testing.assert_allclose(wide, rewards.sum(axis=0))
