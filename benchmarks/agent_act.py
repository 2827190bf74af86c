"""What `learning.agent.Agent.act` costs, against the plain module calls, in the same run.

The reference is the straightforward step (`detection.references.reference_act`): the
encoder's `encode_step` and the policy's `logits` through nn.Module calls, each computing the
observation features itself.
Both are timed on the shipped library as `detection.rollouts.play_episodes` plays: each agent
acts on its own worlds (N worlds in all).

The actions of the two are checked to be equal before anything is timed.

Usage:
    .venv/bin/python benchmarks/agent_act.py [--worlds 3 30] [--steps 100] [--repeat 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from detection.references import reference_act
from learning.agent import Agent
from learning.library import DEFAULT_LIBRARY, load_library
from sim.vector import VectorPredatorPrey


def observations(n: int, steps: int, seed: int = 0) -> np.ndarray:
    """(steps, n, 14) observations of n worlds stepped by a random prey."""
    vec = VectorPredatorPrey(n)
    rng = np.random.default_rng(seed)
    obs, _ = vec.reset(seed=list(range(seed, seed + n)))
    out = [obs]
    for _ in range(steps - 1):
        obs = vec.step(rng.integers(5, size=n))[0]
        out.append(obs)
    return np.stack(out).astype(np.float32)


def grouped(agents: list[Agent], obs: np.ndarray, act) -> np.ndarray:
    """World w played by agent w % len(agents) alone."""
    n = obs.shape[1]
    groups = [np.flatnonzero(np.arange(n) % len(agents) == j) for j in range(len(agents))]
    groups = [(j, rows) for j, rows in enumerate(groups) if len(rows)]
    for j, rows in groups:
        agents[j].reset(len(rows))
    taken = np.empty(obs.shape[:2], dtype=np.int64)
    for t, o in enumerate(obs):
        for j, rows in groups:
            taken[t, rows] = act(agents[j], o[rows])
    return taken


def timed(pattern, agents, obs, act, repeat: int) -> tuple[float, np.ndarray]:
    """(best seconds per step of `repeat` passes, the actions)."""
    best, actions = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        actions = pattern(agents, obs, act)
        best = min(best, (time.perf_counter() - start) / len(obs))
    return best, actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", type=int, nargs="+", default=[3, 30])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    args = parser.parse_args()
    torch.set_num_threads(1)
    library = load_library(args.library)
    agents = [library[name].agent() for name in library.names]
    fast = Agent.act
    for n in args.worlds:
        obs = observations(n, args.steps)
        ref_s, ref_a = timed(grouped, agents, obs, reference_act, args.repeat)
        fast_s, fast_a = timed(grouped, agents, obs, fast, args.repeat)
        if not np.array_equal(ref_a, fast_a):
            raise SystemExit(f"{n} worlds: the actions differ")
        print(f"{n:4d} worlds, {min(n, len(agents))} agents: reference "
              f"{ref_s * 1e3:6.3f} ms a step, Agent.act {fast_s * 1e3:6.3f} ms; "
              f"reference / Agent.act {ref_s / fast_s:4.2f} (same actions)")


if __name__ == "__main__":
    main()
