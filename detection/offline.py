"""Algorithm 1: fit the offline models P, Omega, Theta (and Deep BPR+'s rho) for a library.

For every tau_i and every library pair (pi_j, x_j), K episodes of pi_j against tau_i give K
samples of the episodic reward u, of x_j's reconstruction accuracy w and of the planning
similarity q; a Gaussian is fitted to each (48 in all, with stated std floors). For the
belief's reading of u (`OfflineModels.reward_log_likelihood`), the probability that the prey is
never caught and a Gaussian of u over the episodes in which it is are fitted too. The
reconstruction accuracy of every other x of the library is fitted too (Omega(W | tau, pi, x) for
all x: 64 Gaussians, for the `bayes-lab-a-all` detector). The same episodes
train Deep BPR+'s opponent models on what the prey saw, and fit the synced planning world's move
noise and its opponent models from the true moves of the predators the prey saw
(`detection.planning`, `detection.move_networks`), and how often the prey sees no predator move
in an episode (the novelty test's evidence). Everything is stored in the library's
`extras["offline"]`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

from detection.gaussian import fit_gaussian
from detection.ideal import move_probabilities
from detection.move_networks import MoveModels, fit_move_models
from detection.planning import (
    PROBABILITY_FLOOR,
    candidate_moves,
    fit_move_noise,
    seen_moves,
)
from detection.rollouts import (
    planning_similarity,
    play_episodes,
    reconstruction_accuracy,
    reconstructions,
    sightings,
)
from detection.sighting_networks import SightingModels
from detection.signal_models import OfflineModels, SignalModel
from learning.infra.processes import torch_threads
from learning.library import MAX_LAYER_WIDTH, Library
from sim.actions import N_ACTIONS
from sim.vector import VectorPredatorPrey

STD_FLOORS = {"reward": 0.1, "accuracy": 0.01, "similarity": 1e-3}
"""Smallest std of each fitted Gaussian: one uncaught step's reward (0.1), one point of accuracy
(0.01) and 1e-3 m^2 of observation error; a pair that always gives the same value would
otherwise have a zero variance."""

_OFFLINE = 11  # seed-tree branch of the offline episodes (training and evaluation use others)


@dataclass(frozen=True)
class OfflineConfig:
    """How the offline models are fitted."""

    episodes: int = 100
    """K: episodes per (tau, pi) pair."""
    seed: int = 0
    """Seed of the episodes' world layouts and of the sighting models' weights."""


def fit_caught_reward(
    rewards: np.ndarray, caught: np.ndarray, std_floor: float
) -> tuple[np.ndarray, SignalModel]:
    """The "split" reward model of `OfflineModels.reward_log_likelihood` from K episodes a pair.

    Args:
        rewards: (n_tau, n_pi, K) episodic rewards u.
        caught: (n_tau, n_pi, K) bool, whether the prey was caught in the episode.
        std_floor: the smallest std of the caught episodes' Gaussians.

    Returns:
        (n_tau, n_pi) p_win = (wins + 1) / (K + 2), and the Gaussians of u over each pair's
        caught episodes. A pair caught fewer than twice gets the Gaussian of all the caught
        episodes of the library (of all its episodes, if fewer than two were caught).
    """
    k = rewards.shape[2]
    win_probability = ((~caught).sum(axis=2) + 1.0) / (k + 2.0)
    pooled = fit_gaussian(rewards[caught] if caught.sum() >= 2 else rewards, std_floor)
    mean, std = np.empty(rewards.shape[:2]), np.empty(rewards.shape[:2])
    for index in np.ndindex(*rewards.shape[:2]):
        lost = rewards[index][caught[index]]
        fit = fit_gaussian(lost, std_floor) if len(lost) >= 2 else pooled
        mean[index], std[index] = fit.mean, fit.std
    return win_probability, SignalModel(mean, std)


def offline_seeds(seed: int, tau: int, n: int) -> list[int]:
    """World seeds of the offline episodes against tau_i (a branch of their own)."""
    sequence = np.random.SeedSequence(seed, spawn_key=(_OFFLINE, tau))
    return [int(s) for s in sequence.generate_state(n, np.uint32)]


@torch_threads(1)
def fit_offline(library: Library, config: OfflineConfig, *, progress: bool = True) -> dict:
    """Play Algorithm 1 and return the JSON-ready `extras["offline"]` entry (also stored in the
    library object): the models, Deep BPR+'s sighting models, and the raw per-pair summaries."""
    names = library.names
    n, k = len(names), config.episodes
    agents = [library[name].agent() for name in names]
    world = library.world
    samples = {s: np.zeros((n, n, k)) for s in ("reward", "accuracy", "similarity")}
    samples["caught"] = np.zeros((n, n, k), dtype=bool)
    samples["unseen"] = np.zeros((n, n, k), dtype=bool)
    samples["library_accuracy"] = np.zeros((n, n, k, n))
    sight_features, sight_actions = [], []
    planned = []  # per tau: (observations, the synced planning world's candidates, true moves)
    for i in tqdm(range(n), desc="offline models (per tau)", disable=not progress):
        policies = np.repeat(np.arange(n), k)  # world j * K + e plays pi_j
        seeds = offline_seeds(config.seed, i, k) * n  # every pi meets the same K layouts
        vec = VectorPredatorPrey(n * k, opponent=names[i], config=world)
        episodes = play_episodes(vec, agents, policies, seeds, [names[i]] * (n * k),
                                 fork_worlds=range(n * k))
        recon, library_accuracy = reconstructions(agents, episodes, policies,
                                                  np.ones(n * k, dtype=bool))
        signals = {"reward": episodes.episodic_rewards,
                   "accuracy": reconstruction_accuracy(episodes, recon),
                   "similarity": planning_similarity(episodes, recon)[0],
                   "caught": episodes.caught,
                   "unseen": ~seen_moves(episodes.obs, world).any(axis=(0, 2)),
                   "library_accuracy": library_accuracy}
        for name, values in signals.items():
            samples[name][i] = values.reshape(n, k, *values.shape[1:])
        _, features, actions = sightings(episodes, world.predator_speed * world.dt)
        sight_features.append(features)
        sight_actions.append(actions)
        planned.append((episodes.obs, candidate_moves(episodes.obs, episodes.actions, world),
                        episodes.predator_actions))

    def model(signal: str, floor: str) -> SignalModel:
        x = samples[signal]  # (n_tau, n_pi, K) or, one value per opponent model, (..., K, n_x)
        per_x = x if x.ndim == 4 else x[..., None]
        fits = [[[fit_gaussian(per_x[i, j, :, m], STD_FLOORS[floor])
                  for m in range(per_x.shape[3])] for j in range(n)] for i in range(n)]
        mean = np.array([[[g.mean for g in cell] for cell in row] for row in fits])
        std = np.array([[[g.std for g in cell] for cell in row] for row in fits])
        return SignalModel(mean, std) if x.ndim == 4 else SignalModel(mean[..., 0], std[..., 0])

    obs, candidates, true_moves = (np.concatenate(part, axis=1)
                                   for part in zip(*planned, strict=True))
    move_noise = fit_move_noise(candidates, obs, true_moves, world)
    move_models, move_losses = fit_move_models(
        [o[:-1] for o, _, _ in planned], [seen_moves(o, world) for o, _, _ in planned],
        [a for _, _, a in planned], world.half_size, seed=config.seed)
    win_probability, caught_reward = fit_caught_reward(samples["reward"], samples["caught"],
                                                       STD_FLOORS["reward"])
    models = OfflineModels(model("reward", "reward"), model("accuracy", "accuracy"),
                           model("similarity", "similarity"),
                           model("library_accuracy", "accuracy"),
                           win_rate=1.0 - samples["caught"].mean(axis=2),
                           u_max=0.1 * world.episode_steps, win_probability=win_probability,
                           caught_reward=caught_reward, move_noise=move_noise,
                           move_models=move_models,
                           unseen_probability=(samples["unseen"].sum(axis=2) + 1.0) / (k + 2.0))
    rho = SightingModels(n, world.half_size, seed=config.seed)
    losses = rho.fit(sight_features, sight_actions)
    entry = {"config": asdict(config), "std_floors": STD_FLOORS, "models": models.to_dict(),
             "sightings": rho.to_dict(), "sighting_counts": [len(a) for a in sight_actions],
             "sighting_losses": losses, "move_losses": move_losses}
    library.extras["offline"] = entry
    return entry


SIGNAL_AXES = {"performance": 2, "accuracy": 2, "similarity": 2, "caught_reward": 2,
               "library_accuracy": 3}
"""The stored Gaussians (`OfflineModels`' `SignalModel`s) and how many axes of n_types each
of their `mean` and `std` has: (tau, pi), or (tau, pi, x)."""

TABLES = ("win_rate", "win_probability")
"""The stored (n_types, n_types) tables of `OfflineModels`."""

OPTIONAL_TABLES = ("unseen_probability",)
"""The stored (n_types, n_types) tables of `OfflineModels` that a library may lack."""


def _check_shape(value: object, shape: tuple[int, ...], field: str) -> None:
    """A one-line ValueError naming `field` unless `value` is an array of numbers of `shape`."""
    try:
        found = np.asarray(value, dtype=np.float64).shape
    except (TypeError, ValueError):
        raise ValueError(f"{field} is not an array of numbers") from None
    if found != shape:
        raise ValueError(f"{field} has shape {found}, expected {shape}")


def _network_shapes(inputs: int, hidden: int) -> dict[str, tuple[int, ...]]:
    """The state dict's shapes of one of `SightingModels`' networks: Linear(inputs, hidden),
    Tanh, Linear(hidden, hidden), Tanh, Linear(hidden, 5)."""
    return {"0.weight": (hidden, inputs), "0.bias": (hidden,), "2.weight": (hidden, hidden),
            "2.bias": (hidden,), "4.weight": (N_ACTIONS, hidden), "4.bias": (N_ACTIONS,)}


def _check_networks(data: dict, n_types: int, inputs: int, field: str) -> None:
    """Check stored `SightingModels` (or `MoveModels`) before any network is built: one
    network per type, `hidden` from 1 to `learning.library.MAX_LAYER_WIDTH`, every weight of
    its network's shape."""
    hidden = data["hidden"]
    if type(hidden) is not int or not 1 <= hidden <= MAX_LAYER_WIDTH:
        raise ValueError(f"{field}.hidden must be an integer from 1 to {MAX_LAYER_WIDTH}, got "
                         f"{hidden!r}")
    weights = data["weights"]
    if not isinstance(weights, list) or len(weights) != n_types:
        count = len(weights) if isinstance(weights, list) else "no list of"
        raise ValueError(f"{field}.weights holds {count} networks, expected one per type "
                         f"({n_types})")
    shapes = _network_shapes(inputs, hidden)
    for tau, network in enumerate(weights):
        if not isinstance(network, dict) or set(network) != set(shapes):
            raise ValueError(f"{field}.weights[{tau}] is not a network's weights "
                             f"({', '.join(shapes)})")
        for key, shape in shapes.items():
            _check_shape(network[key], shape, f"{field}.weights[{tau}][{key!r}]")


def check_offline_shapes(entry: dict, n_types: int) -> None:
    """Check the shapes of a library's stored offline models (`fit_offline`'s entry) against
    its number of types, before any of them is built.

    Raises:
        ValueError: one line naming the first field of the wrong shape or size.
        KeyError, TypeError: a field is missing or of the wrong kind.
    """
    models, field = entry["models"], "extras.offline.models"
    for name, axes in SIGNAL_AXES.items():
        for part in ("mean", "std"):
            _check_shape(models[name][part], (n_types,) * axes, f"{field}.{name}.{part}")
    for name in (*TABLES, *(name for name in OPTIONAL_TABLES if name in models)):
        _check_shape(models[name], (n_types, n_types), f"{field}.{name}")
    _check_shape(models["u_max"], (), f"{field}.u_max")
    if "move_models" in models:
        _check_networks(models["move_models"], n_types, MoveModels.inputs,
                        f"{field}.move_models")
    _check_networks(entry["sightings"], n_types, SightingModels.inputs,
                    "extras.offline.sightings")


@dataclass(frozen=True)
class OfflineContext:
    """What the online stage reads of the offline one: the library, its offline models and
    Deep BPR+'s sighting networks."""

    library: Library
    models: OfflineModels
    sightings: SightingModels

    @classmethod
    def of(cls, library: Library) -> OfflineContext:
        """The context of a library, its offline models loaded and checked (`load_offline`)."""
        return cls(library, *load_offline(library))

    def move_models_of(self, signal: str, obs: np.ndarray,
                       seen: np.ndarray) -> tuple[np.ndarray, float]:
        """(n_tau, ..., 3, 5) the move probabilities that score the seen moves of `signal` from
        (..., 14) observations, and their floor: the opponent models' ("moves", only of the
        predators `seen` (..., 3), floored by PROBABILITY_FLOOR) or the scripted policies'
        ("ideal", unfloored)."""
        if signal == "moves":
            return self.models.move_models.move_probabilities(obs, seen), PROBABILITY_FLOOR
        return move_probabilities(obs, self.library.names, self.library.world), 0.0


def load_offline(library: Library) -> tuple[OfflineModels, SightingModels]:
    """The offline models stored in a library, their shapes checked first against the
    library's number of types (`check_offline_shapes`); a clear one-line ValueError when it has
    none or they are malformed."""
    entry = library.extras.get("offline")
    if entry is None:
        raise ValueError("the library has no offline models: run `bayeslab offline` on it first")
    try:
        check_offline_shapes(entry, len(library.names))
        return (OfflineModels.from_dict(entry["models"]),
                SightingModels.from_dict(entry["sightings"]))
    except (KeyError, TypeError, ValueError) as error:
        raise ValueError(f"the library's offline models are malformed ({error})") from None
