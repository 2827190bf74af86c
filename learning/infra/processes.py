"""Worker processes that end with the command that started them, and PyTorch's thread count."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from multiprocessing import get_context

import torch
from tqdm import tqdm

from learning.infra.files import signals_held


@contextmanager
def worker_pool(workers: int) -> Iterator[ProcessPoolExecutor]:
    """A pool of `workers` spawned processes for a `with` block, each of which exits once its
    parent is gone.

    A pool's workers outlive a parent killed by a signal it cannot clean up after (SIGKILL)
    and would go on computing what nobody will read, holding the machine's cores; so each
    worker checks once a second that the process that started it still runs. Workers ignore
    SIGINT: a Ctrl-C reaches the command alone, and when the block ends in an exception (an
    interruption, an error) the workers are terminated at once instead of finishing their
    tasks, and the pool is shut down cleanly (no leaked semaphores).
    """
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"),
                               initializer=_worker_start, initargs=(os.getpid(),))
    try:
        # Every worker is started here, with SIGINT and SIGTERM held back: a signal that came
        # while a worker was being handed its start would leave it to print a traceback.
        with signals_held():
            for _ in range(workers):
                pool.submit(int)
        yield pool
    except BaseException:
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _worker_start(parent: int) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # tqdm's default lock is a multiprocessing semaphore: a worker terminated while holding
    # one leaks it, and the resource tracker warns at the command's exit.
    tqdm.set_lock(threading.RLock())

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
