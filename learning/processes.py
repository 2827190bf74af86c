"""Worker processes that end with the command that started them, and PyTorch's thread count."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context

import torch


def worker_pool(workers: int) -> ProcessPoolExecutor:
    """A pool of `workers` spawned processes, each of which exits once its parent is gone.

    A pool's workers outlive a parent killed by a signal it cannot clean up after (SIGTERM,
    SIGKILL) and would go on computing what nobody will read, holding the machine's cores; so
    each worker checks once a second that the process that started it still runs.
    """
    return ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                               initializer=_exit_with_parent, initargs=(os.getpid(),))


def _exit_with_parent(parent: int) -> None:
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)  # no cleanup to wait for: the results have no reader any more

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


@contextmanager
def torch_threads(n: int = 1) -> Iterator[None]:
    """Run the block with PyTorch on `n` threads, then restore the caller's count.

    The library's networks are small and called on small batches: on this project's 2-core
    machine PyTorch's default threads made the experiment 10x slower than on one thread, and one
    thread keeps the results independent of the machine's cores.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
