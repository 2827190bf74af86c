"""Episodes of library policies against the scripted predators, and the signals read from them.

Shared by the offline stage (Algorithm 1, fitting the Gaussians) and the online experiment
(Algorithm 2): both play batches of episodes in `sim.vector`, each world with its own response
policy, and turn every episode into u (episodic reward), w (reconstruction accuracy), q
(planning similarity) and the predator moves the prey saw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from learning.agent import Agent
from learning.networks import OpponentModel, pad_rows
from sim.actions import STANDBY
from sim.scenario import PREY_POSITION, predator_positions
from sim.vector import VectorPredatorPrey


@dataclass(frozen=True)
class PlayedEpisodes:
    """One episode in each of N worlds; time-major arrays."""

    obs: np.ndarray
    """(T + 1, N, 14) float32 the prey's observations o_0..o_T."""
    actions: np.ndarray
    """(T, N) the prey's actions."""
    predator_actions: np.ndarray
    """(T, N, 3) the predators' actions (ground truth; never given to a detector unless it
    observes them, as Bayes-Lab (A) does)."""
    rewards: np.ndarray
    """(T, N) the prey's rewards."""
    collisions: np.ndarray
    """(T, N, 3) which predators touched the prey at each step."""
    vision: np.ndarray
    """(T + 1, N, 3) which predators the prey saw in o_t."""
    positions: np.ndarray
    """(T + 1, N, 6, 2) float64 true positions of the prey, predators 0-2 and obstacles 0-1."""
    start: VectorPredatorPrey | None
    """A fork of the worlds `start_worlds` at the episode's start (env_p of the planning
    method), if asked for."""
    start_worlds: np.ndarray
    means: np.ndarray | None = None
    """(T, N, latent) float32 the mean of q(z | o_0..o_t, a_<t) that the agent of world i read
    when it acted at step t (its own opponent model's; `means_of`), if the play kept it."""
    means_of: np.ndarray | None = None
    """(N,) the agents index of the model whose `means` row i holds (-1: none)."""

    @property
    def episodic_rewards(self) -> np.ndarray:
        """(N,) u, summed step after step: `sum(axis=0)` sums a one-world batch pairwise, which
        rounds differently from the same world in a wider batch."""
        return np.cumsum(self.rewards, axis=0)[-1]

    @property
    def caught(self) -> np.ndarray:
        """(N,) whether any predator touched the prey during the episode."""
        return self.collisions.any(axis=(0, 2))

    def select(self, rows: np.ndarray, forked: np.ndarray | None = None) -> PlayedEpisodes:
        """The episodes of worlds `rows` (with repeats: as every world saw them, for observers),
        without the start's fork; `forked` marks the selected worlds whose planning world is
        drawn (their rows of `planning_prey_positions`, in order)."""
        start_worlds = np.flatnonzero(forked) if forked is not None else np.zeros(0, np.int64)
        return PlayedEpisodes(self.obs[:, rows], self.actions[:, rows],
                              self.predator_actions[:, rows], self.rewards[:, rows],
                              self.collisions[:, rows], self.vision[:, rows],
                              self.positions[:, rows], None, start_worlds,
                              None if self.means is None else self.means[:, rows],
                              None if self.means_of is None else self.means_of[rows])


def play_episodes(
    vec: VectorPredatorPrey,
    agents: Sequence[Agent],
    policies: np.ndarray,
    seeds: Sequence[int],
    opponents: Sequence[str],
    *,
    fork_worlds: Sequence[int] | None = None,
    step_opponents: Sequence[Sequence[str]] | None = None,
) -> PlayedEpisodes:
    """Play one episode in every world of `vec`, world i with `agents[policies[i]]`.

    Args:
        vec: the worlds (reset here with `seeds` and `opponents`).
        agents: one agent per library policy.
        policies: (N,) index of the policy each world plays.
        seeds: (N,) world seeds.
        opponents: (N,) the predators' policy in each world.
        fork_worlds: these worlds are also forked at the start (for `planning_similarity`).
        step_opponents: (N, T) the predators' policy at every step, when they switch within
            the episode (`opponents` is then its first column).
    """
    obs, info = vec.reset(seed=list(seeds), options={"opponent": list(opponents)})
    fork_rows = np.array([] if fork_worlds is None else fork_worlds, dtype=np.int64)
    start = vec.fork(fork_rows) if len(fork_rows) else None
    groups = [(j, np.flatnonzero(policies == j)) for j in range(len(agents))]
    groups = [(j, rows) for j, rows in groups if len(rows)]
    for j, rows in groups:
        agents[j].reset(len(rows))
    latent = {a.model.config.latent_dim if isinstance(a, Agent) else None for a in agents}
    log = EpisodeLog(vec, obs, info["vision"], latent_dim=latent.pop() if len(latent) == 1
                     else None)  # kept for the reconstructions, where every agent has them
    if log.means is not None:
        for j, rows in groups:
            log.means_of[rows] = j
    by_step = None if step_opponents is None else np.array(step_opponents).T  # (T, N)
    for t in range(vec.config.episode_steps):
        if by_step is not None and t and (by_step[t] != by_step[t - 1]).any():
            vec.switch_opponents(list(by_step[t]))
        for j, rows in groups:
            log.actions[t, rows] = agents[j].act(log.obs[t, rows])
            if log.means is not None:
                log.means[t, rows] = agents[j].latest_mean
        log.step(vec, t)
    return log.played(start, fork_rows)


class EpisodeLog:
    """The arrays of one `PlayedEpisodes` of the worlds of `vec`, filled step by step while it
    plays (by `play_episodes` and by the step-level player, `detection.step_play`).

    Args:
        vec: the worlds, just reset: rows 0..num_envs - 1.
        obs: (N, 14) and vision: (N, 3), what the reset returned.
        capacity: rows to hold (N by default): worlds forked from these mid-episode take the
            rows after them (`fork`).
        latent_dim: if given, the log also holds the agents' means of q (`means`, filled by
            the player, and `means_of`), which spare the reconstructions their encoder.
    """

    def __init__(self, vec: VectorPredatorPrey, obs: np.ndarray, vision: np.ndarray,
                 capacity: int | None = None, latent_dim: int | None = None) -> None:
        steps, n = vec.config.episode_steps, vec.num_envs
        size = n if capacity is None else capacity
        self.means = (None if latent_dim is None
                      else np.empty((steps, size, latent_dim), dtype=np.float32))
        self.means_of = None if latent_dim is None else np.full(size, -1, dtype=np.int64)
        self.obs = np.empty((steps + 1, size, obs.shape[1]), dtype=np.float32)
        self.actions = np.empty((steps, size), dtype=np.int64)
        """The prey's actions: step t's row is written before `step(vec, t)`."""
        self.predator_actions = np.empty((steps, size, 3), dtype=np.int64)
        self.rewards = np.empty((steps, size))
        self.collisions = np.empty((steps, size, 3), dtype=bool)
        self.vision = np.empty((steps + 1, size, 3), dtype=bool)
        self.positions = np.empty((steps + 1, size, 6, 2))
        self.positions[:, :n, 4:] = vec.batch.obstacle_positions
        self.positions[0, :n, :4] = vec.batch.agent_positions
        self.obs[0, :n], self.vision[0, :n] = obs, vision

    def step(self, vec: VectorPredatorPrey, t: int,
             rows: slice | np.ndarray = slice(None)) -> dict[str, np.ndarray]:
        """Step `vec`, the worlds of `rows`, with the prey's actions of step t; keep what it
        returns; its info."""
        obs, reward, _, _, info = vec.step(self.actions[t, rows])
        self.obs[t + 1, rows], self.rewards[t, rows] = obs, reward
        self.vision[t + 1, rows] = info["vision"]
        self.predator_actions[t, rows] = info["predator_actions"]
        self.collisions[t, rows] = info["collisions"]
        self.positions[t + 1, rows, :4] = vec.batch.agent_positions
        return info

    def fork(self, sources: np.ndarray, rows: np.ndarray, t: int) -> None:
        """Rows `rows` start as copies of rows `sources` before step t: worlds forked there."""
        for a in (self.obs, self.vision):
            a[:t + 1, rows] = a[:t + 1, sources]
        for a in (self.actions, self.predator_actions, self.rewards, self.collisions):
            a[:t, rows] = a[:t, sources]
        self.positions[:t + 1, rows] = self.positions[:t + 1, sources]
        self.positions[t + 1:, rows, 4:] = self.positions[t + 1:, sources, 4:]

    def played(self, start: VectorPredatorPrey | None = None,
               start_worlds: np.ndarray | None = None,
               count: int | None = None) -> PlayedEpisodes:
        """The episodes of the first `count` rows (all by default), with the fork of their
        start if there is one."""
        arrays = (self.obs, self.actions, self.predator_actions, self.rewards, self.collisions,
                  self.vision, self.positions)
        return PlayedEpisodes(*(a[:, :count] for a in arrays), start,
                              np.zeros(0, np.int64) if start_worlds is None else start_worlds,
                              None if self.means is None else self.means[:, :count],
                              None if self.means_of is None else self.means_of[:count])


@torch.no_grad()
def reconstruct_actions(model: OpponentModel, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """x's most probable predator actions at every step of N episodes, from the prey's own
    trajectory only (as `learning.agent.Agent.reconstruct`, batched).

    Args:
        obs: (T, N, 14) the prey's observations o_0..o_{T-1}.
        actions: (T, N) the prey's actions.

    Returns:
        (T, N, 3) int64 reconstructed predator actions a*_{-1,recon}.
    """
    return decoded_actions(model, encoded_means(model, obs, actions))


@torch.no_grad()
def decoded_actions(model: OpponentModel, means: torch.Tensor | np.ndarray) -> np.ndarray:
    """(T, N, 3) int64 x's most probable predator actions decoded from (T, N, latent) means
    of its q(z | phi)."""
    z = torch.as_tensor(means)
    n = z.shape[1]  # the networks run on MIN_ROWS worlds at least (learning.networks.MIN_ROWS)
    return (model.decode_actions(pad_rows(z, 1))[:, :n].argmax(-1).numpy()
            .astype(np.int64))


@torch.no_grad()
def encoded_means(model: OpponentModel, obs: np.ndarray, actions: np.ndarray) -> torch.Tensor:
    """(T, N, latent) the means of x's q(z | phi), the encoder run over each episode from its
    start (o_t with the previous action a_{t-1})."""
    n = obs.shape[1]
    o = pad_rows(torch.as_tensor(obs, dtype=torch.float32), 1)
    a = pad_rows(torch.as_tensor(actions, dtype=torch.int64), 1)
    prev = torch.cat([torch.full_like(a[:1], -1), a[:-1]])
    return model.encode(o, prev, model.initial_state(o.shape[1]))[0][:, :n]


def reconstructions(
    agents: Sequence[Agent], episodes: PlayedEpisodes, models_of: np.ndarray,
    every_model: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Each world's reconstruction by its own opponent model, and every model's accuracy.

    Each model x runs once, over the worlds that read it: a world's bits do not depend on the
    worlds beside it in a batch (`learning.networks.MIN_ROWS`). Where the play kept x's means
    (`PlayedEpisodes.means`: the model of the agent that played), x only decodes them: a GRU
    run over an episode rounds as the same steps one by one.

    Args:
        models_of: (N,) the `agents` index of the model that reconstructs world i (-1: none).
        every_model: (N,) bool the worlds that every model reconstructs (none by default).

    Returns:
        (T, N, 3) reconstructed predator actions by each world's own model (all -1 where
        models_of is -1), and (N, n_x) the reconstruction accuracy w of every model x of the
        library on the worlds `every_model` (NaN on the others).
    """
    n = episodes.actions.shape[1]
    every = np.zeros(n, dtype=bool) if every_model is None else np.asarray(every_model, bool)
    kept = np.full(n, -1) if episodes.means_of is None else episodes.means_of
    own_reconstruction = np.full_like(episodes.predator_actions, -1)
    accuracies = np.full((n, len(agents)), np.nan)
    for x, agent in enumerate(agents):
        rows = np.flatnonzero((models_of == x) | every)
        if not len(rows):
            continue
        known = kept[rows] == x
        means = torch.empty((len(episodes.actions), len(rows),  # a torch allocation, as
                             agent.model.config.latent_dim)).numpy()  # the encoder's output
        if known.any():
            means[:, known] = episodes.means[:, rows[known]]
        if not known.all():
            mine = rows[~known]
            means[:, ~known] = encoded_means(agent.model, episodes.obs[:-1, mine],
                                             episodes.actions[:, mine]).numpy()
        recon = decoded_actions(agent.model, means)
        own, all_of = models_of[rows] == x, every[rows]
        own_reconstruction[:, rows[own]] = recon[:, own]
        accuracies[rows[all_of], x] = (recon[:, all_of] == episodes.predator_actions[
            :, rows[all_of]]).mean(axis=(0, 2))
    return own_reconstruction, accuracies


def reconstruction_accuracy(episodes: PlayedEpisodes, reconstructed: np.ndarray) -> np.ndarray:
    """(N,) w: fraction of the predators' real actions the reconstruction recovered."""
    return (reconstructed == episodes.predator_actions).mean(axis=(0, 2))


def planning_similarity(
    episodes: PlayedEpisodes, reconstructed: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """q of the forked worlds (`episodes.start_worlds`): the paper's planning signal
    (Algorithm 1, lines 11-16).

    env_p, a fork of the worlds at the episode's start, replays the prey's real actions with the
    predators taking the reconstructed actions; q is the mean squared error between the prey's
    observations o_{1..T} in env_p and in the real episode (env_b), over steps and the 14
    numbers. Smaller is more similar. Consumes `episodes.start`.

    Args:
        reconstructed: (T, N, 3) reconstructed predator actions of all N worlds.

    Returns:
        (M,) q of the M = len(start_worlds) worlds, and (T, M, 2) the prey's positions in env_p
        (the planning world's prediction, to be drawn beside the real trajectory).
    """
    if episodes.start is None:
        raise ValueError("planning similarity needs the episodes' start (fork_worlds)")
    parallel, rows = episodes.start, episodes.start_worlds
    error = np.zeros(parallel.num_envs)
    predicted = np.empty((len(episodes.actions), len(rows), 2))
    for t in range(len(episodes.actions)):
        obs, _, _, _, _ = parallel.step_joint(episodes.actions[t, rows], reconstructed[t, rows])
        predicted[t] = parallel.batch.agent_positions[:, 0]
        diff = obs.astype(np.float64) - episodes.obs[t + 1, rows]
        error += (diff * diff).mean(axis=1)
    return error / len(episodes.actions), predicted


def sightings(episodes: PlayedEpisodes, speed_step: float) -> tuple[np.ndarray, ...]:
    """The predator moves the prey saw in `episodes` (`sightings_in`)."""
    return sightings_in(episodes.obs, episodes.vision, speed_step)


def sightings_in(obs: np.ndarray, vision: np.ndarray, speed_step: float) -> tuple[np.ndarray, ...]:
    """The predator moves the prey saw: a predator visible in o_t and o_{t+1}, its action read
    off its displacement (the dominant axis; standby below a third of a full move).

    Args:
        obs: (T + 1, N, 14) the prey's observations.
        vision: (T + 1, N, 3) which predators it saw in each.
        speed_step: the distance a predator's move covers in one step (m).

    Returns:
        (world index, features (M, 4): predator position and its offset to the prey in o_t,
        inferred action (M,)), one row per sighting.
    """
    seen = vision[:-1] & vision[1:]  # (T, N, 3)
    t, world, k = np.nonzero(seen)
    before, after = obs[t, world], obs[t + 1, world]
    position = predator_positions(before)[np.arange(len(k)), k]
    move = predator_positions(after)[np.arange(len(k)), k] - position
    horizontal = np.abs(move[:, 0]) > np.abs(move[:, 1])
    action = np.where(horizontal, np.where(move[:, 0] > 0, 1, 3), np.where(move[:, 1] > 0, 0, 2))
    action = np.where(np.abs(move).max(axis=1) < speed_step / 3, STANDBY, action)
    features = np.concatenate([position, before[:, PREY_POSITION] - position], axis=1)
    return world, features.astype(np.float32), action.astype(np.int64)
