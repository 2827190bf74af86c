"""Writing files so that a reader never sees half of one: the project's one atomic-write helper.

Every output (results, tables, figures, libraries, checkpoints, recordings) is written to a
temporary name in its target's folder (same file system, so the rename is atomic), flushed to
disk, given the mode a plain `open` or `mkdir` would give (0666 or 0777 less the umask: mkstemp
and mkdtemp make 0600 and 0700), and renamed over the target. On any failure the temporary is
removed and the target is left as it was.
"""

from __future__ import annotations

import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path


def umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def default_mode(*, directory: bool = False) -> int:
    """The mode a plain `open` (0666) or `mkdir` (0777) gives under the umask."""
    return (0o777 if directory else 0o666) & ~umask()


class AtomicTarget:
    """A temporary path beside `path` to write into, then `commit` (it replaces `path`) or
    `discard` (it is removed, `path` untouched): for writers that stay open a while, such as a
    recording; `atomic_path` is the same as a `with` block.

    A file is flushed to disk before the rename. A folder (`directory=True`, created empty) gets
    its own and its files' default modes; an existing folder at `path` is moved aside first and
    deleted once the new one is in place.
    """

    def __init__(self, path: str | os.PathLike[str], *, directory: bool = False) -> None:
        self.path = Path(path)
        self.directory = directory
        self.path.parent.mkdir(parents=True, exist_ok=True)
        prefix = f".{self.path.name}.tmp-"
        if directory:
            self.tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=self.path.parent))
        else:
            fd, name = tempfile.mkstemp(prefix=prefix, dir=self.path.parent)
            os.close(fd)
            self.tmp = Path(name)

    def commit(self) -> Path:
        """Move what was written to `path`; the temporary is removed if that fails."""
        try:
            if self.directory:
                _commit_folder(self.tmp, self.path)
            else:
                with open(self.tmp, "rb+") as f:
                    os.fsync(f.fileno())
                self.tmp.chmod(default_mode())
                os.replace(self.tmp, self.path)
        except BaseException:
            self.discard()
            raise
        return self.path

    def discard(self) -> None:
        """Remove the temporary; `path` is left as it was."""
        if self.tmp.is_dir():
            shutil.rmtree(self.tmp, ignore_errors=True)
        else:
            self.tmp.unlink(missing_ok=True)


@contextmanager
def atomic_path(path: str | os.PathLike[str], *, directory: bool = False) -> Iterator[Path]:
    """Yield a temporary path beside `path` to write into (`AtomicTarget`); a clean exit
    commits it over `path`, an exception discards it."""
    target = AtomicTarget(path, directory=directory)
    try:
        yield target.tmp
    except BaseException:
        target.discard()
        raise
    target.commit()


def _commit_folder(tmp: Path, target: Path) -> None:
    for file in tmp.rglob("*"):
        file.chmod(default_mode(directory=file.is_dir()))
    tmp.chmod(default_mode(directory=True))
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        os.replace(target, old / target.name)
    os.replace(tmp, target)
    if old is not None:
        shutil.rmtree(old)


def atomic_write(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write text (UTF-8) or bytes to `path` atomically (`atomic_path`); returns the path."""
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)
    return Path(path)


def run_outputs(folder: Path, patterns: Sequence[str]) -> list[Path]:
    """The files in `folder` that match one of a command's output `patterns` (globs)."""
    if not folder.is_dir():
        return []
    return sorted({p for pattern in patterns for p in folder.glob(pattern) if p.is_file()})


def check_output_folder(path: str | os.PathLike[str], patterns: Sequence[str], *,
                        overwrite: bool) -> Path:
    """The `--out` folder of a command whose outputs match `patterns`, checked before any work
    and not created yet: a one-line ValueError if it is a file, or if it holds another run's
    outputs and `overwrite` is not given (a folder holds one run's outputs only)."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    old = run_outputs(out, patterns)
    if old and not overwrite:
        shown = ", ".join(p.name for p in old[:3]) + (", ..." if len(old) > 3 else "")
        raise ValueError(f"--out {out} holds another run's outputs ({shown}): give --overwrite "
                         "to replace them, or another folder")
    return out


def publish_outputs(folder: Path, patterns: Sequence[str],
                    write: Callable[[Path], Sequence[Path]]) -> list[Path]:
    """Write a run's outputs at once: `write(staging)` writes them into a staging folder inside
    `folder` and returns them; then the old outputs (`patterns`) are removed and the new ones
    renamed in, with SIGINT and SIGTERM held back until the last rename (from the main
    thread). Nothing of the new run appears unless all of it was written, and a folder made
    here is removed again if nothing was published into it."""
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".outputs-", dir=folder))
    try:
        written = list(write(staging))
        with _signals_held():
            for old in run_outputs(folder, patterns):
                old.unlink()
            for path in written:
                os.replace(path, folder / path.name)
        return [folder / path.name for path in written]
    finally:
        shutil.rmtree(staging, ignore_errors=True)
        if created and not any(folder.iterdir()):
            folder.rmdir()


@contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back during the block (a signal that came is handled after it);
    nothing to hold outside the main thread, where no handler runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, held)
