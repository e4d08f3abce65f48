"""Every formula against a value computed by hand (numbers written out, not recomputed)."""
import math

import numpy as np
import pytest

from lain import channel, energy


def test_hover_power_from_table2_airframe(params):
    # sqrt((2 * 9.81)^3 / (2 pi * 0.2 * 4 * 1.225)) = sqrt(7552.8 / 6.1575) = 35.02 W
    assert energy.airframe_hover_power_w(params.scenario.flight) == pytest.approx(35.0, abs=0.05)
    assert energy.hover_power_w(2.0, 9.81, 0.2, 4, 1.225) == pytest.approx(35.0224, abs=1e-3)


def test_eq9_abs_path_loss_at_known_elevation():
    # horizontal 300 m, height difference 270 m: theta = 41.987 deg, d = 403.609 m
    # excess = -19 / (1 + 9.61 exp(-0.16 (41.987 - 9.61))) = -18.0254 dB
    # FSPL = 20 lg(4 pi 2.4e9 403.609 / c) = 92.1712 dB; + zeta_NL 20 dB -> 94.1458 dB
    xi = channel.abs_path_loss_db(300.0, 270.0, 2.4e9, 9.61, 0.16, 1.0, 20.0)
    assert float(xi) == pytest.approx(94.1458, abs=1e-3)
    # Straight overhead: theta = 90 deg, excess -> zeta_L - zeta_NL = -19 (nearly)
    assert float(channel.abs_path_loss_db(0.0, 100.0, 2.4e9, 9.61, 0.16, 1.0, 20.0)) == \
        pytest.approx(-19 / (1 + 9.61 * math.exp(-0.16 * 80.39)) + 20 * math.log10(
            4 * math.pi * 2.4e9 * 100 / 299_792_458) + 20, abs=1e-9)


def test_eq11_12_ground_rate():
    # d = 100 m, G0 = -50 dB: G = 1e-5 / 1e4 = 1e-9; P = 0.5 W; N = -114 dBm = 3.981e-15 W
    # SNR = 125594; log2(1 + SNR) = 16.9384; R = 10 MHz * 16.9384 = 169.384 Mbit/s
    g = channel.ground_gain(100.0, -50.0)
    assert float(g) == pytest.approx(1e-9)
    n = channel.dbm_to_w(-114.0)
    assert n == pytest.approx(3.98107e-15, rel=1e-5)
    assert float(channel.rate_bps(1e7, 0.5, g, n)) == pytest.approx(169.384e6, rel=1e-5)


def test_eq10_abs_rate_uses_linear_gain():
    xi = channel.abs_path_loss_db(300.0, 270.0, 2.4e9, 9.61, 0.16, 1.0, 20.0)
    g = 10 ** (-94.1458 / 10)                       # 3.849e-10
    r = channel.rate_bps(1e7, 0.5, channel.db_to_linear(-xi), channel.dbm_to_w(-114.0))
    assert float(r) == pytest.approx(1e7 * math.log2(1 + 0.5 * g / 3.98107e-15), rel=1e-4)


def test_eq17_local_compute_energy():
    # kappa f^2 d c = 1e-28 * (2e9)^2 * 1e6 * 300 = 0.12 J
    assert float(energy.compute_energy_j(1e-28, 2e9, 1e6, 300)) == pytest.approx(0.12)


def test_eq24_offload_energy():
    # P d / R + kappa f^2 d c = 0.5 * 1e6 / 1e8 + 1e-28 * 9e18 * 1e6 * 300 = 0.005 + 0.27
    assert float(energy.offload_energy_j(0.5, 1e6, 1e8, 1e-28, 3e9, 300)) == pytest.approx(0.275)


def test_eq5_6_flight_energy_with_hovering():
    # p_mov(10) = 10 / 15 * (60 - 10) = 33.33 W
    assert float(energy.move_power_w(10.0, 15.0, 60.0, 10.0)) == pytest.approx(33.3333, abs=1e-3)
    # moving 0.5 s of a 1 s slot at 10 m/s: 1 * 35 + 0.5 * 33.33 = 51.667 J
    assert float(energy.flight_energy_j(0.5, 10.0, 1.0, 35.0, 15.0, 60.0, 10.0)) == \
        pytest.approx(51.6667, abs=1e-3)
    # hovering the whole slot: Eq. 6 would be 0/0; the hover power is still drawn
    assert float(energy.flight_energy_j(0.0, 0.0, 1.0, 35.0, 15.0, 60.0, 10.0)) == 35.0
    assert np.all(energy.flight_energy_j(np.zeros(3), 15.0, 1.0, 35.0, 15.0, 60.0, 10.0) >= 0)
