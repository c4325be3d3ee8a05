"""Issue 11, section 4: outputs that do not lie (unique temp names, one mode, stale temporaries cleaned,
folders marked incomplete until committed)."""

from __future__ import annotations

import multiprocessing
import os
import threading
import time

import pytest

from wsrn._atomic import INCOMPLETE, STALE_FILE_AGE_S, Staging, atomic_write, file_mode
from wsrn.config import atomic_write as config_atomic_write


def _hammer(path: str, byte: bytes, n: int, size: int) -> None:
    for _ in range(n):
        atomic_write(path, byte * size)


def test_two_writer_threads_never_tear_each_others_file(tmp_path):
    assert config_atomic_write is atomic_write
    p = tmp_path / "out.bin"
    size, n = 256 * 1024, 60
    errors: list[BaseException] = []
    seen: set[bytes] = set()
    stop = threading.Event()

    def writer(byte: bytes) -> None:
        try:
            _hammer(str(p), byte, n, size)
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    def reader() -> None:
        while not stop.is_set():
            try:
                data = p.read_bytes()
            except FileNotFoundError:
                continue
            seen.add(bytes(set(data)) + bytes([len(data) == size]))

    threads = [threading.Thread(target=writer, args=(b,)) for b in (b"a", b"b")]
    r = threading.Thread(target=reader)
    r.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stop.set()
    r.join()
    assert errors == []
    assert seen <= {b"a\x01", b"b\x01"}  # every read saw one writer's whole file
    assert p.read_bytes() in (b"a" * size, b"b" * size)
    assert [q.name for q in tmp_path.iterdir()] == ["out.bin"]  # no temporary left


def test_two_writer_processes_never_tear_each_others_file(tmp_path):
    # with the old fixed temporary name one writer's rename took the other's file away
    # (FileNotFoundError: exit 1) or renamed it half-written
    p = tmp_path / "out.bin"
    size = 64 * 1024
    ctx = multiprocessing.get_context("fork")
    procs = [ctx.Process(target=_hammer, args=(str(p), b, 300, size)) for b in (b"x", b"y")]
    for q in procs:
        q.start()
    torn = 0
    while any(q.is_alive() for q in procs):
        try:
            data = p.read_bytes()
        except FileNotFoundError:
            continue
        torn += data not in (b"x" * size, b"y" * size)
    for q in procs:
        q.join(60)
    assert [q.exitcode for q in procs] == [0, 0] and torn == 0
    assert p.read_bytes() in (b"x" * size, b"y" * size)
    assert [q.name for q in tmp_path.iterdir()] == ["out.bin"]


def test_files_get_the_mode_open_would_give_them(tmp_path):
    from wsrn.radio import PcapWriter

    atomic_write(tmp_path / "a.json", "{}")
    with PcapWriter(tmp_path / "radio.pcap") as w:
        w.write(0.0, b"\x01\x02")
    plain = tmp_path / "plain.txt"
    plain.write_text("x")
    mode = plain.stat().st_mode & 0o777
    assert mode == file_mode()
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == mode
    assert (tmp_path / "radio.pcap").stat().st_mode & 0o777 == mode  # was 0600


def test_a_killed_writers_temporary_file_is_removed_by_the_next_write_unless_live(tmp_path):
    stale = tmp_path / ".m.json.dead1234.tmp"
    stale.write_text("half")
    old = time.time() - STALE_FILE_AGE_S - 5
    os.utime(stale, (old, old))
    young = tmp_path / ".m.json.young123.tmp"
    young.write_text("in flight")
    atomic_write(tmp_path / "m.json", "{}")
    assert not stale.exists() and young.exists()  # a file younger than the age may be a live writer's
    # a live writer (holding its lock) is never touched, however old
    import fcntl

    live = tmp_path / ".m.json.live1234.tmp"
    live.write_text("writing")
    os.utime(live, (old, old))
    fd = os.open(live, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        atomic_write(tmp_path / "m.json", "{}")
        assert live.exists()
    finally:
        os.close(fd)
    atomic_write(tmp_path / "m.json", "{}")
    assert not live.exists()


def test_a_staging_folder_is_marked_incomplete_locked_and_committed_whole(tmp_path):
    out = tmp_path / "res"
    with Staging(out, ".partial-") as tmp:
        (tmp / "a.txt").write_text("1")
        assert (tmp / INCOMPLETE).exists() and not out.exists()
        # another writer into the same output does not remove a live staging folder
        other = Staging(out, ".partial-")
        assert tmp.exists()
        other.close()
        assert not other.path.exists()
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]
    assert (out / "a.txt").stat().st_mode & 0o777 == file_mode()
    assert [p.name for p in tmp_path.iterdir()] == ["res"]


def test_a_killed_writers_staging_folder_is_removed_by_the_next_writer(tmp_path):
    out = tmp_path / "res"
    dead = tmp_path / ".res.partial-dead"
    dead.mkdir()
    (dead / INCOMPLETE).write_text("")
    with Staging(out, ".partial-") as tmp:
        assert not dead.exists()
        (tmp / "b").write_text("2")
    assert (out / "b").read_text() == "2"


def test_an_error_inside_leaves_the_previous_output(tmp_path):
    out = tmp_path / "res"
    with Staging(out, ".partial-") as tmp:
        (tmp / "v").write_text("old")
    with pytest.raises(KeyboardInterrupt), Staging(out, ".partial-") as tmp:
        (tmp / "v").write_text("new")
        raise KeyboardInterrupt
    assert (out / "v").read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["res"]


def test_a_writer_killed_between_the_two_renames_gets_the_previous_output_back(tmp_path):
    out = tmp_path / "res"
    with Staging(out, ".run-") as tmp:
        (tmp / "v").write_text("old")
    out.rename(tmp_path / ".res.run-old-abc")  # what a kill between the renames leaves
    with Staging(out, ".run-") as tmp:
        assert (out / "v").read_text() == "old"  # restored before anything else
        (tmp / "v").write_text("new")
    assert (out / "v").read_text() == "new" and [p.name for p in tmp_path.iterdir()] == ["res"]
