"""RSSI ranging: the log-distance model (eq. 1) fitted and inverted (eq. 2).

``Prx = Ptx + K - 10 eta log10(d / d0) + Psi``                         (1)

``d_hat = d0 * 10 ** ((Ptx + K - mean(Prx)) / (10 eta))``                (2)

Here ``P0 = Ptx + K`` is the received power at the reference distance ``d0``.

Indoors the power does not fall for ever: a reverberant (diffuse) field of about constant power
``F`` fills the room, so the mean received power is the power sum

``h(d) = 10 log10(10 ** ((P0 - 10 eta log10(d / d0)) / 10) + 10 ** (F / 10))``          (1')

(:class:`PathLossModel` with ``floor_dbm``), whose slope ``dh/dd`` goes to zero where the direct
ray sinks below ``F``: a far link says little about its length, a near one much. Its residual
std may grow with distance, ``sigma(d) = sigma_db (d / d0) ** sigma_exponent``. Such a model is
used in the RSSI (dB) domain (:meth:`PathLossModel.range_std`: the Fisher information of one
reading about the distance is ``1 / range_std(d)**2``), never inverted into ranges for the
paper's mappers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wsrn.errors import DataFileError, WsrnError

__all__ = ["PathLossModel", "RangingError", "RangingModelError", "fit_path_loss", "rssi_to_distance",
           "channel_average", "FLOOR_MARGIN_DB"]

_LN10_10 = np.log(10.0) / 10.0
#: A power this close to the reverberant floor (or below it) is inverted as if this far above it.
FLOOR_MARGIN_DB = 0.5


class RangingError(WsrnError, ValueError):
    """Ranging input that cannot be used (too few points, non-positive distances, ...)."""


class RangingModelError(RangingError, DataFileError):
    """A ranging model file (JSON) that is malformed: the message names the file and the key."""


@dataclass(frozen=True)
class PathLossModel:
    """Fitted eq. (1): ``P0`` (dBm at ``d0``), exponent ``eta``, residual std ``sigma_db``.

    Attributes
    ----------
    p0_dbm : float
        ``Ptx + K``: received power at ``d0``.
    eta : float
    sigma_db : float
        Std of the residual ``Psi`` around the fit.
    d0_m : float
    n : int
        Samples the fit used.
    """

    p0_dbm: float
    eta: float
    sigma_db: float
    d0_m: float = 1.0
    n: int = 0
    offsets_db: dict[str, float] | None = None
    curvature_db: float = 0.0
    floor_dbm: float | None = None
    sigma_exponent: float = 0.0

    @property
    def has_floor(self) -> bool:
        """The model is eq. (1') (a reverberant floor ``floor_dbm``), meant for the dB domain."""
        return self.floor_dbm is not None

    def offset(self, key: str | None) -> float:
        """Per-object (or per-link) RSSI offset fitted from calibration, 0 if unknown."""
        if key is None or not self.offsets_db:
            return 0.0
        return float(self.offsets_db.get(key, 0.0))

    def to_dict(self) -> dict:
        out = {"p0_dbm": self.p0_dbm, "eta": self.eta, "sigma_db": self.sigma_db, "d0_m": self.d0_m,
               "n": self.n, "offsets_db": dict(self.offsets_db or {})}
        if self.curvature_db:
            out["curvature_db"] = self.curvature_db
        if self.floor_dbm is not None:
            out["floor_dbm"] = self.floor_dbm
        if self.sigma_exponent:
            out["sigma_exponent"] = self.sigma_exponent
        return out

    @classmethod
    def from_dict(cls, data: dict, source: str = "ranging model") -> PathLossModel:
        """A model from its JSON form; a malformed one is a :class:`RangingModelError` naming ``source`` and the key."""
        if not isinstance(data, dict):
            raise RangingModelError(f"{source}: invalid ranging model: expected a JSON object with p0_dbm, eta, "
                                    f"sigma_db, got {type(data).__name__}")
        for key in ("p0_dbm", "eta", "sigma_db"):
            if key not in data:
                raise RangingModelError(f"{source}: {key}: missing; invalid ranging model (expected p0_dbm, eta, "
                                        "sigma_db)")
        offsets = data.get("offsets_db", {})
        if offsets is None:
            offsets = {}
        if not isinstance(offsets, dict):
            raise RangingModelError(f"{source}: offsets_db: expected an object of per-object dB offsets, got "
                                    f"{type(offsets).__name__}")

        def num(key: str, value: object, lo: float, hi: float) -> float:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise RangingModelError(f"{source}: {key}: expected a number, got {value!r}")
            try:
                v = float(value)
            except OverflowError:
                raise RangingModelError(f"{source}: {key}: must be in [{lo:g}, {hi:g}], got an integer of "
                                        f"{len(str(abs(value)))} digits") from None
            if not (math.isfinite(v) and lo <= v <= hi):
                raise RangingModelError(f"{source}: {key}: must be in [{lo:g}, {hi:g}], got {value!r}")
            return v

        n = data.get("n", 0)
        if isinstance(n, bool) or not isinstance(n, int) or n < 0:
            raise RangingModelError(f"{source}: n: expected a count >= 0, got {n!r}")
        floor = data.get("floor_dbm")
        m = cls(num("p0_dbm", data["p0_dbm"], -200, 50), num("eta", data["eta"], 0, 10),
                num("sigma_db", data["sigma_db"], 0, 100), num("d0_m", data.get("d0_m", 1.0), 0, 1000), n,
                {str(k): num(f"offsets_db.{k}", v, -100, 100) for k, v in offsets.items()},
                num("curvature_db", data.get("curvature_db", 0.0), -100, 100),
                None if floor is None else num("floor_dbm", floor, -200, 50),
                num("sigma_exponent", data.get("sigma_exponent", 0.0), -10, 10))
        if not (m.eta > 0 and m.d0_m > 0):
            raise RangingModelError(f"{source}: need eta > 0 and d0_m > 0, got eta {m.eta:g}, d0_m {m.d0_m:g}")
        if m.floor_dbm is not None and m.curvature_db:
            raise RangingModelError(f"{source}: a floor model needs a finite floor_dbm and no curvature")
        return m

    def rssi(self, d_m: np.ndarray) -> np.ndarray:
        """Eq. (1) without the fading term (plus ``curvature_db * x**2``, ``x = log10(d / d0)``);
        with ``floor_dbm`` eq. (1'), the power sum with the reverberant floor."""
        x = np.log10(np.asarray(d_m, float) / self.d0_m)
        direct = self.p0_dbm - 10.0 * self.eta * x + self.curvature_db * x**2
        if self.floor_dbm is None:
            return direct
        return np.logaddexp(direct * _LN10_10, self.floor_dbm * _LN10_10) / _LN10_10

    def direct_fraction(self, d_m: np.ndarray | float) -> np.ndarray | float:
        """Share of the direct ray in eq. (1')'s mean power at ``d`` (1 without a floor)."""
        if self.floor_dbm is None:
            return np.ones(np.shape(d_m)) if np.ndim(d_m) else 1.0
        x = np.log10(np.asarray(d_m, float) / self.d0_m)
        gap = (self.floor_dbm - (self.p0_dbm - 10.0 * self.eta * x)) * _LN10_10
        out = 1.0 / (1.0 + np.exp(np.clip(gap, -700.0, 700.0)))
        return float(out) if np.ndim(out) == 0 else out

    def sigma_at(self, d_m: np.ndarray | float) -> np.ndarray | float:
        """Residual std (dB) at distance ``d``: ``sigma_db (d / d0) ** sigma_exponent``."""
        if not self.sigma_exponent:
            return np.full(np.shape(d_m), self.sigma_db) if np.ndim(d_m) else self.sigma_db
        out = self.sigma_db * (np.maximum(np.asarray(d_m, float), 1e-3) / self.d0_m) ** self.sigma_exponent
        return float(out) if np.ndim(out) == 0 else out

    def rssi_slope(self, d_m: np.ndarray | float) -> np.ndarray | float:
        """``dh/dd`` in dB per metre (negative): ``-slope_db_per_decade(d) / (d ln 10)``."""
        d = np.maximum(np.asarray(d_m, float), 1e-3)
        out = -np.asarray(self.slope_db_per_decade(d), float) / (d * np.log(10.0))
        return float(out) if np.ndim(out) == 0 else out

    def range_std(self, d_m: np.ndarray | float) -> np.ndarray | float:
        """``sigma(d) / |dh/dd|`` (m): the std of a distance read from one mean power at ``d``.

        Its inverse square is the Fisher information of one reading about the distance. For
        the straight eq. (1) it is ``d * log_range_sigma()``; with a floor it grows without
        bound where the direct ray sinks below ``F``.
        """
        d = np.maximum(np.asarray(d_m, float), 1e-3)
        out = np.asarray(self.sigma_at(d), float) / np.abs(np.asarray(self.rssi_slope(d), float))
        return float(out) if np.ndim(out) == 0 else out

    @property
    def max_x(self) -> float:
        """Largest ``log10(d / d0)`` where the curved model still decreases (inf when straight)."""
        return np.inf if self.curvature_db <= 0 else 5.0 * self.eta / self.curvature_db

    def distance(self, rssi_dbm: np.ndarray, key: str | None = None) -> np.ndarray:
        """Eq. (2), after removing the calibrated offset of ``key`` (an object id).

        With a curvature the quadratic in ``x`` is solved on its decreasing branch (a power
        weaker than the model's floor gives the distance of the floor). With a reverberant
        floor eq. (1') is inverted, a power within :data:`FLOOR_MARGIN_DB` of the floor (or
        below it) read at that margin: the result is only a starting value (such a model is
        meant for the dB domain, :meth:`range_std`).
        """
        p = np.asarray(rssi_dbm, float) - self.offset(key)
        if self.floor_dbm is not None:
            excess = np.maximum(p, self.floor_dbm + FLOOR_MARGIN_DB)
            direct = excess + np.log1p(-np.exp((self.floor_dbm - excess) * _LN10_10)) / _LN10_10
            return rssi_to_distance(direct, self.p0_dbm, self.eta, self.d0_m)
        if not self.curvature_db:
            return rssi_to_distance(p, self.p0_dbm, self.eta, self.d0_m)
        c, b = self.curvature_db, 10.0 * self.eta
        disc = np.maximum(b * b - 4.0 * c * (self.p0_dbm - p), 0.0)
        x = np.minimum((b - np.sqrt(disc)) / (2.0 * c), self.max_x)
        return self.d0_m * 10.0**x

    def slope_db_per_decade(self, d_m: np.ndarray | float | None = None) -> np.ndarray | float:
        """``-dP/dlog10(d)`` at ``d`` (``10 eta`` for the straight eq. 1; ``10 eta`` times the
        direct ray's share of the power with a floor, floored at 0.01 dB); floored at 1 dB for
        a curvature."""
        if self.floor_dbm is not None and d_m is not None:
            return np.maximum(10.0 * self.eta * np.asarray(self.direct_fraction(d_m), float), 0.01)
        if d_m is None or not self.curvature_db:
            return 10.0 * self.eta if d_m is None else np.full(np.shape(d_m), 10.0 * self.eta)
        x = np.minimum(np.log10(np.asarray(d_m, float) / self.d0_m), self.max_x)
        return np.maximum(10.0 * self.eta - 2.0 * self.curvature_db * x, 1.0)

    def log_range_sigma(self, n_samples: int = 1, d_m: np.ndarray | float | None = None) -> np.ndarray | float:
        """Std of ``ln d_hat`` for a mean over ``n_samples`` independent readings.

        ``sigma_ln = sigma_dB * ln(10) / S / sqrt(n)`` with ``S`` the model's slope in dB per
        decade (``10 eta``; at ``d_m`` for a curved model: near ranges, where the power falls
        fast, are the precise ones): a range from eq. (2) is log-normal around the true
        distance, its std about ``d * sigma_ln``.
        """
        slope = self.slope_db_per_decade(d_m)
        sig = self.sigma_db if d_m is None else self.sigma_at(d_m)
        out = sig * np.log(10.0) / slope / np.sqrt(max(1, n_samples))
        return float(out) if np.ndim(out) == 0 else out


def rssi_to_distance(
    rssi_dbm: np.ndarray | float, p0_dbm: float, eta: float, d0_m: float = 1.0
) -> np.ndarray:
    """Eq. (2): distance from (channel-averaged) received power.

    Parameters
    ----------
    rssi_dbm : array
        Mean received power ``P̄rx`` in dBm.
    p0_dbm : float
        ``Ptx + K``, the power at ``d0``.
    eta : float
        Path-loss exponent.
    d0_m : float
        Reference distance.
    """
    if eta <= 0:
        raise RangingError(f"path-loss exponent must be > 0, got {eta}")
    return d0_m * 10.0 ** ((p0_dbm - np.asarray(rssi_dbm, float)) / (10.0 * eta))


def fit_path_loss(
    d_m: np.ndarray, rssi_dbm: np.ndarray, d0_m: float = 1.0, groups: np.ndarray | None = None,
    curvature: bool = False, floor: bool = False,
) -> PathLossModel:
    """Least-squares fit of eq. (1) to calibration data with known distances.

    With ``curvature`` a term ``c * log10(d / d0)**2`` is fitted too: indoors the reverberant
    (diffuse) field flattens the fall of the power with distance, so a straight eq. (1) fitted
    over 1-8 m reads near links (< 1 m) about 3 dB too strong and their ranges 30-40 % short
    (docs/BENCHMARKS.md, "Where to measure"); the curved model removes that bias.

    With ``floor`` eq. (1') is fitted instead (``P0``, ``eta``, the reverberant floor ``F``
    and the offsets by weighted nonlinear least squares, then ``sigma_db`` and
    ``sigma_exponent`` by maximum likelihood of the residuals, twice): see :func:`_fit_floor`.

    With ``groups`` (one label per sample, e.g. the object's id), a per-group RSSI offset is
    fitted too (the motes' CC2420 offsets and antenna differences), with the offsets summing to
    zero over the samples so that ``P0`` stays the population's.

    Parameters
    ----------
    d_m : (N,) array
        True distances (> 0).
    rssi_dbm : (N,) array
        Measured RSSI (single readings or channel means).
    d0_m : float
        Reference distance.

    Returns
    -------
    PathLossModel
    """
    d = np.asarray(d_m, float).ravel()
    p = np.asarray(rssi_dbm, float).ravel()
    if d.shape != p.shape:
        raise RangingError(f"distances and RSSI differ in length: {d.size} vs {p.size}")
    ok = np.isfinite(d) & np.isfinite(p)
    d, p = d[ok], p[ok]
    if d.size < 3:
        raise RangingError(f"need at least 3 calibration samples, got {d.size}")
    if np.any(d <= 0):
        raise RangingError("calibration distances must be > 0")
    x = -10.0 * np.log10(d / d0_m)
    if np.ptp(x) == 0:
        raise RangingError("calibration distances must not all be equal")
    if curvature and floor:
        raise RangingError("fit_path_loss: curvature and floor are two different models; choose one")
    a = np.column_stack([np.ones_like(x), x] + ([(x / 10.0) ** 2] if curvature else []))
    base = a.shape[1]
    offsets: dict[str, float] | None = None
    labels, inv = np.array(["_"]), np.zeros(d.size, int)
    if groups is not None:
        g = np.asarray(groups).ravel()
        if g.size != ok.size:
            raise RangingError(f"groups: {g.size} labels for {ok.size} samples")
        g = g[ok]
        labels, inv = np.unique(g, return_inverse=True)
        if len(labels) > 1:
            onehot = np.zeros((len(g), len(labels)))
            onehot[np.arange(len(g)), inv] = 1.0
            a = np.column_stack([a, onehot[:, 1:] - onehot[:, :1]])  # sum-to-zero contrasts
    coef, *_ = np.linalg.lstsq(a, p, rcond=None)
    if floor:
        return _fit_floor(d, p, d0_m, coef[:2], labels if groups is not None else None, inv)
    p0, eta = float(coef[0]), float(coef[1])
    curv = float(coef[2]) if curvature else 0.0
    if groups is not None and a.shape[1] > base:
        rest = coef[base:]
        offsets = {str(labels[0]): float(-rest.sum()), **{str(lb): float(v) for lb, v in zip(labels[1:], rest)}}
    resid = p - a @ coef
    sigma = float(np.sqrt(np.sum(resid**2) / max(1, d.size - a.shape[1])))
    if curvature and not (eta > 0 and curv >= 0):
        raise RangingError(f"curved fit is not a decreasing path loss (eta {eta:.3g}, curvature {curv:.3g}): "
                           "calibrate without curvature")
    return PathLossModel(p0, eta, sigma, d0_m, int(d.size), offsets, curv)


def _fit_floor(d: np.ndarray, p: np.ndarray, d0_m: float, start: np.ndarray, labels: np.ndarray | None,
               inv: np.ndarray) -> PathLossModel:
    """Eq. (1') with per-group offsets (sum to zero) and a distance-dependent residual std.

    The mean (``P0``, ``eta``, ``F``, offsets) by least squares weighted with the current
    ``1 / sigma(d)``, then ``(sigma_db, sigma_exponent)`` by maximum likelihood of the
    residuals (``log sigma`` linear in ``log d``); two rounds.
    """
    from scipy.optimize import least_squares, minimize

    n_off = 0 if labels is None else len(labels) - 1
    lx = np.log(d / d0_m)

    def unpack(t: np.ndarray) -> tuple[PathLossModel, np.ndarray]:
        off = np.zeros(1) if not n_off else np.concatenate([[-t[3:].sum()], t[3:]])
        return PathLossModel(float(t[0]), float(t[1]), 1.0, d0_m, int(d.size), None, 0.0, float(t[2])), off

    t = np.concatenate([[start[0], max(start[1], 1.0), float(np.min(p)) - 3.0], np.zeros(n_off)])
    log_sig = np.array([np.log(max(np.std(p - (start[0] + start[1] * -10.0 * np.log10(d / d0_m))), 0.1)), 0.0])
    lo = np.concatenate([[-np.inf, 0.5, -250.0], np.full(n_off, -np.inf)])
    hi = np.concatenate([[np.inf, 8.0, np.inf], np.full(n_off, np.inf)])
    for _ in range(2):
        w = np.exp(-(log_sig[0] + log_sig[1] * lx))

        def resid(t: np.ndarray, w: np.ndarray = w) -> np.ndarray:
            m, off = unpack(t)
            return (m.rssi(d) + off[inv] - p) * w

        t = least_squares(resid, np.clip(t, lo + 1e-9, hi - 1e-9), bounds=(lo, hi)).x
        m, off = unpack(t)
        r = p - m.rssi(d) - off[inv]

        def nll(ab: np.ndarray, r: np.ndarray = r) -> float:
            ls = ab[0] + ab[1] * lx
            return float(np.sum(ls + 0.5 * r * r * np.exp(-2.0 * ls)))

        log_sig = minimize(nll, log_sig, method="Nelder-Mead").x
    m, off = unpack(t)
    offsets = None if labels is None else {str(lb): float(v) for lb, v in zip(labels, off)}
    if not (m.eta > 0 and np.isfinite(m.floor_dbm)):
        raise RangingError(f"floor fit failed (eta {m.eta:.3g}, floor {m.floor_dbm:.3g})")
    return PathLossModel(m.p0_dbm, m.eta, float(np.exp(log_sig[0])), d0_m, int(d.size), offsets, 0.0,
                         float(m.floor_dbm), float(log_sig[1]))


def channel_average(rssi_dbm: np.ndarray, axis: int = -1) -> np.ndarray:
    """``P̄rx``: mean RSSI over RF channels (in dB, as the paper averages), ignoring NaNs."""
    r = np.asarray(rssi_dbm, float)
    with np.errstate(invalid="ignore"):
        cnt = np.sum(np.isfinite(r), axis=axis)
        s = np.nansum(r, axis=axis)
    return np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)
