"""The one atomic-write helper: modes under the umask, nothing half-written, nothing left."""

import os
import signal
import stat
import threading
import time

import pytest

from learning.infra.files import (
    AtomicTarget,
    atomic_path,
    atomic_write,
    publish_outputs,
    signals_held,
)


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_a_written_file_has_the_umask_mode_and_its_content(tmp_path, umask_022):
    path = atomic_write(tmp_path / "a.json", "{}")
    assert path.read_text() == "{}" and _mode(path) == 0o644  # mkstemp alone gives 0600
    os.umask(0o077)
    assert _mode(atomic_write(tmp_path / "b.bin", b"\x00\x01")) == 0o600
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = atomic_write(tmp_path / "results.json", "old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("the writer failed")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.json"]


def test_a_folder_replaces_the_old_one_with_default_modes(tmp_path, umask_022):
    target = tmp_path / "library"
    target.mkdir()
    (target / "stale.txt").write_text("old")
    with atomic_path(target, directory=True) as tmp:
        (tmp / "manifest.json").write_text("{}")
    assert [p.name for p in target.iterdir()] == ["manifest.json"]
    assert _mode(target) == 0o755 and _mode(target / "manifest.json") == 0o644
    assert sorted(p.name for p in tmp_path.iterdir()) == ["library"]


def test_a_discarded_target_is_removed_and_the_path_untouched(tmp_path):
    target = AtomicTarget(tmp_path / "x.rrd")
    target.tmp.write_bytes(b"partial")
    target.discard()
    assert list(tmp_path.iterdir()) == []


def test_a_run_that_fails_before_publishing_leaves_no_folder_and_no_old_output_lost(tmp_path):
    def failing(staging):
        atomic_write(staging / "results.json", "new")
        raise KeyboardInterrupt  # Ctrl-C while the figures are drawn

    with pytest.raises(KeyboardInterrupt):
        publish_outputs(tmp_path / "new", ["results.json"], failing)
    assert list(tmp_path.iterdir()) == []  # the folder it made is gone again
    old = tmp_path / "old"
    atomic_write(old / "results.json", "old")
    with pytest.raises(KeyboardInterrupt):
        publish_outputs(old, ["results.json"], failing)
    assert [p.name for p in old.iterdir()] == ["results.json"]
    assert (old / "results.json").read_text() == "old"
    written = publish_outputs(old, ["results.json"],
                              lambda staging: [atomic_write(staging / "results.json", "new")])
    assert written == [old / "results.json"] and written[0].read_text() == "new"
    assert [p.name for p in old.iterdir()] == ["results.json"]


def test_a_signal_in_a_held_block_is_raised_after_it_whichever_thread_it_reaches():
    """The main thread's signal mask would not hold a signal that another thread receives;
    swapped handlers do."""
    reached = []
    with pytest.raises(KeyboardInterrupt), signals_held():
        sender = threading.Thread(target=os.kill, args=(os.getpid(), signal.SIGINT))
        sender.start()
        sender.join()
        time.sleep(0.1)  # a handler that ran now would raise here
        reached.append("the end of the block")
    assert reached == ["the end of the block"]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
