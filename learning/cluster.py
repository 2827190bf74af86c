"""Tasks on a Ray cluster (the optional extra `ray`): `bayeslab train --ray` and `evaluate --ray`.

A task is a plain function of its inputs, as in Ray's own examples; the large read-only input
that every task shares (a library) goes through Ray's object store once (`ray.put`), not once
per task. Ray retries a task whose worker died, and every task of this project is a
deterministic function of its inputs, so a retried task gives the same bytes.
"""

from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any

INSTALL = "pip install -c constraints-cpu.txt -e '.[ray]'"


def check_ray() -> None:
    """Refuse, in one line, to run on Ray where it is not installed.

    Raises:
        ValueError: how to install it.
    """
    if importlib.util.find_spec("ray") is None:
        raise ValueError(f"--ray needs Ray, which is not installed: {INSTALL}")


def ray_tasks(
    function: Callable[..., Any],
    shared: Any,
    items: Sequence[tuple[Any, ...]],
    *,
    address: str | None,
    cpus: int,
    retries: int = 3,
) -> Iterator[tuple[int, Any]]:
    """Run `function(shared, *item)` for every item as Ray tasks of one CPU each; yield
    (index of the item, result) as each finishes.

    Args:
        function: a module-level function (Ray imports it by name in its workers).
        shared: passed to every task through the object store, put there once.
        items: the other arguments of each task.
        address: the cluster to join (`ray start --head` printed it; "auto" finds one on
            this machine); None or "" starts a local Ray instance of `cpus` CPUs for these
            tasks and stops it at the end.
        cpus: CPUs of the local instance (unused with an address).
        retries: times Ray runs a task again whose worker died.
    """
    check_ray()
    import ray

    local = not address
    # "local": a new instance, never the cluster that `ray start` left in /tmp/ray.
    ray.init(address="local" if local else address, num_cpus=cpus if local else None,
             include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False,
             configure_logging=True)
    try:
        task = ray.remote(num_cpus=1, max_retries=retries)(function)
        ref = ray.put(shared)
        pending = {task.remote(ref, *item): i for i, item in enumerate(items)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            yield pending.pop(done[0]), ray.get(done[0])
    finally:
        ray.shutdown()  # a local instance stops; a cluster's tasks of this driver end with it


@contextlib.contextmanager
def local_cluster(nodes: int = 2, cpus: int = 1, *, timeout: float = 120.0) -> Iterator[str]:
    """A real Ray cluster of `nodes` nodes on this machine (a head and nodes - 1 others, each
    its own `ray start --block` with `cpus` CPUs, bound to 127.0.0.1), for tests and
    benchmarks of the cluster path; yields its address. Every node is stopped when the block
    ends, pass or fail: each runs in a session of its own, whose process group is ended
    (SIGTERM, then SIGKILL after 30 s)."""
    check_ray()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"127.0.0.1:{port}"
    start = [sys.executable, "-m", "ray.scripts.scripts", "start", "--node-ip-address",
             "127.0.0.1", "--num-cpus", str(cpus), "--block", "--disable-usage-stats"]
    started: list[subprocess.Popen] = []
    try:
        for k in range(nodes):
            where = (["--head", "--port", str(port), "--include-dashboard", "false"] if k == 0
                     else ["--address", address])
            started.append(subprocess.Popen([*start, *where], start_new_session=True,
                                            stdout=subprocess.DEVNULL,
                                            stderr=subprocess.DEVNULL))
            _wait_for_cpus(address, (k + 1) * cpus, timeout)
        yield address
    finally:
        for node in reversed(started):
            with contextlib.suppress(ProcessLookupError):
                os.killpg(node.pid, signal.SIGTERM)
        for node in reversed(started):
            try:
                node.wait(timeout=30)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(node.pid, signal.SIGKILL)
                node.wait()
        _forget(port)


def _forget(port: int) -> None:
    """Remove the address file of this machine's latest cluster (which `ray.init()` with no
    address would try to join) if it names the cluster just stopped, as `ray stop` does."""
    from ray._private.utils import get_ray_address_file

    path = get_ray_address_file(None)
    with contextlib.suppress(OSError):
        with open(path) as f:
            mine = f.read().strip().endswith(f":{port}")
        if mine:
            os.unlink(path)


def _wait_for_cpus(address: str, cpus: int, timeout: float) -> None:
    probe = ("import ray, sys; ray.init(address=sys.argv[1], log_to_driver=False); "
             "print(int(ray.cluster_resources().get('CPU', 0)))")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        out = subprocess.run([sys.executable, "-c", probe, address], capture_output=True,
                             text=True)
        if out.returncode == 0 and out.stdout.strip() == str(cpus):
            return
        time.sleep(1)
    raise RuntimeError(f"the Ray cluster at {address} never had {cpus} CPUs")
