"""Weighted multidimensional scaling: the paper's MDS (eq. 3) and MDS Internode (eq. 4).

The smart objects ``1..n`` are placed relative to *virtual beacons*, the robot's
dead-reckoned positions where it measured ranges (§3.2). Only objects move; beacons stay
fixed. The cost is minimised by majorisation (SMACOF, Costa et al.'s dwMDS), eq. (5)-(7).

Cost functions
--------------
With per-pair weights ``w`` and measured ranges ``d_hat`` (``d_ij(Theta)`` the distance in
the current configuration)::

    S(Theta) = sum_i sum_b 2 w_ib (d_hat_ib - d_ib(Theta))^2                         (3)
             + 1/2 sum_i sum_{j != i} w_ij (d_hat_ij - d_ij(Theta))^2                 (4)
             + sum_i r_i ||theta_i - theta_bar_i||^2                    (dwMDS prior)

Eq. (4) is read as Costa et al.'s *global* cost, the sum of the local costs ``S_i`` of the
paper's eq. (4) in which each object pair's term is shared between ``S_i`` and ``S_j``:
with symmetric ``w``, ``d_hat`` each unordered pair counts once with weight ``w_ij``, a
robot-object pair with ``2 w_ib``. This is the cost that the paper's update (5)-(7) with
``alpha = 1`` for object-object and ``alpha = 2`` for object-beacon terms majorises exactly,
so no update can increase it. (Counting each pair twice, as a literal reading of the double
sum suggests, gives a cost whose minimum is *not* a fixed point of (5)-(7); the paper's
update can then increase it.)

Update (one object, everything else fixed)::

    theta_i <- a_i * ( r_i theta_bar_i
                       + sum_{j<=n} w_ij  [theta_j + d_hat_ij (theta_i - theta_j) / d_ij]
                       + sum_{j>n} 2 w_ij [theta_j + d_hat_ij (theta_i - theta_j) / d_ij] )  (5)-(7)
    a_i = ( sum_{j<=n, j!=i} w_ij + sum_{j>n} 2 w_ij + r_i )^-1                              (6)

When ``d_ij(Theta) = 0`` the term ``d_hat_ij (theta_i - theta_j) / d_ij`` is taken as 0: the
majorising inequality ``-||x|| <= -x.y / ||y||`` becomes ``-||x|| <= 0``, still valid, so
the step stays a majorisation.

References
----------
.. [1] A. Bardella et al., "Autonomous robot exploration in smart environments exploiting
   wireless sensors and visual features", Ann. Telecommun., 2012, §3.2, eq. (3)-(7).
.. [2] J. A. Costa, N. Patwari, A. O. Hero III, "Distributed weighted-multidimensional scaling
   for node localization in sensor networks", ACM Trans. Sensor Networks 2(1), 2006.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from wsrn.mapping._base import Mapper, MapResult, register
from wsrn.mapping._observations import MappingError, Observations

__all__ = [
    "DEFAULT_PTH_DBM",
    "INIT_OFFSET_FRACTION",
    "INIT_ROTATION_RAD",
    "VirtualBeacons",
    "virtual_beacons",
    "BeaconPairs",
    "beacon_pairs",
    "weight_paper",
    "weight_costa",
    "weight_inverse_variance",
    "mds_stress",
    "mds_iterate",
    "mds_covariance",
    "mds_initial_guess",
    "WeightedMds",
    "MdsInternode",
]

#: Default ranging power threshold ``Pth`` of the paper's weight: the CC2420's sensitivity.
DEFAULT_PTH_DBM = -95.0

#: The ``init="paper"`` guess leaves the strongest beacon by this fraction of its measured
#: range. Small: the object is within that range of the beacon, and from close to it the
#: iteration reaches the global minimum more often than from the full range away (exact
#: ranges, 100 random layouts of 5 objects x 4 beacon geometries: 100 % at 0.001-0.5 against
#: 99.2-99.8 % at 1.0).
INIT_OFFSET_FRACTION = 0.1

#: ... toward the beacons' centroid turned by this angle, so that collinear beacons (a
#: straight path) do not pin the guess, and with it every later iterate, to the
#: mirror-symmetry line.
INIT_ROTATION_RAD = 0.1

Weighting = Literal["paper", "costa", "inverse-variance"]
Sweep = Literal["gauss-seidel", "jacobi"]
_WEIGHTINGS = ("paper", "costa", "inverse-variance")
_SWEEPS = ("gauss-seidel", "jacobi")


# --------------------------------------------------------------------------------------------
# Weights
# --------------------------------------------------------------------------------------------


def weight_paper(p_dbm: np.ndarray | float, pth_dbm: float = DEFAULT_PTH_DBM) -> np.ndarray:
    """The paper's weight ``w = exp(-P_rx^2 / P_th^2)`` (§3.2, after eq. 3).

    Parameters
    ----------
    p_dbm : array
        Channel-averaged received power ``P_rx`` in dBm (NaN propagates).
    pth_dbm : float
        Ranging power threshold ``P_th`` in dBm (non-zero).

    Returns
    -------
    array
        Weights in (0, 1]: a weak signal (large ``|P_rx|``) gets a small weight.
    """
    if not np.isfinite(pth_dbm) or pth_dbm == 0:
        raise MappingError(f"pth_dbm must be finite and non-zero, got {pth_dbm!r}")
    p = np.asarray(p_dbm, float)
    return np.exp(-(p**2) / pth_dbm**2)


def weight_costa(d_hat: np.ndarray | float, h: np.ndarray | float) -> np.ndarray:
    """Costa et al.'s weight ``w_ij = exp(-d_hat_ij^2 / h_i^2)`` [2]_.

    Parameters
    ----------
    d_hat : array
        Measured ranges (m).
    h : array, broadcastable to ``d_hat``
        The largest range measured at the node (m); 0 is treated as "no scale" (weight 1).
    """
    d, h = np.broadcast_arrays(np.asarray(d_hat, float), np.asarray(h, float))
    ratio = np.divide(d, h, out=np.zeros(d.shape), where=h > 0)
    out = np.exp(-(ratio**2))
    return out if out.ndim else out[()]


def weight_inverse_variance(sigma_m: np.ndarray | float) -> np.ndarray:
    """Inverse-variance weight ``w = 1 / sigma^2`` (the maximum-likelihood weight)."""
    s = np.asarray(sigma_m, float)
    if np.any(s <= 0):
        raise MappingError("weight_inverse_variance: sigma must be > 0")
    return 1.0 / s**2


# --------------------------------------------------------------------------------------------
# Core: cost, update, covariance
# --------------------------------------------------------------------------------------------


@dataclass
class _Problem:
    """Validated input in the form the update uses: only the measured pairs, as lists.

    Object-beacon pairs ``(ob_i, ob_b)`` sorted by object then beacon; object-object pairs
    ``(oo_i, oo_j)``, ``i < j``, one entry per unordered pair, sorted likewise. Memory and
    every step are O(n + m + number of pairs), never O(n m) or O(n^2).
    """

    beacons: np.ndarray  # (m, 2)
    n: int
    ob_i: np.ndarray  # (E,) int
    ob_b: np.ndarray  # (E,) int
    ob_c: np.ndarray  # (E,): 2 w_ib > 0
    ob_d: np.ndarray  # (E,): d_hat_ib
    oo_i: np.ndarray  # (F,) int, oo_i < oo_j
    oo_j: np.ndarray  # (F,) int
    oo_c: np.ndarray  # (F,): (w_ij + w_ji) / 2 > 0
    oo_d: np.ndarray  # (F,): weighted mean of d_hat_ij, d_hat_ji
    const_oo: float  # cost left over by the symmetrisation (0 for symmetric input)
    prior: np.ndarray  # (n, 2)
    r: np.ndarray  # (n,)

    @property
    def coupled(self) -> bool:
        return len(self.oo_c) > 0

    @property
    def a_inv(self) -> np.ndarray:
        """``1 / a_i`` of eq. (6) (with the prior's ``r_i``), (n,)."""
        n = self.n
        return (
            np.bincount(self.ob_i, self.ob_c, n)
            + np.bincount(self.oo_i, self.oo_c, n)
            + np.bincount(self.oo_j, self.oo_c, n)
            + self.r
        )

    def n_links(self) -> np.ndarray:
        n = self.n
        return (np.bincount(self.ob_i, minlength=n) + np.bincount(self.oo_i, minlength=n)
                + np.bincount(self.oo_j, minlength=n))


def _ints(x: Any) -> np.ndarray:
    return np.asarray(x, dtype=np.int64).reshape(-1)


def _problem_from_pairs(
    beacons: np.ndarray,
    n: int,
    ob: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    oo: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
    const_oo: float = 0.0,
    prior: np.ndarray | None = None,
    r: np.ndarray | None = None,
) -> _Problem:
    """A :class:`_Problem` from pair lists ``(i, b, c, d)`` and ``(i, j, c, d)`` (``i < j``).

    Pairs with ``c <= 0`` are dropped; the lists are sorted (object, then beacon or object).
    """
    oi, ob_b, oc, od = (_ints(ob[0]), _ints(ob[1]), np.asarray(ob[2], float), np.asarray(ob[3], float))
    keep = oc > 0
    oi, ob_b, oc, od = oi[keep], ob_b[keep], oc[keep], od[keep]
    order = np.lexsort((ob_b, oi))
    oi, ob_b, oc, od = oi[order], ob_b[order], oc[order], od[order]
    if oo is None:
        e = np.zeros(0, np.int64)
        ii, jj, cc, dd = e, e, np.zeros(0), np.zeros(0)
    else:
        ii, jj, cc, dd = _ints(oo[0]), _ints(oo[1]), np.asarray(oo[2], float), np.asarray(oo[3], float)
        keep = cc > 0
        ii, jj, cc, dd = ii[keep], jj[keep], cc[keep], dd[keep]
        order = np.lexsort((jj, ii))
        ii, jj, cc, dd = ii[order], jj[order], cc[order], dd[order]
    pr = np.zeros((n, 2)) if prior is None else np.asarray(prior, float)
    rr = np.zeros(n) if r is None else np.asarray(r, float)
    return _Problem(np.asarray(beacons, float).reshape(-1, 2), int(n), oi, ob_b, oc, od, ii, jj, cc, dd,
                    float(const_oo), pr, rr)


def _check_matrix(x: Any, shape: tuple[int, int], name: str) -> np.ndarray:
    a = np.asarray(x, float)
    if a.shape != shape:
        raise MappingError(f"{name}: expected shape {shape}, got {a.shape}")
    return a


def _prepare(
    theta: Any,
    beacons: Any,
    d_ob: Any,
    w_ob: Any,
    d_oo: Any = None,
    w_oo: Any = None,
    prior: Any = None,
    r: Any = None,
) -> tuple[np.ndarray, _Problem]:
    """Validate the dense arrays of the public functions and keep only their measured pairs."""
    th = np.asarray(theta, float)
    if th.ndim != 2 or th.shape[1] != 2:
        raise MappingError(f"theta: expected an (n, 2) array, got shape {th.shape}")
    if not np.all(np.isfinite(th)):
        raise MappingError("theta: positions must be finite (drop the objects that cannot be placed)")
    n = th.shape[0]
    b = np.asarray(beacons, float).reshape(-1, 2) if np.size(beacons) else np.zeros((0, 2))
    if not np.all(np.isfinite(b)):
        raise MappingError("beacons: positions must be finite")
    m = b.shape[0]
    w = _check_matrix(w_ob, (n, m), "w_ob")
    d = _check_matrix(d_ob, (n, m), "d_ob")
    if np.any(~np.isfinite(w)) or np.any(w < 0):
        raise MappingError("w_ob: weights must be finite and >= 0")
    used = w > 0
    if np.any(~np.isfinite(d[used])) or np.any(d[used] < 0):
        raise MappingError("d_ob: ranges with a positive weight must be finite and >= 0")
    bi, bb = np.nonzero(used)
    ob = (bi, bb, 2.0 * w[bi, bb], d[bi, bb])

    if (d_oo is None) != (w_oo is None):
        raise MappingError("d_oo and w_oo go together: give both or neither")
    oo = None
    const = 0.0
    if w_oo is not None:
        wo = _check_matrix(w_oo, (n, n), "w_oo").copy()
        do = _check_matrix(d_oo, (n, n), "d_oo").copy()
        np.fill_diagonal(wo, 0.0)
        if np.any(~np.isfinite(wo)) or np.any(wo < 0):
            raise MappingError("w_oo: weights must be finite and >= 0")
        uo = wo > 0
        if np.any(~np.isfinite(do[uo])) or np.any(do[uo] < 0):
            raise MappingError("d_oo: ranges with a positive weight must be finite and >= 0")
        do = np.where(uo, do, 0.0)
        wsum = wo + wo.T
        with np.errstate(invalid="ignore", divide="ignore"):
            dd = np.where(wsum > 0, (wo * do + wo.T * do.T) / wsum, 0.0)
        const = float(0.5 * np.sum(wo * (do - dd) ** 2))
        ii, jj = np.nonzero(np.triu(wsum > 0, 1))
        oo = (ii, jj, 0.5 * wsum[ii, jj], dd[ii, jj])

    if (prior is None) != (r is None):
        raise MappingError("prior and r go together: give both or neither")
    if r is None:
        rr = np.zeros(n)
        pr = np.zeros((n, 2))
    else:
        rr = np.broadcast_to(np.asarray(r, float), (n,)).copy()
        pr = _check_matrix(prior, (n, 2), "prior")
        if np.any(~np.isfinite(rr)) or np.any(rr < 0):
            raise MappingError("r: prior weights must be finite and >= 0")
        if np.any(~np.isfinite(pr[rr > 0])):
            raise MappingError("prior: positions with a positive r must be finite")
        pr = np.where(rr[:, None] > 0, pr, 0.0)
    return th, _problem_from_pairs(b, n, ob, oo, const, pr, rr)


def _scatter(idx: np.ndarray, v: np.ndarray, n: int) -> np.ndarray:
    """``out[k] = sum of v[e] over the pairs e with idx[e] = k``, (n, 2) for ``v`` (E, 2)."""
    return np.column_stack([np.bincount(idx, v[:, 0], n), np.bincount(idx, v[:, 1], n)])


def _geom_ob(th: np.ndarray, p: _Problem) -> tuple[np.ndarray, np.ndarray]:
    diff = th[p.ob_i] - p.beacons[p.ob_b]
    return diff, np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2)


def _geom_oo(th: np.ndarray, p: _Problem) -> tuple[np.ndarray, np.ndarray]:
    diff = th[p.oo_i] - th[p.oo_j]
    return diff, np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2)


def _stress(th: np.ndarray, p: _Problem) -> float:
    _, dist = _geom_ob(th, p)
    s = float(np.sum(p.ob_c * (p.ob_d - dist) ** 2))
    if p.coupled:
        _, do = _geom_oo(th, p)
        s += float(np.sum(p.oo_c * (p.oo_d - do) ** 2)) + p.const_oo
    if np.any(p.r > 0):
        s += float(np.sum(p.r * np.sum((th - p.prior) ** 2, axis=1)))
    return s


def mds_stress(
    theta: np.ndarray,
    beacons: np.ndarray,
    d_ob: np.ndarray,
    w_ob: np.ndarray,
    d_oo: np.ndarray | None = None,
    w_oo: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    r: np.ndarray | float | None = None,
) -> float:
    """The weighted stress ``S(Theta)`` of eq. (3), or of eq. (4) with object-object ranges.

    Parameters
    ----------
    theta : (n, 2) array
        Object positions.
    beacons : (m, 2) array
        Virtual beacon positions (fixed).
    d_ob, w_ob : (n, m) arrays
        Object-beacon ranges ``d_hat_ib`` and weights ``w_ib >= 0``; a missing pair has
        weight 0 (its range may then be NaN).
    d_oo, w_oo : (n, n) arrays, optional
        Object-object ranges and weights (eq. 4); the diagonal is ignored. Each ordered pair
        enters with ``w_ij / 2`` (see the module notes): for symmetric input each unordered
        pair counts once with ``w_ij``.
    prior : (n, 2) array, optional
        dwMDS prior positions ``theta_bar_i`` [2]_.
    r : (n,) array or float, optional
        Prior weights ``r_i >= 0`` (with ``prior``).

    Returns
    -------
    float
        ``sum 2 w_ib (d_hat_ib - d_ib)^2 + 1/2 sum_{i != j} w_ij (d_hat_ij - d_ij)^2
        + sum r_i ||theta_i - theta_bar_i||^2``.

    Notes
    -----
    The dense arrays are a convenience of this interface; internally (and in the mappers,
    which never build them) only the pairs with a positive weight are kept.
    """
    th, p = _prepare(theta, beacons, d_ob, w_ob, d_oo, w_oo, prior, r)
    return _stress(th, p)


def _beacon_pull(th: np.ndarray, p: _Problem) -> np.ndarray:
    """``sum_b 2 w_ib [b + d_hat_ib (theta_i - b) / d_ib]`` for every object, (n, 2)."""
    diff, dist = _geom_ob(th, p)
    ratio = np.divide(p.ob_c * p.ob_d, dist, out=np.zeros_like(dist), where=dist > 0)
    return _scatter(p.ob_i, p.ob_c[:, None] * p.beacons[p.ob_b] + ratio[:, None] * diff, p.n)


def _object_push(th: np.ndarray, p: _Problem) -> np.ndarray:
    """``sum_j w_ij d_hat_ij (theta_i - theta_j) / d_ij`` for every object, (n, 2)."""
    diff, dist = _geom_oo(th, p)
    ratio = np.divide(p.oo_c * p.oo_d, dist, out=np.zeros_like(dist), where=dist > 0)
    v = ratio[:, None] * diff
    return _scatter(p.oo_i, v, p.n) - _scatter(p.oo_j, v, p.n)


def _sweep_uncoupled(th: np.ndarray, p: _Problem, active: np.ndarray, a_inv: np.ndarray) -> np.ndarray:
    """Eq. (5)-(7) for all objects at once: exact when objects do not interact (eq. 3)."""
    num = _beacon_pull(th, p) + p.r[:, None] * p.prior
    out = th.copy()
    out[active] = num[active] / a_inv[active, None]
    return out


#: Up to this many active objects the Jacobi sweep's ``V`` is pseudo-inverted densely (as
#: before the sparse rewrite); above, it is factorised sparsely (LU).
DENSE_MAX = 1500


def _jacobi_solver(p: _Problem, active: np.ndarray, a_inv: np.ndarray):
    """``x -> V^+ x`` for ``V = diag(1/a_i) - W_oo`` over the active objects."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    ia = np.flatnonzero(active)
    pos = np.full(p.n, -1)
    pos[ia] = np.arange(len(ia))
    k = len(ia)
    rows = np.concatenate([np.arange(k), pos[p.oo_i], pos[p.oo_j]])
    cols = np.concatenate([np.arange(k), pos[p.oo_j], pos[p.oo_i]])
    vals = np.concatenate([a_inv[ia], -p.oo_c, -p.oo_c])
    v = sp.csc_matrix((vals, (rows, cols)), shape=(k, k))
    if k <= DENSE_MAX:
        v_pinv = np.linalg.pinv(v.toarray())
        return lambda x: v_pinv @ x
    # V is a weighted Laplacian plus a positive diagonal wherever an object has a beacon
    # link or a prior: non-singular unless a group of objects floats; a tiny ridge keeps LU
    # defined then (the floating group's translation is then fixed where it is).
    lam = 1e-12 * float(np.max(a_inv[ia], initial=1.0))
    lu = spla.splu((v + lam * sp.identity(k, format="csc")).tocsc())
    return lu.solve


def _sweep_jacobi(th: np.ndarray, p: _Problem, active: np.ndarray, solve) -> np.ndarray:
    """SMACOF Guttman transform: minimise the joint majoriser, ``V Theta = B(Theta_h)``."""
    rhs = _beacon_pull(th, p) + _object_push(th, p) + p.r[:, None] * p.prior
    out = th.copy()
    out[active] = solve(np.ascontiguousarray(rhs[active]))
    return out


@dataclass
class _Links:
    """Per-object neighbour lists for the Gauss-Seidel sweep."""

    beacon_pos: list[np.ndarray]
    beacon_cd: list[np.ndarray]
    beacon_sum: np.ndarray  # (n, 2): sum_b c_ib b
    obj_idx: list[np.ndarray]
    obj_c: list[np.ndarray]
    obj_cd: list[np.ndarray]


def _split(idx: np.ndarray, n: int, *arrays: np.ndarray) -> list[list[np.ndarray]]:
    """Split arrays sorted by ``idx`` into one piece per value ``0..n-1``."""
    cuts = np.searchsorted(idx, np.arange(1, n))
    return [np.split(a, cuts) for a in arrays]


def _links(p: _Problem) -> _Links:
    n = p.n
    bpos, bcd = _split(p.ob_i, n, p.beacons[p.ob_b], p.ob_c * p.ob_d)
    # Each unordered pair in both directions, sorted by (object, neighbour).
    src = np.concatenate([p.oo_i, p.oo_j])
    dst = np.concatenate([p.oo_j, p.oo_i])
    c = np.concatenate([p.oo_c, p.oo_c])
    cd = np.concatenate([p.oo_c * p.oo_d] * 2)
    order = np.lexsort((dst, src))
    src, dst, c, cd = src[order], dst[order], c[order], cd[order]
    oi, oc, ocd = _split(src, n, dst, c, cd)
    bsum = _scatter(p.ob_i, p.ob_c[:, None] * p.beacons[p.ob_b], n)
    return _Links(bpos, bcd, bsum, oi, oc, ocd)


def _pull(x: np.ndarray, pos: np.ndarray, c: np.ndarray, cd: np.ndarray) -> np.ndarray:
    """``sum_j c_j [p_j + d_hat_j (x - p_j) / d_j]`` for one point, (2,)."""
    diff = x - pos
    dist = np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2)
    ratio = np.divide(cd, dist, out=np.zeros_like(dist), where=dist > 0)
    return c @ pos + ratio @ diff


def _sweep_gauss_seidel(th: np.ndarray, p: _Problem, active: np.ndarray, a_inv: np.ndarray, ln: _Links) -> np.ndarray:
    """The paper's per-object update (5)-(7), each object using the others' latest positions."""
    out = th.copy()
    for i in np.flatnonzero(active):
        x = out[i]
        num = p.r[i] * p.prior[i]
        if len(ln.beacon_cd[i]):
            diff = x - ln.beacon_pos[i]
            dist = np.sqrt(diff[:, 0] ** 2 + diff[:, 1] ** 2)
            ratio = np.divide(ln.beacon_cd[i], dist, out=np.zeros_like(dist), where=dist > 0)
            num = num + ln.beacon_sum[i] + ratio @ diff
        if len(ln.obj_idx[i]):
            num = num + _pull(x, out[ln.obj_idx[i]], ln.obj_c[i], ln.obj_cd[i])
        out[i] = num / a_inv[i]
    return out


def _iterate(th: np.ndarray, p: _Problem, eps: float, max_iter: int, sweep: Sweep) -> tuple[np.ndarray, list[float]]:
    a_inv = p.a_inv
    active = a_inv > 0
    if not p.coupled:
        step = lambda x: _sweep_uncoupled(x, p, active, a_inv)  # noqa: E731
    elif sweep == "jacobi":
        solve = _jacobi_solver(p, active, a_inv)
        step = lambda x: _sweep_jacobi(x, p, active, solve)  # noqa: E731
    else:
        ln = _links(p)
        step = lambda x: _sweep_gauss_seidel(x, p, active, a_inv, ln)  # noqa: E731
    history = [_stress(th, p)]
    for _ in range(int(max_iter)):
        th = step(th)
        history.append(_stress(th, p))
        if history[-2] - history[-1] < eps or history[-1] == 0.0:
            break
    return th, history


def mds_iterate(
    theta0: np.ndarray,
    beacons: np.ndarray,
    d_ob: np.ndarray,
    w_ob: np.ndarray,
    d_oo: np.ndarray | None = None,
    w_oo: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    r: np.ndarray | float | None = None,
    eps: float = 1e-6,
    max_iter: int = 500,
    sweep: Sweep = "gauss-seidel",
) -> tuple[np.ndarray, list[float]]:
    """Minimise ``S(Theta)`` (eq. 3 or 4) by the majorisation updates of eq. (5)-(7).

    Parameters
    ----------
    theta0 : (n, 2) array
        Initial object positions (finite).
    beacons, d_ob, w_ob, d_oo, w_oo, prior, r
        As in :func:`mds_stress`.
    eps : float
        Stop when ``S(h-1) - S(h) < eps`` (the paper's rule; absolute, in the cost's units).
    max_iter : int
        At most this many updates (sweeps over all objects).
    sweep : {"gauss-seidel", "jacobi"}
        Only matters with object-object ranges. ``"gauss-seidel"``: the paper's per-object
        update (5)-(7) in index order, each object seeing the others' latest positions (an
        exact block majorisation). ``"jacobi"``: the SMACOF Guttman transform, all objects at
        once from the joint majoriser, ``V Theta(h+1) = B(Theta(h))`` with the constant
        ``V = diag(1/a_i) - W_oo`` factorised once. Without object-object ranges the objects
        do not interact and both reduce to one vectorised application of (5)-(7).

    Returns
    -------
    theta : (n, 2) array
    history : list of float
        ``S`` at the start and after every update; never increasing (up to rounding).

    Notes
    -----
    An object with no positive weight at all (and no prior) stays where it is. A group of
    objects tied only to each other floats: the cost does not fix its translation.
    """
    if not (np.isfinite(eps) and eps >= 0):
        raise MappingError(f"eps must be finite and >= 0, got {eps!r}")
    if int(max_iter) != max_iter or max_iter < 0:
        raise MappingError(f"max_iter must be a non-negative integer, got {max_iter!r}")
    if sweep not in _SWEEPS:
        raise MappingError(f"sweep must be one of {_SWEEPS}, got {sweep!r}")
    th, p = _prepare(theta0, beacons, d_ob, w_ob, d_oo, w_oo, prior, r)
    return _iterate(th, p, eps, max_iter, sweep)


def mds_covariance(
    theta: np.ndarray,
    beacons: np.ndarray,
    d_ob: np.ndarray,
    w_ob: np.ndarray,
    d_oo: np.ndarray | None = None,
    w_oo: np.ndarray | None = None,
    prior: np.ndarray | None = None,
    r: np.ndarray | float | None = None,
    var_ob: np.ndarray | None = None,
    var_oo: np.ndarray | None = None,
) -> np.ndarray:
    """Per-object 2x2 covariance from the curvature of the weighted stress at ``theta``.

    Gauss-Newton: treat each pair as a measurement ``d_hat_p = d_p(Theta) + e_p`` with
    ``var(e_p) = s^2 / c_p`` (``c_p`` its weight in ``S``: ``2 w_ib`` or ``w_ij``), so the
    information is ``H = J^T C J / s^2``, ``J`` the Jacobian of the distances (unit vectors),
    plus ``r_i I`` for the prior. The covariance of object ``i`` is the 2x2 diagonal block of
    ``H^-1`` (for eq. 4 the joint matrix is inverted, so the marginal includes the other
    objects' uncertainty), scaled by the residual variance of the object's own terms

        ``s_i^2 = max(S_i / (N_i - 2), sum_p c_p var_p / N_i)``,

    ``S_i = sum_p c_p (d_hat_p - d_p)^2`` over the ``N_i`` pairs of object ``i``: the a-posteriori
    variance (eq. 3's residuals) unless the a-priori one (from the ranging model's
    ``var_p``) is larger: exact data would otherwise claim a zero covariance, and an object
    with two links has no residual degree of freedom. Directions the data do not constrain
    (one beacon, collinear beacons) get a huge variance, from a regularisation of ``H`` by
    ``1e-9 * max(diag H, mean c)``.

    Parameters
    ----------
    theta, beacons, d_ob, w_ob, d_oo, w_oo, prior, r
        As in :func:`mds_stress`.
    var_ob : (n, m) array, optional
        Variance of each object-beacon range (m^2); NaN where missing.
    var_oo : (n, n) array, optional
        Variance of each object-object range (m^2).

    Returns
    -------
    (n, 2, 2) array
        Symmetric positive definite for every object with at least one link or a prior;
        NaN for an object with neither.
    """
    th, p = _prepare(theta, beacons, d_ob, w_ob, d_oo, w_oo, prior, r)
    n, m = th.shape[0], p.beacons.shape[0]
    v_ob = v_oo = None
    if var_ob is not None:
        v = _check_matrix(var_ob, (n, m), "var_ob")
        v_ob = v[p.ob_i, p.ob_b]
    if var_oo is not None and p.coupled:
        vo = _check_matrix(var_oo, (n, n), "var_oo")
        v_oo = vo[p.oo_i, p.oo_j]
    return _covariance(th, p, v_ob, v_oo)


def _diag_blocks_of_inverse(h, k: int) -> np.ndarray:
    """The ``k`` diagonal 2x2 blocks of ``h^-1`` for a sparse SPD ``h`` (2k x 2k).

    Sparse LU once, then the block columns solved in batches: exact, O(k) solves against
    the factor, memory O(fill + 2k x batch).
    """
    import scipy.sparse.linalg as spla

    lu = spla.splu(h.tocsc())
    out = np.empty((k, 2, 2))
    batch = 64  # objects per batch: the right-hand sides take 2k x 128 floats
    for s in range(0, k, batch):
        e = min(k, s + batch)
        rhs = np.zeros((2 * k, 2 * (e - s)))
        cols = np.arange(2 * s, 2 * e)
        rhs[cols, np.arange(len(cols))] = 1.0
        x = lu.solve(rhs)
        blk = x[cols].reshape(e - s, 2, e - s, 2)
        out[s:e] = blk[np.arange(e - s), :, np.arange(e - s), :]
    return out


def _covariance(th: np.ndarray, p: _Problem, var_ob: np.ndarray | None = None,
                var_oo: np.ndarray | None = None) -> np.ndarray:
    """:func:`mds_covariance` on the pair lists; ``var_ob`` / ``var_oo`` per pair."""
    import scipy.sparse as sp

    n = p.n
    diff, dist = _geom_ob(th, p)
    u = np.divide(diff, dist[:, None], out=np.zeros_like(diff), where=dist[:, None] > 0)
    c = p.ob_c
    s_num = np.bincount(p.ob_i, c * (p.ob_d - dist) ** 2, n)
    n_links = p.n_links().astype(float)
    vsum = np.zeros(n)
    if var_ob is not None:
        vsum += np.bincount(p.ob_i, c * np.nan_to_num(var_ob), n)

    def outer_blocks(idx: np.ndarray, cc: np.ndarray, uu: np.ndarray) -> np.ndarray:
        b = np.zeros((n, 2, 2))
        for k in range(2):
            for l in range(2):
                b[:, k, l] = np.bincount(idx, cc * uu[:, k] * uu[:, l], n)
        return b

    blocks = outer_blocks(p.ob_i, c, u)  # H_ii from the beacons
    hoff = None
    if p.coupled:
        diff_o, dist_o = _geom_oo(th, p)
        uo = np.divide(diff_o, dist_o[:, None], out=np.zeros_like(diff_o), where=dist_o[:, None] > 0)
        co = p.oo_c
        blocks = blocks + outer_blocks(p.oo_i, co, uo) + outer_blocks(p.oo_j, co, uo)
        res = co * (p.oo_d - dist_o) ** 2
        s_num += np.bincount(p.oo_i, res, n) + np.bincount(p.oo_j, res, n)
        if var_oo is not None:
            vv = co * np.nan_to_num(var_oo)
            vsum += np.bincount(p.oo_i, vv, n) + np.bincount(p.oo_j, vv, n)
        hoff = (uo, co)
    blocks = blocks + p.r[:, None, None] * np.eye(2)
    placed = (n_links > 0) | (p.r > 0)

    with np.errstate(invalid="ignore", divide="ignore"):
        s_post = np.where(n_links > 2, s_num / (n_links - 2), 0.0)
        s_prior = np.where(n_links > 0, vsum / n_links, 0.0)
    positive = np.concatenate([c, p.oo_c, p.oo_c])
    scale = float(np.mean(positive)) if len(positive) else 1.0
    s2 = np.maximum(np.maximum(s_post, s_prior), 1e-12 * scale)

    cov = np.full((n, 2, 2), np.nan)
    if hoff is None:
        lam = 1e-9 * np.max(np.einsum("nkk->nk", blocks), axis=1, initial=scale)
        inv = np.linalg.inv(blocks[placed] + lam[placed, None, None] * np.eye(2))
        cov[placed] = inv
    else:
        # The joint information matrix over the placed objects: diagonal blocks ``blocks``,
        # off-diagonal ``-c_ij u_ij u_ij^T`` for each measured pair; sparse.
        uo, co = hoff
        ip = np.flatnonzero(placed)
        pos = np.full(n, -1)
        pos[ip] = np.arange(len(ip))
        k = len(ip)
        lam = 1e-9 * float(np.max(np.einsum("nkk->nk", blocks[ip]), initial=scale))
        kk, ll = np.meshgrid([0, 1], [0, 1], indexing="ij")
        kk, ll = kk.ravel(), ll.ravel()
        rows = [(2 * np.arange(k))[:, None] + kk]
        cols = [(2 * np.arange(k))[:, None] + ll]
        vals = [blocks[ip][:, kk, ll] + lam * (kk == ll)]
        a, b = pos[p.oo_i], pos[p.oo_j]
        off = -(co[:, None] * uo[:, kk] * uo[:, ll])
        for x, y in ((a, b), (b, a)):
            rows.append((2 * x)[:, None] + kk)
            cols.append((2 * y)[:, None] + ll)
            vals.append(off)
        h = sp.csc_matrix((np.concatenate([v.ravel() for v in vals]),
                           (np.concatenate([v.ravel() for v in rows]), np.concatenate([v.ravel() for v in cols]))),
                          shape=(2 * k, 2 * k))
        if 0 < k <= DENSE_MAX:
            inv = np.linalg.inv(h.toarray())
            cov[ip] = np.stack([inv[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] for j in range(k)])
        elif k:
            cov[ip] = _diag_blocks_of_inverse(h, k)
    cov = cov * s2[:, None, None]
    return 0.5 * (cov + cov.transpose(0, 2, 1))


# --------------------------------------------------------------------------------------------
# Initial guesses
# --------------------------------------------------------------------------------------------


def _rot(v: np.ndarray, ang: float) -> np.ndarray:
    ca, sa = np.cos(ang), np.sin(ang)
    return np.array([ca * v[0] - sa * v[1], sa * v[0] + ca * v[1]])


def _toward(origin: np.ndarray, target: np.ndarray, dist: float) -> np.ndarray:
    """``origin`` moved by ``dist`` toward ``target``, turned by :data:`INIT_ROTATION_RAD`."""
    v = target - origin
    nv = float(np.hypot(v[0], v[1]))
    u = v / nv if nv > 1e-9 else np.array([1.0, 0.0])
    return origin + dist * _rot(u, INIT_ROTATION_RAD)


def _multilaterate(anchors: np.ndarray, d: np.ndarray, w: np.ndarray) -> np.ndarray | None:
    """Weighted linear least squares on squared ranges; None if under-determined."""
    if len(anchors) < 3:
        return None
    wk = w / w.sum()
    bbar = wk @ anchors
    q = np.sum(anchors**2, axis=1) - d**2
    a = 2.0 * (anchors - bbar)
    y = q - wk @ q
    ata = (a * wk[:, None]).T @ a
    ev = np.linalg.eigvalsh(ata)
    if not ev[0] > 1e-6 * ev[1]:
        return None
    return np.linalg.solve(ata, (a * wk[:, None]).T @ y)


def _loudest(anchors: np.ndarray, d: np.ndarray, w: np.ndarray, rssi: np.ndarray | None) -> np.ndarray:
    """The paper-style guess: the loudest (else nearest) anchor, moved a little toward the rest."""
    j = int(np.nanargmax(rssi)) if rssi is not None and np.any(np.isfinite(rssi)) else int(np.argmin(d))
    centroid = (w @ anchors) / w.sum()
    return _toward(anchors[j], centroid, INIT_OFFSET_FRACTION * float(d[j]))


def mds_initial_guess(
    beacons: np.ndarray,
    d_ob: np.ndarray,
    w_ob: np.ndarray,
    rssi_ob: np.ndarray | None = None,
    d_oo: np.ndarray | None = None,
    w_oo: np.ndarray | None = None,
    method: Literal["paper", "multilateration"] = "paper",
) -> tuple[np.ndarray, int]:
    """A coarse starting configuration for :func:`mds_iterate`.

    ``"paper"``: the object starts at the virtual beacon that heard it loudest (largest mean
    RSSI; shortest range where no RSSI is known), moved by :data:`INIT_OFFSET_FRACTION` of
    that beacon's measured range toward the weighted centroid of the beacons that ranged the
    object (turned by :data:`INIT_ROTATION_RAD`). The paper seeds MDS from its particle
    filter's guess (§5) and says no more; the loudest beacon is the one piece of coarse
    position information the radio gives without any solver. Pass a particle filter's guess
    to the mappers as ``init``.

    ``"multilateration"``: weighted linear least squares on the squared ranges,
    ``2 (b_j - b_bar)^T theta = q_j - q_bar`` with ``q_j = ||b_j||^2 - d_hat_j^2``; objects
    with fewer than 3 links or near-collinear beacons fall back to ``"paper"``.

    Objects without a beacon link but with object-object ranges are then placed from their
    already placed neighbours, by multilateration where three or more of them are not
    collinear, else from the nearest one as above; objects reached by neither stay NaN.

    Returns
    -------
    theta0 : (n, 2) array
        NaN rows for objects that cannot be placed.
    n_fallback : int
        Objects for which multilateration fell back to the ``"paper"`` guess.
    """
    b = np.asarray(beacons, float).reshape(-1, 2)
    d = np.asarray(d_ob, float)
    w = np.asarray(w_ob, float)
    n = d.shape[0]
    rs = np.full_like(d, np.nan) if rssi_ob is None else np.asarray(rssi_ob, float)
    bi, bb = np.nonzero(w > 0)
    oo = None
    if w_oo is not None and d_oo is not None:
        wo = np.asarray(w_oo, float)
        wo = wo + wo.T
        do = np.asarray(d_oo, float)
        do = np.where(np.isfinite(do), do, do.T)
        ii, jj = np.nonzero(wo > 0)
        oo = (ii, jj, wo[ii, jj], do[ii, jj])
    return _initial_guess(b, n, (bi, bb, w[bi, bb], d[bi, bb], rs[bi, bb]), oo, method)


def _initial_guess(
    b: np.ndarray,
    n: int,
    ob: tuple[np.ndarray, ...],
    oo: tuple[np.ndarray, ...] | None,
    method: str,
) -> tuple[np.ndarray, int]:
    """:func:`mds_initial_guess` on pair lists: ``ob = (i, b, w, d, rssi)`` sorted by (i, b);
    ``oo = (i, j, w, d)`` with both directions of each pair, sorted by (i, j)."""
    oi, ob_b, ow, od, ors = ob
    out = np.full((n, 2), np.nan)
    fallback = 0
    cuts = np.searchsorted(oi, np.arange(n + 1))
    for i in np.flatnonzero(np.diff(cuts)):
        s = slice(cuts[i], cuts[i + 1])
        k = ob_b[s]
        guess = _multilaterate(b[k], od[s], ow[s]) if method == "multilateration" else None
        if guess is None:
            fallback += method == "multilateration"
            guess = _loudest(b[k], od[s], ow[s], ors[s])
        out[i] = guess
    if oo is not None:
        ii, jj, wo, do = oo
        oc = np.searchsorted(ii, np.arange(n + 1))
        changed = True
        while changed:
            changed = False
            for i in np.flatnonzero(np.isnan(out[:, 0]) & (np.diff(oc) > 0)):
                s = slice(oc[i], oc[i + 1])
                nb = jj[s]
                ok = np.isfinite(out[nb, 0])
                if not ok.any():
                    continue
                k = nb[ok]
                guess = _multilaterate(out[k], do[s][ok], wo[s][ok])
                out[i] = guess if guess is not None else _loudest(out[k], do[s][ok], wo[s][ok], None)
                changed = True
    return out, fallback


# --------------------------------------------------------------------------------------------
# Virtual beacons from Observations
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VirtualBeacons:
    """Robot-object ranges aggregated per virtual beacon (§3.2).

    Attributes
    ----------
    positions : (m, 2) array
        Dead-reckoned robot position at each beacon's mean reading time.
    time_s : (m,) array
        That mean time.
    station : (m,) int array
        Harvesting station of the beacon; -1 for a time bin of readings taken on the move.
    range_m, rssi_dbm : (n, m) arrays
        Mean range and mean RSSI per (object, beacon); NaN where there is none.
    var_m2 : (n, m) array
        Variance of that mean range, ``sum sigma^2 / k^2`` over its ``k`` readings.
    count : (n, m) int array
    """

    positions: np.ndarray
    time_s: np.ndarray
    station: np.ndarray
    range_m: np.ndarray
    rssi_dbm: np.ndarray
    var_m2: np.ndarray
    count: np.ndarray

    @property
    def n_beacons(self) -> int:
        return len(self.time_s)


@dataclass(frozen=True)
class BeaconPairs:
    """Robot-object ranges aggregated per virtual beacon, only the measured pairs (§3.2).

    Attributes
    ----------
    positions, time_s, station
        As in :class:`VirtualBeacons`, one per beacon.
    obj, beacon : (E,) int arrays
        The pairs (object, beacon) that have readings, sorted by object then beacon.
    range_m, rssi_dbm, var_m2, count : (E,) arrays
        Mean range, mean RSSI (NaN without), variance of the mean range, number of readings.
    """

    positions: np.ndarray
    time_s: np.ndarray
    station: np.ndarray
    obj: np.ndarray
    beacon: np.ndarray
    range_m: np.ndarray
    rssi_dbm: np.ndarray
    var_m2: np.ndarray
    count: np.ndarray

    @property
    def n_beacons(self) -> int:
        return len(self.time_s)


def beacon_pairs(obs: Observations, bin_s: float = 5.0) -> BeaconPairs:
    """:func:`virtual_beacons` without the dense (n, m) arrays: O(readings) memory."""
    if not (np.isfinite(bin_s) and bin_s > 0):
        raise MappingError(f"bin_s must be finite and > 0, got {bin_s!r}")
    rg = obs.ranges
    st = rg.station
    moving = st < 0
    key = np.where(moving, -1, st).astype(np.int64)
    if np.any(moving):
        t_mv = rg.time_s[moving]
        bins = np.floor((t_mv - t_mv.min()) / bin_s).astype(np.int64)
        key = key.copy()
        key[moving] = -1 - bins  # -1, -2, ...: time bins, never clashing with stations
    keys, beacon = np.unique(key, return_inverse=True)
    m = len(keys)
    cnt_b = np.bincount(beacon, minlength=m)
    t_b = np.bincount(beacon, weights=rg.time_s, minlength=m) / cnt_b
    pos = obs.poses_at(t_b)[:, :2]
    pairs, cnt, mean_r, rssi, var = _pair_means(np.asarray(rg.object_index, np.int64) * m + beacon, rg.range_m,
                                                rg.sigma_m, rg.rssi_dbm)
    station = np.where(keys >= 0, keys, -1)
    return BeaconPairs(pos, t_b, station, pairs // m, pairs % m, mean_r, rssi, var, cnt)


def _pair_means(flat: np.ndarray, range_m: np.ndarray, sigma_m: np.ndarray, rssi_dbm: np.ndarray
                ) -> tuple[np.ndarray, ...]:
    """Readings grouped by their pair key ``flat``: (sorted keys, readings, mean range, mean
    RSSI (NaN without any), variance of the mean range ``sum sigma^2 / k^2``)."""
    pairs, inv = np.unique(flat, return_inverse=True)
    e = len(pairs)
    cnt = np.bincount(inv, minlength=e)
    rsum = np.bincount(inv, weights=range_m, minlength=e)
    vsum = np.bincount(inv, weights=sigma_m**2, minlength=e)
    fin = np.isfinite(rssi_dbm)
    psum = np.bincount(inv[fin], weights=rssi_dbm[fin], minlength=e)
    pcnt = np.bincount(inv[fin], minlength=e)
    with np.errstate(invalid="ignore", divide="ignore"):
        rssi = np.where(pcnt > 0, psum / pcnt, np.nan)
    return pairs, cnt, rsum / cnt, rssi, vsum / cnt.astype(float) ** 2


def virtual_beacons(obs: Observations, bin_s: float = 5.0) -> VirtualBeacons:
    """Aggregate ``obs.ranges`` into virtual beacons.

    Readings with a station (``>= 0``) form one beacon per station; readings without
    (``-1``, ranges taken while driving) are binned by time, ``bin_s`` wide from the first
    such reading, one beacon per non-empty bin. Each beacon sits at the dead-reckoned robot
    position (:meth:`Observations.poses_at`) at the mean time of its readings; per (object,
    beacon) the ranges and RSSI values are averaged.

    Dense (n, m) arrays, for inspection; the mappers use :func:`beacon_pairs`.
    """
    bp = beacon_pairs(obs, bin_s)
    n, m = obs.n_objects, bp.n_beacons
    rng, rssi, var = (np.full((n, m), np.nan) for _ in range(3))
    cnt = np.zeros((n, m), np.int64)
    for a, v in ((rng, bp.range_m), (rssi, bp.rssi_dbm), (var, bp.var_m2), (cnt, bp.count)):
        a[bp.obj, bp.beacon] = v
    return VirtualBeacons(bp.positions, bp.time_s, bp.station, rng, rssi, var, cnt)


def _object_pairs(obs: Observations) -> tuple[np.ndarray, ...]:
    """Object-object ranges averaged per unordered pair ``i < j``: (i, j, range, RSSI, variance)."""
    o = obs.object_ranges
    n = obs.n_objects
    i = np.minimum(o.i, o.j).astype(np.int64)
    j = np.maximum(o.i, o.j).astype(np.int64)
    keep = i != j
    pairs, _, mean_r, rssi, var = _pair_means((i * n + j)[keep], o.range_m[keep], o.sigma_m[keep], o.rssi_dbm[keep])
    return pairs // n, pairs % n, mean_r, rssi, var


# --------------------------------------------------------------------------------------------
# Mappers
# --------------------------------------------------------------------------------------------


def _component_with_beacons(has_beacon: np.ndarray, ii: np.ndarray, jj: np.ndarray) -> np.ndarray:
    """Objects with a beacon link or tied to one through object-object links (pairs ii-jj)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(has_beacon)
    if not len(ii):
        return has_beacon.copy()
    adj = sp.coo_matrix((np.ones(len(ii)), (ii, jj)), shape=(n, n))
    _, label = connected_components(adj, directed=False)
    return np.isin(label, np.unique(label[has_beacon]))


class WeightedMds(Mapper):
    """The paper's weighted MDS (eq. 3) on virtual beacons from odometry (§3.2).

    Parameters
    ----------
    weighting : {"inverse-variance", "paper", "costa"}
        The default ``"inverse-variance"``: ``1 / var`` of each mean range, the maximum-likelihood
        weight, which measures best (docs/BENCHMARKS.md: on the simulated testbeds 1.44 / 1.31 m
        indoors against the paper's 4.35 / 2.20 m; on Plaza1's UWB ranges, all of one sigma,
        Costa's weight, the paper's fallback without RSSI, is better: 0.56 against 0.67 m aligned).
        ``"paper"``: ``w = exp(-P_rx^2 / P_th^2)`` from the mean RSSI (pairs without RSSI,
        e.g. UWB ranges, fall back to ``"costa"``; ``info["weight_fallback"]`` counts them);
        ``"costa"``: ``w_ij = exp(-d_hat_ij^2 / h_i^2)``, ``h_i`` the largest (mean) range at
        object ``i``. :data:`wsrn.mapping.PAPER_PARAMS` holds the paper's choice (Table 1 uses
        it). Weights are divided by their mean, so ``eps`` is in m^2 whatever the weighting.
    pth_dbm : float
        ``P_th`` of the paper's weight.
    eps : float
        Stop when the stress decreases by less than this (m^2).
    max_iter : int
    prior_weight : float
        dwMDS prior ``r_i = prior_weight * sum_j alpha w_ij`` pulling each object toward its
        initial guess (0: the paper's plain MDS).
    init : {"paper", "multilateration"} or (n, 2) array
        Starting configuration (:func:`mds_initial_guess`); an array's NaN rows fall back to
        ``"paper"``.
    bin_s : float
        Width of the time bins that turn ranges taken on the move into virtual beacons.
    """

    name = "mds"
    paper = "Bardella et al. 2012 §3.2 eq. (3), (5)-(7); Costa et al. 2006 (dwMDS)"
    _internode = False

    def __init__(
        self,
        weighting: Weighting = "inverse-variance",
        pth_dbm: float = DEFAULT_PTH_DBM,
        eps: float = 1e-6,
        max_iter: int = 500,
        prior_weight: float = 0.0,
        init: Literal["paper", "multilateration"] | np.ndarray = "paper",
        bin_s: float = 5.0,
    ) -> None:
        if weighting not in _WEIGHTINGS:
            raise MappingError(f"{self.name}: weighting must be one of {_WEIGHTINGS}, got {weighting!r}")
        if not np.isfinite(pth_dbm) or pth_dbm == 0:
            raise MappingError(f"{self.name}: pth_dbm must be finite and non-zero, got {pth_dbm!r}")
        if not (np.isfinite(eps) and eps >= 0):
            raise MappingError(f"{self.name}: eps must be >= 0, got {eps!r}")
        if int(max_iter) != max_iter or max_iter < 1:
            raise MappingError(f"{self.name}: max_iter must be a positive integer, got {max_iter!r}")
        if not (np.isfinite(prior_weight) and prior_weight >= 0):
            raise MappingError(f"{self.name}: prior_weight must be >= 0, got {prior_weight!r}")
        if not (np.isfinite(bin_s) and bin_s > 0):
            raise MappingError(f"{self.name}: bin_s must be > 0, got {bin_s!r}")
        if isinstance(init, str):
            if init not in ("paper", "multilateration"):
                raise MappingError(
                    f"{self.name}: init must be 'paper', 'multilateration' or an (n, 2) array, got {init!r}"
                )
        else:
            init = np.asarray(init, float)
            if init.ndim != 2 or init.shape[1] != 2:
                raise MappingError(f"{self.name}: init array must be (n, 2), got shape {init.shape}")
        self.weighting = weighting
        self.pth_dbm = float(pth_dbm)
        self.eps = float(eps)
        self.max_iter = int(max_iter)
        self.prior_weight = float(prior_weight)
        self.init = init
        self.bin_s = float(bin_s)

    def _sweep_kind(self) -> Sweep:
        return getattr(self, "sweep", "gauss-seidel")

    # -- weights ---------------------------------------------------------------------------
    def _weights(self, d: np.ndarray, rssi: np.ndarray, var: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, int]:
        """Weights of measured pairs (ranges ``d``, scale ``h`` per pair); (weights, #fallback)."""
        if self.weighting == "inverse-variance":
            return 1.0 / var, 0
        costa = weight_costa(d, h)
        if self.weighting == "costa":
            return costa, 0
        fin = np.isfinite(rssi)
        w = np.where(fin, weight_paper(np.where(fin, rssi, 0.0), self.pth_dbm), costa)
        return w, int(np.sum(~fin))

    def _locate(self, obs: Observations) -> MapResult:
        n = obs.n_objects
        bp = beacon_pairs(obs, self.bin_s)
        empty_i = np.zeros(0, np.int64)
        if self._internode:
            if len(obs.object_ranges) == 0:
                raise MappingError(
                    f"{self.name}: the observations carry no object-object ranges "
                    "(obs.object_ranges is empty); use 'mds' or supply ObjectRanges"
                )
            oi, oj, d_oo, rssi_oo, var_oo = _object_pairs(obs)
        else:
            oi, oj, d_oo, rssi_oo, var_oo = empty_i, empty_i, np.zeros(0), np.zeros(0), np.zeros(0)
        h = np.zeros(n)
        np.maximum.at(h, bp.obj, bp.range_m)
        np.maximum.at(h, oi, d_oo)
        np.maximum.at(h, oj, d_oo)
        w_ob, fb1 = self._weights(bp.range_m, bp.rssi_dbm, bp.var_m2, h[bp.obj])
        w_i, fb2 = self._weights(d_oo, rssi_oo, var_oo, h[oi])
        w_j, _ = self._weights(d_oo, rssi_oo, var_oo, h[oj])
        w_oo = 0.5 * (w_i + w_j)  # the Costa weight uses each end's own h
        if not (np.all(np.isfinite(w_ob)) and np.all(np.isfinite(w_oo))):
            raise MappingError(f"{self.name}: weights must be finite (a range with zero variance?)")
        pos_ob, pos_oo = w_ob > 0, w_oo > 0
        n_pos = int(pos_ob.sum()) + 2 * int(pos_oo.sum())  # each object pair in both directions
        if not n_pos:
            raise MappingError(f"{self.name}: every range got a zero weight (check pth_dbm and the RSSI values)")
        scale = float((np.sum(w_ob[pos_ob]) + 2.0 * np.sum(w_oo[pos_oo])) / n_pos)
        w_ob, w_oo = w_ob / scale, w_oo / scale
        ob_i, ob_b, d_ob, rssi_ob, var_ob = (a[pos_ob] for a in (bp.obj, bp.beacon, bp.range_m, bp.rssi_dbm, bp.var_m2))
        w_ob = w_ob[pos_ob]
        oi, oj, d_oo, var_oo, w_oo = (a[pos_oo] for a in (oi, oj, d_oo, var_oo, w_oo))

        has_beacon = np.bincount(ob_i, minlength=n) > 0
        placed = _component_with_beacons(has_beacon, oi, oj) if self._internode else has_beacon
        n_links = np.bincount(ob_i, minlength=n) + np.bincount(oi, minlength=n) + np.bincount(oj, minlength=n)

        method = self.init if isinstance(self.init, str) else "paper"
        oo_guess = None
        if self._internode:  # both directions, sorted by (object, neighbour), weight w_ij + w_ji
            src, dst = np.concatenate([oi, oj]), np.concatenate([oj, oi])
            order = np.lexsort((dst, src))
            oo_guess = (src[order], dst[order], np.concatenate([w_oo, w_oo])[order] * 2.0,
                        np.concatenate([d_oo, d_oo])[order])
        vb_pos = bp.positions
        theta0, n_fallback = _initial_guess(vb_pos, n, (ob_i, ob_b, w_ob, d_ob, rssi_ob), oo_guess,
                                            method)
        if not isinstance(self.init, str):
            if self.init.shape != (n, 2):
                raise MappingError(f"{self.name}: init array has shape {self.init.shape}, expected ({n}, 2)")
            given = np.all(np.isfinite(self.init), axis=1)
            theta0[given] = self.init[given]

        ip = np.flatnonzero(placed)
        new = np.full(n, -1)
        new[ip] = np.arange(len(ip))
        keep_oo = placed[oi] & placed[oj]
        oo = (new[oi[keep_oo]], new[oj[keep_oo]], w_oo[keep_oo], d_oo[keep_oo]) if self._internode else None
        ob = (new[ob_i], ob_b, 2.0 * w_ob, d_ob)  # every object with a beacon link is placed
        prior = r = None
        if self.prior_weight > 0:
            r = self.prior_weight * (np.bincount(new[ob_i], 2.0 * w_ob, len(ip))
                                     + np.bincount(oo[0], oo[2], len(ip)) + np.bincount(oo[1], oo[2], len(ip))
                                     if oo is not None else np.bincount(new[ob_i], 2.0 * w_ob, len(ip)))
            prior = theta0[ip]
        p = _problem_from_pairs(vb_pos, len(ip), ob, oo, 0.0, prior, r)
        theta, hist = _iterate(theta0[ip].copy(), p, self.eps, self.max_iter, self._sweep_kind())
        # The variances in the problem's (sorted) pair order.
        v_ob = var_ob[np.lexsort((ob_b, new[ob_i]))]
        v_oo = var_oo[keep_oo][np.lexsort((oo[1], oo[0]))] if oo is not None else None
        cov_p = _covariance(theta, p, v_ob, v_oo)

        positions = np.full((n, 2), np.nan)
        covariances = np.full((n, 2, 2), np.nan)
        positions[ip] = theta
        covariances[ip] = cov_p
        ids = obs.object_ids
        info: dict[str, Any] = {
            "iterations": len(hist) - 1,
            "stress": [float(hist[0]), float(hist[-1])],
            "weighting": self.weighting,
            "init": method if isinstance(self.init, str) else "given",
            "n_beacons": bp.n_beacons,
            "unplaced": [ids[i] for i in np.flatnonzero(~placed)],
            "underdetermined": [ids[i] for i in np.flatnonzero(placed & (n_links < 3))],
        }
        if self.weighting == "paper":
            info["weight_fallback"] = fb1 + fb2
        if method == "multilateration":
            info["init_fallback"] = n_fallback
        return self._dead_reckoning_result(obs, positions, covariances, info=info)


class MdsInternode(WeightedMds):
    """MDS Internode (eq. 4): :class:`WeightedMds` plus the object-object ranges.

    Parameters
    ----------
    weighting, pth_dbm, eps, max_iter, prior_weight, init, bin_s
        As in :class:`WeightedMds`; the weights of object-object pairs come from their own
        RSSI, ranges or variances the same way.
    sweep : {"gauss-seidel", "jacobi"}
        ``"gauss-seidel"``: the paper's per-object update (5)-(7); ``"jacobi"``: the
        vectorised SMACOF Guttman transform (see :func:`mds_iterate`). Both never increase
        the stress.

    Notes
    -----
    ``obs.object_ranges`` must not be empty. Objects with no robot range but object-object
    ranges that tie them to placed objects are mapped too.
    """

    name = "mds-internode"
    paper = "Bardella et al. 2012 §3.2 eq. (4)-(7); Costa et al. 2006 (dwMDS)"
    _internode = True

    def __init__(
        self,
        weighting: Weighting = "inverse-variance",
        pth_dbm: float = DEFAULT_PTH_DBM,
        eps: float = 1e-6,
        max_iter: int = 500,
        prior_weight: float = 0.0,
        init: Literal["paper", "multilateration"] | np.ndarray = "paper",
        bin_s: float = 5.0,
        sweep: Sweep = "gauss-seidel",
    ) -> None:
        super().__init__(weighting, pth_dbm, eps, max_iter, prior_weight, init, bin_s)
        if sweep not in _SWEEPS:
            raise MappingError(f"{self.name}: sweep must be one of {_SWEEPS}, got {sweep!r}")
        self.sweep = sweep


register(WeightedMds)
register(MdsInternode)
