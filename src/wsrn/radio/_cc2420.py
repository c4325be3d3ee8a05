"""The CC2420 receiver: RSSI register, O-QPSK bit error rate, packet errors, detection.

The TmoteSky's radio (TI/Chipcon CC2420) reports the received power in an 8-bit two's
complement register, ``RSSI_VAL``, averaged over 8 symbols (128 µs); the power in dBm is
``RSSI_VAL + RSSI_OFFSET`` with ``RSSI_OFFSET`` about -45 dB. The datasheet gives about 100 dB
of range (-100 ... 0 dBm), +/- 6 dB absolute accuracy (the per-device offset of
:class:`wsrn.world.SmartObject`) and 1 dB steps. Decoding follows the IEEE 802.15.4 2.4 GHz
O-QPSK/DSSS error model (the standard's Annex E, as used by ns-3's ``LrWpanErrorModel``) with a
noise floor chosen so that the datasheet's sensitivity definition holds: a 20-byte PSDU at
-95 dBm is lost 1 % of the time.

References
----------
.. [1] Texas Instruments, "CC2420 2.4 GHz IEEE 802.15.4 / ZigBee-ready RF Transceiver",
   datasheet SWRS041c: sensitivity, RSSI and CCA.
.. [2] IEEE Std 802.15.4-2006, §6.5.3.3 (receiver sensitivity: PER < 1 % for a 20-octet PSDU)
   and Annex E.4.1.8 (O-QPSK bit error rate).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from scipy.special import comb

from wsrn.errors import RadioError

__all__ = [
    "CC2420_CCA_THRESHOLD_DBM",
    "CC2420_DETECTION_THRESHOLD_DBM",
    "CC2420_RSSI_MAX_DBM",
    "CC2420_RSSI_MIN_DBM",
    "CC2420_RSSI_OFFSET_DB",
    "CC2420_SENSITIVITY_DBM",
    "CC2420_SYNC_MARGIN_DB",
    "NOISE_FLOOR_DBM",
    "RSSI_REGISTER_MAX",
    "RSSI_REGISTER_MIN",
    "SENSITIVITY_PER",
    "SENSITIVITY_PSDU_BYTES",
    "SHR_BITS",
    "ber_oqpsk",
    "frame_detected",
    "measured_rssi_dbm",
    "packet_error_rate",
    "packet_success_probability",
    "rssi_dbm_from_register",
    "rssi_register",
]

#: Datasheet receiver sensitivity, dBm (PER 1 % for a 20-byte PSDU).
CC2420_SENSITIVITY_DBM = -95.0
#: Default clear-channel-assessment threshold (CCA_THR reset value), dBm.
CC2420_CCA_THRESHOLD_DBM = -77.0
#: ``P[dBm] = RSSI_VAL + CC2420_RSSI_OFFSET_DB``.
CC2420_RSSI_OFFSET_DB = -45
#: The RSSI's useful range ("about 100 dB"), dBm.
CC2420_RSSI_MIN_DBM = -100
CC2420_RSSI_MAX_DBM = 0
#: What an 8-bit two's complement register can hold.
RSSI_REGISTER_MIN = -128
RSSI_REGISTER_MAX = 127
#: The sensitivity definition of IEEE 802.15.4 §6.5.3.3.
SENSITIVITY_PSDU_BYTES = 20
SENSITIVITY_PER = 0.01
#: Synchronisation header: 4 bytes of preamble and the SFD byte.
SHR_BITS = 40

#: Thermal noise plus the receiver's noise figure, dBm in the 2 MHz channel: the level at which
#: ``packet_error_rate(-95 - NOISE_FLOOR_DBM, 20) == 0.01`` (SINR 0.4035 dB, BER 6.28e-5),
#: found numerically with the BER of :func:`ber_oqpsk` (the test re-derives it). For
#: comparison, kT in 2 MHz is -111 dBm: this is a noise figure of about 15.6 dB.
NOISE_FLOOR_DBM = -95.4035

#: The correlator finds the SFD only if the 40-bit synchronisation header comes through: at
#: 6 dB below the sensitivity (-101 dBm, SINR -5.6 dB, BER 0.10) that happens 1.3 % of the time,
#: and below it less. Weaker frames do not lock the receiver (they only add interference).
CC2420_SYNC_MARGIN_DB = 6.0
CC2420_DETECTION_THRESHOLD_DBM = CC2420_SENSITIVITY_DBM - CC2420_SYNC_MARGIN_DB

_K = np.arange(2, 17)
_BER_TERMS = (-1.0) ** _K * comb(16, _K)  # (-1)^k C(16, k)
_BER_SCALE = (8.0 / 15.0) * (1.0 / 16.0)
# The same for the scalar fast path (the medium calls these once per frame).
_BER_PAIRS = tuple((float(c), 1.0 / float(k) - 0.5) for c, k in zip(_BER_TERMS, _K, strict=True))
_SCALARS = (int, float, np.integer, np.floating)
_REG_LO = CC2420_RSSI_MIN_DBM - CC2420_RSSI_OFFSET_DB
_REG_HI = CC2420_RSSI_MAX_DBM - CC2420_RSSI_OFFSET_DB


def _ber_scalar(s: float) -> float:
    if not s > 0.0:  # also NaN
        return 0.5 if s == s else 0.0
    if s == math.inf:
        return 0.0
    a = 20.0 * s
    exp = math.exp
    total = 0.0  # summed left to right, as sum() would
    for c, e in _BER_PAIRS:
        total += c * exp(a * e)
    return min(max(_BER_SCALE * math.exp(-10.0 * s) * total, 0.0), 0.5)


def _scalar_or_array(x: np.ndarray, like: object) -> float | np.ndarray:
    return x.item() if np.ndim(like) == 0 else x


def ber_oqpsk(sinr_linear: float | np.ndarray) -> float | np.ndarray:
    """Bit error rate of IEEE 802.15.4 2.4 GHz O-QPSK with 16-ary DSSS.

    .. math::

        BER = \\frac{8}{15} \\cdot \\frac{1}{16} \\sum_{k=2}^{16} (-1)^k \\binom{16}{k}
              e^{20\\,\\mathrm{SINR}\\,(1/k - 1)}

    evaluated as ``e^{-10 SINR} sum_k (-1)^k C(16, k) e^{20 SINR (1/k - 1/2)}``: every
    exponent is <= 0, so nothing overflows and the result underflows gracefully to 0.

    Parameters
    ----------
    sinr_linear : float or array
        Signal to interference-plus-noise ratio (linear, not dB); negative values count as 0.

    Returns
    -------
    float or array
        BER in [0, 0.5], same shape as the input.
    """
    if isinstance(sinr_linear, _SCALARS):
        return _ber_scalar(float(sinr_linear))
    s = np.clip(np.asarray(sinr_linear, dtype=float), 0.0, None)
    finite = np.isfinite(s)
    s_f = np.where(finite, s, 0.0)[..., None]
    terms = _BER_TERMS * np.exp(20.0 * s_f * (1.0 / _K - 0.5))
    ber = _BER_SCALE * np.exp(-10.0 * s_f[..., 0]) * terms.sum(axis=-1)
    ber = np.where(finite, np.clip(ber, 0.0, 0.5), 0.0)
    return _scalar_or_array(ber, sinr_linear)


def packet_error_rate(sinr_db: float | np.ndarray, n_bytes: int | np.ndarray) -> float | np.ndarray:
    """Probability that a frame of ``n_bytes`` at constant SINR has a bit error.

    ``PER = 1 - (1 - BER)^(8 n_bytes)``, computed as ``-expm1(8 n log1p(-BER))``.

    Parameters
    ----------
    sinr_db : float or array
    n_bytes : int or array
        Bytes exposed to errors (broadcast with ``sinr_db``).
    """
    ber = np.asarray(ber_oqpsk(10.0 ** (np.asarray(sinr_db, dtype=float) / 10.0)))
    n_bits = 8.0 * np.asarray(n_bytes, dtype=float)
    if np.any(n_bits < 0):
        raise RadioError(f"n_bytes must be >= 0, got {n_bytes!r}")
    per = -np.expm1(n_bits * np.log1p(-ber))
    return _scalar_or_array(per, np.broadcast(np.asarray(sinr_db), np.asarray(n_bytes)))


def packet_success_probability(segments: Iterable[tuple[float, float]]) -> float:
    """Probability that a frame decodes when its SINR changes during reception.

    Parameters
    ----------
    segments : iterable of (sinr_db, n_bits)
        Piecewise-constant SINR over the frame: ``n_bits`` (may be fractional) received at
        ``sinr_db`` each (interferers starting or ending mid-frame split it into segments).

    Returns
    -------
    float
        ``prod_i (1 - BER(sinr_i))^(n_bits_i)``; 1.0 for no segments.
    """
    log_p = 0.0
    for sinr_db, n_bits in segments:
        if n_bits < 0:
            raise RadioError(f"packet_success_probability: n_bits must be >= 0, got {n_bits}")
        ber = _ber_scalar(10.0 ** (float(sinr_db) / 10.0))
        if ber > 0.0:
            log_p += float(n_bits) * math.log1p(-ber)
    return math.exp(log_p)


def rssi_register(p_dbm: float | np.ndarray, device_offset_db: float = 0.0) -> int | np.ndarray:
    """The ``RSSI_VAL`` register a CC2420 shows for an input power ``p_dbm``.

    ``round(p_dbm + device_offset_db - CC2420_RSSI_OFFSET_DB)`` (1-dB steps, halves rounded up),
    saturated to the register values of the RSSI's range -100 ... 0 dBm (-55 ... 45), which an
    8-bit two's complement register holds.

    Parameters
    ----------
    p_dbm : float or array
        True received power.
    device_offset_db : float
        This mote's reading error (``SmartObject.rssi_offset_db``).

    Returns
    -------
    int or int array
    """
    if isinstance(p_dbm, _SCALARS):
        x = float(p_dbm) + float(device_offset_db)
        if x != x:
            raise RadioError("rssi_register: power is NaN")
        return int(min(max(math.floor(x - CC2420_RSSI_OFFSET_DB + 0.5), _REG_LO), _REG_HI))
    p = np.asarray(p_dbm, dtype=float) + float(device_offset_db)
    if np.any(np.isnan(p)):
        raise RadioError("rssi_register: power is NaN")
    reg = np.floor(p - CC2420_RSSI_OFFSET_DB + 0.5)
    reg = np.clip(
        reg,
        CC2420_RSSI_MIN_DBM - CC2420_RSSI_OFFSET_DB,
        CC2420_RSSI_MAX_DBM - CC2420_RSSI_OFFSET_DB,
    )
    out = reg.astype(np.int64)
    return int(out) if out.ndim == 0 else out


def rssi_dbm_from_register(reg: int | np.ndarray) -> int | np.ndarray:
    """Power in dBm from an ``RSSI_VAL`` register value: ``reg + CC2420_RSSI_OFFSET_DB``.

    Raises
    ------
    RadioError
        If ``reg`` is not an 8-bit two's complement integer (-128 ... 127).
    """
    if isinstance(reg, (int, np.integer)) and not isinstance(reg, bool):
        if not RSSI_REGISTER_MIN <= reg <= RSSI_REGISTER_MAX:
            raise RadioError(f"RSSI register must be an integer in -128..127, got {reg!r}")
        return int(reg) + CC2420_RSSI_OFFSET_DB
    r = np.asarray(reg)
    if not np.issubdtype(r.dtype, np.integer) or np.any(
        (r < RSSI_REGISTER_MIN) | (r > RSSI_REGISTER_MAX)
    ):
        raise RadioError(f"RSSI register must be an integer in -128..127, got {reg!r}")
    out = r.astype(np.int64) + CC2420_RSSI_OFFSET_DB
    return int(out) if out.ndim == 0 else out


def measured_rssi_dbm(p_dbm: float | np.ndarray, device_offset_db: float = 0.0) -> int | np.ndarray:
    """The RSSI (dBm) a mote reports for input power ``p_dbm``.

    1-dB steps, the device's offset added, clipped to -100 ... 0 dBm: what
    ``rssi_dbm_from_register(rssi_register(p_dbm, device_offset_db))`` gives.
    """
    return rssi_dbm_from_register(rssi_register(p_dbm, device_offset_db))


def frame_detected(p_dbm: float | np.ndarray) -> bool | np.ndarray:
    """Whether the receiver synchronises to a frame arriving at ``p_dbm``.

    True from :data:`CC2420_DETECTION_THRESHOLD_DBM` (sensitivity minus
    :data:`CC2420_SYNC_MARGIN_DB` = -101 dBm) up: weaker frames never get past the SFD search
    (the 40-bit synchronisation header decodes with probability < 1.3 %), do not lock the
    receiver and are not counted as receptions. Between -101 and -95 dBm a frame is detected
    but usually fails (see :func:`packet_error_rate`).
    """
    if isinstance(p_dbm, _SCALARS):
        return bool(p_dbm >= CC2420_DETECTION_THRESHOLD_DBM)
    det = np.asarray(p_dbm, dtype=float) >= CC2420_DETECTION_THRESHOLD_DBM
    return bool(det) if det.ndim == 0 else det
