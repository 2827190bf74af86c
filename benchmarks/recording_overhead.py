"""What recording a rollout into a rerun .rrd file costs, relative to the rollout itself.

Plays N episodes of a seeded random prey twice with the same seeds and actions: once plainly,
once collecting every step in an `EpisodeBuffer` and writing each episode to a `Recorder`
(including opening and closing the file). Runs alternate, and the best of `--repeats` of each is
kept, so that drift and one-off stalls do not count. Both wall-clock and process CPU time are
reported: on a shared machine the CPU time (all of this process's threads, rerun's encoder
included) is the steadier of the two. The goal is a cost below 20% of the rollout's own time.

Usage:
    .venv/bin/python benchmarks/recording_overhead.py [--episodes 100] [--repeats 7]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

from sim import OPPONENT_NAMES, PredatorPreyEnv
from sim.actions import N_ACTIONS
from viz.recording import EpisodeBuffer, Recorder, run_episode

GOAL = 0.20


def _policy(seed: int) -> Callable[[np.ndarray], int]:
    """A uniformly random prey drawing from its own seeded generator."""
    rng = np.random.default_rng(seed)
    return lambda obs: int(rng.integers(N_ACTIONS))


class Clock:
    """Wall-clock and process CPU time (all threads: rerun encodes in threads of its own)."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self) -> tuple[float, float]:
        """(wall, cpu) seconds since the clock started."""
        return time.perf_counter() - self.wall, time.process_time() - self.cpu


def plain(env: PredatorPreyEnv, episodes: int, seed: int) -> tuple[tuple[float, float], float]:
    """(wall, cpu) seconds for `episodes` rollouts without recording, and their summed return."""
    policy = _policy(seed)
    clock = Clock()
    total = sum(run_episode(env, policy, seed=seed + k) for k in range(episodes))
    return clock.lap(), total


def recorded(env: PredatorPreyEnv, episodes: int, seed: int, path: Path,
             batch_steps: int | None = None) -> tuple[tuple[float, float], float, float]:
    """(wall, cpu) seconds for the same rollouts recorded into `path`, the wall seconds spent
    writing (`write_episode` and `close`), and the summed return."""
    policy = _policy(seed)
    buffer = EpisodeBuffer()
    clock = Clock()
    writing = 0.0
    total = 0.0
    options = {} if batch_steps is None else {"batch_steps": batch_steps}
    recorder = Recorder(path, prefix="bench", config=env.config, **options)
    for k in range(episodes):
        total += run_episode(env, policy, seed=seed + k, buffer=buffer)
        t = time.perf_counter()
        recorder.write_episode(buffer)
        writing += time.perf_counter() - t
    t = time.perf_counter()
    recorder.close()
    writing += time.perf_counter() - t
    return clock.lap(), writing, total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100, help="episodes per run")
    parser.add_argument("--repeats", type=int, default=7, help="runs of each kind; best is kept")
    parser.add_argument("--seed", type=int, default=0, help="seed of layouts and prey actions")
    parser.add_argument("--opponent", choices=OPPONENT_NAMES, default=OPPONENT_NAMES[0])
    parser.add_argument("--batch-steps", type=int, default=None,
                        help="the Recorder's batch_steps (default: the Recorder's own)")
    args = parser.parse_args(argv)

    env = PredatorPreyEnv(opponent=args.opponent)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.rrd"
        recorded(env, 2, args.seed, path)  # warm-up: imports, rerun's first stream
        plain(env, 2, args.seed)
        base, rec, write = [], [], []
        for _ in range(args.repeats):
            t, ret_plain = plain(env, args.episodes, args.seed)
            base.append(t)
            t, w, ret_rec = recorded(env, args.episodes, args.seed, path, args.batch_steps)
            rec.append(t)
            write.append(w)
            if ret_plain != ret_rec:  # same seeds must give the same rollouts
                raise SystemExit("recorded and plain rollouts differ")
        size = path.stat().st_size

    steps = args.episodes * env.config.episode_steps
    base_a, rec_a = np.array(base), np.array(rec)  # (repeats, 2): wall, cpu
    b, r = base_a.min(axis=0), rec_a.min(axis=0)
    cost = r / b - 1.0
    w = min(write)
    print(f"recording overhead: {args.episodes} episodes ({steps} steps) against "
          f"{args.opponent}, best of {args.repeats} runs of each")
    print(f"  rollout alone   {b[0]:7.3f} s wall, {b[1]:7.3f} s cpu  "
          f"({1e6 * b[0] / steps:5.1f} us/step)")
    print(f"  with recording  {r[0]:7.3f} s wall, {r[1]:7.3f} s cpu  "
          f"({1e6 * r[0] / steps:5.1f} us/step); writing {1e3 * w / args.episodes:.2f} "
          "ms/episode, the rest collecting")
    print(f"  file size       {size / 1e6:7.2f} MB ({size / args.episodes / 1e3:.1f} kB/episode)")
    print(f"  recording cost  {100 * cost[0]:5.1f} % of the rollout's wall time, "
          f"{100 * cost[1]:5.1f} % of its cpu time (goal < {100 * GOAL:.0f} %: "
          f"{'met' if cost.max() < GOAL else 'NOT met'})")
    print("  (the .rrd went to a temporary folder, removed on exit)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
