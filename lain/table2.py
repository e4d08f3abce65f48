"""Table II of the paper beside the values this run uses, generated from params (never typed
by hand)."""
from __future__ import annotations

import numpy as np
import pandas as pd

from lain.config import Params, learner_params
from lain.energy import airframe_hover_power_w


def table2(params: Params) -> pd.DataFrame:
    """Table II of the paper beside the values this run uses (from params.yaml)."""
    # D-HAPPO's own settings (training.by_method): Table II lists the proposed method's
    sc, tr = params.scenario, learner_params(params, "dhappo").training
    t = sc.task
    d_range = (t.size_mean_mbit * (1 - t.size_rel_halfwidth),
               t.size_mean_mbit * (1 + t.size_rel_halfwidth))
    # (parameter, paper value(s), this run's value(s), unit, note)
    rows = [
        ("f_c", (2.4,), (sc.channel.carrier_hz / 1e9,), "GHz", ""),
        ("N_G", (-114,), (sc.channel.noise_dbm,), "dBm", ""),
        ("B", (10,), (sc.channel.bandwidth_hz / 1e6,), "MHz", "per receiving node"),
        ("H", (30,), (sc.uav_altitude_m,), "m", ""),
        ("v_max", (15,), (sc.flight.v_max,), "m/s", ""),
        ("P_fly", (35,), (airframe_hover_power_w(sc.flight),), "W", "hover power from Eq. 4"),
        ("p_stop", (10,), (sc.flight.p_stop_w,), "W", ""),
        ("p_max", (60,), (sc.flight.p_max_w,), "W", ""),
        ("d", (0.5, 1.0), d_range, "Mbit", "uniform"),
        ("c", (300,), (t.cycles_per_bit,), "cycles/bit", ""),
        ("f_u, f_b, f_h", (2, 3, 4), (sc.cpu.uav_hz / 1e9, sc.cpu.tbs_hz / 1e9,
                                      sc.cpu.abs_hz / 1e9), "GHz", ""),
        ("kappa_u", (1e-28,), (sc.cpu.kappa_uav,), "", ""),
        ("Learning rate", (1e-4,), (tr.actor_lr,), "",
         "actor; chosen on the validation episodes (model.md §10)"),
        ("Batch size", (128,), (tr.minibatch_size,), "", "PPO minibatch"),
    ]
    fmt = lambda v: ", ".join(f"{x:.4g}" for x in v)
    return pd.DataFrame({
        "parameter": [r[0] for r in rows],
        "paper (Table II)": [fmt(r[1]) for r in rows],
        "this run": [fmt(r[2]) for r in rows],
        "unit": [r[3] for r in rows],
        "same": [bool(np.allclose(r[1], r[2], rtol=1e-3)) for r in rows],
        "note": [r[4] for r in rows],
    })
