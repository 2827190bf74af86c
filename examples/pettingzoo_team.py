"""A predator team trained on the PettingZoo API of this world, and the opponent plugin that
plays it.

Run as a script, it trains one small policy network that all three predators share (the
14-number observation of one predator -> logits over its 5 moves, `sim.actions`) with A2C, on
episodes of `sim.multiagent.parallel_env()` against a prey that moves uniformly at random, and
saves the network's weights (a `state_dict`):

    python examples/pettingzoo_team.py --episodes 4000 --seed 0 --out team.pt

Imported as an opponent plugin, it registers the saved team as the opponent `pettingzoo-team`
(`sim.opponents.register_team`), read from the file that `BAYESLAB_TEAM_WEIGHTS` names, or
from `team.pt` in the current folder where that variable is not set; without either file it
registers nothing. Every command then plays it as any other opponent:

    bayeslab demo --opponent-plugin examples/pettingzoo_team.py
    bayeslab evaluate --opponent-plugin examples/pettingzoo_team.py --novel pettingzoo-team \\
        --runs 1 --intervals 10 --out runs/team

Every process that loads the plugin (each worker of `evaluate`) reads the weights file, so it
must be reachable from each of them.

The predators learn from the env's team reward (+1, +5, +10 per step for 1, 2, 3 predators
touching the prey, -0.1 otherwise) plus a potential-based shaping term, `SHAPING` times
d(o) - GAMMA d(o'), with d a predator's distance to the prey (Ng, Harada and Russell 1999: it
leaves the best team unchanged). Predators that move at random almost never touch the prey, so
the env's reward alone gives the gradient next to nothing to follow. The returns printed are the
env's alone.

The network reads the predators' observations without their own velocities
(`positions_only`), so the team's moves are a function of the bodies' positions.

Training is seeded by `--seed` alone: the network's initial weights and the predators' sampled
moves come from PyTorch's generator, seeded inside `torch.random.fork_rng`, the layouts from
`reset(seed=...)`, the prey's moves from `numpy.random.default_rng`; the same seed gives the
same weights, byte for byte, on the same machine. The registered team is stateless and
deterministic given its inputs: each predator samples its move from the network's
probabilities by the world's own noise (`uses_noise=True`), and the network runs without
gradients, on one thread and on `learning.networks.MIN_ROWS` rows or more (`pad_rows`), so a
world's moves do not depend on how many worlds share its batch.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torch import nn

from learning.infra.processes import torch_threads
from learning.networks import pad_rows
from sim.actions import N_ACTIONS
from sim.opponents import moves_by_noise, register_team
from sim.scenario import PREDATOR_OBS_DIM

if TYPE_CHECKING:  # sim.multiagent needs the pettingzoo extra; the plugin does not
    from sim.multiagent import PredatorPreyParallelEnv

NAME = "pettingzoo-team"
"""The opponent's name in every command."""
WEIGHTS_VARIABLE = "BAYESLAB_TEAM_WEIGHTS"
"""The environment variable that names the weights file the plugin loads."""
DEFAULT_WEIGHTS = "team.pt"
"""The weights file the plugin loads where the variable is not set (in the current folder)."""

HIDDEN = 64  # units of each hidden layer
ENVS = 8  # episodes played side by side, one update of the networks per batch of them
GAMMA = 0.99  # discount of the predators' return
GAE_LAMBDA = 0.9  # generalised advantage estimation's trade of bias for variance
LEARNING_RATE = 3e-3
ENTROPY_COEF = 0.01  # weight of the entropy bonus, which keeps the moves varied early on
SHAPING = 1.0  # weight of the distance shaping (per metre)


def mlp(n_out: int) -> nn.Sequential:
    """A predator's observation (14,) -> n_out numbers: the policy's logits or the value."""
    return nn.Sequential(nn.Linear(PREDATOR_OBS_DIM, HIDDEN), nn.Tanh(),
                         nn.Linear(HIDDEN, HIDDEN), nn.Tanh(), nn.Linear(HIDDEN, n_out))


# Training on the PettingZoo env ------------------------------------------------------------

def positions_only(observations: np.ndarray) -> np.ndarray:
    """(..., 14) predator observations with the predator's own velocity (entries 2 and 3)
    zeroed: the team reads positions only, so its move probabilities are a function of where
    the bodies are, which is what the ideal observer reads."""
    out = np.array(observations, dtype=np.float32)
    out[..., 2:4] = 0.0
    return out


def predator_observations(observations: list[dict[str, np.ndarray]]) -> torch.Tensor:
    """(E, 3, 14) the predators' observations of E envs, from each env's dict (positions
    only)."""
    from sim.multiagent import PREDATORS

    return torch.as_tensor(positions_only(np.stack([[obs[a] for a in PREDATORS]
                                                    for obs in observations])))


def play_batch(envs: list[PredatorPreyParallelEnv], policy: nn.Sequential,
               prey: np.random.Generator, seeds: list[int | None]
               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """One episode in each env, side by side: the predators sample their moves from `policy`
    (PyTorch's generator), the prey moves uniformly at random (`prey`).

    Returns:
        observations (T + 1, E, 3, 14), the last one after the last step; the predators'
        moves (T, E, 3); the team's rewards (T, E).
    """
    from sim.multiagent import PREDATORS, PREY

    observations = [env.reset(seed=seed)[0] for env, seed in zip(envs, seeds, strict=True)]
    seen, moves, rewards = [predator_observations(observations)], [], []
    while envs[0].agents:  # every episode lasts episode_steps steps
        with torch.no_grad():
            move = torch.multinomial(policy(seen[-1]).softmax(-1).flatten(0, 1), 1)
        move = move.reshape(len(envs), len(PREDATORS))
        reward = []
        for k, env in enumerate(envs):
            actions = dict(zip(PREDATORS, move[k].tolist(), strict=True))
            actions[PREY] = int(prey.integers(N_ACTIONS))
            observations[k], step_rewards, _, _, _ = env.step(actions)
            reward.append(step_rewards[PREDATORS[0]])  # the team's, the same for all three
        seen.append(predator_observations(observations))
        moves.append(move)
        rewards.append(reward)
    return torch.stack(seen), torch.stack(moves), torch.tensor(rewards)


def shaped_rewards(observations: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
    """(T, E, 3) each predator's reward to learn from: the team's plus SHAPING (d - GAMMA d'),
    d its distance to the prey before the step, d' after it."""
    distance = torch.linalg.vector_norm(observations[..., 4:6] - observations[..., 0:2], dim=-1)
    return rewards[..., None] + SHAPING * (distance[:-1] - GAMMA * distance[1:])


def advantages(rewards: torch.Tensor, values: torch.Tensor) -> torch.Tensor:
    """(T, ...) generalised advantage estimates from the rewards (T, ...) and the values
    (T + 1, ...) of every observation: the episodes are cut off by a time limit, not ended, so
    the last observation's value stands for what would follow."""
    deltas = rewards + GAMMA * values[1:] - values[:-1]
    out = torch.zeros_like(deltas)
    running = torch.zeros_like(deltas[0])
    for t in reversed(range(len(deltas))):
        running = deltas[t] + GAMMA * GAE_LAMBDA * running
        out[t] = running
    return out


def update(policy: nn.Sequential, critic: nn.Sequential, optimizer: torch.optim.Optimizer,
           observations: torch.Tensor, moves: torch.Tensor, rewards: torch.Tensor) -> None:
    """One A2C step on a batch of episodes: each predator's log-probability of its moves,
    weighted by their advantages; the critic V(o) regresses the returns they imply."""
    values = critic(observations)[..., 0]  # (T + 1, E, 3)
    gae = advantages(shaped_rewards(observations, rewards), values.detach())
    returns = gae + values[:-1].detach()
    dist = torch.distributions.Categorical(logits=policy(observations[:-1]))
    weights = (gae - gae.mean()) / (gae.std() + 1e-8)
    policy_loss = -(dist.log_prob(moves) * weights).mean()
    value_loss = 0.5 * ((values[:-1] - returns) ** 2).mean()
    loss = policy_loss + value_loss - ENTROPY_COEF * dist.entropy().mean()
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()


def train(episodes: int, seed: int) -> tuple[nn.Sequential, list[float]]:
    """Train the shared predator policy for `episodes` episodes, seeded by `seed` alone.

    Returns:
        The policy network and each episode's predator return (the env's, undiscounted).
    """
    from sim.multiagent import parallel_env

    envs = [parallel_env() for _ in range(min(ENVS, episodes))]
    seeds = [int(s) for s in np.random.SeedSequence(seed).generate_state(len(envs))]
    prey = np.random.default_rng(seed)
    episode_returns: list[float] = []
    # The caller's PyTorch generator is neither used nor changed; one thread keeps the numbers
    # independent of the machine's cores (and is the fastest for a network this small).
    with torch.random.fork_rng(devices=[]), torch_threads(1):
        torch.manual_seed(seed)
        policy, critic = mlp(N_ACTIONS), mlp(1)
        optimizer = torch.optim.Adam([*policy.parameters(), *critic.parameters()],
                                     lr=LEARNING_RATE)
        for start in range(0, episodes, len(envs)):
            batch = envs[:episodes - start]
            # Each env's first reset seeds its generator; later resets go on drawing from it.
            first = seeds if start == 0 else [None] * len(batch)
            observations, moves, rewards = play_batch(batch, policy, prey, first)
            update(policy, critic, optimizer, observations, moves, rewards)
            episode_returns += rewards.sum(0).tolist()
    return policy, episode_returns


def save(policy: nn.Sequential, path: str) -> None:
    """The policy's weights at `path`: a `state_dict` (torch), or with a .npz suffix the
    arrays w0, b0, w1, b1, w2, b2 of its three layers, as `sim.pool.TrainedTeam` reads them."""
    if not path.endswith(".npz"):
        torch.save(policy.state_dict(), path)
        return
    linear = [m for m in policy if isinstance(m, nn.Linear)]
    np.savez(path, **{f"{kind}{k}": getattr(m, name).detach().numpy()
                      for k, m in enumerate(linear) for kind, name in (("w", "weight"),
                                                                       ("b", "bias"))})


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    parser.add_argument("--episodes", type=int, default=4000, help="training episodes")
    parser.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    parser.add_argument("--out", default=DEFAULT_WEIGHTS,
                        help="where to save the weights (.npz: as sim.pool's trained teams)")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error("--episodes must be at least 1")
    policy, returns = train(args.episodes, args.seed)
    save(policy, args.out)
    tenth = max(1, len(returns) // 10)
    print(f"mean predator return: first {tenth} episodes {np.mean(returns[:tenth]):.2f}, "
          f"last {tenth} episodes {np.mean(returns[-tenth:]):.2f}")
    print(f"weights saved to {args.out}")


# The trained team as an opponent -----------------------------------------------------------

class Team:
    """The trained predators as a `register_team` team: stateless, deterministic given the
    observations and the world's noise."""

    def __init__(self, policy: nn.Sequential, where: str) -> None:
        self.policy = policy.eval()
        self.where = where

    def __repr__(self) -> str:
        return f"Team({self.where!r})"

    def __call__(self, observations: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """(N, 3, 14) observations and (N, 3, 2) uniforms -> (N, 3) int64 moves, each sampled
        from the policy's probabilities by inverting their CDF at noise[..., 0]."""
        x = torch.as_tensor(positions_only(observations).reshape(-1, PREDATOR_OBS_DIM))
        with torch.no_grad(), torch_threads(1):
            logits = self.policy(pad_rows(x))[:len(x)]
            probabilities = torch.softmax(logits, -1).double().numpy()
        return moves_by_noise(probabilities.reshape(*observations.shape[:2], N_ACTIONS), noise)


def load_team(path: str | Path) -> Team:
    """The team whose policy weights (a `state_dict` saved by `main`) are at `path`."""
    policy = mlp(N_ACTIONS)
    policy.load_state_dict(torch.load(path, weights_only=True))
    return Team(policy, str(path))


def register_saved_team() -> None:
    """Register `NAME` from the weights file of `WEIGHTS_VARIABLE` (default `DEFAULT_WEIGHTS`),
    if there is one; a variable naming no file is an error (FileNotFoundError)."""
    named = os.environ.get(WEIGHTS_VARIABLE)
    path = Path(named or DEFAULT_WEIGHTS)
    if not path.is_file():
        if named:
            raise FileNotFoundError(f"{WEIGHTS_VARIABLE} names no file: {named}")
        return
    register_team(NAME, load_team(path), uses_noise=True)


if __name__ == "__main__":
    main()
else:
    register_saved_team()
