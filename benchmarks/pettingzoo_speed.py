"""Steps per second of the PettingZoo ParallelEnv against the Gymnasium env, for the same world.

Both play `--steps` steps of the default world from the same seed, resets included: the
Gymnasium env (`sim.PredatorPreyEnv`) with a random prey against its scripted opponent, the
ParallelEnv (`sim.multiagent`) with random actions for all four agents, drawn beforehand (the
actions dicts are the caller's work, not the env's). The two alternate and the best of
`--repeats` of each is kept, so that drift and other jobs' stalls (noise only slows down) count
less; the result is the ratio ParallelEnv / Gymnasium, whose target is at least 0.8.

Usage:
    .venv/bin/python benchmarks/pettingzoo_speed.py [--steps 20000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from sim import PredatorPreyEnv
from sim.multiagent import AGENTS, PREY, parallel_env


def gymnasium_rate(actions: list[int], seed: int) -> float:
    env = PredatorPreyEnv(opponent="vertical")
    env.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        if env.step(a)[3]:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def parallel_rate(actions: list[dict[str, int]], seed: int) -> float:
    env = parallel_env()
    env.reset(seed=seed)
    start = time.perf_counter()
    for joint in actions:
        env.step(joint)
        if not env.agents:
            env.reset()
    return len(actions) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per measurement")
    parser.add_argument("--repeats", type=int, default=5, help="measurements of each; best kept")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    draws = np.random.default_rng(args.seed).integers(5, size=(args.steps, len(AGENTS))).tolist()
    joint = [dict(zip(AGENTS, row, strict=True)) for row in draws]
    prey = [d[PREY] for d in joint]  # the Gymnasium prey plays the ParallelEnv prey's actions

    gymnasium_rate(prey[:2000], args.seed)  # warm up: first allocations, caches
    parallel_rate(joint[:2000], args.seed)
    gym_rates, parallel_rates = [], []
    for _ in range(args.repeats):
        gym_rates.append(gymnasium_rate(prey, args.seed))
        parallel_rates.append(parallel_rate(joint, args.seed))
    gym_best, parallel_best = max(gym_rates), max(parallel_rates)
    print(f"{args.steps} steps per measurement, best of {args.repeats}, resets included")
    print(f"  Gymnasium env (scripted predators)  {gym_best:9.0f} steps/s")
    print(f"  PettingZoo ParallelEnv (4 agents)   {parallel_best:9.0f} steps/s")
    print(f"  ratio ParallelEnv / Gymnasium       {parallel_best / gym_best:9.2f}  (target >= 0.8)")


if __name__ == "__main__":
    main()
