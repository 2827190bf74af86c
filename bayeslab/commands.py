"""The `bayeslab` commands: each takes the parsed arguments, calls the packages and returns
the exit status; bad input raises ValueError or OSError (`bayeslab.cli.main` turns them into one
line on stderr and exit status 2)."""

from __future__ import annotations

import argparse
import json
import sys
from contextlib import nullcontext
from pathlib import Path

import numpy as np

EVALUATE_OUTPUTS = ("results.json", "table1.md", "runs.csv", "provenance.json", "figure*.png")
OFFLINE_OUTPUTS = ("offline.json", "provenance.json", "figure*.png", "reward_matrix.png")
"""What `evaluate` and `offline` write into --out (globs): a folder holds one run's outputs."""


def progress(args: argparse.Namespace) -> bool:
    """Progress bars only for a person watching: not with --quiet, nor when stderr is a file
    or a pipe (a log would fill with carriage returns and cursor codes)."""
    return not args.quiet and sys.stderr.isatty()


def _load_library(path: str | None):
    import torch

    from learning.library import DEFAULT_LIBRARY, load_library

    torch.set_num_threads(1)  # results must not depend on the machine's cores
    where = Path(path) if path else DEFAULT_LIBRARY
    if not where.exists():
        raise FileNotFoundError(f"no policy library at {where}")
    return where, load_library(where)


def offline(args: argparse.Namespace) -> int:
    """Algorithm 1 on a library: cross-play, the Gaussians, Figures 4-7."""
    import time

    from bayeslab.arguments import load_opponent_plugins
    from detection.offline import OfflineConfig, fit_offline
    from learning.infra.files import atomic_write, check_output_folder, folder_lock, publish_outputs
    from learning.infra.provenance import provenance
    from viz import figures

    where, library = _load_library(args.library)
    load_opponent_plugins(args, *library.names)
    args.locks.enter_context(folder_lock(args.out))
    out = check_output_folder(args.out, OFFLINE_OUTPUTS, overwrite=args.overwrite,
                              command="offline")
    start = time.perf_counter()
    entry = fit_offline(library, OfflineConfig(episodes=args.episodes, seed=args.seed),
                        progress=progress(args))
    if args.library:
        library.save(where)
    models = entry["models"]
    perf_mean, perf_std = np.array(models["performance"]["mean"]), np.array(
        models["performance"]["std"])
    diag_accuracy = np.diag(np.array(models["accuracy"]["mean"]))
    report = {
        "library": str(where), "episodes": args.episodes, "seed": args.seed,
        "opponents": library.names,
        "reward": {"mean": perf_mean.tolist(), "std": perf_std.tolist(),
                   "rows": "tau (predators)", "columns": "pi (prey policy)"},
        "reconstruction_accuracy": dict(zip(library.names, diag_accuracy.tolist(), strict=True)),
        "win_rate": models["win_rate"],
        "win_probability": models["win_probability"],
        "caught_reward": models["caught_reward"],
        "std_floors": entry["std_floors"],
    }
    wall = time.perf_counter() - start

    names = library.names

    def write(folder: Path) -> list[Path]:
        return [
            atomic_write(folder / "offline.json", json.dumps(report, indent=2)),
            atomic_write(folder / "provenance.json", json.dumps(
                provenance(library=where, wall_s=wall, processes=1, argv=args.argv), indent=2)),
            figures.reconstruction_bars(diag_accuracy, folder / "figure4.png", names),
            figures.gaussian_grid(models["performance"],
                                  "Figure 5: performance model P(U | tau, pi)",
                                  "episodic reward u", folder / "figure5.png", names),
            figures.gaussian_grid(models["accuracy"],
                                  "Figure 6: reconstruction accuracy model Omega", "accuracy w",
                                  folder / "figure6.png", names),
            figures.gaussian_grid(models["similarity"],
                                  "Figure 7: planning similarity model Theta",
                                  "observation MSE q (m^2)", folder / "figure7.png", names),
            figures.reward_matrix(perf_mean, perf_std, folder / "reward_matrix.png", names),
        ]

    written = publish_outputs(out, OFFLINE_OUTPUTS, write)
    print(f"mean episodic reward (rows tau_1..{len(library.names)}, columns "
          f"pi_1..{len(library.names)}):")
    for name, row in zip(library.names, perf_mean, strict=True):
        print(f"  {name:>16}: " + " ".join(f"{v:7.2f}" for v in row))
    print("reconstruction accuracy of x_i with pi_i against tau_i: "
          + ", ".join(f"{v:.3f}" for v in diag_accuracy))
    print(f"offline models stored in the library at {where}" if args.library else
          f"the shipped library at {where} is left as it is (give --library to store the "
          "models in a library)")
    print(f"wrote {out / 'offline.json'} and " + ", ".join(p.name for p in written[1:]))
    return 0


def train(args: argparse.Namespace) -> int:
    """Train one pair (pi_i, x_i) per opponent and write a library; resumable."""
    from bayeslab.arguments import load_opponent_plugins
    from learning.config import TrainConfig
    from learning.infra.cluster import check_ray
    from learning.infra.files import folder_lock, remove_made
    from learning.library import check_library_target
    from learning.train import reusable, reuse_from, train_library
    from sim.opponents import OPPONENT_NAMES

    opponents = list(args.opponents)
    if args.ray is not None:
        if args.record:
            raise ValueError("--record needs one process: not with --ray")
        check_ray()
    plugins = load_opponent_plugins(args, *opponents)
    out = args.locks.enter_context(folder_lock(args.out))
    check_library_target(out, overwrite=args.overwrite)  # before hours of training, not after
    reuse = None
    if args.reuse:
        reuse = reuse_from([_load_library(path)[1] for path in args.reuse])
    checkpoints = out.with_name(out.name + ".checkpoints")  # survives an interruption
    checkpoints.mkdir(exist_ok=True)
    args.kept = f"the checkpoints are kept in {checkpoints}: rerun the same command to resume"
    config = TrainConfig(seed=args.seed)
    if args.steps is not None:
        config = TrainConfig(seed=args.seed, total_timesteps=args.steps)
    kept = [] if reuse is None else reusable(reuse, config, opponents)
    print(f"training {len(opponents) - len(kept)} pair(s) ("
          + ", ".join(n for n in opponents if n not in kept)
          + f"), {config.total_timesteps} steps each, seed {args.seed}"
          + (f"; reusing {', '.join(kept)} from {', '.join(args.reuse)} (trained with this "
             "config)"
             if kept else "")
          + f"; checkpoints in {checkpoints} (rerun the same command to resume)")
    import time

    observers, workers = [], args.workers
    if args.record:
        from viz.training_recording import TrainingRecorder

        observers, workers = [TrainingRecorder(args.record, every=args.record_every)], 1
        print(f"recording world 0's episode of every {args.record_every}th batch "
              "(one process: the recorder lives in it)")
    start = time.perf_counter()
    try:
        library = train_library(config, opponents=opponents, checkpoint_dir=checkpoints,
                                workers=workers, observers=observers, progress=progress(args),
                                plugins=plugins, reuse=reuse, ray=args.ray)
    except BaseException:
        for observer in observers:
            observer.abort()
        raise
    from learning.infra.provenance import provenance

    made = provenance(library=None, wall_s=time.perf_counter() - start, processes=workers,
                      argv=args.argv)
    for observer in observers:
        observer.send_provenance(made)
        print(f"recorded training episodes to {observer.close()}")
    library.extras["training"] = {
        "command": f"bayeslab train --out {args.out} --seed {args.seed}"
                   + ("" if args.steps is None else f" --steps {args.steps}")
                   + "".join(f" --opponent-plugin {p}" for p in plugins)
                   + ("" if opponents == list(OPPONENT_NAMES)
                      else " --opponents " + " ".join(opponents)),
        "seed": args.seed, "workers": workers, "opponents": opponents,
        "opponent_plugins": list(plugins), "reused": kept,
        "wall_s": round(time.perf_counter() - start, 1),
        "note": "wall time of this invocation (a resumed run counts only its last part)",
    }
    library.save(out)
    remove_made(checkpoints, [f"{name}.pt" for name in opponents if name not in kept])
    for name, pair in library.pairs.items():
        t = pair.training
        print(f"  {name:>16}: final mean return {t['final_mean_return']:.2f}, "
              f"{t['wall_s']:.0f} s")
    print(f"wrote the library to {out} ({library.extras['training']['wall_s']:.0f} s)")
    return 0


EXTEND_OUTPUTS = ("extend.json", "provenance.json", "learning_curves.png")
DIVERSITY_OUTPUTS = ("diversity.json", "provenance.json", "diversity.png")


def extend(args: argparse.Namespace) -> int:
    """A new pair for an opponent the library never met, warm-started from the best old one."""
    import time

    from bayeslab.arguments import load_opponent_plugins
    from detection.offline import OfflineConfig, fit_offline
    from learning.extend import ExtendConfig, extend_library, speedup
    from learning.infra.files import (
        atomic_write,
        check_output_folder,
        folder_lock,
        publish_outputs,
        remove_made,
    )
    from learning.infra.provenance import provenance
    from learning.library import check_library_target
    from learning.train import WarmStart
    from viz import figures

    # A bad warm start fails here, before anything is written.
    warm = WarmStart(args.warm_start, **{name: value for name, value in (
        ("kickstart_lambda", args.kickstart_lambda), ("kickstart_steps", args.kickstart_steps))
        if value is not None})
    where, library = _load_library(args.library)
    plugins = load_opponent_plugins(args, args.opponent)
    if args.opponent in library.pairs:
        raise ValueError(f"the library at {where} already holds a pair for {args.opponent!r}")
    if Path(args.report).resolve() == Path(args.out).resolve():
        raise ValueError("--report and --out must be two folders (saving the library replaces "
                         "its whole folder)")
    target = args.locks.enter_context(folder_lock(args.out))
    args.locks.enter_context(folder_lock(args.report))
    check_library_target(target, overwrite=args.overwrite)
    report_dir = check_output_folder(args.report, EXTEND_OUTPUTS, overwrite=args.overwrite,
                                     command="extend")
    checkpoints = target.with_name(target.name + ".checkpoints")
    checkpoints.mkdir(exist_ok=True)
    args.kept = f"the checkpoints are kept in {checkpoints}: rerun the same command to resume"
    config = ExtendConfig(opponent=args.opponent, total_timesteps=args.steps,
                          seed=args.seed, cold=args.cold, warm=warm, train_seed=args.train_seed,
                          **({} if args.warm_episodes is None
                             else {"warm_episodes": args.warm_episodes}))
    print(f"extend {where} with a pair for {args.opponent} ({args.warm_start} warm start)"
          + (" (and a cold start beside it, for the comparison)" if args.cold else ""))
    start = time.perf_counter()
    bigger, report = extend_library(library, config, checkpoint_dir=checkpoints,
                                    workers=args.workers, plugins=plugins)
    fit_offline(bigger, OfflineConfig(episodes=args.episodes, seed=args.seed),
                progress=progress(args))
    wall = time.perf_counter() - start
    bigger.save(target)
    remove_made(checkpoints, [f"{args.opponent}.{run}.pt" for run in report["runs"]])
    made = provenance(library=where, wall_s=wall, processes=args.workers, argv=args.argv)

    def write(folder: Path) -> list[Path]:
        return [atomic_write(folder / "extend.json", json.dumps(report, indent=1)),
                atomic_write(folder / "provenance.json", json.dumps(made, indent=2)),
                figures.learning_curves(report, folder / "learning_curves.png")]

    publish_outputs(report_dir, EXTEND_OUTPUTS, write)
    errors = report["warm_start_errors"]
    scores = ", ".join(f"{k} {v:.2f} +- {errors[k]:.2f}"
                       for k, v in report["warm_start_scores"].items())
    print(f"mean reward of the library's policies against {args.opponent}: {scores}; "
          f"warm start from {report['warm_start']}")
    for run, data in report["runs"].items():
        print(f"  {run}: {data['steps_to_9']} steps to a mean reward of 9, final mean "
              f"{data['final_mean_return']:.2f}")
    ratio = speedup(report)
    if ratio is not None:
        print(f"  the warm start reached 9 in 1/{ratio:.2f} of the cold start's steps")
    print(f"wrote the library to {target} ({wall:.0f} s) and {report_dir / 'extend.json'}, "
          f"provenance.json, learning_curves.png")
    return 0


def evaluate(args: argparse.Namespace) -> int:
    """Algorithm 2: every detector at every interval; results.json, Table 1, Figures 8-12."""
    import time

    from bayeslab.arguments import experiment_observers, load_opponent_plugins
    from detection.detectors import DETECTORS
    from detection.experiment import ExperimentConfig, check_opponents, run_experiment, shard_plan
    from detection.offline import load_offline
    from detection.report import run_rows, table1
    from detection.shards import ShardStore, digest
    from learning.infra.cluster import check_ray
    from learning.infra.files import atomic_write, check_output_folder, folder_lock, publish_outputs
    from learning.infra.processes import worker_pool
    from learning.infra.provenance import provenance
    from sim.plugins import load_plugins
    from viz import figures

    order = tuple(args.order.split(",")) if args.order else None
    novel = tuple(args.novel.split(",")) if args.novel else ()
    plugins = tuple(args.plugin)
    load_plugins(plugins)  # before the default below: every detector registered by then
    config = ExperimentConfig(runs=args.runs, intervals=args.intervals,
                              detectors=tuple(args.detectors or DETECTORS), seed=args.seed,
                              order=order, reward_likelihood=args.reward_likelihood,
                              plugins=plugins, opponent_plugins=tuple(args.opponent_plugin),
                              switch_steps=args.switch_steps, novel=novel,
                              episodes=args.episodes, segments=args.segments,
                              search=args.search)
    where, library = _load_library(args.library)
    load_opponent_plugins(args, *library.names, *novel)
    check_opponents(library, config)
    try:
        load_offline(library)  # before any worker starts
    except ValueError as error:
        raise ValueError(f"{error} (`bayeslab offline --library {where} --out DIR`)") from None
    args.locks.enter_context(folder_lock(args.out))
    out = check_output_folder(args.out, EVALUATE_OUTPUTS, overwrite=args.overwrite,
                              command="evaluate")
    if args.ray is not None:
        if args.record:
            raise ValueError("--record needs one process: not with --ray")
        check_ray()
    store = None if args.record else ShardStore(
        out / "shards", digest(library, config), fresh=args.fresh,
        say=lambda line: print(line, file=sys.stderr))
    if store is not None:
        store.check()
    workers = 1 if args.record else args.workers  # the recorder lives in this process
    observers = experiment_observers(args, names=library.names, config=library.world)
    # the recorder plays each interval whole
    shard_runs, parts = shard_plan(config, workers, args.shard_runs, recording=bool(args.record))
    # The shards' processes then draw the figures side by side.
    with (worker_pool(workers) if workers > 1 and args.ray is None else nullcontext()) as pool:
        start = time.perf_counter()
        try:
            results = run_experiment(library, config, workers=workers, observers=observers,
                                     progress=progress(args), shard_runs=args.shard_runs,
                                     store=store, ray=args.ray, pool=pool)
        except BaseException:
            for observer in observers:
                observer.abort()
            raise
        wall = time.perf_counter() - start
        made = provenance(library=where, wall_s=wall, processes=workers, argv=args.argv)
        made["ray"] = args.ray  # None: local processes; "": a local Ray instance
        made["shards"] = {"runs": shard_runs, "detectors": [list(p) for p in parts if p],
                          "reused": 0 if store is None else store.reused}
        for observer in observers:
            observer.send_provenance(made)
            print(f"recorded the first {args.record_runs} run(s) of every detector to "
                  f"{observer.close()}")
        table = table1(results.to_dict())

        def write(folder: Path) -> list[Path]:
            return [atomic_write(folder / "results.json", results.to_json()),
                    atomic_write(folder / "table1.md", table),
                    atomic_write(folder / "runs.csv", run_rows(results.runs)),
                    atomic_write(folder / "provenance.json", json.dumps(made, indent=2)),
                    *figures.online_figures(results.to_dict(), folder, runs=results.runs,
                                            pool=pool)]

        written = publish_outputs(out, EVALUATE_OUTPUTS, write)
    if store is not None:  # the run is whole: nothing left to resume
        store.clear()
        if store.reused:
            print(f"resumed: {store.reused} finished shard(s) reused from {store.folder}")
    print(table)
    print(f"wrote {out / 'results.json'}, {out / 'table1.md'}, {out / 'runs.csv'} (one row per "
          f"run), {out / 'provenance.json'} (how it was made) and "
          + ", ".join(p.name for p in written[4:]))
    return 0


def diversity(args: argparse.Namespace) -> int:
    """OMIS's diversity of the predator teams: the KL divergence of every two teams' moves."""
    import time

    from bayeslab.arguments import load_opponent_plugins
    from learning.infra.files import atomic_write, check_output_folder, folder_lock, publish_outputs
    from learning.infra.provenance import provenance
    from sim import DEFAULT_CONFIG
    from sim import diversity as measure
    from sim.opponents import opponent_names
    from viz import figures

    load_opponent_plugins(args, *(args.opponents or ()))
    names = list(args.opponents or opponent_names())
    if len(names) < 2 or len(set(names)) < len(names):
        raise ValueError("--opponents must name two or more teams, each once")
    args.locks.enter_context(folder_lock(args.out))
    out = check_output_folder(args.out, DIVERSITY_OUTPUTS, overwrite=args.overwrite,
                              command="diversity")
    start = time.perf_counter()
    view = measure.shared_states(names, DEFAULT_CONFIG, args.episodes, args.seed)
    matrix = measure.divergence_matrix(measure.move_distributions(names, view, DEFAULT_CONFIG))
    share = measure.share_above(matrix)
    report = {"opponents": names, "episodes": args.episodes, "seed": args.seed,
              "states": len(view.positions), "divergence": matrix.tolist(),
              "rows": "P_i, the team whose moves are the reference", "columns": "P_j",
              "threshold": measure.THRESHOLD, "share_above_threshold": share}
    made = provenance(library=None, wall_s=time.perf_counter() - start, processes=1,
                      argv=args.argv)

    def write(folder: Path) -> list[Path]:
        return [atomic_write(folder / "diversity.json", json.dumps(report, indent=2)),
                atomic_write(folder / "provenance.json", json.dumps(made, indent=2)),
                figures.divergence_matrix(matrix, share, folder / "diversity.png", names)]

    publish_outputs(out, DIVERSITY_OUTPUTS, write)
    print(f"diversity of {len(names)} teams on {report['states']} shared states: "
          f"{share:.3f} of the ordered pairs diverge by more than {measure.THRESHOLD:g} "
          f"(nats); wrote {out}")
    return 0


def demo(args: argparse.Namespace) -> int:
    """A seeded rollout of the world: a random prey against each predator policy."""
    from bayeslab.arguments import load_opponent_plugins
    from sim import PredatorPreyEnv
    from sim.opponents import opponent_names

    load_opponent_plugins(args)
    rng = np.random.default_rng(args.seed)
    print(f"demo: {args.episodes} episodes per opponent, uniformly random prey, seed {args.seed}")
    for name in opponent_names():
        env = PredatorPreyEnv(opponent=name)
        returns = []
        for episode in range(args.episodes):
            env.reset(seed=args.seed + episode)
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, _ = env.step(int(rng.integers(5)))
                total += reward
                done = terminated or truncated
            returns.append(total)
        shown = " ".join(f"{r:.1f}" for r in returns)
        print(f"  {name:>16}: mean {np.mean(returns):8.2f}  episodes: {shown}")
    return 0


def record(args: argparse.Namespace) -> int:
    """Record seeded rollouts of a prey policy (`viz.policy_recording.record`)."""
    from bayeslab.arguments import load_opponent_plugins
    from viz.policy_recording import RANDOM_POLICY
    from viz.policy_recording import record as record_rollouts

    load_opponent_plugins(args, args.opponent)
    path = record_rollouts(args.opponent, args.episodes, args.seed, args.out, args.prefix,
                  policy=args.policy, library=args.library, argv=args.argv)
    prey = ("a uniformly random prey" if args.policy == RANDOM_POLICY
            else f"the prey's {args.policy} response policy")
    print(f"record: {args.episodes} episodes of {prey} against {args.opponent} "
          f"(seed {args.seed}) written to {path}")
    return 0


def replay(args: argparse.Namespace) -> int:
    """Show a recording (`viz.replay.replay`)."""
    from viz.replay import replay

    replay(args.file)
    return 0


PROTOCOL_OUTPUTS = ("protocol.json", "protocol.md", "provenance.json", "protocol-*.png")


def protocol(args: argparse.Namespace) -> int:
    """The in-context protocol: seen and unseen teams at ratios, every detector."""
    import time

    from bayeslab.arguments import load_opponent_plugins
    from detection.protocol import (
        ProtocolConfig,
        check_library,
        check_pool_library,
        protocol_table,
        run_protocol,
    )
    from learning.infra.files import atomic_write, check_output_folder, folder_lock, publish_outputs
    from learning.infra.provenance import provenance
    from sim.pool import POOL, split
    from viz import figures

    pool = list(args.pool or POOL)
    plugins = load_opponent_plugins(args, *pool)
    seen, unseen = split(pool, args.split)
    config = ProtocolConfig(tuple(seen), tuple(unseen), ratios=args.ratios,
                            switch_every=args.switch_every, seeds=args.seeds, runs=args.runs,
                            episodes=args.episodes, seed=args.seed,
                            detectors=tuple(args.detectors) if args.detectors else None,
                            opponent_plugins=plugins)
    where, library = _load_library(args.library)
    check_library(library, config)
    in_context = [_load_in_context(path, library) for path in args.in_context]
    pool_library = None
    if args.pool_oracle:
        pool_library = _load_library(args.pool_oracle)[1]
        check_pool_library(pool_library, config)
    args.locks.enter_context(folder_lock(args.out))
    out = check_output_folder(args.out, PROTOCOL_OUTPUTS, overwrite=args.overwrite,
                              command="protocol")
    start = time.perf_counter()
    report = run_protocol(library, config, workers=args.workers, progress=progress(args),
                          pool_library=pool_library, in_context=in_context,
                          search=args.search)
    made = provenance(library=where, wall_s=time.perf_counter() - start,
                      processes=args.workers, argv=args.argv)
    report["pool"], report["split"] = pool, args.split

    def write(folder: Path) -> list[Path]:
        by_ratio: dict[tuple[int, int], list[dict]] = {}
        for row in report["rows"]:
            by_ratio.setdefault(tuple(row["ratio"]), []).append(row)
        return [atomic_write(folder / "protocol.json", json.dumps(report, indent=1)),
                atomic_write(folder / "protocol.md", protocol_table(report)),
                atomic_write(folder / "provenance.json", json.dumps(made, indent=2)),
                *(figures.protocol_figure(rows, folder / f"protocol-{s}-{u}.png")
                  for (s, u), rows in by_ratio.items())]

    publish_outputs(out, PROTOCOL_OUTPUTS, write)
    print(f"{len(config.ratios)} ratio(s) x {len(config.switch_every)} E, {config.seeds} test "
          f"seed(s) of {config.runs} run(s); wrote {out}")
    return 0


def _load_in_context(path: str, library):
    from detection.in_context import check_model
    from learning.in_context import load_model

    model = load_model(path)
    check_model(model, library)
    return model


def in_context(args: argparse.Namespace) -> int:
    """Train the in-context baseline on a library's own episodes; write its model file."""
    import time

    from bayeslab.arguments import load_opponent_plugins
    from detection.in_context import collect_episodes
    from learning.in_context import InContextConfig
    from learning.in_context_training import train_in_context
    from learning.infra.files import atomic_write, folder_lock

    where, library = _load_library(args.library)
    load_opponent_plugins(args, *library.names)
    out = Path(args.out)
    args.locks.enter_context(folder_lock(out))
    if out.is_dir():
        raise ValueError(f"{out} is a folder, not a model file")
    if out.exists() and not args.overwrite:
        raise ValueError(f"{out} exists: give --overwrite to replace it, or another path")
    config = InContextConfig(reads=args.reads, embedding_iterations=args.embedding_iterations,
                             response_iterations=args.response_iterations, seed=args.seed)
    start = time.perf_counter()
    data = collect_episodes(library, args.episodes, args.seed, progress=progress(args))
    model = train_in_context(data, library.names, config, progress=progress(args))
    wall = time.perf_counter() - start
    atomic_write(out, model.to_bytes({"library": str(where), "episodes": args.episodes,
                                      "seed": args.seed, "wall_s": round(wall, 1),
                                      "argv": args.argv}))
    print(f"in-context model ({args.reads}) trained on {len(data.teams)} episodes of "
          f"{len(library.names)} pairs in {wall:.0f} s; wrote {out}")
    return 0
