"""The command line's conventions in one place: paths, ``--config``, progress, numbers for people.

* **Paths.** Every input is checked (:func:`input_file`, :func:`input_folder`) and every output
  (:func:`output_file`, :func:`output_folder`) before a command starts its work, each problem
  one :class:`~wsrn.errors.PathError` line in one wording (``PATH: no such file``, ``PATH: exists;
  pass --force to replace it``, ...). An output is never written into an input's folder, and an
  existing one is replaced only with ``--force``. A command writing several files writes them
  into a hidden folder beside ``--out`` and renames it into place when all are complete
  (:class:`FolderCommit`): an interrupted command leaves no half-written output.
* **--config.** One TOML schema for every command (:data:`CONFIG_TABLES`): the whole file is
  checked whichever command reads it (an unknown table or key is an error naming it), and each
  command reads its own tables.
* **Progress.** :class:`Progress`: a bar with ETA on stderr (rich) when stderr is a terminal,
  whatever stdout is; plain lines when it is not; nothing with ``--quiet``.

Light at import (no numpy): the parser stays instant.
"""

from __future__ import annotations

import hashlib
import math
import os
import sys
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from wsrn.errors import ConfigError, PathError

__all__ = ["EXIT_OK", "EXIT_ERROR", "EXIT_USAGE", "EXIT_INTERRUPTED", "CONFIG_TABLES", "input_file", "input_folder",
           "output_file", "output_folder", "FolderCommit", "read_config", "Progress", "cache_dir", "config_hash",
           "fmt_num", "fmt_m"]

#: The exit status policy (README, "Exit status").
EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

#: The one ``--config`` schema: each top-level key, and the commands that read it.
CONFIG_TABLES = {
    "scenario": ("run", "render"),
    "radio": ("run",),
    "protocol": ("run",),
    "loss": ("run",),
    "mission": ("run",),
    "online": ("run",),
    "camera": ("run", "render"),
    "vision": ("run",),
    "security": ("run",),
    "attack": ("run",),
    "faults": ("run",),
    "mapper": ("map",),
}

#: The environment variable that moves the cache (default ``$XDG_CACHE_HOME/wsrn``, ``~/.cache/wsrn``).
CACHE_ENV = "WSRN_CACHE_DIR"


# -- paths ----------------------------------------------------------------------------------------
def input_file(path: Path, what: str = "file") -> Path:
    """``path`` is a readable file, else a PathError (``PATH: no such file``)."""
    p = Path(path)
    if not p.exists():
        raise PathError(f"{p}: no such {what}")
    if p.is_dir():
        raise PathError(f"{p}: is a folder, not a {what}")
    if not os.access(p, os.R_OK):
        raise PathError(f"{p}: cannot be read (permission denied)")
    return p


def input_folder(path: Path, what: str = "folder") -> Path:
    """``path`` is a readable folder, else a PathError (``PATH: no such folder``)."""
    p = Path(path)
    if not p.exists():
        raise PathError(f"{p}: no such {what}")
    if not p.is_dir():
        raise PathError(f"{p}: is a file, not a {what}")
    if not os.access(p, os.R_OK | os.X_OK):
        raise PathError(f"{p}: cannot be read (permission denied)")
    return p


def _creatable(folder: Path) -> None:
    """``folder`` exists as a writable folder or can be made: its first existing ancestor is one."""
    p = Path(os.path.abspath(folder))
    while not p.exists():
        p = p.parent
    if not p.is_dir():
        raise PathError(f"{_rel(p)}: is a file, not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise PathError(f"{_rel(p)}: cannot be written (permission denied)")


def _rel(p: Path) -> Path:
    try:
        return p.relative_to(Path.cwd())
    except ValueError:
        return p


def _inside(path: Path, folders: Iterable[Path]) -> Path | None:
    """The first of ``folders`` that ``path`` lies in (or is), else None."""
    a = Path(os.path.realpath(path))
    for f in folders:
        b = Path(os.path.realpath(f))
        if a == b or b in a.parents:
            return Path(f)
    return None


def output_file(path: str | Path, force: bool, inputs: Iterable[Path] = ()) -> Path:
    """Check an output file before any work: not a folder, not existing (unless ``force``), writable.

    ``inputs``: the command's input files and folders; the output may not be one of them, nor
    lie in an input folder.
    """
    p = Path(path)
    if str(path).endswith(("/", os.sep)):
        raise PathError(f"{path}: names a folder; --out names the file to write")
    where = _inside(p, inputs)
    if where is not None:
        kind = "in an input" if Path(where).is_dir() else "an input"
        raise PathError(f"{p}: is {kind} ({where}); write the output elsewhere")
    if p.is_dir():
        raise PathError(f"{p}: is a folder; --out names the file to write")
    if p.exists() and not force:
        raise PathError(f"{p}: exists; pass --force to replace it")
    _creatable(p.parent)
    if p.exists() and not os.access(p, os.W_OK):
        raise PathError(f"{p}: cannot be written (permission denied)")
    return p


def output_folder(path: str | Path, force: bool, inputs: Iterable[Path] = ()) -> Path:
    """Check an output folder before any work: not a file, empty or absent (unless ``force``), writable.

    The folder may not be (or lie in, or hold) one of the command's ``inputs``.
    """
    p = Path(path)
    inputs = list(inputs)
    where = _inside(p, [i for i in inputs if Path(i).is_dir()])
    if where is not None:
        raise PathError(f"{p}: is in an input folder ({where}); write the output elsewhere")
    held = [i for i in inputs if _inside(i, [p]) is not None]
    if held:
        raise PathError(f"{p}: holds an input ({held[0]}); write the output elsewhere")
    if p.exists() and not p.is_dir():
        raise PathError(f"{p}: is a file; --out names a folder for this command's files")
    if p.is_dir() and any(p.iterdir()) and not force:
        raise PathError(f"{p}: exists and is not empty; pass --force to replace it")
    _creatable(p.parent)
    return p


class FolderCommit:
    """Write a folder whole: into a hidden temporary folder beside it, renamed into place at the end.

    ``with FolderCommit(out) as tmp: ...write into tmp...``; on success the previous ``out`` (if
    any: the caller checked ``--force``) is replaced; on an error or Ctrl-C nothing changes. The
    temporary folder (``.NAME.partial-*``) is locked and marked ``INCOMPLETE`` while it is written;
    what a killed command left is removed by the next command writing ``out``
    (:class:`wsrn._atomic.Staging`).
    """

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.tmp: Path | None = None
        self._staging: Any = None

    def __enter__(self) -> Path:
        from wsrn._atomic import Staging

        self._staging = Staging(self.out, ".partial-")
        self.tmp = self._staging.path
        return self.tmp

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self._staging.__exit__(exc_type, exc, tb)


# -- --config -------------------------------------------------------------------------------------
def read_config(path: Path | None, command: str, quiet: bool = False) -> dict[str, Any]:
    """The ``--config`` file, every table checked; ``{}`` without one.

    A missing or unreadable file is a PathError; a syntax error, an unknown table or key, or a bad
    value a ConfigError naming the file and the dotted key. A file that sets nothing ``command``
    reads is said on stderr (unless ``quiet``): it is not an error (one file configures every
    command), but it is not silence either.
    """
    if path is None:
        return {}
    from wsrn.config import load_toml

    input_file(path)
    data = load_toml(path)
    for key in data:
        if key not in CONFIG_TABLES:
            raise ConfigError(f"{path}: unknown table [{key}] (known: {', '.join(CONFIG_TABLES)})")
    run_part = {k: v for k, v in data.items() if k != "mapper"}
    if run_part:
        from wsrn.mission._config import RunConfig

        try:
            RunConfig().with_overrides(run_part).resolve_scenario()
        except ConfigError as exc:
            raise ConfigError(f"{path}: {exc}") from None
    if "mapper" in data:
        _check_mapper_tables(path, data["mapper"])
    used = [k for k in data if command in CONFIG_TABLES[k]]
    if not used and not quiet:
        mine = ", ".join(f"[{k}]" for k, v in CONFIG_TABLES.items() if command in v)
        print(f"wsrn: note: {path} sets nothing `{command}` reads ({mine})", file=sys.stderr)
    return data


def _check_mapper_tables(path: Path, tables: Any) -> None:
    import inspect

    from wsrn.mapping._base import MAPPERS, make_mapper
    from wsrn.registry import MAPPER_MODULES

    if not isinstance(tables, dict) or not all(isinstance(v, dict) for v in tables.values()):
        raise ConfigError(f"{path}: mapper: expected tables [mapper.NAME] (NAME one of {', '.join(MAPPER_MODULES)})")
    for name, params in tables.items():
        if name not in MAPPER_MODULES:
            raise ConfigError(f"{path}: unknown table [mapper.{name}] (known mappers: {', '.join(MAPPER_MODULES)})")
        make_mapper(name)  # registers it
        sig = inspect.signature(MAPPERS[name].__init__)
        known = [p for p in sig.parameters if p != "self"]
        for key in params:
            if key not in known:
                raise ConfigError(f"{path}: mapper.{name}.{key}: unknown parameter (known: {', '.join(known)})")


# -- the cache ------------------------------------------------------------------------------------
def cache_dir() -> Path:
    """Where wsrn keeps what it computed implicitly: ``$WSRN_CACHE_DIR``, else ``$XDG_CACHE_HOME/wsrn``,
    else ``~/.cache/wsrn``."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wsrn"


def config_hash(*parts: str) -> str:
    """A short stable key for a cache entry (SHA-256 over the parts)."""
    h = hashlib.sha256()
    for p in parts:
        h.update(p.encode())
        h.update(b"\0")
    return h.hexdigest()[:16]


# -- progress -------------------------------------------------------------------------------------
class Progress:
    """A progress bar with ETA on stderr, or plain lines when stderr is not a terminal.

    ``with Progress(label, enabled) as bar: bar.update(done, total, what)``. Whatever stdout is
    (piped, redirected), the bar goes to stderr; ``enabled=False`` (``--quiet``) shows nothing.
    """

    #: Without a terminal: at most one line per this many seconds (and every change of ``what``).
    PLAIN_EVERY_S = 5.0

    def __init__(self, label: str, enabled: bool = True, total: int | None = None) -> None:
        self.label = label
        self.enabled = enabled
        self.total = total
        self._bar: Any = None
        self._task: Any = None
        self._t0 = time.perf_counter()
        self._last_line = -math.inf
        self._last_what: str | None = None

    def __enter__(self) -> Progress:
        if not self.enabled:
            return self
        self._t0 = time.perf_counter()
        if sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                                     TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                                     console=Console(stderr=True), transient=True)
            self._bar.__enter__()
            self._task = self._bar.add_task(self.label, total=self.total)
        return self

    def update(self, done: int | None = None, total: int | None = None, what: str | None = None) -> None:
        if not self.enabled:
            return
        if total is not None:
            self.total = total
        desc = f"{self.label}: {what}" if what else self.label
        if self._bar is not None:
            kw: dict[str, Any] = {"description": desc}
            if done is not None:
                kw["completed"] = done
            if self.total is not None:
                kw["total"] = self.total
            self._bar.update(self._task, **kw)
            return
        now = time.perf_counter()
        if what != self._last_what or now - self._last_line >= self.PLAIN_EVERY_S:
            count = f" {done}/{self.total}" if done is not None and self.total and not what else ""
            print(f"  [{now - self._t0:6.1f} s] {desc}{count}", file=sys.stderr, flush=True)
            self._last_line, self._last_what = now, what

    def note(self, text: str) -> None:
        """A line that stays (above the bar)."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.console.print(text, markup=False, highlight=False)
        else:
            print(text, file=sys.stderr, flush=True)

    def __exit__(self, *exc: Any) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
            self._bar = None


# -- numbers for people ---------------------------------------------------------------------------
def fmt_num(v: Any, digits: int = 3) -> str:
    """A number as people write it: ``0.1`` not ``0.10000000149011612``, ``-`` for None/NaN."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.{digits}g}"
    if isinstance(v, (list, tuple)):
        return " x ".join(fmt_num(x, digits) for x in v)
    return str(v)


def fmt_m(v: float | None, digits: int = 2) -> str:
    """A length in metres, ``-`` when there is none."""
    return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f} m"
