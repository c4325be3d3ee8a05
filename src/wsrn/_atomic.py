"""Outputs that never look complete when they are not: files and folders committed by one rename.

* :func:`atomic_write` writes a file through a temporary file beside it with a name unique to
  the writer (``.NAME.XXXXXXXX.tmp``), renamed onto ``NAME`` when complete: two writers of the
  same file never tear each other's bytes (the last rename wins, whole).
* :class:`Staging` is a hidden temporary folder beside an output folder (``.NAME<tag>XXXXXXXX``),
  held under an exclusive ``flock`` for as long as its writer lives and marked with an
  ``INCOMPLETE`` file until it is committed; :meth:`Staging.commit` moves it into place.
* :func:`clean_stale` removes what killed writers left: temporary files and folders of one output
  that no live process holds locked.

Every file and folder gets the permissions a plain ``open()``/``mkdir()`` would give under the
process's umask (``tempfile`` makes them private: 0600/0700), so that one output does not mix
0600 and 0644 files.
"""

from __future__ import annotations

import fcntl
import glob
import os
import shutil
import stat
import tempfile
import time
from pathlib import Path

__all__ = ["atomic_write", "Staging", "clean_stale", "file_mode", "dir_mode", "INCOMPLETE", "is_locked"]

#: The marker a staging folder holds until it is committed: a reader must refuse a folder that has it.
INCOMPLETE = "INCOMPLETE"
#: A temporary file younger than this is never taken for a killed writer's (it may be between its
#: creation and its lock).
STALE_FILE_AGE_S = 10.0


def _umask() -> int:
    try:  # Linux: read it without changing it (os.umask would race with other threads)
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def file_mode() -> int:
    """The mode ``open(path, "w")`` gives a new file (0666 less the umask; 0644 with umask 022)."""
    return 0o666 & ~_umask()


def dir_mode() -> int:
    """The mode ``mkdir`` gives a new folder (0777 less the umask; 0755 with umask 022)."""
    return 0o777 & ~_umask()


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    return True


def is_locked(path: str | Path) -> bool:
    """Whether a live process holds ``path`` (a file or folder) under ``flock``."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        return not _try_lock(fd)
    finally:
        os.close(fd)


def clean_stale(out: str | Path, tags: tuple[str, ...], folders: bool = True) -> list[Path]:
    """Remove the temporary files and folders of ``out`` that killed writers left.

    A candidate is a hidden sibling ``.NAME<tag>*`` for each tag in ``tags``: a folder (when
    ``folders``), or a file ending in ``.tmp`` at least :data:`STALE_FILE_AGE_S` old; it is
    removed only when no process holds it locked (a live writer always does). Returns what was
    removed.
    """
    p = Path(out)
    removed = []
    now = time.time()
    for tag in tags:
        for cand in sorted(p.parent.glob(f".{glob.escape(p.name)}{glob.escape(tag)}*")):
            try:
                st = cand.lstat()
            except OSError:
                continue
            if stat.S_ISDIR(st.st_mode):
                if not folders:
                    continue
            elif not (stat.S_ISREG(st.st_mode) and cand.name.endswith(".tmp")
                      and now - st.st_mtime >= STALE_FILE_AGE_S):
                continue
            try:
                fd = os.open(cand, os.O_RDONLY | os.O_NOFOLLOW)
            except OSError:
                continue
            try:
                if not _try_lock(fd):
                    continue  # a live writer
                if stat.S_ISDIR(st.st_mode):
                    shutil.rmtree(cand, ignore_errors=True)
                else:
                    cand.unlink(missing_ok=True)
                removed.append(cand)
            finally:
                os.close(fd)
    return removed


def atomic_write(path: str | Path, data: bytes | str) -> None:
    """Write a file so that readers never see it half-written (unique temp file + one rename).

    The temporary file ``.NAME.XXXXXXXX.tmp`` is unique to this call and locked while it is
    written; what a killed writer left is removed by the next write of the same file. The file
    gets the umask's mode, as ``open()`` would give it.
    """
    p = Path(path)
    clean_stale(p, (".",), folders=False)
    payload = data.encode() if isinstance(data, str) else bytes(data)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        os.fchmod(fd, file_mode())
        view = memoryview(payload)
        while view:
            view = view[os.write(fd, view):]
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    finally:
        os.close(fd)


class Staging:
    """A hidden temporary folder beside ``out``, locked by its writer and marked incomplete.

    ``tag`` names the kind of writer (``".run-"``, ``".partial-"``): the folder is
    ``.NAME<tag>XXXXXXXX``. Stale folders of the same output and tag (killed writers: not locked)
    are removed when a new one is made. :meth:`commit` removes the ``INCOMPLETE`` marker and
    moves the folder into place (the previous ``out``, if any, moved aside first and deleted
    after); :meth:`close` deletes what was not committed.
    """

    def __init__(self, out: str | Path, tag: str) -> None:
        self.out = Path(out)
        self.tag = tag
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.restore_moved_aside()
        clean_stale(self.out, (tag,))
        self.path = Path(tempfile.mkdtemp(prefix=f".{self.out.name}{tag}", dir=self.out.parent))
        self._fd: int | None = os.open(self.path, os.O_RDONLY)
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        self.path.chmod(dir_mode())  # mkdtemp made it private
        (self.path / INCOMPLETE).write_text(
            f"written by process {os.getpid()}; a folder holding this file is not a complete result\n")

    def _old_prefix(self) -> str:
        return f".{self.out.name}{self.tag}old-"

    def restore_moved_aside(self) -> None:
        """A writer killed between the two renames of :meth:`commit` left ``out`` moved aside: restore it."""
        if self.out.exists():
            return
        for cand in sorted(self.out.parent.glob(f"{glob.escape(self._old_prefix())}*")):
            if cand.is_dir() and not is_locked(cand) and not (cand / INCOMPLETE).exists():
                cand.rename(self.out)
                return

    def commit(self) -> None:
        """Move the complete folder into place (two renames: ``out`` aside, the folder onto ``out``)."""
        for f in self.path.iterdir():
            if f.is_file() and f.name != INCOMPLETE:
                f.chmod(file_mode())
        (self.path / INCOMPLETE).unlink()
        old = None
        if self.out.exists():
            old = Path(tempfile.mkdtemp(prefix=self._old_prefix(), dir=self.out.parent))
            os.rmdir(old)
            self.out.rename(old)
        try:
            self.path.rename(self.out)
        except BaseException:
            if old is not None and not self.out.exists():
                old.rename(self.out)
            raise
        self.path = self.out
        self.close()
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)

    def close(self) -> None:
        """Release the lock; delete the folder unless it was committed."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if self.path != self.out:
                shutil.rmtree(self.path, ignore_errors=True)
        finally:
            os.close(fd)

    def __enter__(self) -> Path:
        return self.path

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None and self._fd is not None and self.path != self.out:
            self.commit()
        self.close()
