"""What the online experiment (Algorithm 2) costs, against the bare physics of the worlds it plays.

Runs one interval of `detection.experiment.run_interval` (`--detectors`, by default the eight
of the paper's rows and references, `--runs` runs of 100 episodes) in this process and counts
the world-steps it actually plays in `sim.vector` (episodes shared by the detectors of a run
that choose the same policy count once; the planning worlds of Bayes-Lab and the step-level
detectors' worlds count too). The reference, measured in the same run, steps a bare
`sim.vector` of the same mean size with a random prey for as many world-steps: the ratio
experiment / reference is the cost of everything that is not physics (the agents' networks, the
signals, the detectors).

The time does not scale linearly down from the paper's 500 runs: small runs pay the networks'
per-call overhead on small batches, so time the paper's scale itself with
`bayeslab evaluate --runs 500` (or `benchmarks/paper_scale.py`).

`--split` also times, within the experiment, the networks' own kernels (every `torch.gru`,
linear layer, tanh and relu call) and Chipmunk's (the C loops' `step_worlds`, `build_world`
and `free_world`), and prints what the ratio would be if everything else cost nothing.

Usage:
    .venv/bin/python benchmarks/experiment_scale.py [--runs 25] [--library PATH] [--split]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from torch.nn import functional as F

import detection.experiment as experiment
from detection.detectors import DETECTORS, EIGHT_DETECTORS
from learning.library import DEFAULT_LIBRARY, load_library
from sim import physics
from sim.vector import VectorPredatorPrey


def kernels() -> dict[str, list[tuple[object, str]]]:
    """The calls `--split` times, by part: (where the callers look them up, name)."""
    loops = physics._chipmunk_loops
    return {"networks": [(torch, "gru"), (torch._VF, "gru"), (F, "linear"), (torch, "tanh"),
                         (torch, "relu")],
            "Chipmunk": [] if loops is None else [(loops, name) for name in
                                                  ("step_worlds", "build_world", "free_world")]}


def timed(parts: dict[str, list[tuple[object, str]]], spent: dict[str, float]) -> list:
    """Wrap every call of `parts` to add its time to spent[part]; the originals, to restore."""
    originals = []
    for part, calls in parts.items():
        for owner, name in calls:
            plain = getattr(owner, name)
            originals.append((owner, name, plain))

            def call(*args, _plain=plain, _part=part, **kwargs):
                start = time.perf_counter()
                try:
                    return _plain(*args, **kwargs)
                finally:
                    spent[_part] += time.perf_counter() - start
            setattr(owner, name, call)
    return originals


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=25)
    parser.add_argument("--library", default=str(DEFAULT_LIBRARY))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--detectors", nargs="+", default=list(EIGHT_DETECTORS),
                        choices=list(DETECTORS),
                        help="default: detection.detectors.EIGHT_DETECTORS")
    parser.add_argument("--split", action="store_true",
                        help="also time the networks' and Chipmunk's calls in the experiment")
    args = parser.parse_args()
    torch.set_num_threads(1)
    library = load_library(args.library)
    steps = library.world.episode_steps

    counted = {"world_steps": 0, "calls": 0}

    def counting(method):
        def step(self, *args, **kwargs):
            counted["world_steps"] += self.num_envs
            counted["calls"] += 1
            return method(self, *args, **kwargs)
        return step

    plain = VectorPredatorPrey.step, VectorPredatorPrey.step_joint
    VectorPredatorPrey.step, VectorPredatorPrey.step_joint = map(counting, plain)
    config = experiment.ExperimentConfig(runs=args.runs, intervals=(10,), seed=args.seed,
                                         detectors=tuple(args.detectors))
    spent = {"networks": 0.0, "Chipmunk": 0.0}
    originals = timed(kernels(), spent) if args.split else []
    start = time.perf_counter()
    experiment.run_interval(library, config, 10, progress=False)
    elapsed = time.perf_counter() - start
    for owner, name, original in originals:
        setattr(owner, name, original)
    VectorPredatorPrey.step, VectorPredatorPrey.step_joint = plain

    world_steps = counted["world_steps"]
    mean_size = max(1, round(world_steps / counted["calls"]))
    rng = np.random.default_rng(args.seed)
    vec = VectorPredatorPrey(mean_size, config=library.world)
    episodes = max(1, round(world_steps / (mean_size * steps)))
    start = time.perf_counter()
    for e in range(episodes):
        vec.reset(seed=[e * mean_size + i for i in range(mean_size)])
        for _ in range(steps):
            vec.step(rng.integers(5, size=mean_size))
    reference = time.perf_counter() - start

    every = len(args.detectors) * args.runs * config.episodes * steps
    print(f"experiment: {args.runs} runs x {len(args.detectors)} detectors, interval 10: "
          f"{elapsed:.1f} s, {world_steps:,} world-steps played "
          f"({world_steps / every:.2f} of one episode per detector and run, planning included)")
    print(f"reference: the same world-steps in a bare vector of {mean_size} worlds: "
          f"{reference:.1f} s; ratio experiment / reference = {elapsed / reference:.2f}")
    if args.split:
        rest = elapsed - sum(spent.values())
        print(f"of the experiment: the networks' kernels {spent['networks']:.1f} s, Chipmunk "
              f"{spent['Chipmunk']:.1f} s, everything else {rest:.1f} s; the ratio if everything "
              f"else cost nothing: {(spent['networks'] + spent['Chipmunk']) / reference:.2f}")


if __name__ == "__main__":
    main()
