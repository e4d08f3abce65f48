"""Air-to-ground and ground channels (paper Eq. 9-12), vectorised over any array shape."""
from __future__ import annotations

import numpy as np

SPEED_OF_LIGHT = 299_792_458.0


def dbm_to_w(dbm: float) -> float:
    return 10.0 ** ((dbm - 30.0) / 10.0)


def db_to_linear(db):
    return 10.0 ** (np.asarray(db, dtype=float) / 10.0)


def abs_path_loss_db(horizontal_m, height_diff_m, carrier_hz: float, a: float, b: float,
                     zeta_los_db: float, zeta_nlos_db: float) -> np.ndarray:
    """Eq. 9 (Al-Hourani): mean path loss UAV -> ABS in dB.

    xi = (zeta_L - zeta_NL) / (1 + a exp(-b (theta - a))) + 20 lg(4 pi f_c d / c) + zeta_NL,
    theta = elevation angle in degrees, d = 3-D distance.
    """
    horizontal_m = np.asarray(horizontal_m, dtype=float)
    height_diff_m = np.abs(np.asarray(height_diff_m, dtype=float))
    theta_deg = np.degrees(np.arctan2(height_diff_m, horizontal_m))
    dist = np.hypot(horizontal_m, height_diff_m)
    excess = (zeta_los_db - zeta_nlos_db) / (1.0 + a * np.exp(-b * (theta_deg - a)))
    fspl = 20.0 * np.log10(4.0 * np.pi * carrier_hz * dist / SPEED_OF_LIGHT)
    return excess + fspl + zeta_nlos_db


def ground_gain(distance_m, g0_db: float) -> np.ndarray:
    """Eq. 11: G = G0 * d^-2 (UAV -> TBS and UAV -> UAV, 3-D distance)."""
    d = np.asarray(distance_m, dtype=float)
    return db_to_linear(g0_db) / np.maximum(d, 1.0) ** 2   # closer than 1 m: the 1 m reference


def spectral_efficiency(tx_power_w: float, gain, noise_w: float) -> np.ndarray:
    """log2(1 + P G / N), bit/s/Hz (the factor of Eq. 10 and 12 beside the bandwidth)."""
    return np.log2(1.0 + tx_power_w * np.asarray(gain, dtype=float) / noise_w)


def rate_bps(bandwidth_hz, tx_power_w: float, gain, noise_w: float) -> np.ndarray:
    """Eq. 10 / 12: R = B log2(1 + P G / N)."""
    return np.asarray(bandwidth_hz, dtype=float) * spectral_efficiency(tx_power_w, gain, noise_w)


def station_gain(horizontal_m, height_diff_m, channel, n_tbs: int) -> np.ndarray:
    """Channel gain to the stations, the one place it is computed: (..., B + 1) from horizontal
    distances (..., B + 1) and height differences (B + 1,) to the B TBSs (Eq. 11, G0 d^-2 at the
    3-D distance) and the ABS (last; Eq. 9, 10^(-xi / 10)). `channel` is the scenario's
    `Channel` (g0_db, carrier_hz, los_a, los_b, zeta_los_db, zeta_nlos_db)."""
    hor = np.asarray(horizontal_m, dtype=float)
    dz = np.asarray(height_diff_m, dtype=float)
    B = n_tbs
    gain = np.empty(hor.shape)
    gain[..., :B] = ground_gain(np.hypot(hor[..., :B], dz[..., :B]), channel.g0_db)
    gain[..., B] = db_to_linear(-abs_path_loss_db(
        hor[..., B], dz[..., B], channel.carrier_hz, channel.los_a, channel.los_b,
        channel.zeta_los_db, channel.zeta_nlos_db))
    return gain
