"""The 2.4 GHz link gain: eq. (1) path loss, image-source multipath, blockage and shadowing.

The gain of a link from ``tx`` to ``rx`` on IEEE 802.15.4 channel ``ch`` (``Prx = Ptx + G``) is
the sum of four terms,

.. math::

    G = -PL(d_0) - 10\\,\\eta \\log_{10}(d/d_0) + F(f_{ch}) + B + X,

the first two being eq. (1) of Bardella et al. (2012) with ``K = -PL(d0)``:

``F`` -- multipath (deterministic, frequency selective)
    ``10 log10 |sum_r a_r exp(-j 2 pi f l_r / c)|^2 / |a_0|^2``: the coherent sum of the direct
    ray and the rays reflected by the room's walls, floor and ceiling (image sources, up to
    ``RadioParams.reflection_order`` reflections) or, outdoors, by the ground (two-ray). Each
    reflection applies the Fresnel coefficient of the surface's ITU-R P.2040 material at the
    ray's incidence angle (permittivity at :data:`BAND_CENTRE_HZ`: over the 75 MHz band the
    coefficients move by about 1e-3, while the phases ``2 pi f l_r / c`` are what changes); the
    amplitude falls as ``1/l_r``. This is the part of the fading that changes completely with a
    few cm of displacement or a change of channel (the paper's §3.1: 2.40 -> 2.45 GHz turns a
    3 m longer ray by about pi), and that averaging RSSI over channels removes -- but only for
    rays whose excess length exceeds about ``c / 75 MHz = 4 m``: a floor bounce a few dm longer
    than the direct ray interferes alike on all 16 channels, so the channel mean of ``F`` keeps
    a spread of its own (about 3 dB indoors, against 4 dB on one channel).
``B`` -- blockage (frequency flat)
    minus the sum of the ``loss_db`` of the obstacles the direct ray crosses. Reflected rays
    that cross obstacles are attenuated too, so ``B + F`` is exactly the coherent sum of all
    rays, each with its obstacle losses, relative to the unobstructed direct ray.
``X`` -- shadowing (frequency flat, spatially correlated)
    a zero-mean Gaussian field over the pair of end points, std ``shadowing_sigma_db``,
    correlation ``exp(-(|dp|^2 + |dq|^2) / shadowing_corr_m^2)`` when the ends move by ``dp`` and
    ``dq``, reciprocal (``X(p, q) = X(q, p)``). It stands for what the geometry does not model
    (furniture, people, the antenna's pattern): the part of ``Psi`` in eq. (1) that channel
    averaging cannot remove (Zanella & Bardella 2014).

The small temporal fluctuation is not here: the medium adds it per frame.

Antennas are modelled as vertically polarised with isotropic gain: the field leaves the
transmitter along the polar unit vector ``theta_hat`` of its departure direction, and the
receiver picks up the ``theta_hat`` component of the field arriving at it. A real short dipole
would also have a ``sin`` pattern; the TmoteSky's inverted-F antenna is far from a dipole and
roughly omnidirectional, so we keep the polarisation and drop the pattern (the direct ray then
has ``a_0 = 1/l_0`` exactly, the normalisation of ``F`` above).

With a vertical antenna, the polarisation each surface sees follows from the plane of
incidence (the plane containing the ray and the surface normal):

* floor and ceiling (normal ``z``): ``theta_hat`` lies in the plane of incidence, so the wave is
  **TM (parallel)** whatever the direction -- the classic two-ray model with vertical
  polarisation, with a Brewster angle and ``Gamma_TM -> -1`` at grazing incidence;
* walls (normal ``x`` or ``y``): a horizontally travelling ray has its field along ``z``,
  perpendicular to the plane of incidence: **TE (perpendicular)**; a ray that also climbs or
  descends has a TM part as well.

So we do not assume one polarisation per surface: the field is tracked as a vector. In the
unfolded (image) frame, where a reflected ray is a straight line of direction ``k`` from the
image source to the receiver, a reflection off a plane of normal ``n`` acts on the transverse
field as ``R = Gamma_TE P_TE - Gamma_TM P_TM`` (``P_TE`` the projection on ``k x n``, ``P_TM``
on ``k x (k x n)``; Fresnel coefficients in the convention ``Gamma_TM -> +1`` for a perfect
conductor, see :func:`fresnel_coefficients`), the reflections being applied in the order the
ray meets the surfaces. A perfect conductor gives ``R = -I``, i.e. the image dipole of image
theory: a vertical dipole is mirrored in phase by the floor and in antiphase by a wall. For a
reflection off the floor at grazing incidence the received ray has coefficient ``-1``: the
textbook two-ray model.

References
----------
.. [1] A. Bardella et al., "Autonomous robot exploration in smart environments exploiting
   wireless sensors and visual features", Ann. Telecommun. 67 (2012), eq. (1).
.. [2] J. B. Allen, D. A. Berkley, "Image method for efficiently simulating small-room
   acoustics", JASA 65 (1979) -- the image lattice of a box.
.. [3] ITU-R P.2040-3 (2023), "Effects of building materials and structures on radiowave
   propagation above about 100 MHz", §2 (Fresnel coefficients) and Table 3 (materials).
.. [4] A. Zanella, A. Bardella, "RSS-based ranging by multichannel RSS averaging", IEEE
   Wireless Commun. Lett. 3(1) (2014): averaging is "ineffective against fading caused by
   obstacles".
.. [5] A. Rahimi, B. Recht, "Random features for large-scale kernel machines", NIPS 2007
   (random Fourier features of a Gaussian field).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from wsrn.errors import RadioError
from wsrn.world._geometry import segments_cross_box
from wsrn.world._materials import MATERIALS
from wsrn.world._scenario import Scenario

__all__ = [
    "CHANNELS",
    "CHANNEL_BASE_HZ",
    "CHANNEL_SPACING_HZ",
    "BAND_CENTRE_HZ",
    "GEOMETRY_CACHE_SIZE",
    "MIN_DISTANCE_M",
    "MULTIPATH_FLOOR_DB",
    "SHADOWING_FEATURES",
    "SPEED_OF_LIGHT_M_S",
    "ChannelModel",
    "channel_frequency_hz",
    "fresnel_coefficients",
]

#: Speed of light in vacuum, m/s.
SPEED_OF_LIGHT_M_S = 299_792_458.0
#: IEEE 802.15.4 2.4 GHz O-QPSK channels.
CHANNELS = tuple(range(11, 27))
#: Centre frequency of channel 11, Hz.
CHANNEL_BASE_HZ = 2405e6
#: Channel spacing, Hz.
CHANNEL_SPACING_HZ = 5e6
#: Distances (direct and reflected path lengths) are clipped below at this, m.
MIN_DISTANCE_M = 0.1
#: The multipath factor never goes below this, dB (diffuse scattering fills perfect nulls).
MULTIPATH_FLOOR_DB = -40.0
#: Number of random Fourier features of the shadowing field.
SHADOWING_FEATURES = 128
#: How many link geometries the model remembers (LRU).
GEOMETRY_CACHE_SIZE = 256
#: Carrier at which the materials' permittivities are evaluated, Hz (centre of channels 11-26;
#: over the 75 MHz of the band the Fresnel coefficients change by about 1e-3).
BAND_CENTRE_HZ = 2442.5e6

_TWO_PI = 2.0 * np.pi

# Surface kinds: index into the per-surface permittivity table.
_WALLS, _FLOOR, _CEILING = 0, 1, 2
_AXES = np.eye(3)


def channel_frequency_hz(ch: int | np.ndarray) -> float | np.ndarray:
    """Centre frequency of IEEE 802.15.4 2.4 GHz channel(s) ``ch``: ``2405 + 5 (ch - 11)`` MHz.

    Parameters
    ----------
    ch : int or array of int
        Channel number(s), 11..26.

    Returns
    -------
    float or array of float
        Frequency in Hz, same shape as ``ch``.

    Raises
    ------
    RadioError
        If a channel is not an integer in 11..26.
    """
    arr = np.asarray(ch)
    if arr.dtype == bool or not np.issubdtype(arr.dtype, np.number):
        raise RadioError(f"channel must be an integer in 11..26, got {ch!r}")
    bad = (arr != np.round(arr)) | (arr < CHANNELS[0]) | (arr > CHANNELS[-1])
    if np.any(bad):
        raise RadioError(
            f"channel {arr[bad].ravel()[0]!r} is not an IEEE 802.15.4 2.4 GHz channel (11..26)"
        )
    f = CHANNEL_BASE_HZ + CHANNEL_SPACING_HZ * (arr.astype(float) - CHANNELS[0])
    return float(f) if f.ndim == 0 else f


def fresnel_coefficients(eps: np.ndarray, cos_theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fresnel reflection coefficients of a half space of relative permittivity ``eps``.

    .. math::

        \\Gamma_{TE} = \\frac{\\cos\\theta - \\sqrt{\\eta - \\sin^2\\theta}}
                            {\\cos\\theta + \\sqrt{\\eta - \\sin^2\\theta}}, \\qquad
        \\Gamma_{TM} = \\frac{\\eta\\cos\\theta - \\sqrt{\\eta - \\sin^2\\theta}}
                            {\\eta\\cos\\theta + \\sqrt{\\eta - \\sin^2\\theta}}

    (ITU-R P.2040-3 §2, incidence from air). ``Gamma_TM`` is in the convention where a
    perfect conductor gives ``+1`` (it is the ratio of the tangential magnetic fields); at
    normal incidence ``Gamma_TM = -Gamma_TE``, at grazing incidence both are ``-1``.

    Parameters
    ----------
    eps : complex array
        Complex relative permittivity (:meth:`wsrn.world.Material.complex_permittivity`).
    cos_theta : array
        Cosine of the incidence angle (from the normal), in [0, 1]; broadcast with ``eps``.

    Returns
    -------
    gamma_te, gamma_tm : complex arrays
    """
    eps = np.asarray(eps, dtype=complex)
    c = np.clip(np.asarray(cos_theta, dtype=float), 0.0, 1.0)
    root = np.sqrt(eps - (1.0 - c * c))
    with np.errstate(divide="ignore", invalid="ignore"):
        gte = (c - root) / (c + root)
        gtm = (eps * c - root) / (eps * c + root)
    # 0/0 only for a vacuum "surface" at grazing incidence: nothing is reflected.
    return np.nan_to_num(gte), np.nan_to_num(gtm)


def _image_indices(order: int, room: bool) -> np.ndarray:
    """Image lattice indices ``(nx, ny, nz)`` with at most ``order`` reflections.

    Indoors every ``|nx| + |ny| + |nz| <= order``; outdoors only the ground image ``(0, 0, -1)``.
    The direct ray ``(0, 0, 0)`` comes first.
    """
    if not room:
        return np.array([[0, 0, 0]] + ([[0, 0, -1]] if order >= 1 else []), dtype=int)
    rng = range(-order, order + 1)
    idx = [(a, b, c) for a in rng for b in rng for c in rng if abs(a) + abs(b) + abs(c) <= order]
    idx.sort(key=lambda n: (sum(map(abs, n)), n))
    return np.array(idx, dtype=int).reshape(-1, 3)


def _image_coordinate(n: np.ndarray, x: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Coordinate of the image of ``x`` with index ``n`` in a slab ``[0, length]``.

    Even ``n``: ``n L + x`` (a translation); odd ``n``: ``(n + 1) L - x`` (a mirror). ``|n|``
    is the number of reflections off the two faces of the slab.
    """
    return np.where(n % 2 == 0, n * length + x, (n + 1) * length - x)


def _crossings(n: np.ndarray) -> list[tuple[int, int, int]]:
    """The planes an image ray crosses in the unfolded frame: ``(axis, plane index j, surface)``.

    The ray from image ``n`` (cell ``[n L, (n + 1) L]``) to the receiver (cell ``[0, L]``)
    crosses the planes ``x = j L`` for ``j = 1..n`` (``n > 0``) or ``j = n + 1..0`` (``n < 0``).
    Plane ``j`` is the image of the face at 0 for even ``j``, of the face at ``L`` for odd ``j``
    (floor / ceiling on the z axis; both walls are the same material).
    """
    out = []
    for axis in range(3):
        na = int(n[axis])
        planes = range(1, na + 1) if na > 0 else range(na + 1, 1)
        for j in planes:
            surface = _WALLS if axis < 2 else (_FLOOR if j % 2 == 0 else _CEILING)
            out.append((axis, j, surface))
    return out


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.sqrt(np.sum(v * v, axis=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        u = v / n[..., None]
    return u, n


def _normalised_pair(
    a: np.ndarray, b: np.ndarray, fa: float, fb: float
) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b) / |(a, b)|``, or ``(fa, fb)`` where the pair vanishes."""
    n = np.sqrt(a * a + b * b)
    ok = n > 1e-12
    safe = np.where(ok, n, 1.0)
    return np.where(ok, a / safe, fa), np.where(ok, b / safe, fb)


def _launch_components(k: np.ndarray, axis: np.ndarray, k_axis: np.ndarray) -> np.ndarray:
    """Components of the antenna's ``theta_hat`` on the TE/TM basis of a surface: (2, ...).

    In the transverse plane of the ray ``k`` the TE/TM basis of the surface of normal ``n_a`` is
    ``u_a = k x n_a / s_a``, ``w_a = k x u_a = (k_a k - n_a) / s_a`` (``s_a = sqrt(1 - k_a^2)``).
    The vertical antenna's unit vector is ``e = (z - k_z k) / s_z = -w_z``, so
    ``e . u_a = -eps_{zac} k_c / (s_z s_a)`` and ``e . w_a = -(delta_{za} - k_z k_a) / (s_z s_a)``.
    """
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    along_u = np.where(axis == 0, -ky, np.where(axis == 1, kx, 0.0))
    along_w = np.where(axis == 2, -(1.0 - kz * kz), kz * k_axis)
    return np.stack(_normalised_pair(along_u, along_w, 0.0, -1.0))


def _basis_rotation(
    k_a: np.ndarray, k_b: np.ndarray, k_c: np.ndarray, a: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """``T[p, q] = v_{b,p} . v_{a,q}``, ``v = (u, w)``: from surface a's TE/TM basis to b's.

    ``u_b . u_a = w_b . w_a = (delta_ab - k_a k_b) / (s_a s_b)`` and
    ``w_b . u_a = -u_b . w_a = eps_{bac} k_c / (s_a s_b)``: a rotation of the transverse plane.
    Returns (2, 2, ...).
    """
    same = a == b
    cosine = np.where(same, 1.0 - k_a * k_a, -k_a * k_b)
    sine = np.where(same, 0.0, np.where(a == (b + 1) % 3, k_c, -k_c))
    cosine, sine = _normalised_pair(cosine, sine, 1.0, 0.0)
    return np.stack([np.stack([cosine, -sine]), np.stack([sine, cosine])])


def _segments_cross_boxes(
    p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Whether segments ``p[i] -> q[i]`` (N, 3) cross boxes ``[lo[b], hi[b]]`` (B, 3): (B, N).

    The slab method of :func:`wsrn.world.segments_cross_box` (touching counts as crossing). An
    axis along which a segment does not move gets a huge, finite inverse, so that no special
    case is needed. All boxes at once (the same operations, element by element, as one box at a
    time), in chunks of segments that keep the (B, chunk) temporaries small.
    """
    d = (q - p).T
    d = np.where(np.abs(d) < 1e-15, 1e-300, d)
    inv = 1.0 / d
    pt = np.ascontiguousarray(p.T)
    n = p.shape[0]
    out = np.empty((len(lo), n), dtype=bool)
    step = max(1, _CROSS_CHUNK // max(len(lo), 1))
    for s0 in range(0, n, step):
        sl = slice(s0, min(n, s0 + step))
        t0 = np.zeros((len(lo), sl.stop - sl.start))
        t1 = np.ones_like(t0)
        for a in range(3):
            ta = (lo[:, a, None] - pt[a, None, sl]) * inv[a, None, sl]
            tb = (hi[:, a, None] - pt[a, None, sl]) * inv[a, None, sl]
            np.maximum(t0, np.minimum(ta, tb), out=t0)
            np.minimum(t1, np.maximum(ta, tb), out=t1)
        out[:, sl] = t0 <= t1
    return out


def _segments_from_cross_boxes(p: np.ndarray, q: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """:func:`wsrn.world.segments_cross_box` of segments from one point ``p`` (3,) to ``q`` (N, 3)
    against every box (B, 3) at once: (B, N), the same operations element by element."""
    return segments_cross_box(np.asarray(p, float)[None, None, :], np.asarray(q, float)[None, :, :],
                              np.asarray(lo, float)[:, None, :], np.asarray(hi, float)[:, None, :])


#: Elements of the (boxes, segments) temporaries of :func:`_segments_cross_boxes` per chunk.
_CROSS_CHUNK = 1 << 20


def _cos_sin(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``cos`` and ``sin`` of ``theta``: reduced to [-pi, pi] in float64, evaluated in float32.

    NumPy's float64 ``cos`` is scalar code, its float32 one vectorised (tens of times faster);
    after the reduction float32 keeps the phase to about 1e-7 rad, far below what matters here.
    """
    r = (theta - _TWO_PI * np.rint(theta / _TWO_PI)).astype(np.float32)
    return np.cos(r), np.sin(r)


@dataclass
class _Geometry:
    """Everything about a set of M links that does not depend on the channel."""

    log_distance_db: np.ndarray  # (M,)
    blockage_db: np.ndarray  # (M,)
    shadowing_db: np.ndarray  # (M,)
    ray_amp: np.ndarray  # (R, M) complex: reflected rays relative to the obstructed direct ray
    excess_m: np.ndarray  # (R, M): path length minus the direct ray's


class ChannelModel:
    """Deterministic link gain of a scenario: eq. (1), multipath, blockage, shadowing.

    Parameters
    ----------
    scenario : Scenario
        Geometry (room box or open ground), materials, obstacles and ``RadioParams``.
    seed : int
        Seed of the shadowing field; the model is a pure function of ``(scenario, seed)``.
    n_features : int
        Random Fourier features of the shadowing field.
    cache_size : int
        How many transmitters' link geometries to remember (LRU); 0 disables. A call with a
        remembered transmitter and the same number of receivers recomputes only the receivers
        that moved, so a harvesting round among static motes costs only the phase sum.

    Notes
    -----
    All methods take ``tx_xyz`` (3,), ``rx_xyz`` (M, 3) (or (3,)) and ``channels`` (K,) (or an
    int), and return (K, M) arrays in dB; see the module docstring for the model. The gain is
    reciprocal: ``path_gain_db(p, [q], ch) == path_gain_db(q, [p], ch)``. A receiver at the
    transmitter's position gets a finite (meaningless) value.
    """

    def __init__(
        self,
        scenario: Scenario,
        seed: int,
        *,
        n_features: int = SHADOWING_FEATURES,
        cache_size: int = GEOMETRY_CACHE_SIZE,
    ) -> None:
        if n_features < 1:
            raise RadioError(f"n_features must be >= 1, got {n_features}")
        env = scenario.environment
        self.scenario = scenario
        self.seed = int(seed)
        self.radio = scenario.radio
        self._room = env.kind == "room"
        self._size = np.asarray(env.size_m, dtype=float)
        freqs = np.asarray(channel_frequency_hz(np.array(CHANNELS)))
        self._freqs = freqs
        self._eps = np.array(
            [
                MATERIALS[name].complex_permittivity(BAND_CENTRE_HZ)
                for name in (env.walls, env.floor, env.ceiling)
            ]
        )  # walls, floor, ceiling
        self._obs_lo = np.array([o.lo for o in scenario.obstacles], dtype=float).reshape(-1, 3)
        self._obs_hi = np.array([o.hi for o in scenario.obstacles], dtype=float).reshape(-1, 3)
        self._obs_loss = np.array([o.loss_db for o in scenario.obstacles], dtype=float)
        images = _image_indices(self.radio.reflection_order, self._room)
        self.images = images
        order = np.abs(images).sum(axis=1)
        self._groups: list[tuple[int, np.ndarray, np.ndarray]] = []
        for n in range(1, int(order.max()) + 1):
            idx = images[order == n]
            if len(idx):
                table = np.array([_crossings(i) for i in idx], dtype=int).reshape(len(idx), n, 3)
                self._groups.append((n, idx, table))
        rng = np.random.default_rng(self.seed)
        # Gaussian kernel exp(-|D|^2 / Lc^2) = exp(-|D|^2 / (2 l^2)), l = Lc / sqrt(2):
        # spectral density N(0, I / l^2).
        self._omega = rng.normal(size=(n_features, 6)) * (
            np.sqrt(2.0) / self.radio.shadowing_corr_m
        )
        self._phase = rng.uniform(0.0, 2.0 * np.pi, size=n_features)
        # Diffuse multipath: fixed points of the environment, each with a fixed phase.
        drng = np.random.default_rng([self.seed, 0xD1FF])
        n_d = self.radio.diffuse_paths
        lo, hi = self._diffuse_box()
        self.diffuse_xyz = lo + (hi - lo) * drng.random((n_d, 3))
        self._diffuse_phase = np.exp(1j * drng.uniform(0.0, 2.0 * np.pi, n_d))
        self._cache: OrderedDict[bytes, tuple[np.ndarray, _Geometry]] = OrderedDict()
        self._cache_size = int(cache_size)

    # -- public API -----------------------------------------------------------------------
    def image_sources(self, tx_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image sources of a transmitter.

        Returns
        -------
        indices : (R, 3) int array
            Lattice index ``(nx, ny, nz)``; ``|nx| + |ny| + |nz|`` reflections, the direct ray
            ``(0, 0, 0)`` first.
        positions : (R, 3) array
            Image positions in the unfolded frame (metres).
        """
        tx = self._point(tx_xyz)
        return self.images.copy(), self._image_positions(self.images, tx)

    def path_gain_db(
        self, tx_xyz: np.ndarray, rx_xyz: np.ndarray, channels: np.ndarray
    ) -> np.ndarray:
        """Link gain ``G`` in dB (``Prx = Ptx + G``), (K, M).

        The sum of :meth:`log_distance_gain_db` (eq. 1), :meth:`multipath_gain_db`,
        :meth:`blockage_db` and :meth:`shadowing_db`.
        """
        geom, ch = self._prepare(tx_xyz, rx_xyz, channels)
        flat = geom.log_distance_db + geom.blockage_db + geom.shadowing_db
        return flat[None, :] + self._multipath(geom, ch)

    def mean_gain_db(
        self, tx_xyz: np.ndarray, rx_xyz: np.ndarray, channels: np.ndarray = CHANNELS
    ) -> np.ndarray:
        """Channel-averaged gain, (M,): the mean of :meth:`path_gain_db` in dB over ``channels``.

        The average is taken in dB, as the robot averages the RSSI values (dBm) it harvests on
        each channel before inverting eq. (2).
        """
        return self.path_gain_db(tx_xyz, rx_xyz, channels).mean(axis=0)

    def log_distance_gain_db(
        self, tx_xyz: np.ndarray, rx_xyz: np.ndarray, channels: np.ndarray
    ) -> np.ndarray:
        """Eq. (1) without fading: ``-PL(d0) - 10 eta log10(d / d0)``, (K, M)."""
        geom, ch = self._prepare(tx_xyz, rx_xyz, channels)
        return np.broadcast_to(geom.log_distance_db, (len(ch), len(geom.log_distance_db))).copy()

    def multipath_gain_db(
        self, tx_xyz: np.ndarray, rx_xyz: np.ndarray, channels: np.ndarray
    ) -> np.ndarray:
        """Multipath factor ``F`` in dB relative to the (obstructed) direct ray, (K, M).

        ``10 log10 |1 + sum_{r >= 1} (t_r / t_0) (l_0 / l_r) c_r exp(-j 2 pi f (l_r - l_0) / c)|^2``
        with ``t`` the rays' obstacle transmission, ``c_r`` the polarimetric product of the
        Fresnel coefficients; clipped below at :data:`MULTIPATH_FLOOR_DB`.
        """
        geom, ch = self._prepare(tx_xyz, rx_xyz, channels)
        return self._multipath(geom, ch)

    def blockage_db(
        self, tx_xyz: np.ndarray, rx_xyz: np.ndarray, channels: np.ndarray
    ) -> np.ndarray:
        """Minus the summed ``loss_db`` of the obstacles the direct ray crosses, (K, M)."""
        geom, ch = self._prepare(tx_xyz, rx_xyz, channels)
        return np.broadcast_to(geom.blockage_db, (len(ch), len(geom.blockage_db))).copy()

    def shadowing_db(
        self, tx_xyz: np.ndarray, rx_xyz: np.ndarray, channels: np.ndarray
    ) -> np.ndarray:
        """Log-normal shadowing ``X`` in dB, (K, M): the same on every channel."""
        geom, ch = self._prepare(tx_xyz, rx_xyz, channels)
        return np.broadcast_to(geom.shadowing_db, (len(ch), len(geom.shadowing_db))).copy()

    # -- inputs and cache -----------------------------------------------------------------
    @staticmethod
    def _point(xyz: np.ndarray) -> np.ndarray:
        p = np.asarray(xyz, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise RadioError(f"a position must be 3 finite coordinates, got {xyz!r}")
        return p

    def _prepare(
        self, tx_xyz: np.ndarray, rx_xyz: np.ndarray, channels: np.ndarray
    ) -> tuple[_Geometry, np.ndarray]:
        tx = self._point(tx_xyz)
        rx = np.asarray(rx_xyz, dtype=float)
        if rx.ndim == 1:
            rx = rx.reshape(1, -1)
        if rx.ndim != 2 or rx.shape[1] != 3 or not np.all(np.isfinite(rx)):
            raise RadioError(
                f"receivers must be an (M, 3) array of finite positions, got shape {rx.shape}"
            )
        ch = np.atleast_1d(np.asarray(channels))
        if ch.ndim != 1:
            raise RadioError(f"channels must be a 1-D array, got shape {ch.shape}")
        channel_frequency_hz(ch)  # validates
        ch_idx = ch.astype(int) - CHANNELS[0]
        return self._cached_geometry(tx, rx), ch_idx

    def _cached_geometry(self, tx: np.ndarray, rx: np.ndarray) -> _Geometry:
        """The geometry of links ``tx -> rx``, reusing the last one computed from ``tx``.

        Entries are keyed by the transmitter; when the same transmitter is asked for the same
        number of receivers and only some of them moved (a robot among static motes), only
        those rows are recomputed.
        """
        if self._cache_size <= 0:
            return self._geometry(tx, rx)
        key = tx.tobytes()
        hit = self._cache.get(key)
        if hit is not None and hit[0].shape == rx.shape:
            old_rx, geom = hit
            moved = np.flatnonzero(np.any(old_rx != rx, axis=1))
            if len(moved) == 0:
                self._cache.move_to_end(key)
                return geom
            if len(moved) <= len(rx) // 2:
                part = self._geometry(tx, rx[moved])
                geom = _Geometry(
                    *(
                        self._splice(getattr(geom, f), getattr(part, f), moved)
                        for f in _Geometry.__dataclass_fields__
                    )
                )
            else:
                geom = self._geometry(tx, rx)
        else:
            geom = self._geometry(tx, rx)
        self._cache[key] = (rx.copy(), geom)
        self._cache.move_to_end(key)
        if len(self._cache) > self._cache_size:
            self._cache.popitem(last=False)
        return geom

    @staticmethod
    def _splice(full: np.ndarray, part: np.ndarray, cols: np.ndarray) -> np.ndarray:
        out = full.copy()
        out[..., cols] = part
        return out

    # -- frequency-independent part --------------------------------------------------------
    def _image_positions(self, idx: np.ndarray, tx: np.ndarray) -> np.ndarray:
        return _image_coordinate(idx, tx[None, :], self._size[None, :])

    def _fold(self, u: np.ndarray) -> np.ndarray:
        """Unfolded-frame points back into the room (the inverse of the image lattice)."""
        if not self._room:
            out = u.copy()
            out[..., 2] = np.abs(u[..., 2])
            return out
        two = 2.0 * self._size
        w = u - two * np.floor(u / two)
        return np.where(w > self._size, two - w, w)

    def _geometry(self, tx: np.ndarray, rx: np.ndarray) -> _Geometry:
        radio = self.radio
        m = len(rx)
        v0 = rx - tx[None, :]
        l0 = np.maximum(np.sqrt(np.sum(v0 * v0, axis=1)), MIN_DISTANCE_M)
        log_distance = -radio.path_loss_d0_db - 10.0 * radio.path_loss_exponent * np.log10(
            l0 / radio.d0_m
        )
        blockage = np.zeros(m)
        if len(self._obs_loss):
            crossed = _segments_from_cross_boxes(tx, rx, self._obs_lo, self._obs_hi)  # (B, M)
            for b, loss in enumerate(self._obs_loss):
                blockage -= loss * crossed[b]
        amps, excess = [np.zeros((0, m), dtype=complex)], [np.zeros((0, m))]
        for n, idx, table in self._groups:
            a, e = self._ray_group(n, idx, table, tx, rx, l0, blockage)
            amps.append(a)
            excess.append(e)
        if len(self.diffuse_xyz):
            a, e = self._diffuse_rays(tx, rx, l0, blockage)
            amps.append(a)
            excess.append(e)
        return _Geometry(
            log_distance,
            blockage,
            self._shadowing(tx, rx),
            np.concatenate(amps),
            np.concatenate(excess),
        )

    def _diffuse_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the diffuse paths bounce: the room, or around the open area (buildings, trees)."""
        if self._room:
            return np.zeros(3), self._size.copy()
        margin = np.array([0.5 * self._size[0], 0.5 * self._size[1], 0.0])
        return -margin, np.array([self._size[0], self._size[1], 0.0]) + margin + np.array([0, 0, 6.0])

    def _diffuse_rays(
        self, tx: np.ndarray, rx: np.ndarray, l0: np.ndarray, direct_blockage_db: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Diffuse rays relative to the (obstructed) direct ray, (S, M) complex, and excess (S, M).

        Ray ``s`` goes ``tx -> p_s -> rx``: excess length ``e = l1 + l2 - l0``, power weight
        ``exp(-e / (c tau))`` (exponential power-delay profile), fixed random phase. The weights
        are normalised so that the total diffuse power of every link is ``P_d = 1 / K(l0)``
        relative to the unobstructed direct ray, ``K(l0) = K_1m (1 m / l0)^2``: the direct
        ray's power falls as ``1/l0^2``, the reverberant power is the same everywhere.
        The direct ray's obstacle loss is undone: diffuse power goes around obstacles.
        """
        p = self.diffuse_xyz
        l1 = np.linalg.norm(p - tx[None, :], axis=1)  # (S,)
        l2 = np.linalg.norm(rx[None, :, :] - p[:, None, :], axis=2)  # (S, M)
        excess = l1[:, None] + l2 - l0[None, :]
        tau_m = SPEED_OF_LIGHT_M_S * self.radio.diffuse_decay_ns * 1e-9
        w = np.exp(-excess / tau_m)
        w /= np.sum(w, axis=0, keepdims=True)
        k_lin = 10.0 ** (self.radio.diffuse_k_1m_db / 10.0) / np.maximum(l0, MIN_DISTANCE_M) ** 2
        unblock = 10.0 ** (-direct_blockage_db / 20.0)  # blockage_db <= 0 -> factor >= 1
        amp = np.sqrt(w / k_lin[None, :]) * unblock[None, :]
        return amp * self._diffuse_phase[:, None], excess

    def _ray_group(
        self,
        n: int,
        idx: np.ndarray,
        table: np.ndarray,
        tx: np.ndarray,
        rx: np.ndarray,
        l0: np.ndarray,
        direct_blockage_db: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Amplitudes (R, M) complex relative to the direct ray, and excess lengths (R, M)."""
        r_count, m = len(idx), len(rx)
        img = self._image_positions(idx, tx)  # (R, 3)
        v = rx[None, :, :] - img[:, None, :]  # (R, M, 3)
        k, length = _unit(v)
        k = np.where((length < 1e-12)[..., None], _AXES[2], k)
        length = np.maximum(length, MIN_DISTANCE_M)
        kt = np.moveaxis(k, 2, 1)  # (R, 3, M)
        # Where the unfolded ray crosses each plane; sorting gives the order of the reflections
        # (the co-polar sum is symmetric under reversing that order -- the same antenna at both
        # ends -- so it matters from 3 reflections on).
        axis, plane, surface = table[..., 0], table[..., 1], table[..., 2]  # (R, n)
        start = np.take_along_axis(img, axis, axis=1)  # (R, n)
        span = np.take_along_axis(np.moveaxis(v, 2, 1), axis[:, :, None], axis=1)  # (R, n, M)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (plane * self._size[axis] - start)[:, :, None] / span
        t = np.clip(np.nan_to_num(t, nan=0.5, posinf=1.0, neginf=0.0), 0.0, 1.0)
        if n > 1:
            order = np.argsort(t, axis=1, kind="stable")
            t = np.take_along_axis(t, order, axis=1)
            axis_s = np.take_along_axis(
                np.broadcast_to(axis[:, :, None], order.shape), order, axis=1
            )
            surf_s = np.take_along_axis(
                np.broadcast_to(surface[:, :, None], order.shape), order, axis=1
            )
        else:
            axis_s = np.broadcast_to(axis[:, :, None], t.shape)
            surf_s = np.broadcast_to(surface[:, :, None], t.shape)
        k_s = np.take_along_axis(kt, axis_s, axis=1)  # (R, n, M): k component along each normal
        # The transverse field on the TE/TM basis of each surface met, reflected by each:
        # R = Gamma_TE P_TE - Gamma_TM P_TM (see the module docstring); closed-form bases.
        gte, gtm = fresnel_coefficients(self._eps[surf_s], np.abs(k_s))  # (R, n, M)
        field = _launch_components(k, axis_s[:, 0], k_s[:, 0]) * np.stack([gte[:, 0], -gtm[:, 0]])
        for s in range(1, n):
            a, b = axis_s[:, s - 1], axis_s[:, s]
            k_c = np.take_along_axis(kt, (3 - a - b)[:, None, :] % 3, axis=1)[:, 0]
            rot = _basis_rotation(k_s[:, s - 1], k_s[:, s], k_c, a, b)  # (2, 2, R, M)
            field = np.einsum("pqrm,qrm->prm", rot, field) * np.stack([gte[:, s], -gtm[:, s]])
        receiver = _launch_components(k, axis_s[:, -1], k_s[:, -1])  # (2, R, M)
        sign = np.where(np.abs(idx[:, 2]) % 2 == 1, -1.0, 1.0)[:, None]  # receiver's z mirror
        co = sign * np.sum(field * receiver, axis=0)  # (R, M)
        # Real-space polyline tx -> reflection points -> rx, for the obstacles on the way.
        loss = np.zeros((r_count, m))
        if len(self._obs_loss):
            pts = self._fold(
                img[:, None, None, :] + t[..., None] * v[:, None, :, :]
            )  # (R, n, M, 3)
            verts = np.concatenate(
                [
                    np.broadcast_to(tx, (r_count, 1, m, 3)),
                    pts,
                    np.broadcast_to(rx, (r_count, 1, m, 3)),
                ],
                axis=1,
            )
            hit = _segments_cross_boxes(
                verts[:, :-1].reshape(-1, 3),
                verts[:, 1:].reshape(-1, 3),
                self._obs_lo,
                self._obs_hi,
            )  # (B, R * (n + 1) * M)
            loss = (
                (self._obs_loss @ hit.reshape(len(self._obs_loss), -1))
                .reshape(r_count, n + 1, m)
                .sum(1)
            )
        # Relative to the obstructed direct ray: t_r / t_0 = 10^((B_0 - B_r) / 20), B = -sum(loss).
        amp = (l0[None, :] / length) * 10.0 ** ((-loss - direct_blockage_db[None, :]) / 20.0)
        return amp * co, length - l0[None, :]

    def _shadowing(self, tx: np.ndarray, rx: np.ndarray) -> np.ndarray:
        """Reciprocal Gaussian field over the pair of ends, std ``shadowing_sigma_db``.

        ``g(p, q) = sqrt(2 / N) sum_i cos(omega_i . (p, q) + phi_i)`` is a unit-variance random-
        Fourier-feature field over the 6-D pair coordinate with kernel
        ``exp(-(|dp|^2 + |dq|^2) / Lc^2)`` (``omega_i ~ N(0, 2 I / Lc^2)``). Then
        ``X = sigma (g(p, q) + g(q, p)) / sqrt(2 (1 + c))``, with ``c = exp(-2 |p - q|^2 / Lc^2)``
        the kernel between ``(p, q)`` and ``(q, p)``, has variance ``sigma^2`` on every link and
        is symmetric; it stays correlated when either end moves by much less than ``Lc`` and is
        uncorrelated between far-apart links.
        """
        sigma = self.radio.shadowing_sigma_db
        if sigma == 0:
            return np.zeros(len(rx))
        w_tx, w_rx = self._omega[:, :3], self._omega[:, 3:]
        a_tx = tx @ w_tx.T  # (N,)
        a_rx = tx @ w_rx.T
        b_tx = rx @ w_tx.T  # (M, N)
        b_rx = rx @ w_rx.T
        c1, _ = _cos_sin(a_tx[None, :] + b_rx + self._phase)  # g(tx, rx)
        c2, _ = _cos_sin(b_tx + a_rx[None, :] + self._phase)  # g(rx, tx)
        g = np.sqrt(2.0 / len(self._phase)) * (
            c1.sum(axis=1, dtype=float) + c2.sum(axis=1, dtype=float)
        )
        d2 = np.sum((rx - tx) ** 2, axis=1)
        c = np.exp(-2.0 * d2 / self.radio.shadowing_corr_m**2)
        return sigma * g / np.sqrt(2.0 * (1.0 + c))

    # -- frequency-dependent part ----------------------------------------------------------
    def _multipath(self, geom: _Geometry, ch_idx: np.ndarray) -> np.ndarray:
        """``10 log10 |1 + sum_r A_r exp(-j 2 pi f (l_r - l_0) / c)|^2`` per channel, (K, M)."""
        wavenumber = _TWO_PI * self._freqs[ch_idx] / SPEED_OF_LIGHT_M_S  # (K,)
        cos, sin = _cos_sin(wavenumber[:, None, None] * geom.excess_m[None])  # (K, R, M)
        re = 1.0 + np.sum(geom.ray_amp.real * cos + geom.ray_amp.imag * sin, axis=1, dtype=float)
        im = np.sum(geom.ray_amp.imag * cos - geom.ray_amp.real * sin, axis=1, dtype=float)
        power = np.maximum(re * re + im * im, 10.0 ** (MULTIPATH_FLOOR_DB / 10.0))
        return 10.0 * np.log10(power)
