"""Flight and computing energy (paper Eq. 4-6, 17, 24)."""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike


def hover_power_w(mass_kg: float, gravity: float, propeller_radius_m: float, n_propellers: int,
                  air_density: float) -> float:
    """Eq. 4: p_hov = sqrt((M g)^3 / (2 pi rho p theta))."""
    return math.sqrt((mass_kg * gravity) ** 3
                     / (2.0 * math.pi * propeller_radius_m * n_propellers * air_density))


def airframe_hover_power_w(flight) -> float:
    """Eq. 4 on a scenario's airframe (config.Flight): 35.0 W with Table II's values."""
    f = flight
    return hover_power_w(f.mass_kg, f.gravity, f.propeller_radius_m, f.n_propellers,
                         f.air_density)


def move_power_w(speed, v_max: float, p_max_w: float, p_stop_w: float):
    """Eq. 5: p_mov(v) = v / v_max (p_max - p_stop)."""
    return np.asarray(speed, dtype=float) / v_max * (p_max_w - p_stop_w)


def flight_energy_j(move_time_s, speed, slot_s: float, p_hov_w: float, v_max: float,
                    p_max_w: float, p_stop_w: float):
    """Eq. 6 with hovering: moving time (p_hov + p_mov(v)) + hovering time p_hov.

    Eq. 6 alone is 0/0 for a hovering UAV; a hovering rotorcraft still draws p_hov (model.md §5).
    """
    move_time_s = np.asarray(move_time_s, dtype=float)
    return slot_s * p_hov_w + move_time_s * move_power_w(speed, v_max, p_max_w, p_stop_w)


def compute_energy_j(kappa: float | np.ndarray, cpu_hz, bits, cycles_per_bit):
    """Eq. 17 (and the remote part of Eq. 24): kappa f^2 d c."""
    return np.asarray(kappa) * np.asarray(cpu_hz, dtype=float) ** 2 * bits * cycles_per_bit


def offload_energy_j(tx_power_w: float, bits, rate_bps, kappa, cpu_hz, cycles_per_bit):
    """Eq. 24: P d / R + kappa_alpha f_alpha^2 d c (counted in the sending UAV's E_proc)."""
    return tx_power_w * bits / rate_bps + compute_energy_j(kappa, cpu_hz, bits, cycles_per_bit)


# --- the cruise speed (large timescale: trajectories) ---
def flight_energy_per_metre(
    v: ArrayLike, p_hov: float, p_max: float, p_stop: float, v_max: float
) -> np.ndarray | float:
    """Energy per metre e(v) = P(v) / v at speed v in (0, v_max], with the linear power model
    P(v) = p_hov + v / v_max * (p_max - p_stop)."""
    v = np.asarray(v, dtype=float)
    if np.any(v <= 0) or np.any(v > v_max):
        raise ValueError(f"speed must be in (0, v_max={v_max}]; got {v}")
    e = (p_hov + v / v_max * (p_max - p_stop)) / v
    return float(e) if e.ndim == 0 else e


def energy_optimal_speed(p_hov: float, p_max: float, p_stop: float, v_max: float) -> float:
    """Speed in (0, v_max] minimising energy per metre e(v) = P(v) / v.

    In general an interior minimiser satisfies e'(v) = 0, i.e. P'(v) = P(v) / v (the tangent
    from the origin to the power curve, as for the usual rotary-wing model with a convex,
    cubic-ish P), else the optimum is at the boundary v_max. The paper's power model is
    linear, P(v) = p_hov + c v with c = (p_max - p_stop) / v_max, so e(v) = p_hov / v + c:
    the speed-proportional part costs the same c per metre at every speed, and the hovering
    part p_hov / v only shrinks with speed. For p_hov > 0, e is strictly decreasing and the
    answer is v_max; for p_hov = 0 every speed ties and we return v_max too. For p_hov < 0
    (non-physical) the infimum is at v -> 0 and is not attained, so this raises ValueError.
    """
    if v_max <= 0:
        raise ValueError(f"v_max must be positive; got {v_max}")
    if p_hov < 0:
        raise ValueError(f"p_hov must be non-negative (else no minimiser exists); got {p_hov}")
    return float(v_max)
