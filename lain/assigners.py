"""Assigners: the large timescale, every `epoch_slots` inside the env (model.md §8-9).

An assigner maps what the env shows at an epoch boundary (`EpochView`: where the UAVs are,
each node's remaining work, the tasks waiting in each area's queue) to a target area per (env,
UAV). Here: Alg. 1's estimate and the bids it gives (`estimate`, `place_values`,
`auction_values`), the auction assigners (`vcg`, `paper-greedy`, on the mechanism of
lain/auction.py), GM-SP's nearest area, MU-SO's and LB-RBO's matchings; `ASSIGNERS` names them
all and `resolve_assigner` turns a name into one. The env imports this module; nothing here
imports the env.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Union

import numpy as np

from lain.auction import paper_greedy, vcg_assignment
from lain.channel import spectral_efficiency, station_gain
from lain.config import ASSIGNERS as ASSIGNER_NAMES, Scenario
from lain.world import World

__all__ = ["Assigner", "EpochView", "ASSIGNERS", "resolve_assigner", "nearest_area", "estimate",
           "uav_task_rate", "place_values", "auction_values", "make_auction_assigner", "mu_so_assigner",
           "lb_rbo_assigner"]



@dataclass(frozen=True)
class EpochView:
    """What an assigner reads at an epoch boundary (BatchedEnv.epoch_view()): read-only."""
    scenario: Scenario
    world: World
    t: int                           # the slot
    pos: np.ndarray                  # (E, U, 2) the UAVs' positions
    work: np.ndarray                 # (E, N) each node's remaining work W, seconds
    target: np.ndarray               # (E, U) the areas assigned until now
    queued_tasks: Callable[..., tuple]   # () -> (bits, arrival_s, deadline_s, weight), each
                                         # (E, M, n): the tasks waiting in each area's queue

    @property
    def n_envs(self) -> int:
        return self.pos.shape[0]

    @property
    def n_agents(self) -> int:
        return self.pos.shape[1]

    @property
    def n_areas(self) -> int:
        return len(self.world.area_xy)


Assigner = Callable[[EpochView], np.ndarray]   # the epoch's view -> target area per (env, UAV)


def nearest_area(env: EpochView) -> np.ndarray:
    """Each UAV to the area whose centre is nearest (GM-SP's assignment)."""
    d = np.linalg.norm(env.pos[:, :, None, :] - env.world.area_xy[None, None], axis=-1)
    return d.argmin(axis=-1)


# --- Alg. 1: estimation, and the bids -----------------------------------------------------------
def estimate(fly_dist_m, speed, p_fly_w, now_s, task_bits, task_arrival_s, task_deadline_s,
             task_weight, opt_rate_bps, opt_hz, opt_kappa, opt_work_s, local_hz, local_kappa,
             local_work_s, tx_power_w, cycles_per_bit):
    """Alg. 1 for every UAV and area at once: S~ (tasks meeting their deadline) and E~ (energy).

    Shapes: E envs, U UAVs, M areas, n tasks per area, A remote candidates (TBSs, ABS).
      fly_dist_m (E, U, M): distance to fly to reach the area; speed, p_fly_w: the planned speed
        and the flight power at it (p_hov + p_mov(v)).
      task_* (E, M, n): the area's tasks; task_weight (E, M, n) counts how many identical tasks a
        row stands for (0 = padding).
      opt_rate_bps (E, M, A): rate to each remote candidate from inside the area (full bandwidth);
        opt_hz, opt_kappa (A,), opt_work_s (E, A): its CPU speed, energy coefficient, backlog.
      local_* : the UAV's own CPU; local_work_s (E, U) its backlog.
    For each task, the cheapest execution (line 12: local vs each candidate, Eq. 17 vs Eq. 24);
    it counts as a success (line 15) if, started when both the UAV and the task are there,
    it completes by its deadline: max(now + T_fly, arrival) + wait + upload + service.
    Returns S~ (E, U, M) weighted success counts and E~ (E, U, M) = E_fly + the sum of the
    chosen executions' energy over all the area's tasks (lines 17-18: line 18 sums E_{u,i} over
    every task of N_m, not only those that meet their deadline).
    """
    t_fly = fly_dist_m / speed                                            # line 2
    e_fly = p_fly_w * t_fly                                               # line 3
    cycles = task_bits * cycles_per_bit                                   # (E, M, n)
    e_local = local_kappa * local_hz ** 2 * cycles                        # line 6
    up = task_bits[..., None] / opt_rate_bps[:, :, None, :]               # (E, M, n, A)
    e_off = tx_power_w * up + opt_kappa * opt_hz ** 2 * cycles[..., None]  # lines 8-10
    best = e_off.argmin(axis=-1)
    e_best_off = np.take_along_axis(e_off, best[..., None], axis=-1)[..., 0]
    go_local = e_local <= e_best_off                                      # line 12 (ties: local)
    x_off = (np.take_along_axis(up + cycles[..., None] / opt_hz, best[..., None], axis=-1)[..., 0]
             + np.take_along_axis(np.broadcast_to(opt_work_s[:, None, None, :], up.shape),
                                  best[..., None], axis=-1)[..., 0])
    e_task = np.where(go_local, e_local, e_best_off)                      # (E, M, n)
    # Execution time from the start: local waits for the UAV's own backlog (depends on u).
    x_local = cycles / local_hz                                           # (E, M, n)
    x = np.where(go_local[:, None], local_work_s[:, :, None, None] + x_local[:, None],
                 x_off[:, None])                                          # (E, U, M, n)
    begin = np.maximum(now_s + t_fly[..., None], task_arrival_s[:, None])
    ok = (begin + x <= task_deadline_s[:, None]) & (task_weight[:, None] > 0)   # line 13
    w = np.where(ok, task_weight[:, None], 0.0)
    s_est = w.sum(axis=-1)                                                # line 15-17
    e_est = e_fly + (task_weight * e_task).sum(axis=-1)[:, None]          # line 18
    return s_est, e_est


def uav_task_rate(scenario: Scenario) -> float:
    """Tasks per second one UAV serving an area can complete (model.md §8): what it can
    dispatch (k_pull per slot) or what it can get computed, its own CPU plus an equal share of
    the stations' CPUs, in tasks of the mean size, whichever is less."""
    sc = scenario
    stations_hz = sc.n_tbs * sc.cpu.tbs_hz + sc.cpu.abs_hz
    cycles = sc.task.size_mean_mbit * 1e6 * sc.task.cycles_per_bit
    return min(sc.k_pull / sc.slot_s, (sc.cpu.uav_hz + stations_hz / sc.n_uavs) / cycles)


def place_values(s_est, e_est, rate, e_fly, stay_s, n_places, gamma1, gamma2, beta):
    """Bids b = beta (gamma2 S~ - gamma1 E~) for every place k of every area (model.md §8).

    The (k+1)-th UAV in an area adds the tasks the first k could not complete: each UAV
    completes at most `cap = stay_s * rate` tasks while it serves the area within the horizon
    (`rate`: tasks per second, `uav_task_rate`), so place k is credited with
    clip(S~ - k cap, 0, cap) tasks and their share of the energy. So the first UAV of an area
    is worth nearly all its tasks and an area left empty loses them all.
    Returns (E, U, M, n_places), non-increasing in k.
    """
    cap = (np.asarray(stay_s) * rate)[..., None]
    k = np.arange(n_places)
    s_k = np.clip(s_est[..., None] - k * cap, 0.0, cap)
    share = np.where(s_est[..., None] > 0, s_k / np.maximum(s_est[..., None], 1e-12), 0.0)
    e_k = e_fly[..., None] + share * (e_est - e_fly)[..., None]
    values = beta * (gamma2 * s_k - gamma1 * e_k)
    return np.minimum.accumulate(values, axis=-1)         # guard against rounding: non-increasing


def auction_values(env: EpochView) -> np.ndarray:
    """Per env, the (U, M, places) bid values of Alg. 1 + model.md §8 at the env's current state."""
    sc, w = env.scenario, env.world
    asg, ch, f = sc.assignment, sc.channel, sc.flight
    E, U, M = env.n_envs, env.n_agents, env.n_areas
    tau, now = sc.slot_s, env.t * sc.slot_s
    speed = w.speed
    p_fly = w.p_hov_w + speed / f.v_max * (f.p_max_w - f.p_stop_w)
    # Distance to the nearest point of each area's disc.
    d_centre = np.linalg.norm(env.pos[:, :, None] - w.area_xy[None, None], axis=-1)
    fly = np.maximum(d_centre - w.area_r, 0.0)
    # The horizon: `horizon_epochs` epochs from this auction's (a UAV usually keeps its area at
    # the next auction, and a far area's flight can outlast one epoch), cut at the episode end.
    horizon_end = min(sc.slots, (env.t // sc.epoch_slots + asg.horizon_epochs)
                      * sc.epoch_slots) * tau
    stay = np.maximum(horizon_end - (now + fly / speed), 0.0)
    # The area's tasks: what waits in its queue now, plus the arrivals expected within the
    # horizon (one row per slot, lambda_m tasks of the mean size and mean relative deadline).
    q_bits, q_arr, q_dl, q_w = env.queued_tasks()
    n_future = max(0, int(round(horizon_end / tau)) - env.t - 1)
    t_ = sc.task
    mean_bits = t_.size_mean_mbit * 1e6
    mean_rel = 0.5 * (t_.deadline_slots_min + t_.deadline_slots_max) * tau
    lam = np.array([a.arrival_rate for a in sc.areas])
    f_arr = now + tau * (1 + np.arange(n_future))
    fut = lambda v: np.broadcast_to(v, (E, M, n_future))
    bits = np.concatenate([q_bits, fut(mean_bits)], axis=2)
    arr = np.concatenate([q_arr, fut(f_arr)], axis=2)
    dl = np.concatenate([q_dl, fut(f_arr + mean_rel)], axis=2)
    wt = np.concatenate([q_w, fut(lam[:, None])], axis=2)
    st = w.station_xyz
    B = sc.n_tbs
    hor = np.linalg.norm(w.area_xy[:, None] - st[None, :, :2], axis=-1)      # (M, B + 1)
    gain = station_gain(hor, st[:, 2] - sc.uav_altitude_m, ch, B)            # from the centres
    rate = ch.bandwidth_hz * spectral_efficiency(ch.tx_power_w, gain, w.noise_w)
    s_est, e_est = estimate(
        fly, speed, p_fly, now, bits, arr, dl, wt, np.broadcast_to(rate, (E, M, B + 1)),
        w.node_hz[U:], w.node_kappa[U:], env.work[:, U:], w.node_hz[0], w.node_kappa[0],
        env.work[:, :U], ch.tx_power_w, t_.cycles_per_bit)
    places = asg.capacity or U
    return place_values(s_est, e_est, uav_task_rate(sc), p_fly * fly / speed, stay, places,
                        asg.gamma1, asg.gamma2, asg.beta)


def make_auction_assigner(name: str, scenario):
    """The env's assigner for `vcg` (exact welfare maximum) or `paper-greedy` (Alg. 2)."""
    places = scenario.assignment.capacity or scenario.n_uavs

    def assign(env: EpochView) -> np.ndarray:
        values = auction_values(env)
        out = np.empty((env.n_envs, env.n_agents), np.int64)
        for e in range(env.n_envs):
            if name == "vcg":
                a = vcg_assignment(values[e], places)
            else:
                a = paper_greedy(values[e]).assignment
            # An unassigned UAV (every value negative) stays with its current area.
            out[e] = np.where(a >= 0, a, env.target[e])
        return out

    assign.__name__ = f"{name}_assigner"
    return assign


# --- MU-SO and LB-RBO's matchings (their offloaders are in lain/baselines.py) ------------
def _match(env: EpochView, values: np.ndarray, places: int) -> np.ndarray:
    """Welfare-maximising matching per env; a UAV left unassigned keeps its current area."""
    out = np.stack([vcg_assignment(values[e], places) for e in range(env.n_envs)])
    return np.where(out >= 0, out, env.target)


def mu_so_assigner(env: EpochView) -> np.ndarray:
    """Max-utility matching: score = w_p proximity + w_u urgency, areas shared evenly.

    proximity = 1 - distance / region diagonal; urgency of an area = sum over its waiting tasks
    of tau / time-to-deadline (tasks due sooner weigh more), scaled by the largest area's.
    The matching maximises the total score with ceil(U / M) places per area (Hungarian).
    """
    sc, w = env.scenario, env.world
    a = sc.assignment
    d = np.linalg.norm(env.pos[:, :, None] - w.area_xy[None, None], axis=-1)
    proximity = 1.0 - d / (np.sqrt(2) * sc.region_m)
    _, _, dl, weight = env.queued_tasks()
    slack = np.maximum(dl - env.t * sc.slot_s, sc.slot_s)
    pressure = (weight * sc.slot_s / slack).sum(axis=2)                     # (E, M)
    urgency = pressure / np.maximum(pressure.max(axis=1, keepdims=True), 1e-12)
    score = a.mu_so_w_proximity * proximity + a.mu_so_w_urgency * urgency[:, None, :]
    return _match(env, score, places=-(-env.n_agents // env.n_areas))


def lb_rbo_assigner(env: EpochView) -> np.ndarray:
    """Spread UAVs by area load: the (k+1)-th UAV of an area is worth load / (k + 1) tasks
    (load = arrival rate x epoch + waiting tasks), less the arrivals it misses while flying
    there; the assignment maximising the total is solved exactly (Hungarian)."""
    sc, w = env.scenario, env.world
    lam = np.array([a.arrival_rate for a in sc.areas])
    load = lam[None] * sc.epoch_slots + env.queued_tasks()[3].sum(axis=2)   # (E, M)
    d = np.linalg.norm(env.pos[:, :, None] - w.area_xy[None, None], axis=-1)
    missed = lam * np.maximum(d - w.area_r, 0.0) / (w.speed * sc.slot_s)   # (E, U, M)
    k = np.arange(env.n_agents)
    value = load[:, None, :, None] / (k + 1.0) - missed[..., None]          # (E, U, M, U)
    return _match(env, value, places=env.n_agents)


# --- the names ----------------------------------------------------------------------------------
# name -> factory(scenario) -> assigner; the names are lain.config.ASSIGNERS (what params allow).
ASSIGNERS: dict[str, Callable[[Scenario], Assigner]] = {
    "vcg": lambda sc: make_auction_assigner("vcg", sc),
    "paper-greedy": lambda sc: make_auction_assigner("paper-greedy", sc),
    "nearest": lambda sc: nearest_area,
    "gm-sp": lambda sc: nearest_area,
    "mu-so": lambda sc: mu_so_assigner,
    "lb-rbo": lambda sc: lb_rbo_assigner,
}
assert set(ASSIGNERS) == set(ASSIGNER_NAMES), "lain.config.ASSIGNERS and ASSIGNERS disagree"


def resolve_assigner(name_or_fn: Union[str, Assigner, None], scenario: Scenario) -> Assigner:
    """A callable as it is; a name from ASSIGNERS; None: the scenario's own `assigner`."""
    if callable(name_or_fn):
        return name_or_fn
    name = scenario.assigner if name_or_fn is None else name_or_fn
    if name not in ASSIGNERS:
        raise ValueError(f"assigner: unknown {name!r}; allowed: {', '.join(ASSIGNERS)}, or a "
                         "callable env -> (n_envs, n_uavs) areas")
    return ASSIGNERS[name](scenario)
