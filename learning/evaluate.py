"""Playing preys against the scripted predators: episodic rewards and the cross-play matrix."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from learning.agent import Agent
from learning.library import Library
from sim.config import DEFAULT_CONFIG, WorldConfig
from sim.opponents import OPPONENT_NAMES, opponent_index
from sim.vector import VectorPredatorPrey

_EVAL = 7  # spawn-key branch of evaluation world seeds (training uses other branches)


def evaluation_seeds(seed: int, opponent: str, episodes: int) -> list[int]:
    """World seeds of `episodes` evaluation episodes against `opponent` (disjoint branch of the
    seed tree from training's)."""
    sequence = np.random.SeedSequence(seed, spawn_key=(_EVAL, opponent_index(opponent)))
    return [int(s) for s in sequence.generate_state(episodes, np.uint32)]


def episode_returns(
    agent: Agent | Callable[[np.ndarray], np.ndarray],
    opponent: str,
    *,
    episodes: int = 64,
    seed: int = 0,
    num_envs: int = 64,
    world: WorldConfig = DEFAULT_CONFIG,
) -> np.ndarray:
    """Episodic rewards of a prey against one predator policy.

    Args:
        agent: an `Agent` (reset per batch of episodes), or any function (N, 14) obs -> (N,)
            actions.
        opponent: the predators' policy.
        episodes: number of episodes.
        seed: seed of the world layouts (`evaluation_seeds`).
        num_envs: worlds played at once.
        world: the world's constants.

    Returns:
        (episodes,) float64 episodic rewards, in the order of `evaluation_seeds`.
    """
    seeds = evaluation_seeds(seed, opponent, episodes)
    out = []
    for start in range(0, episodes, num_envs):
        chunk = seeds[start:start + num_envs]
        envs = VectorPredatorPrey(len(chunk), opponent=opponent, config=world)
        obs, _ = envs.reset(seed=chunk)
        if isinstance(agent, Agent):
            agent.reset(len(chunk))
        total = np.zeros(len(chunk))
        for _ in range(world.episode_steps):
            obs, rewards, _, _, _ = envs.step(agent.act(obs) if isinstance(agent, Agent)
                                              else agent(obs))
            total += rewards
        out.append(total)
    return np.concatenate(out)


def random_prey(seed: int = 0) -> Callable[[np.ndarray], np.ndarray]:
    """A uniformly random prey (the baseline), drawing from its own seeded generator."""
    rng = np.random.default_rng(seed)
    return lambda obs: rng.integers(0, 5, size=len(obs))


def cross_play(
    library: Library,
    *,
    opponents: Sequence[str] = OPPONENT_NAMES,
    episodes: int = 64,
    seed: int = 0,
    greedy: bool = True,
    world: WorldConfig = DEFAULT_CONFIG,
) -> dict[str, dict[str, float]]:
    """Mean episodic reward of every policy pi of the library against every opponent tau.

    Every cell uses the same world seeds per opponent, so the policies face the same layouts.

    Returns:
        matrix[pi_name][tau_name] = mean reward.
    """
    matrix: dict[str, dict[str, float]] = {}
    for name, pair in library.pairs.items():
        agent = pair.agent(greedy=greedy, seed=seed)
        matrix[name] = {tau: float(episode_returns(agent, tau, episodes=episodes, seed=seed,
                                                   world=world).mean())
                        for tau in opponents}
    return matrix


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m learning evaluate LIBRARY`: the cross-play matrix and a random prey's row."""
    import argparse
    import sys

    from learning.library import load_library

    parser = argparse.ArgumentParser(prog="python -m learning evaluate", description=main.__doc__)
    parser.add_argument("library", help="library folder")
    parser.add_argument("--episodes", type=int, default=128, help="episodes per cell")
    parser.add_argument("--seed", type=int, default=0, help="seed of the evaluation worlds")
    parser.add_argument("--sample", action="store_true", help="sampling agents (default greedy)")
    args = parser.parse_args(argv)
    try:
        library = load_library(args.library)
    except ValueError as error:
        print(f"learning.evaluate: error: {error}", file=sys.stderr)
        return 2
    matrix = cross_play(library, episodes=args.episodes, seed=args.seed, greedy=not args.sample)
    rows = dict(matrix)
    rows["random prey"] = {tau: float(episode_returns(random_prey(args.seed), tau,
                                                      episodes=args.episodes,
                                                      seed=args.seed).mean())
                           for tau in OPPONENT_NAMES}
    print(f"mean episodic reward over {args.episodes} episodes (rows: prey policy, columns: "
          f"predator policy)")
    print(f"{'':>18}" + "".join(f"{tau:>18}" for tau in OPPONENT_NAMES))
    for name, row in rows.items():
        label = name if name == "random prey" else f"pi[{name}]"
        print(f"{label:>18}" + "".join(f"{row[tau]:>18.2f}" for tau in OPPONENT_NAMES))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
