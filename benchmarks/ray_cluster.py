"""`bayeslab evaluate` on a two-node Ray cluster on this machine against 2 local processes.

Starts a real cluster (`learning.infra.cluster.local_cluster`: a head and a second node, one CPU
each, bound to 127.0.0.1), runs the same `bayeslab evaluate` with `--workers 2` and with
`--ray ADDRESS`, one right after the other, and prints both wall times (as each
provenance.json records them: the experiment, without the command's start), their ratio and
whether the two results.json are the same bytes. The cluster is stopped at the end.

Usage:
    python benchmarks/ray_cluster.py [--runs 50] [--intervals 10] [--detectors ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

from learning.infra.cluster import local_cluster  # noqa: E402


def _evaluate(out: Path, common: list[str], *extra: str) -> float:
    subprocess.run([sys.executable, "-m", "bayeslab", "evaluate", *common, "--quiet",
                    "--out", str(out), *extra], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return json.loads((out / "provenance.json").read_text())["wall_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="50")
    parser.add_argument("--intervals", default="10")
    parser.add_argument("--seed", default="0")
    parser.add_argument("--shard-runs", help="default: evaluate's own (for 2 workers)")
    parser.add_argument("--detectors", nargs="+", default=[])
    args = parser.parse_args()
    common = ["--runs", args.runs, "--intervals", args.intervals, "--seed", args.seed,
              "--workers", "2"]  # with --ray ADDRESS, what the shards are planned for
    if args.shard_runs:
        common += ["--shard-runs", args.shard_runs]
    if args.detectors:
        common += ["--detectors", *args.detectors]
    with tempfile.TemporaryDirectory() as tmp:
        local = _evaluate(Path(tmp) / "local", common)
        with local_cluster(nodes=2, cpus=1) as address:
            on_ray = _evaluate(Path(tmp) / "ray", common, "--ray", address)
        same = ((Path(tmp) / "local" / "results.json").read_bytes()
                == (Path(tmp) / "ray" / "results.json").read_bytes())
    print(f"bayeslab evaluate {' '.join(common)}")
    print(f"  2 local processes          {local:8.1f} s")
    print(f"  two-node Ray cluster       {on_ray:8.1f} s   ratio {on_ray / local:.3f}")
    print(f"  results.json the same bytes: {same}")


if __name__ == "__main__":
    main()
