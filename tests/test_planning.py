"""The synced planning world, its move likelihoods, the ideal observer's move model and the
paper's open-loop env_p, on episodes of the real world."""

from dataclasses import replace

import numpy as np
import pytest

from detection import planning
from detection.detectors import make_detector
from detection.episode_signals import move_signals
from detection.ideal import move_probabilities
from detection.offline import OfflineContext, load_offline
from detection.planning import (
    MoveNoise,
    candidate_moves,
    fit_move_noise,
    move_log_likelihoods,
    seen_moves,
)
from detection.rollouts import PlayedEpisodes, planning_similarity, play_episodes
from detection.signals import EpisodeSignals, MoveEvidence
from sim.actions import STANDBY
from sim.config import DEFAULT_CONFIG
from sim.opponents import OPPONENT_NAMES
from sim.scenario import obstacle_positions, predator_positions
from sim.vector import VectorPredatorPrey
from sim.worlds import WorldState

N = 16


class _Standby:
    """A prey that stands still half the time, so that the predators reach it and push."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, n: int) -> None:
        self.n = n

    def act(self, obs: np.ndarray) -> np.ndarray:
        moves = self.rng.integers(5, size=len(obs))
        return np.where(self.rng.random(len(obs)) < 0.5, STANDBY, moves)


@pytest.fixture(scope="module")
def played():
    """N episodes per type of a random prey, forked at the start."""
    out = {}
    for i, name in enumerate(OPPONENT_NAMES):
        vec = VectorPredatorPrey(N, opponent=name)
        out[name] = play_episodes(vec, [_Standby(i)], np.zeros(N, dtype=np.int64),
                                  list(range(100 * i, 100 * i + N)), [name] * N,
                                  fork_worlds=range(N))
    return out


def test_env_p_replaying_the_true_predator_actions_has_similarity_zero(played):
    episodes = played["clockwise"]
    q, predicted = planning_similarity(episodes, episodes.predator_actions)
    assert (q == 0.0).all()
    assert np.array_equal(predicted, episodes.positions[1:, :, 0])


def _displacement_reading(episodes) -> np.ndarray:
    """(T, N, 3) a seen predator's action read off its displacement alone (the dominant axis;
    standby below a third of a move), as `detection.rollouts.sightings` does for Deep BPR+."""
    move = np.diff(predator_positions(episodes.obs).astype(np.float64), axis=0)
    horizontal = np.abs(move[..., 0]) > np.abs(move[..., 1])
    action = np.where(horizontal, np.where(move[..., 0] > 0, 1, 3),
                      np.where(move[..., 1] > 0, 0, 2))
    step = DEFAULT_CONFIG.predator_speed * DEFAULT_CONFIG.dt
    return np.where(np.abs(move).max(axis=-1) < step / 3, STANDBY, action)


def test_the_synced_world_predicts_every_seen_move_blocked_ones_too(played):
    config = DEFAULT_CONFIG
    hits = blocked = total = 0
    for episodes in played.values():
        candidates = candidate_moves(episodes.obs, episodes.actions, config)
        moves = seen_moves(episodes.obs, config)
        y = predator_positions(episodes.obs[1:]).astype(np.float64)
        error = np.linalg.norm(candidates - y[:, :, :, None], axis=-1)  # (T, N, 3, 5)
        true = np.take_along_axis(error, episodes.predator_actions[..., None], axis=-1)[..., 0]
        hits += (true[moves] < 1e-3).sum()
        total += moves.sum()
        # A move a displacement reads wrongly (blocked by a wall, an obstacle or a body) is still
        # predicted by the planning world for the move actually made.
        misread = moves & (_displacement_reading(episodes) != episodes.predator_actions)
        blocked += (misread & (true < 1e-3)).sum()
    assert total > 1000
    assert hits / total > 0.97
    assert blocked > 20


def test_predators_clear_of_contact_are_predicted_with_the_bits_of_the_physics(played,
                                                                              monkeypatch):
    """The straight-line shortcut for seen predators that touch nothing (`free_moves`) gives
    the same candidates as stepping every planning world."""
    config = DEFAULT_CONFIG
    episodes = played["vertical"]
    obs = episodes.obs[:-1].reshape(-1, 14).astype(np.float64)
    seen = planning.seen_in(obs, config)
    place = np.concatenate([obs[:, None, 0:2], predator_positions(obs)], axis=1)
    place[:, 1:][~seen] = 30.0  # parked, as the planner parks the unseen ones
    clear = planning.clear_of_contact(place, obstacle_positions(obs), config)
    assert 0.3 < (clear | ~seen).all(axis=1)[seen.any(axis=1)].mean() < 0.99  # both paths run
    shortcut = [candidate_moves(e.obs, e.actions, config) for e in played.values()]
    monkeypatch.setattr(planning, "clear_of_contact",
                        lambda place, *_: np.zeros((len(place), 3), dtype=bool))
    stepped = [candidate_moves(e.obs, e.actions, config) for e in played.values()]
    assert all(np.array_equal(a, b, equal_nan=True)
               for a, b in zip(shortcut, stepped, strict=True))


def test_a_free_move_by_hand():
    config = DEFAULT_CONFIG
    got = planning.free_moves(np.array([[1.0, -2.0]]), config)[0]  # (5, 2)
    step = config.predator_speed * config.dt
    assert got == pytest.approx(np.array([[1.0, -2.0 + step], [1.0 + step, -2.0],
                                          [1.0, -2.0 - step], [1.0 - step, -2.0],
                                          [1.0, -2.0]]), abs=1e-15)


def test_noise_fit_and_likelihood_by_hand():
    # One world, one step, predator 0 seen twice; it lands 0.003 m from move 1's prediction.
    config = DEFAULT_CONFIG
    obs = np.full((2, 1, 14), config.mask_value, dtype=np.float32)
    obs[:, 0, 4:6] = [[0.0, 0.0], [0.058, 0.0]]
    candidates = np.full((1, 1, 3, 5, 2), np.nan)
    candidates[0, 0, 0] = [[0.0, 0.055], [0.055, 0.0], [0.0, -0.055], [-0.055, 0.0], [0, 0]]
    noise = MoveNoise(std=0.002, outlier=0.1, outlier_radius=0.055)
    probs = np.zeros((2, 1, 1, 3, 5))
    probs[0, ..., 1] = 1.0  # a model sure of move 1
    probs[1, ..., 4] = 1.0  # one sure of standby
    got = move_log_likelihoods(candidates, obs, probs, noise, config, floor=0.0)[:, 0, 0]
    y = float(np.float32(0.058))  # observations are float32
    s2, d2 = 0.002**2, (y - 0.055) ** 2
    gauss = 0.9 * np.exp(-d2 / (2 * s2)) / (2 * np.pi * s2)
    outlier = 0.1 / (np.pi * 0.055**2)
    far = 0.9 * np.exp(-(y**2) / (2 * s2)) / (2 * np.pi * s2)
    assert got == pytest.approx(np.log([gauss + outlier, far + outlier]), rel=1e-9)
    # Its true move is 1: the fit puts s at 0.003 / sqrt(2), and nothing is an outlier.
    fitted = fit_move_noise(candidates, obs, np.array([[[1, 4, 4]]]), config)
    assert fitted.std == pytest.approx((y - 0.055) / np.sqrt(2))
    assert fitted.outlier == pytest.approx(1 / 3)  # the rule of succession on one move


def test_the_ideal_move_model_is_the_scripted_policy():
    config = DEFAULT_CONFIG
    obs = np.zeros((1, 14), dtype=np.float32)
    obs[0, 4:10] = [0.0, -2.0, 2.0, 0.1, -1.0, 0.0]  # prey at the origin
    p = move_probabilities(obs, ["vertical", "horizontal"], config)[:, 0]
    up, right, down, left = 0, 1, 2, 3
    eps = config.greedy_noise
    assert p[0, 0, up] == pytest.approx(1 - eps + eps / 5)  # far below: close dy first
    assert p[0, 1, left] == pytest.approx(1 - eps + eps / 5)  # |dy| under 0.3: go along x
    assert p[1, 0, up] == pytest.approx(1 - eps + eps / 5)  # |dx| = 0: go along y
    assert p[1, 2, right] == pytest.approx(1 - eps + eps / 5)
    assert p[0, 0, down] == pytest.approx(eps / 5)
    assert p.sum(axis=-1) == pytest.approx(np.ones((2, 3)))


def test_the_ideal_observer_names_the_type_that_played(played):
    config = DEFAULT_CONFIG
    right = 0
    for i, episodes in enumerate(played.values()):
        candidates = candidate_moves(episodes.obs, episodes.actions, config)
        noise = fit_move_noise(candidates, episodes.obs, episodes.predator_actions, config)
        exact = move_probabilities(episodes.obs[:-1], OPPONENT_NAMES, config)
        total = move_log_likelihoods(candidates, episodes.obs, exact, noise, config,
                                     floor=0.0).sum(axis=1)
        right += (total.argmax(axis=0) == i).sum()
    assert right / (4 * N) > 0.85


def _sync_belief(lib, models, episodes: PlayedEpisodes) -> bytes:
    n = episodes.actions.shape[1]
    wants = {"moves": np.ones(n, dtype=bool), "ideal": np.zeros(n, dtype=bool)}
    offline = OfflineContext(lib, models, None)
    moves = move_signals(episodes, wants, offline)["moves"]
    detector = make_detector("bayes-lab-sync", models)
    for w in range(n):
        detector.update(EpisodeSignals(policy=0, reward=10.0, caught=False,
                                       moves=MoveEvidence(moves[w], float("nan"))))
    return detector.belief().tobytes()


def test_bayes_lab_sync_ignores_everything_the_prey_does_not_sense(untrained_library):
    """The predators' true actions and positions may be anything: the belief is the same, bit
    for bit; a different observation changes it."""
    lib, _ = untrained_library
    models, _ = load_offline(lib)
    agents = [lib[name].agent() for name in lib.names]
    vec = VectorPredatorPrey(4, opponent="vertical")
    episodes = play_episodes(vec, agents, np.arange(4), [3, 4, 5, 6], ["vertical"] * 4)
    rng = np.random.default_rng(0)
    other = replace(episodes,
                    predator_actions=rng.integers(5, size=episodes.predator_actions.shape),
                    positions=rng.uniform(-4, 4, size=episodes.positions.shape))
    belief = _sync_belief(lib, models, episodes)
    assert _sync_belief(lib, models, other) == belief
    moved = episodes.obs.copy()
    moved[10:, :, 0] += 0.05  # the prey somewhere else from step 10 on
    assert _sync_belief(lib, models, replace(episodes, obs=moved)) != belief


def _joint_episode(unseen_start: list[list[float]], unseen_actions: np.ndarray) -> PlayedEpisodes:
    """A real episode in which predator 0 moves about the prey and predators 1 and 2, from
    `unseen_start`, make `unseen_actions` (T, 2) out of the prey's sight."""
    config = DEFAULT_CONFIG
    vec = VectorPredatorPrey(1)
    vec.reset(seed=0)
    agents = np.array([[0.0, 0.0], [0.9, 0.2], *unseen_start])
    obstacles = np.array([[-1.5, -1.5], [1.5, -1.8]])
    vec.batch.load(0, WorldState(agents, np.zeros((4, 2)), obstacles, np.zeros(3, dtype=bool),
                                 np.zeros((100, 3, 2)), "vertical", 0))
    rng = np.random.default_rng(7)
    prey = np.where(rng.random(100) < 0.7, STANDBY, rng.integers(4, size=100))
    seen_predator = rng.integers(5, size=100)
    obs = [vec.batch.observe()[0]]
    for t in range(100):
        actions = np.array([[seen_predator[t], *unseen_actions[t]]])
        obs.append(vec.step_joint(prey[t:t + 1], actions)[0])
    obs = np.array(obs)
    n, t = 1, 100
    return PlayedEpisodes(obs, prey[:, None].astype(np.int64), np.zeros((t, n, 3), np.int64),
                          np.zeros((t, n)), np.zeros((t, n, 3), bool),
                          predator_positions(obs)[..., 0] != config.mask_value,
                          np.zeros((t + 1, n, 6, 2)), None,
                          np.zeros(0, np.int64))


def test_unseen_predators_anywhere_doing_anything_give_the_same_belief(untrained_library):
    """Two real episodes whose predators 1 and 2 start in other corners and make other moves,
    never seen: the prey's observations are the same bytes, and so is the belief."""
    lib, _ = untrained_library
    models, _ = load_offline(lib)
    rng = np.random.default_rng(1)
    a = _joint_episode([[3.5, 3.5], [-3.5, 3.5]], np.full((100, 2), STANDBY))
    b = _joint_episode([[3.6, 3.3], [-3.4, 3.6]], rng.integers(5, size=(100, 2)))
    assert (a.vision[:, 0, 0]).sum() > 50 and not a.vision[:, 0, 1:].any()
    assert not b.vision[:, 0, 1:].any()
    assert a.obs.tobytes() == b.obs.tobytes()
    assert _sync_belief(lib, models, a) == _sync_belief(lib, models, b)
