"""Tasks on a Ray cluster (the optional extra `ray`): `bayeslab train --ray` and `evaluate --ray`.

A task is a plain function of its inputs, as in Ray's own examples; the large read-only input
that every task shares (a library) goes through Ray's object store once (`ray.put`), not once
per task, and so do the sources of the plugin files loaded here (`sim.plugins.plugin_sources`):
a worker loads a `--plugin` / `--opponent-plugin` file from the driver's source, whatever its
own folder holds. Ray retries a task whose worker died, and every task of this project is a
deterministic function of its inputs, so a retried task gives the same bytes.

Security: a Ray cluster runs whatever code its clients send it (tasks are pickled Python
functions and arguments, and here the plugins' sources too), so anyone who can reach its ports
and pass its authentication can run any code, as the user that runs Ray, on every node. The
local instance that `--ray` without an address starts has the node address 127.0.0.1, so
that Ray's servers listen on the loopback interface only, and no dashboard: only processes of
this machine can reach it. On a cluster (`--ray ADDRESS`) bayes-lab is one more client, and
the cluster's own security is all there is: run its nodes on a private network that no one
else can reach (a firewall or security group that opens its ports only to the nodes and the
clients), keep Ray's token authentication on (`RAY_AUTH_MODE=token`, Ray's default for every
cluster from Ray 2.61 and for local ones from 2.59; for `ray start` on 2.60 set it on
every node and client, with the token of `ray get-auth-token` in ~/.ray/auth_token), never
set `RAY_AUTH_MODE=disabled` where others can reach the ports, turn on Ray's TLS
(`RAY_USE_TLS=1` with `RAY_TLS_SERVER_CERT`, `RAY_TLS_SERVER_KEY`, `RAY_TLS_CA_CERT`) where
the network between the nodes is not private, since the token travels in the clear without
it, and keep the dashboard on 127.0.0.1 (`ray start`'s default `--dashboard-host`), as Ray's
security guide says (https://docs.ray.io/en/latest/ray-security/index.html).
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

from sim.plugins import Source, plugin_sources, receive_sources

INSTALL = "pip install -c constraints-cpu.txt -e '.[ray]'"
LOOPBACK = "127.0.0.1"
"""The node address of the local Ray instance of `ray_tasks`."""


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
    (index of the item, result) as each finishes. Every task carries the sources of the plugin
    files loaded in this process (`_task`), which the function's `load_plugins` then loads.

    Args:
        function: a module-level function (Ray imports it by name in its workers).
        shared: passed to every task through the object store, put there once.
        items: the other arguments of each task.
        address: the cluster to join (`ray start --head` printed it; "auto" finds one on
            this machine); None or "" starts a local Ray instance of `cpus` CPUs on
            127.0.0.1 for these tasks (`init_arguments`) and stops it at the end.
        cpus: CPUs of the local instance (unused with an address).
        retries: times Ray runs a task again whose worker died.
    """
    check_ray()
    import ray

    with contextlib.nullcontext() if address else _loopback_only():
        ray.init(**init_arguments(address, cpus))
    try:
        task = ray.remote(num_cpus=1, max_retries=retries)(_task).options(
            name=function.__name__)  # the worker's process title: ray::<function>
        plugins, ref = ray.put(plugin_sources()), ray.put(shared)
        pending = {task.remote(function, plugins, ref, *item): i for i, item in enumerate(items)}
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            yield pending.pop(done[0]), ray.get(done[0])
    finally:
        ray.shutdown()  # a local instance stops; a cluster's tasks of this driver end with it


def init_arguments(address: str | None, cpus: int) -> dict[str, Any]:
    """`ray.init`'s arguments for `ray_tasks`: the cluster at `address`, or without one a new
    local instance of `cpus` CPUs (never the cluster that `ray start` left in /tmp/ray) whose
    node address is `LOOPBACK`; no dashboard either way."""
    common = dict(include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False,
                  configure_logging=True)
    if address:
        return {"address": address, "num_cpus": None, **common}
    return {"address": "local", "num_cpus": cpus, "_node_ip_address": LOOPBACK, **common}


@contextlib.contextmanager
def _loopback_only() -> Iterator[None]:
    """While a local instance starts: Ray's single-machine mode (its default on Windows and
    macOS, `RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`), in which the node address `LOOPBACK` stays
    127.0.0.1 instead of being replaced by this machine's network address. Ray's servers of a
    node whose address is 127.0.0.1 (GCS, raylet, workers, agents) listen on it alone."""
    from ray._private import ray_constants

    before = ray_constants.ENABLE_RAY_CLUSTER
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = before


def _task(function: Callable[..., Any], plugins: dict[str, Source], shared: Any,
          *item: Any) -> Any:
    """One Ray task of `ray_tasks`: `function(shared, *item)`, its `load_plugins` calls reading
    the driver's plugin files from `plugins` (`sim.plugins.receive_sources`)."""
    receive_sources(plugins)
    return function(shared, *item)


@contextlib.contextmanager
def local_cluster(nodes: int = 2, cpus: int = 1, *, timeout: float = 120.0) -> Iterator[str]:
    """A real Ray cluster of `nodes` nodes on this machine (a head and nodes - 1 others, each
    its own `ray start --block` with `cpus` CPUs, joined at 127.0.0.1; Ray gives the nodes of
    a cluster this machine's network address, on which their servers listen), for tests and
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
