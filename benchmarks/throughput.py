"""World throughput on this machine, in world-steps per second, as ratios to a reference loop.

The reference loop does only what any Pymunk rollout of this world must: set the 4 agents'
velocities, step the space (`substeps` times) and read the 4 positions, through Pymunk's public
API. A second, "raw" reference does the same through Chipmunk's C calls (what `sim.physics`
uses), the floor of the physics cost. Everything runs on one core (CPU affinity is pinned), and
each figure is the best of `--repeats` measurements (as `timeit` does: noise only slows down).

Usage: python benchmarks/throughput.py [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from pymunk._chipmunk_cffi import lib

from sim import DEFAULT_CONFIG, PredatorPreyEnv
from sim.actions import DIRECTIONS
from sim.physics import PhysicsWorld
from sim.scenario import sample_layout
from sim.vector import VectorPredatorPrey


def _world(seed: int) -> tuple[PhysicsWorld, np.ndarray]:
    rng = np.random.default_rng(seed)
    agents, obstacles = sample_layout(rng, DEFAULT_CONFIG)
    world = PhysicsWorld(DEFAULT_CONFIG, agents, np.zeros_like(agents), obstacles,
                         np.zeros(3, dtype=bool), in_pymunk=True)  # the references' own API
    targets = DIRECTIONS[rng.integers(5, size=(1000, 4))] * DEFAULT_CONFIG.predator_speed
    return world, targets.tolist()


def reference_public(steps: int) -> float:
    world, targets = _world(0)
    bodies, space = world._bodies, world.space
    h, substeps = DEFAULT_CONFIG.dt / DEFAULT_CONFIG.substeps, DEFAULT_CONFIG.substeps
    start = time.perf_counter()
    for t in range(steps):
        for body, v in zip(bodies, targets[t % 1000], strict=True):
            body.velocity = v
        for _ in range(substeps):
            space.step(h)
        _ = [body.position for body in bodies]
    return steps / (time.perf_counter() - start)


def reference_raw(steps: int) -> float:
    world, targets = _world(0)
    bodies, space = world._c_bodies, world._c_space
    h, substeps = DEFAULT_CONFIG.dt / DEFAULT_CONFIG.substeps, DEFAULT_CONFIG.substeps
    start = time.perf_counter()
    for t in range(steps):
        for body, v in zip(bodies, targets[t % 1000], strict=True):
            lib.cpBodySetVelocity(body, v)
        for _ in range(substeps):
            lib.cpSpaceStep(space, h)
        _ = [lib.cpBodyGetPosition(body) for body in bodies]
    return steps / (time.perf_counter() - start)


def single_env(steps: int) -> float:
    env = PredatorPreyEnv(opponent="vertical")
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(5, size=steps).tolist()
    start = time.perf_counter()
    for a in actions:
        if env.step(a)[3]:
            env.reset()
    return steps / (time.perf_counter() - start)


def vector(n_worlds: int, steps: int) -> float:
    opponents = ["vertical", "horizontal", "clockwise", "counterclockwise"] * (n_worlds // 4)
    vec = VectorPredatorPrey(n_worlds, opponent=opponents)
    vec.reset(seed=0)
    actions = np.random.default_rng(0).integers(5, size=(100, n_worlds))
    rounds = max(1, steps // n_worlds)
    start = time.perf_counter()
    for t in range(rounds):
        if vec.step(actions[t % 100])[3].all():
            vec.reset()
    return rounds * n_worlds / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps", type=int, default=100_000, help="world-steps per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="measurements per row; best kept")
    args = parser.parse_args()
    steps = args.steps
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    reference_public(2000)  # warm up
    measurements = [("reference loop (Pymunk public API)", lambda: reference_public(steps)),
                    ("reference loop (Chipmunk C calls)", lambda: reference_raw(steps)),
                    ("env.step, one env, scripted predators", lambda: single_env(steps)),
                    ("sim.vector, 64 worlds", lambda: vector(64, steps)),
                    ("sim.vector, 256 worlds", lambda: vector(256, steps))]
    rows = [(name, max(measure() for _ in range(args.repeats))) for name, measure in measurements]
    ref, raw = rows[0][1], rows[1][1]
    print(f"world-steps per second on one core ({DEFAULT_CONFIG.substeps} substeps per step; "
          f"env and vector include their resets; best of {args.repeats})")
    print(f"{'':40s} {'steps/s':>10s} {'/ reference':>12s} {'/ raw':>8s}")
    for name, rate in rows:
        print(f"{name:40s} {rate:10.0f} {rate / ref:12.2f} {rate / raw:8.2f}")


if __name__ == "__main__":
    main()
