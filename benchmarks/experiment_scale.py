"""What the online experiment (Algorithm 2) costs, against the bare physics of the worlds it plays.

Runs one interval of `detection.experiment.run_interval` (every detector, `--runs` runs of 100
episodes) in this process and counts the world-steps it actually plays (episodes shared by the
detectors of a run that choose the same policy count once; the planning worlds of Bayes-Lab
count too). The reference, measured in the same run, steps a bare `sim.vector` of the same mean
size with a random prey for as many world-steps: the ratio experiment / reference is the cost of
everything that is not physics (the agents' networks, the signals, the detectors).

The time does not scale linearly down from the paper's 500 runs: small runs pay the networks'
per-call overhead on small batches (10 runs cost 3.8 s a run on the format 1 library; the
500-run experiment at 4 intervals took 23.4 and 26.7 minutes on 2 processes with the shipped one,
1.4-1.6 s a run and interval, once its worlds' garbage was collected once an episode), so time
the paper's scale itself with `bayeslab evaluate --runs 500`. Most of a run's time is the physics
of the worlds it plays.

Usage:
    .venv/bin/python benchmarks/experiment_scale.py [--runs 25] [--library PATH]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import detection.experiment as experiment
from detection.detectors import DETECTORS
from learning.library import DEFAULT_LIBRARY, load_library
from sim.vector import VectorPredatorPrey


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=25)
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    torch.set_num_threads(1)
    library = load_library(args.library)
    steps = library.world.episode_steps

    played = {"worlds": 0, "forked": 0, "episodes": 0}
    play = experiment.play_episodes

    def counting_play(vec, agents, policies, seeds, opponents, *, fork_worlds=None, **more):
        played["worlds"] += vec.num_envs
        played["forked"] += 0 if fork_worlds is None else len(fork_worlds)
        played["episodes"] += 1
        return play(vec, agents, policies, seeds, opponents, fork_worlds=fork_worlds, **more)

    experiment.play_episodes = counting_play
    config = experiment.ExperimentConfig(runs=args.runs, intervals=(10,), seed=args.seed)
    start = time.perf_counter()
    experiment.run_interval(library, config, 10, progress=False)
    elapsed = time.perf_counter() - start
    experiment.play_episodes = play

    world_steps = (played["worlds"] + played["forked"]) * steps
    mean_size = max(1, round(played["worlds"] / played["episodes"]))
    rng = np.random.default_rng(args.seed)
    vec = VectorPredatorPrey(mean_size, config=library.world)
    episodes = max(1, round(world_steps / (mean_size * steps)))
    start = time.perf_counter()
    for e in range(episodes):
        vec.reset(seed=[e * mean_size + i for i in range(mean_size)])
        for _ in range(steps):
            vec.step(rng.integers(5, size=mean_size))
    reference = time.perf_counter() - start

    every = len(DETECTORS) * args.runs * played["episodes"] * steps
    print(f"experiment: {args.runs} runs x {len(DETECTORS)} detectors, interval 10: "
          f"{elapsed:.1f} s, {world_steps:,} world-steps played "
          f"({world_steps / every:.2f} of one episode per detector and run, planning included)")
    print(f"reference: the same world-steps in a bare vector of {mean_size} worlds: "
          f"{reference:.1f} s; ratio experiment / reference = {elapsed / reference:.2f}")


if __name__ == "__main__":
    main()
