"""Tasks on a Ray cluster (the optional extra `ray`): `bayeslab train --ray` and `evaluate --ray`.

A task is a plain function of its inputs, as in Ray's own examples; the large read-only input
that every task shares (a library) goes through Ray's object store once (`ray.put`), not once
per task. Ray retries a task whose worker died, and every task of this project is a
deterministic function of its inputs, so a retried task gives the same bytes.
"""

from __future__ import annotations

import importlib.util
import logging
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
    ray.init(address=None if local else address, num_cpus=cpus if local else None,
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
