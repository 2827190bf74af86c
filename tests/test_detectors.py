"""Detectors on synthetic offline models with hand-chosen Gaussians."""

import math
from dataclasses import replace

import numpy as np
import pytest

from detection.detectors import DETECTORS, BayesToMoP, Reference, make_detector
from detection.signal_models import OfflineModels, SignalModel
from detection.signals import EpisodeSignals

N = 4


def _model(diag_mean, off_mean, diag_std, off_std) -> SignalModel:
    eye = np.eye(N, dtype=bool)
    return SignalModel(np.where(eye, diag_mean, off_mean), np.where(eye, diag_std, off_std))


@pytest.fixture
def models() -> OfflineModels:
    # Rewards barely tell the off-diagonal pairs apart; w and q do. Signals are drawn from the
    # "split" reward model (win or not, then the caught episode's reward).
    return OfflineModels(
        performance=_model(9.5, -20.0, 1.0, 15.0),
        accuracy=_model(0.8, 0.4, 0.05, 0.08),
        similarity=_model(0.05, 0.8, 0.03, 0.3),
        # x_i reconstructs tau_i's actions best whatever pi is played: [tau, pi, x]
        library_accuracy=SignalModel(
            np.where(np.eye(N, dtype=bool)[:, None, :], 0.7, 0.35).repeat(N, axis=1),
            np.full((N, N, N), 0.08)),
        win_rate=np.where(np.eye(N, dtype=bool), 0.8, 0.1),
        u_max=10.0,
        win_probability=np.where(np.eye(N, dtype=bool), 0.8, 0.1),
        caught_reward=_model(5.0, -20.0, 2.0, 15.0),
    )


def _signals(models: OfflineModels, tau: int, policy: int, rng) -> EpisodeSignals:
    draw = lambda m: rng.normal(m.mean[tau, policy], m.std[tau, policy])  # noqa: E731
    caught = bool(rng.random() >= models.win_probability[tau, policy])
    reward = draw(models.caught_reward) if caught else models.u_max
    library = models.library_accuracy
    return EpisodeSignals(policy=policy, reward=reward, caught=caught,
                          accuracy=draw(models.accuracy), similarity=draw(models.similarity),
                          library_accuracy=rng.normal(library.mean[tau, policy],
                                                      library.std[tau, policy]),
                          sightings=np.zeros(N))


def _play(name: str, models: OfflineModels, schedule: list[int], seed: int = 0) -> list[int]:
    rng = np.random.default_rng(seed)
    detector = make_detector(name, models)
    detected = []
    for tau in schedule:
        if hasattr(detector, "reveal"):
            detector.reveal(tau)
        policy = detector.choose()
        detector.update(_signals(models, tau, policy, rng))
        detected.append(int(np.argmax(detector.belief())))
    return detected


def test_every_name_is_registered_and_unknown_names_are_refused(models):
    assert set(DETECTORS) == {"bayes-lab", "bayes-lab-a", "bayes-lab-a-all", "bpr-plus",
                              "deep-bpr-plus", "bayes-tomop", "bayes-lab-sync",
                              "bayes-lab-sync-step", "bayes-okr", "oracle", "lag1-oracle",
                              "ideal-observer", "ideal-observer-step"}
    with pytest.raises(ValueError, match="unknown detector 'bpr'"):
        make_detector("bpr", models)


def test_only_references_are_told_the_true_type():
    told = {name for name, cls in DETECTORS.items() if issubclass(cls, Reference)}
    assert told == {"oracle", "lag1-oracle"}


@pytest.mark.parametrize("name", ["bayes-lab", "bayes-lab-a"])
def test_bayes_lab_follows_a_switch_within_two_episodes(name, models):
    schedule = [1] * 6 + [2] * 6 + [0] * 6
    hits = 0
    for seed in range(20):
        detected = _play(name, models, schedule, seed)
        hits += sum(detected[k] == schedule[k] for k in (3, 4, 5, 9, 10, 11, 15, 16, 17))
    assert hits / (20 * 9) > 0.9


def test_signals_with_more_information_detect_better_than_rewards_alone(models):
    """Every opponent model's accuracy on every episode names the type whatever policy is
    played; the reward says only whether the played policy is the type's. (Here the played
    model's own w says no more than the reward: whether `bayes-lab-a` beat `bpr-plus` turned
    on BPR-EI's ties between these symmetric models, which the CPU's last bits break: 0.57
    against 0.62 on an AVX2 machine, 0.48 to 0.53 against 0.51 to 0.59 with the means moved by
    1e-9.)"""
    schedule = [1, 1, 1, 2, 2, 2, 0, 0, 0, 3, 3, 3] * 2
    def accuracy(name):
        right = sum(
            np.sum(np.array(_play(name, models, schedule, seed)) == schedule) for seed in range(30)
        )
        return right / (30 * len(schedule))
    assert accuracy("bayes-lab-a-all") > accuracy("bpr-plus") + 0.2


def test_library_model_likelihood_sums_over_the_opponent_models():
    # Two types, two policies, two models; by hand: log N(x; m, s) = -((x-m)/s)^2/2 - log s
    # - log(2 pi)/2, summed over the two models x.
    mean = np.array([[[0.5, 0.2], [0.0, 0.0]], [[0.1, 0.6], [0.0, 0.0]]])
    std = np.array([[[0.1, 0.2], [1.0, 1.0]], [[0.1, 0.1], [1.0, 1.0]]])
    w = np.array([0.4, 0.4])
    got = SignalModel(mean, std).log_likelihood(w, 0)
    c = math.log(2 * math.pi)
    tau0 = (-0.5 * 1.0 - math.log(0.1) - c / 2) + (-0.5 * 1.0 - math.log(0.2) - c / 2)
    tau1 = (-0.5 * 9.0 - math.log(0.1) - c / 2) + (-0.5 * 4.0 - math.log(0.1) - c / 2)
    assert got == pytest.approx([tau0, tau1], abs=1e-12)


def test_every_opponent_model_detects_better_than_the_played_ones_alone(models):
    # The played x_pi's own w only says "tau_pi or not"; all models together name the type.
    blunt = replace(models, accuracy=_model(0.7, 0.35, 0.08, 0.08),
                    performance=_model(9.0, 8.0, 1.0, 1.0))
    schedule = [1, 1, 1, 2, 2, 2, 0, 0, 0, 3, 3, 3] * 2
    def accuracy(name):
        right = sum(np.sum(np.array(_play(name, blunt, schedule, seed)) == schedule)
                    for seed in range(30))
        return right / (30 * len(schedule))
    assert accuracy("bayes-lab-a-all") > accuracy("bayes-lab-a") + 0.1


def test_deep_bpr_plus_without_sightings_is_bpr_plus(models):
    schedule = [0, 0, 3, 3, 1, 2]
    assert _play("deep-bpr-plus", models, schedule, 3) == _play("bpr-plus", models, schedule, 3)


def test_references(models):
    schedule = [2, 2, 0, 3]
    oracle = make_detector("oracle", models)
    lag = make_detector("lag1-oracle", models)
    chosen_oracle, chosen_lag = [], []
    for tau in schedule:
        oracle.reveal(tau)
        lag.reveal(tau)
        chosen_oracle.append(oracle.choose())
        chosen_lag.append(lag.choose())
    assert chosen_oracle == schedule
    assert chosen_lag[1:] == schedule[:-1]


def test_bayes_tomop_drops_its_reasoning_flag_after_a_losing_window(models):
    detector = BayesToMoP(models)
    assert detector.reasoning and detector.delta == pytest.approx(0.64)
    for _ in range(detector.window):
        policy = detector.choose()
        detector.update(EpisodeSignals(policy=policy, reward=-30.0, caught=True))
    assert detector.reasoning and len(detector.outcomes) == detector.window
    assert detector.c1 < 0.01
    detector.choose()
    assert not detector.reasoning
    b0 = detector.belief()
    assert np.isfinite(b0).all() and b0.sum() == pytest.approx(1.0)


def test_bpr_plus_counts_episodes_no_model_explains(models):
    detector = make_detector("bpr-plus", models)
    for _ in range(3):
        detector.update(EpisodeSignals(policy=0, reward=200.0, caught=False))
    assert detector.novelty_events == 1
    detector.update(EpisodeSignals(policy=0, reward=9.5, caught=False))
    assert detector.novelty_events == 1


def test_schedule_paper_order_and_seeded_draws():
    from detection.schedule import default_order, order_indices, schedule

    rng = np.random.default_rng(0)
    names = ["vertical", "horizontal", "clockwise", "counterclockwise"]
    paper = schedule(100, 10, 4, rng, order=default_order(10, names))
    # Section 4.3: tau_2, tau_3, tau_1, tau_3, tau_4, tau_1, tau_4, tau_1, tau_3, tau_1.
    assert paper[::10].tolist() == [1, 2, 0, 2, 3, 0, 3, 0, 2, 0] and (paper[:10] == 1).all()
    # Types are named: a library in another order plays the same policies.
    reordered = ["clockwise", "vertical", "counterclockwise", "horizontal"]
    again = schedule(100, 10, 4, rng, order=default_order(10, reordered))
    assert [reordered[k] for k in again] == [names[k] for k in paper]
    assert default_order(4, names) is None and default_order(10, [*names, "ambush"]) is None
    with pytest.raises(ValueError, match="no pair for opponent 'ambush'"):
        order_indices(["vertical", "ambush"], names)
    a = schedule(100, 4, 4, np.random.default_rng(5))
    b = schedule(100, 4, 4, np.random.default_rng(5))
    assert np.array_equal(a, b) and len(a) == 100
    segments = a[::4]
    assert (segments[1:] != segments[:-1]).all() and set(segments.tolist()) == {0, 1, 2, 3}
    assert schedule(10, 3, 4, rng, order=[3, 1]).tolist() == [3, 3, 3, 1, 1, 1, 3, 3, 3, 1]
    with pytest.raises(ValueError, match="at least 1"):
        schedule(100, 0, 4, rng)


def test_sighting_log_likelihoods_are_tempered_sums_per_world():
    from detection.sighting_networks import MAX_FACTORS, SightingModels

    rho = SightingModels(N, scale=4.0, seed=0)
    rng = np.random.default_rng(1)
    worlds = np.array([0] * 3 + [2] * 25)
    features = rng.normal(size=(28, 4)).astype(np.float32)
    actions = rng.integers(5, size=28)
    l_t = rho.log_likelihoods(worlds, features, actions, 3)
    logp = rho.log_probs(features)[:, np.arange(28), actions]  # (n_types, 28)
    assert np.allclose(l_t[0], logp[:, :3].sum(axis=1))
    assert np.array_equal(l_t[1], np.zeros(N))  # no sighting: plain BPR+
    assert np.allclose(l_t[2], logp[:, 3:].sum(axis=1) * MAX_FACTORS / 25)


def test_split_reward_likelihood_by_hand(models):
    # Policy 1 played: p_win = (0.1, 0.8, 0.1, 0.1); caught rewards N(-20, 15^2), but N(5, 2^2)
    # for tau_2. log N(x; m, s) = -((x - m) / s)^2 / 2 - log s - log(2 pi) / 2.
    won = models.reward_log_likelihood(10.0, False, 1)
    assert won == pytest.approx(np.log([0.1, 0.8, 0.1, 0.1]), abs=1e-12)
    c = 0.5 * math.log(2 * math.pi)
    off = math.log(0.9) - 0.5 * (23.0 / 15.0) ** 2 - math.log(15.0) - c
    own = math.log(0.2) - 0.5 * 1.0 - math.log(2.0) - c
    lost = models.reward_log_likelihood(3.0, True, 1)
    assert lost == pytest.approx([off, own, off, off], abs=1e-12)
    gaussian = models.reward_log_likelihood(3.0, True, 1, "gaussian")
    assert np.array_equal(gaussian, models.performance.log_likelihood(3.0, 1))
    with pytest.raises(ValueError, match="unknown reward likelihood 'tobit'"):
        models.reward_log_likelihood(3.0, True, 1, "tobit")
    with pytest.raises(ValueError, match="unknown reward likelihood 'tobit'"):
        make_detector("bayes-lab-a", models, reward_likelihood="tobit")


def test_an_uncaught_episode_moves_the_belief_by_the_win_probabilities_alone(models):
    # From the uniform belief, one uncaught episode of policy 1: beta ∝ p_win(., 1); the
    # Gaussian P would also weigh each type by how narrow its Gaussian is at u = U_max.
    flat = replace(models, performance=_model(9.5, 9.5, 1.0, 1.0))
    detector = make_detector("bpr-plus", flat)
    detector.update(EpisodeSignals(policy=1, reward=10.0, caught=False))
    assert detector.belief() == pytest.approx(np.array([0.1, 0.8, 0.1, 0.1]) / 1.1, abs=1e-12)
    paper = make_detector("bpr-plus", flat, reward_likelihood="gaussian")
    paper.update(EpisodeSignals(policy=1, reward=10.0, caught=False))
    assert paper.belief() == pytest.approx(np.full(N, 0.25), abs=1e-12)


def test_the_belief_is_a_fresh_copy_that_follows_every_update(models):
    detector = make_detector("bpr-plus", models)
    first = detector.belief()
    first[:] = 0.0  # the caller's copy: the detector's belief is untouched
    assert detector.belief() == pytest.approx(np.full(N, 0.25), abs=1e-12)
    detector.update(EpisodeSignals(policy=1, reward=10.0, caught=False))
    assert detector.belief() == pytest.approx(
        np.exp(detector.log_belief) / np.exp(detector.log_belief).sum(), abs=1e-12)
    assert not np.allclose(detector.belief(), 0.25)


def test_fit_caught_reward_by_hand():
    from detection.offline import fit_caught_reward

    rewards = np.array([[[10.0, 10.0, 10.0, 4.0], [10.0, 2.0, 6.0, 10.0]]])
    caught = rewards < 10.0
    p_win, lost = fit_caught_reward(rewards, caught, std_floor=0.1)
    assert p_win == pytest.approx(np.array([[4 / 6, 3 / 6]]), abs=1e-12)
    # Pair 1 was caught once: it takes the Gaussian of all caught episodes, u = 4, 2, 6.
    assert lost.mean == pytest.approx(np.array([[4.0, 4.0]]), abs=1e-12)
    assert lost.std == pytest.approx(np.array([[math.sqrt(8 / 3), 2.0]]), abs=1e-12)
