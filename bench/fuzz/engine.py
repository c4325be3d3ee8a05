"""One fuzzing worker: a target, a driver (atheris or the fallback mutator), a time budget.

Run by :mod:`bench.fuzz` in a process of its own per target (``python -m bench.fuzz.engine``), so
that a hang or an allocation the memory cap stops ends one worker, not the run. Every input goes
through :func:`execute`, the same for both drivers:

* the target runs under a per-input CPU-time alarm (``ITIMER_PROF``, so libFuzzer's own
  ``SIGALRM`` for ``-timeout`` stays free): a decoder still running when it fires is a ``hang``;
* the worker's address space is capped (``RLIMIT_AS``: what the imports hold plus ``--mem-mb``),
  so a decoder allocating what a length field claims gets a ``MemoryError`` (a ``memory``
  finding); a peak-RSS jump above ``--rss-jump-mb`` for one input is a finding too;
* any exception escaping the target is an ``exception`` finding (the targets swallow
  :class:`wsrn.errors.WsrnError`, the only error allowed; one with an empty message comes out
  as an ``unexplained`` finding).

A finding is saved once per distinct place (exception type and innermost wsrn frame): the input
as ``<kind>-<sha1>.bin`` and its traceback as ``.txt`` in ``--out``; the worker goes on fuzzing.
Statistics are written to ``--work/stats.json`` every half second (libFuzzer ends the process
with ``exit()``, so there is no final hook). Under atheris, libFuzzer's ``-timeout`` and
``-rss_limit_mb`` are a backstop for what the alarm or the cap cannot interrupt (a C loop); its
artifacts land in ``--out`` too and the parent restarts the worker.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import re
import resource
import signal
import sys
import time
import traceback
from pathlib import Path

#: Tokens the fallback's text mutations insert (and atheris' dictionary for text targets).
TEXT_TOKENS = (
    b"0", b"-1", b"1", b"-0", b"0.0", b"1e400", b"-1e400", b"1e308", b"-1e308", b"5e-324", b"nan", b"inf",
    b"-inf", b"+inf", b"99999999999999999999999999999", b"1" + b"0" * 400, b"4294967296", b"65535", b"65536",
    b"2147483648", b"-2147483649", b"18446744073709551616", b"0x7fffffff", b"1_000", b"true", b"false", b"null",
    b'""', b"[]", b"{}", b"[[]]", b"[", b"]", b"{", b"}", b"=", b",", b'"', b"'", b"\n", b"#", b"\\u0000",
    b"\\", b"\xc3\x28", b"\xff", b"\x00", b"[[a]]", b"a = 1\n", b"[a]\n", b'"\\ud800"', b"1979-05-27T07:32:00Z",
    b"NaN", b"Infinity", b"-Infinity",
)
#: The fallback's long tokens (libFuzzer dictionary entries are short): an integer past Python's
#: 4300-digit str-to-int limit, one past the float range, a long name.
_LONG_TOKENS = (b"9" * 4400, b"1" + b"0" * 400, b"a" * 300)
_INTERESTING = (0, 1, 0x7F, 0x80, 0xFF, 0x100, 0x7FFF, 0x8000, 0xFFFF, 0x10000, 0x7FFFFFFF, 0x80000000,
                0xFFFFFFFF, 0xFFFFFFFFFFFFFFFF)
_NUMBER = re.compile(rb"-?\d+(\.\d+)?([eE][-+]?\d+)?")


class Hang(BaseException):
    """Raised by the per-input alarm (a BaseException: a decoder's ``except Exception`` cannot eat it)."""


def _alarm(_sig, _frame):
    raise Hang


class Runner:
    """Runs inputs through one target, classifying and saving what is not the typed error."""

    def __init__(self, name: str, fn, out: Path, work: Path, timeout_s: float, rss_jump_mb: float,
                 driver: str) -> None:
        self.name, self.fn, self.out, self.work = name, fn, out, work
        self.timeout_s = timeout_s
        self.rss_jump_kb = rss_jump_mb * 1024
        self.driver = driver
        self.execs = 0
        self.findings: dict[str, dict] = {}
        self.t0 = time.monotonic()
        self._next_stats = 0.0
        self._maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        self._current = os.open(work / "current.bin", os.O_RDWR | os.O_CREAT | os.O_TRUNC, 0o644)
        signal.signal(signal.SIGPROF, _alarm)

    def execute(self, data: bytes) -> dict | None:
        """Run one input; the finding (also recorded) or None."""
        self.execs += 1
        if self.driver == "fallback":  # what was running, should the process die (atheris saves it itself)
            os.ftruncate(self._current, 0)
            os.pwrite(self._current, data, 0)
        finding = None
        signal.setitimer(signal.ITIMER_PROF, self.timeout_s)
        try:
            self.fn(data)
        except Hang:
            finding = self._finding("hang", data, f"still running after {self.timeout_s:g} s of CPU time")
        except MemoryError:
            finding = self._finding("memory", data, "MemoryError under the address-space cap")
        except Exception as exc:  # noqa: BLE001 - the targets swallow the typed error; anything else is the point
            kind = "unexplained" if type(exc).__name__ == "UnexplainedError" else "exception"
            finding = self._finding(kind, data, f"{type(exc).__name__}: {exc}")
        finally:
            signal.setitimer(signal.ITIMER_PROF, 0)
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        if rss - self._maxrss > self.rss_jump_kb and finding is None:
            finding = self._finding("memory", data, f"peak RSS grew by {(rss - self._maxrss) / 1024:.0f} MB "
                                    f"on an input of {len(data)} bytes", where="rss")
        self._maxrss = max(self._maxrss, rss)
        now = time.monotonic()
        if now >= self._next_stats:
            self.write_stats()
            self._next_stats = now + 0.5
        return finding

    def _finding(self, kind: str, data: bytes, message: str, where: str | None = None) -> dict:
        tb = traceback.format_exc() if sys.exc_info()[0] is not None else ""
        if where is None:
            frames = traceback.extract_tb(sys.exc_info()[2]) if sys.exc_info()[2] else []
            wsrn = [f for f in frames if "/wsrn/" in f.filename] or frames
            last = wsrn[-1] if wsrn else None
            where = f"{last.filename.split('/src/')[-1]}:{last.lineno} ({last.name})" if last else "?"
        key = f"{kind}|{message.split(':')[0] if kind == 'exception' else ''}|{where}"
        f = self.findings.get(key)
        if f is not None:
            f["count"] += 1
            return f
        sha = hashlib.sha1(data).hexdigest()[:12]
        rep = self.out / f"{kind}-{sha}.bin"
        rep.write_bytes(data)
        rep.with_suffix(".txt").write_text(f"target {self.name}: {kind} at {where}\n{message}\n\n{tb}")
        f = {"key": key, "kind": kind, "where": where, "message": message[:500], "count": 1, "reproducer": str(rep),
             "input_bytes": len(data), "after_s": round(time.monotonic() - self.t0, 2)}
        self.findings[key] = f
        self.write_stats()
        return f

    def write_stats(self) -> None:
        s = {"target": self.name, "driver": self.driver, "executions": self.execs,
             "seconds": round(time.monotonic() - self.t0, 3), "findings": list(self.findings.values())}
        tmp = self.work / ".stats.json.tmp"
        tmp.write_text(json.dumps(s, indent=1))
        tmp.replace(self.work / "stats.json")


class Mutator:
    """The fallback driver's inputs: seeds mutated by 1-8 random byte (and, for text, token) edits."""

    def __init__(self, seeds: list[bytes], text: bool, rng: random.Random, max_len: int) -> None:
        self.seeds = [s for s in seeds] or [b""]
        self.text = text
        self.rng = rng
        self.max_len = max_len

    def __call__(self) -> bytes:
        r = self.rng
        b = bytearray(r.choice(self.seeds))
        for _ in range(r.randint(1, 8)):
            op = r.randrange(14 if self.text else 10)
            n = len(b)
            if op == 0 and n:  # flip a bit
                i = r.randrange(n)
                b[i] ^= 1 << r.randrange(8)
            elif op == 1 and n:  # a random byte
                b[r.randrange(n)] = r.randrange(256)
            elif op == 2 and n:  # an interesting integer, either byte order
                size = r.choice((1, 2, 4, 8))
                v = r.choice(_INTERESTING) & ((1 << 8 * size) - 1)
                i = r.randrange(n)
                b[i:i + size] = v.to_bytes(size, r.choice(("little", "big")))
            elif op == 3:  # insert random bytes
                i = r.randrange(n + 1)
                b[i:i] = bytes(r.randrange(256) for _ in range(r.randint(1, 16)))
            elif op == 4 and n:  # delete a range
                i = r.randrange(n)
                del b[i:i + r.randint(1, max(1, n // 4))]
            elif op == 5 and n:  # duplicate a range
                i = r.randrange(n)
                j = min(n, i + r.randint(1, 64))
                b[j:j] = b[i:j]
            elif op == 6:  # splice another seed
                other = r.choice(self.seeds)
                if other:
                    i, j = r.randrange(len(other)), r.randrange(n + 1)
                    b[j:] = other[i:]
            elif op == 7 and n:  # truncate
                del b[r.randrange(n):]
            elif op == 8 and n:  # overwrite a range with one byte
                i = r.randrange(n)
                b[i:i + r.randint(1, 32)] = bytes([r.choice((0, 0xFF, 0x20, 0x7F))]) * r.randint(1, 32)
            elif op == 9:  # a random byte string appended
                b += bytes(r.randrange(256) for _ in range(r.randint(1, 32)))
            elif op == 10:  # a number replaced by an interesting one
                nums = list(_NUMBER.finditer(b))
                if nums:
                    m = r.choice(nums)
                    b[m.start():m.end()] = r.choice(TEXT_TOKENS[:24] if r.random() < 0.9 else _LONG_TOKENS)
            elif op == 11:  # a token inserted
                i = r.randrange(n + 1)
                b[i:i] = r.choice(TEXT_TOKENS)
            elif op == 12 or op == 13:  # a line deleted, duplicated or moved
                lines = bytes(b).split(b"\n")
                k = r.randrange(len(lines))
                if op == 12:
                    del lines[k]
                else:
                    lines.insert(r.randrange(len(lines) + 1), lines[k])
                b = bytearray(b"\n".join(lines))
        return bytes(b[: self.max_len])


def _cap_memory(mem_mb: float) -> int:
    """RLIMIT_AS: what the process maps now plus ``mem_mb``; returns the cap in MB."""
    vm = 0
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            vm = int(line.split()[1]) * 1024
    cap = vm + int(mem_mb * 2**20)
    resource.setrlimit(resource.RLIMIT_AS, (cap, resource.getrlimit(resource.RLIMIT_AS)[1]))
    return cap // 2**20


def _dict_file(path: Path) -> Path:
    with path.open("w") as fh:
        for tok in TEXT_TOKENS:
            fh.write('"' + "".join(chr(c) if 32 <= c < 127 and c not in (34, 92) else f"\\x{c:02x}"
                                   for c in tok) + '"\n')
    return path


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("target")
    ap.add_argument("--seconds", type=float, required=True)
    ap.add_argument("--out", type=Path, required=True, help="reproducers (and libFuzzer's artifacts)")
    ap.add_argument("--work", type=Path, required=True, help="scratch: stats.json, corpus, the current input")
    ap.add_argument("--driver", choices=("atheris", "fallback"), required=True)
    ap.add_argument("--timeout", type=float, default=5.0, help="per input, CPU seconds")
    ap.add_argument("--mem-mb", type=float, default=1024, help="address space allowed beyond the imports")
    ap.add_argument("--rss-jump-mb", type=float, default=256, help="peak-RSS growth on one input that is a finding")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    args.work.mkdir(parents=True, exist_ok=True)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    os.environ["WSRN_FUZZ_SCRATCH"] = str(args.work / "scratch")  # removed with the work folder

    if args.driver == "atheris":
        import atheris

        # coverage feedback from wsrn's decoders and the pure-Python TOML parser
        with atheris.instrument_imports(include=["wsrn", "tomllib"]):
            from bench.fuzz.targets import TARGETS

            target = TARGETS[args.target]
            seeds = target.seeds()
            for s in seeds:  # imports every module the target reaches, inside the hook
                target.fn(s)
    else:
        from bench.fuzz.targets import TARGETS

        target = TARGETS[args.target]
        seeds = target.seeds()
    import cv2

    cv2.setNumThreads(1)
    runner = Runner(target.name, target.fn, args.out, args.work, args.timeout, args.rss_jump_mb, args.driver)
    cap_mb = _cap_memory(args.mem_mb)
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024
    max_len = max(4096, 2 * max(len(s) for s in seeds))
    (args.work / "worker.json").write_text(json.dumps({"address_space_cap_mb": cap_mb, "rss_at_start_mb": rss_mb,
                                                      "max_len": max_len, "seeds": len(seeds)}))
    if args.driver == "atheris":
        corpus = args.work / "corpus"
        corpus.mkdir(exist_ok=True)
        for s in seeds:
            (corpus / hashlib.sha1(s).hexdigest()).write_bytes(s)
        flags = [f"-max_total_time={max(1, int(args.seconds))}", f"-timeout={int(args.timeout) + 10}",
                 f"-rss_limit_mb={rss_mb + int(args.mem_mb) + 512}", f"-max_len={max_len}",
                 f"-artifact_prefix={args.out}/", f"-seed={args.seed}", "-print_final_stats=1"]
        if target.text:
            flags.append(f"-dict={_dict_file(args.work / 'tokens.dict')}")

        def one(data: bytes) -> None:
            runner.execute(data)

        atheris.Setup([sys.argv[0], *flags, str(corpus)], one)
        atheris.Fuzz()  # ends the process (exit) when the time is up
    else:
        mutate = Mutator(seeds, target.text, random.Random(args.seed), max_len)
        end = time.monotonic() + args.seconds
        for s in seeds:
            runner.execute(s)
        while time.monotonic() < end:
            for _ in range(50):
                runner.execute(mutate())
        runner.write_stats()


if __name__ == "__main__":
    main()
