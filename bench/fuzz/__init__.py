"""Fuzzing wsrn's decoders (issue 11, section 2): ``python -m bench.fuzz``, and ``make bench`` for a fixed budget.

Every decoder of untrusted input (802.15.4 frames, secured frames, protocol messages, pcap,
descriptor clouds, calibration / scenario / run / sweep TOML, CSV logs, Plaza1 folders, run
folders, images, PFM, feature files, ranging JSON) is a target in :mod:`bench.fuzz.targets`;
the contract: only wsrn's typed error (:class:`wsrn.errors.WsrnError`), no hang, no allocation
beyond the memory cap. Drivers: atheris (libFuzzer, coverage-guided; ``pip install -e
.[fuzz]``) when it is installed, else a random-mutation fallback on the same targets and
seeds, so the harness runs everywhere; fuzz.json says which ran.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["main", "run"]

OUT = Path(__file__).resolve().parents[1] / "out"
#: libFuzzer artifact prefixes: a crash, a hang past its -timeout, RSS past -rss_limit_mb.
_ARTIFACTS = {"crash-": "crash", "timeout-": "hang", "oom-": "memory", "leak-": "leak"}
_MAX_RESTARTS = 25


def atheris_version() -> str | None:
    try:
        from importlib.metadata import version

        import atheris  # noqa: F401
    except ImportError:
        return None
    try:
        return version("atheris")
    except Exception:  # noqa: BLE001
        return "?"


def _merge(findings: dict[str, dict], new: list[dict]) -> None:
    for f in new:
        key = f.get("key") or f"{f['kind']}|{f['where']}"
        if key in findings:
            findings[key]["count"] += f["count"]
        else:
            findings[key] = dict(f)


def fuzz_target(name: str, seconds: float, driver: str, out_root: Path, timeout_s: float, mem_mb: float,
                seed: int, verbose: bool = True) -> dict:
    """Fuzz one target for ``seconds`` (restarting its worker after a fatal finding)."""
    from bench.fuzz.targets import TARGETS, shm

    target = TARGETS[name]
    out = out_root / "fuzz" / name
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    findings: dict[str, dict] = {}
    execs, restarts, fuzz_s = 0, 0, 0.0
    info: dict = {}
    t0 = time.monotonic()
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    while True:
        left = seconds - (time.monotonic() - t0)
        if restarts and (left < 1 or restarts > _MAX_RESTARTS):  # the first run always runs
            break
        left = max(left, 0.5)
        with tempfile.TemporaryDirectory(prefix=f"wsrn-fuzz-{name}-", dir=shm()) as work_dir:
            work = Path(work_dir)
            cmd = [sys.executable, "-m", "bench.fuzz.engine", name, "--seconds", f"{left:.1f}", "--out", str(out),
                   "--work", str(work), "--driver", driver, "--timeout", str(timeout_s), "--mem-mb", str(mem_mb),
                   "--seed", str(seed + restarts)]
            with open(work / "log.txt", "wb") as log:
                try:
                    rc = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
                                        env=env, timeout=left + 120).returncode
                except subprocess.TimeoutExpired:
                    rc = "timeout"
            stats = json.loads((work / "stats.json").read_text()) if (work / "stats.json").exists() else {}
            if (work / "worker.json").exists():
                info = json.loads((work / "worker.json").read_text())
            execs += stats.get("executions", 0)
            fuzz_s += stats.get("seconds", 0.0)
            _merge(findings, stats.get("findings", []))
            fatal = []
            for art in sorted(out.iterdir()):
                prefix = next((p for p in _ARTIFACTS if art.name.startswith(p)), None)
                if art.name.startswith("slow-unit-"):
                    art.unlink()
                elif prefix is not None and art.suffix != ".bin":
                    rep = art.with_name(f"{_ARTIFACTS[prefix]}-{art.name[len(prefix):][:12]}.bin")
                    art.replace(rep)
                    fatal.append({"kind": _ARTIFACTS[prefix], "where": f"libFuzzer {prefix[:-1]}",
                                  "message": f"the worker was stopped by libFuzzer ({prefix[:-1]})", "count": 1,
                                  "reproducer": str(rep), "input_bytes": rep.stat().st_size})
            if rc not in (0, "timeout") and not fatal:
                if (work / "current.bin").exists() and driver == "fallback":
                    data = (work / "current.bin").read_bytes()
                    rep = out / f"crash-{abs(hash(data)) % 16**12:012x}.bin"
                    rep.write_bytes(data)
                    fatal.append({"kind": "crash", "where": f"worker exit status {rc}", "count": 1,
                                  "message": "the worker died (signal or exit) on this input",
                                  "reproducer": str(rep), "input_bytes": len(data)})
                elif not stats:
                    tail = (work / "log.txt").read_text(errors="replace")[-2000:]
                    raise RuntimeError(f"fuzz worker for {name} failed (exit {rc}):\n{tail}")
            _merge(findings, fatal)
            if rc == "timeout":
                _merge(findings, [{"kind": "hang", "where": "worker wall-clock timeout", "count": 1,
                                   "message": "the worker overran its budget by 120 s", "reproducer": None}])
            if rc == 0 and not fatal:
                break
            restarts += 1
    wall = time.monotonic() - t0
    res = {"decoder": target.decoder, "driver": driver, "seconds": round(wall, 1), "executions": execs,
           "inputs_per_s": round(execs / fuzz_s, 1) if fuzz_s else 0.0, "restarts": restarts,
           "findings": sorted(findings.values(), key=lambda f: (f["kind"], f["where"])), **info}
    if verbose:
        print(f"  {name:14s} {execs:9d} inputs  {res['inputs_per_s']:9.1f}/s  findings {len(findings)}"
              + "".join(f"\n      {f['kind']}: {f['where']}: {f['message'][:160]} (x{f['count']}) -> {f['reproducer']}"
                        for f in res["findings"]), flush=True)
    return res


def run(seconds: float = 20.0, only: list[str] | None = None, driver: str = "auto", out_root: Path = OUT,
        timeout_s: float = 5.0, mem_mb: float = 1024, seed: int = 1) -> dict:
    """Fuzz every target (or ``only``) for ``seconds`` each; writes ``out_root``/fuzz.json."""
    from bench.fuzz.targets import TARGETS

    names = only or list(TARGETS)
    unknown = [n for n in names if n not in TARGETS]
    if unknown:
        raise SystemExit(f"bench.fuzz: unknown target(s) {', '.join(unknown)}; known: {', '.join(TARGETS)}")
    version = atheris_version()
    if driver == "auto":
        driver = "atheris" if version else "fallback"
    if driver == "atheris" and not version:
        raise SystemExit("bench.fuzz: --driver atheris, but atheris is not installed (pip install -e '.[fuzz]')")
    label = (f"atheris {version} (libFuzzer, coverage of wsrn and tomllib)" if driver == "atheris"
             else f"fallback (random mutations of the seeds; atheris {'not used' if version else 'not installed'})")
    print(f"bench.fuzz: driver {label}; {seconds:g} s per target, per-input timeout {timeout_s:g} s CPU, "
          f"memory cap +{mem_mb:g} MB", flush=True)
    results = {}
    for name in names:
        results[name] = fuzz_target(name, seconds, driver, out_root, timeout_s, mem_mb, seed)
    doc = {
        "driver": driver, "driver_label": label, "atheris": version, "seconds_per_target": seconds,
        "per_input_timeout_cpu_s": timeout_s, "memory_cap_mb_beyond_imports": mem_mb,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version()},
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "totals": {"targets": len(results), "executions": sum(r["executions"] for r in results.values()),
                   "findings": sum(len(r["findings"]) for r in results.values())},
        "targets": results,
    }
    out_root.mkdir(parents=True, exist_ok=True)
    path = out_root / ("fuzz.json" if only is None else f"fuzz_{'_'.join(names)}.json" if len(names) <= 3
                       else "fuzz_subset.json")
    path.write_text(json.dumps(doc, indent=1) + "\n")
    t = doc["totals"]
    print(f"bench.fuzz: {t['targets']} targets, {t['executions']} inputs, {t['findings']} findings -> {path}")
    return doc


def reproduce(target: str, path: Path) -> int:
    """Run one saved input through ``target`` here; 1 when something other than the typed error escapes."""
    import traceback

    from bench.fuzz.targets import TARGETS

    try:
        TARGETS[target].fn(path.read_bytes())
    except Exception:  # noqa: BLE001
        traceback.print_exc()
        return 1
    print(f"{path}: {target}: only the typed error (or none)")
    return 0


def main(argv: list[str] | None = None, quick: bool = False) -> None:
    ap = argparse.ArgumentParser(prog="python -m bench.fuzz", description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0 if quick else 20.0, help="budget per target (default 20)")
    ap.add_argument("--only", nargs="+", metavar="TARGET", help="these targets only")
    ap.add_argument("--driver", choices=("auto", "atheris", "fallback"), default="auto")
    ap.add_argument("--timeout", type=float, default=5.0, help="per-input CPU-time limit, s (a hang)")
    ap.add_argument("--mem-mb", type=float, default=1024, help="address space a worker may add to its imports")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--reproduce", type=Path, metavar="FILE", help="run FILE through the one --only target")
    ap.add_argument("--list", action="store_true", help="list the targets")
    args = ap.parse_args([] if argv is None else argv)  # bench.run_all calls main(quick=...)
    if args.list:
        from bench.fuzz.targets import TARGETS

        for t in TARGETS.values():
            print(f"{t.name:14s} {t.decoder}")
        return
    if args.reproduce is not None:
        if not args.only or len(args.only) != 1:
            raise SystemExit("bench.fuzz: --reproduce needs one --only TARGET")
        raise SystemExit(reproduce(args.only[0], args.reproduce))
    run(args.seconds, args.only, args.driver, OUT, args.timeout, args.mem_mb, args.seed)
