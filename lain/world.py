"""Geometry, compute nodes and task draws of one scenario (model.md §1-2).

Node numbering, used everywhere: 0..U-1 the UAV CPUs, U..U+B-1 the TBSs, U+B the ABS.
Action numbering of UAV u: 0 = local, 1..U-1 = the other UAVs in index order (u skipped),
U..U+B-1 = the TBSs, U+B = the ABS. `World.dest_node[u, a]` maps one to the other.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lain.channel import dbm_to_w
from lain.config import Scenario


@dataclass(frozen=True)
class World:
    scenario: Scenario
    area_xy: np.ndarray      # (M, 2)
    area_r: np.ndarray       # (M,)
    station_xyz: np.ndarray  # (B + 1, 3): TBSs then the ABS
    node_hz: np.ndarray      # (N,) CPU speed of every node
    node_kappa: np.ndarray   # (N,)
    dest_node: np.ndarray    # (U, n_dest) node index of action a for UAV u
    noise_w: float
    p_hov_w: float
    speed: float             # planned cruise speed (energy-optimal, model.md §8)

    @classmethod
    def from_scenario(cls, sc: Scenario) -> "World":
        U, B = sc.n_uavs, sc.n_tbs
        area_xy = np.array([[a.x, a.y] for a in sc.areas], dtype=float)
        area_r = np.array([a.radius for a in sc.areas], dtype=float)
        stations = [[b.x, b.y, b.height] for b in sc.tbs] + [[sc.abs.x, sc.abs.y, sc.abs.altitude]]
        c = sc.cpu
        node_hz = np.array([c.uav_hz] * U + [c.tbs_hz] * B + [c.abs_hz], dtype=float)
        node_kappa = np.array([c.kappa_uav] * U + [c.kappa_tbs] * B + [c.kappa_abs], dtype=float)
        a = np.arange(sc.n_dest)
        u = np.arange(U)[:, None]
        other = np.where(a - 1 < u, a - 1, a)           # skip u itself among the other UAVs
        dest_node = np.where(a == 0, u, np.where(a < U, other, a))
        from lain.energy import airframe_hover_power_w, energy_optimal_speed
        f = sc.flight
        p_hov = airframe_hover_power_w(f)
        return cls(sc, area_xy, area_r, np.array(stations, dtype=float), node_hz, node_kappa,
                   dest_node.astype(np.int64), dbm_to_w(sc.channel.noise_dbm), p_hov,
                   float(energy_optimal_speed(p_hov, f.p_max_w, f.p_stop_w, f.v_max)))


@dataclass
class TaskDraw:
    """All tasks of a batch of episodes, per (env, area) in arrival order, padded to C."""
    arrival_slot: np.ndarray  # (E, M, C) int; padding = slots (never arrives)
    size_bits: np.ndarray     # (E, M, C)
    deadline_s: np.ndarray    # (E, M, C); padding = -inf (never valid)
    n_tasks: np.ndarray       # (E, M)
    first_idx: np.ndarray     # (E, M, T + 1): index of the first task arriving at slot s
    start_xy: np.ndarray      # (E, U, 2) UAV start positions


def episode_rng(seed: int, env_index: int, episode: int) -> np.random.Generator:
    """One stream per (seed, env, episode): an episode does not depend on the batch size."""
    return np.random.default_rng([seed, env_index, episode])


def _arrival_rates(sc: Scenario, lam: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(M, T) Poisson rate of each area at each slot. Plain Poisson (burst_ratio 1): lambda_m
    throughout, and no draw is made. Bursty: a two-state Markov chain per area (busy lambda r,
    calm lambda (2 - r), so the mean stays lambda), started in either state with probability
    1/2 (its stationary law) and switching with probability burst_switch every slot."""
    T, t = sc.slots, sc.task
    if t.burst_ratio == 1.0:
        return np.broadcast_to(lam[:, None], (lam.size, T))
    flips = rng.random((lam.size, T)) < t.burst_switch
    flips[:, 0] = rng.random(lam.size) < 0.5                 # the initial state
    busy = np.cumsum(flips, axis=1) % 2 == 1
    return lam[:, None] * np.where(busy, t.burst_ratio, 2.0 - t.burst_ratio)


def draw_tasks(sc: Scenario, seed: int, env_indices: np.ndarray, episode: int) -> TaskDraw:
    T, M, U, tau = sc.slots, sc.n_areas, sc.n_uavs, sc.slot_s
    lam = np.array([a.arrival_rate for a in sc.areas])
    backlog = np.array([a.backlog for a in sc.areas])
    t = sc.task
    mean = t.size_mean_mbit * 1e6
    lo, hi = mean * (1 - t.size_rel_halfwidth), mean * (1 + t.size_rel_halfwidth)
    per_env = []
    for e in env_indices:
        rng = episode_rng(seed, int(e), episode)
        start = rng.uniform(0.0, sc.region_m, size=(U, 2))
        counts = rng.poisson(_arrival_rates(sc, lam, rng), size=(M, T))
        counts[:, 0] += backlog                      # the backlog N_m is there at t = 0
        n = counts.sum(axis=1)
        sizes = rng.uniform(lo, hi, size=int(n.sum()))
        rel = rng.integers(t.deadline_slots_min, t.deadline_slots_max + 1, size=int(n.sum()))
        per_env.append((start, counts, n, sizes, rel))
    E = len(per_env)
    C = max(1, max(int(p[2].max()) for p in per_env))
    arrival = np.full((E, M, C), T, dtype=np.int64)
    size = np.zeros((E, M, C))
    deadline = np.full((E, M, C), -np.inf)
    first_idx = np.zeros((E, M, T + 1), dtype=np.int64)
    start_xy = np.stack([p[0] for p in per_env])
    n_tasks = np.stack([p[2] for p in per_env])
    for i, (_, counts, n, sizes, rel) in enumerate(per_env):
        off = 0
        for m in range(M):
            k = int(n[m])
            slots = np.repeat(np.arange(T), counts[m])
            arrival[i, m, :k] = slots
            size[i, m, :k] = sizes[off:off + k]
            deadline[i, m, :k] = (slots + rel[off:off + k]) * tau
            first_idx[i, m, 1:] = np.cumsum(counts[m])
            off += k
    return TaskDraw(arrival, size, deadline, n_tasks, first_idx, start_xy)
