"""The sweep's results summarised: mean error and 95 % interval per family (over its seeds)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from wsrn.sweep._spec import TRIAL_KEYS

__all__ = ["summarise", "format_summary"]


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One record per family (the trial values but the seed), in first-seen order.

    ``{..values.., "seeds": n, "ok": n_ok, "error_m": mean, "ci95_m": half-interval (Student t,
    NaN with fewer than 2), "mapped": mean share of objects placed}``.
    """
    from wsrn.experiments._table1 import _t95

    fams: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        fams.setdefault(tuple(r[k] for k in TRIAL_KEYS), []).append(r)
    out = []
    for key, rs in fams.items():
        ok = [r for r in rs if r["status"] == "ok"]
        e = np.array([r["error_m"] for r in ok], float)
        e = e[np.isfinite(e)]
        n = len(e)
        share = [r["mapped"] / r["objects"] for r in ok if r["objects"]]
        out.append({**dict(zip(TRIAL_KEYS, key)), "seeds": len(rs), "ok": len(ok),
                    "error_m": float(e.mean()) if n else math.nan,
                    "ci95_m": float(_t95(n) * e.std(ddof=1) / math.sqrt(n)) if n > 1 else math.nan,
                    "mapped": float(np.mean(share)) if share else math.nan})
    return out


def _fmt(v: float, digits: int = 2) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def format_summary(summary: list[dict[str, Any]]) -> str:
    """A Markdown table of :func:`summarise`'s records: the values that vary, then the figures."""
    if not summary:
        return "(no trials)"
    varying = [k for k in TRIAL_KEYS if len({s[k] for s in summary}) > 1] or ["mapper"]
    head = [*varying, "seeds", "error (m)", "95 % interval (m)", "mapped"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in summary:
        ok = f"{s['ok']}" if s["ok"] == s["seeds"] else f"{s['ok']} of {s['seeds']}"
        cells = [str(s[k]) for k in varying] + [ok, _fmt(s["error_m"]), "± " + _fmt(s["ci95_m"]) if
                                                math.isfinite(s["ci95_m"]) else "–",
                                                f"{100 * s['mapped']:.0f} %" if math.isfinite(s["mapped"]) else "–"]
        lines.append("| " + " | ".join(cells) + " |")
    fixed = [f"{k} = {summary[0][k]}" for k in TRIAL_KEYS if k not in varying]
    if fixed:
        lines.append("")
        lines.append("(every trial: " + ", ".join(fixed) + ")")
    return "\n".join(lines)
