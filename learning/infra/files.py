"""Writing files so that a reader never sees half of one: the project's one atomic-write helper.

Every output (results, tables, figures, libraries, checkpoints, recordings) is written to a
temporary name in its target's folder (same file system, so the rename is atomic), flushed to
disk, given the mode a plain `open` or `mkdir` would give (0666 or 0777 less the umask: mkstemp
and mkdtemp make 0600 and 0700), and renamed over the target. On any failure the temporary is
removed and the target is left as it was.
"""

from __future__ import annotations

import fcntl
import json
import os
import shlex
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager, suppress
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
        _fsync(file)
    tmp.chmod(default_mode(directory=True))
    _fsync(tmp)
    old = None
    if target.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
        os.replace(target, old / target.name)
    os.replace(tmp, target)
    if old is not None:
        shutil.rmtree(old)


def _fsync(path: Path) -> None:
    """Flush a file's (or a folder's entries') content to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write text (UTF-8) or bytes to `path` atomically (`atomic_path`); returns the path."""
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)
    return Path(path)


def remove_made(folder: Path, names: Iterable[str]) -> None:
    """Remove the files `names` in `folder` (those one command made there), then `folder` if
    that left it empty: whatever else is there stays."""
    for name in names:
        (folder / name).unlink(missing_ok=True)
    with suppress(OSError):
        folder.rmdir()


def run_outputs(folder: Path, patterns: Sequence[str]) -> list[Path]:
    """The files in `folder` that match one of a command's output `patterns` (globs)."""
    if not folder.is_dir():
        return []
    return sorted({p for pattern in patterns for p in folder.glob(pattern) if p.is_file()})


def check_output_folder(path: str | os.PathLike[str], patterns: Sequence[str], *,
                        overwrite: bool, command: str) -> Path:
    """The `--out` folder of `bayeslab command`, whose outputs match `patterns`, checked
    before any work and not created yet: a one-line ValueError if it is a file, or if it holds
    another run's outputs and `overwrite` is not given (a folder holds one run's outputs
    only), or if those outputs are not `command`'s (its `provenance.json` names the command
    that wrote them): `overwrite` replaces the outputs of the same command only."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a folder")
    old = run_outputs(out, patterns)
    if not old:
        return out
    shown = ", ".join(p.name for p in old[:3]) + (", ..." if len(old) > 3 else "")
    if not overwrite:
        raise ValueError(f"--out {out} holds another run's outputs ({shown}): give --overwrite "
                         "to replace them, or another folder")
    writer = written_by(out)
    if writer != command:
        made = f"of `bayeslab {writer}`" if writer else "that no provenance.json names"
        raise ValueError(f"--out {out} holds outputs {made} ({shown}): --overwrite replaces "
                         f"only those of `bayeslab {command}`; choose another folder")
    return out


def written_by(folder: Path) -> str | None:
    """The command (`evaluate`, `offline`, ...) that wrote the outputs in `folder`, as its
    `provenance.json` says; None without a readable one."""
    try:
        made = json.loads((folder / "provenance.json").read_text(encoding="utf-8"))
        words = shlex.split(made["command"])[1:]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return next((w for w in words if not w.startswith("-")), None)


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
        with signals_held():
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
def signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back during the block: a signal that comes is recorded and
    raised again after it, to the handler there was before. (Python runs signal handlers in
    the main thread whichever thread the signal reaches, so the handlers are swapped rather
    than the main thread's signal mask.) Nothing to hold outside the main thread, where no
    handler runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    kinds = (signal.SIGINT, signal.SIGTERM)
    before = {kind: signal.signal(kind, lambda signum, frame: came.append(signum))
              for kind in kinds}
    try:
        yield
    finally:
        for kind, handler in before.items():
            signal.signal(kind, signal.SIG_DFL if handler is None else handler)
        for signum in dict.fromkeys(came):
            signal.raise_signal(signum)


@contextmanager
def folder_lock(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold the folder at `path` (made or not) for one command, for the block: a lock file
    beside it (`.NAME.lock`, holding the holder's pid, locked with `flock`) that a second
    command into the same folder finds held, and is refused by in one ValueError line. A lock
    file left by a process that died is not held, and is taken over. The folders made for the
    lock file are removed again if they are empty at the end.

    Returns:
        `path`, resolved.
    """
    target = Path(path).resolve()
    if not target.name:
        raise ValueError(f"--out {path} is the root folder: choose a folder inside it")
    made = [p for p in (target.parent, *target.parent.parents) if not p.exists()]
    target.parent.mkdir(parents=True, exist_ok=True)
    lock = target.parent / f".{target.name}.lock"
    try:
        fd = _take_lock(lock, path)
        try:
            yield target
        finally:
            lock.unlink(missing_ok=True)
            os.close(fd)
    finally:
        for folder in made:  # innermost first
            with suppress(OSError):
                folder.rmdir()


def _take_lock(lock: Path, shown: object) -> int:
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, default_mode())
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise ValueError(f"--out {shown} is in use by another bayeslab command (pid "
                             f"{holder}): wait for it to end, or choose another folder") from None
        with suppress(FileNotFoundError):
            if os.stat(lock).st_ino == os.fstat(fd).st_ino:
                break
        os.close(fd)  # its last holder removed it meanwhile: take the one there now
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd
