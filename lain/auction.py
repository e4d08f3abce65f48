"""Auctions that assign UAVs to service areas.

Mechanism section: the exact VCG auction (welfare-maximising assignment of UAVs to
(area, place) slots plus Clarke-pivot payments), the paper's greedy Alg. 2 taken
literally (for comparison: it is neither optimal nor truthful, see
``GREEDY_COUNTEREXAMPLE``), and the energy-optimal cruise speed of the flight model.

Conventions: ``values[u, m, k]`` is UAV u's value for being the (k+1)-th UAV in area m
(non-increasing in k); a 2-D ``values[u, m]`` means the same value for every place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import linear_sum_assignment

# --- mechanism ---


@dataclass(frozen=True)
class AuctionResult:
    """Outcome of an auction over U UAVs.

    assignment: int (U,), area index per UAV, -1 = unassigned.
    prices:     float (U,), payment per UAV, 0 for unassigned.
    welfare:    sum of the assigned UAVs' (reported) values.
    values_won: float (U,), each UAV's reported value in the place it got, 0 if unassigned.
    places:     int (U,), the place k in its area (it is valued at ``values[u, m, k]``),
                -1 if unassigned. Needed to evaluate true utilities with place-dependent values.
    """

    assignment: np.ndarray
    prices: np.ndarray
    welfare: float
    values_won: np.ndarray
    places: np.ndarray


@dataclass(frozen=True)
class _Slots:
    """A validated instance flattened to one column per (area, place) slot."""

    gains: np.ndarray  # (U, P): value of UAV u in slot j
    area: np.ndarray  # (P,): area of slot j
    start: np.ndarray  # (M,): first slot of each area; slot of (m, k) is start[m] + k


def _slots(values: ArrayLike, capacity: ArrayLike) -> _Slots:
    v = np.asarray(values, dtype=float)
    if v.ndim not in (2, 3):
        raise ValueError(f"values must be 2-D (U, M) or 3-D (U, M, K); got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values must be finite")
    n_uav, n_area = v.shape[:2]

    cap = np.asarray(capacity)
    if cap.ndim == 0:
        cap = np.full(n_area, cap)
    if cap.shape != (n_area,):
        raise ValueError(
            f"capacity must be an int or have shape ({n_area},) (one per area); got shape {cap.shape}"
        )
    if cap.dtype == bool or not np.all(np.mod(cap, 1) == 0):
        raise ValueError(f"capacity must hold integers; got {cap!r}")
    cap = cap.astype(np.int64)
    if np.any(cap < 0):
        raise ValueError(f"capacity must be non-negative; got {cap.tolist()}")

    k_max = int(cap.max()) if n_area else 0
    if v.ndim == 2:
        v = np.broadcast_to(v[:, :, None], (n_uav, n_area, k_max))
    elif v.shape[2] < k_max:
        raise ValueError(
            f"values has {v.shape[2]} places per area but capacity needs {k_max} (shape {v.shape})"
        )
    # Place-filling-in-order is only optimal if later places are worth no more than earlier ones.
    used = np.arange(1, k_max)[None, :] < cap[:, None]  # (M, k_max - 1): pair (k-1, k) both in use
    if np.any((np.diff(v[:, :, :k_max], axis=2) > 0) & used):
        raise ValueError("values[u, m, k] must be non-increasing in k over the places in use")

    start = np.cumsum(cap) - cap
    area = np.repeat(np.arange(n_area), cap)
    place = np.arange(area.size) - start[area]
    return _Slots(gains=v[:, area, place], area=area, start=start)


def _solve(s: _Slots) -> np.ndarray:
    """Welfare-maximising slot per UAV (-1 = unassigned), places in each area filled in order.

    One rectangular assignment problem over the P slot columns plus U zero-valued "stay
    unassigned" columns, so a UAV is left out when every slot it could get is worth < 0.
    Ties are broken deterministically: scipy's solver is deterministic for a given matrix,
    and the slots of an area are then renumbered 0, 1, ... in the solver's order.
    """
    n_uav, n_slot = s.gains.shape
    gain = np.hstack([s.gains, np.zeros((n_uav, n_uav))])
    _, col = linear_sum_assignment(gain, maximize=True)
    slot = np.where(col < n_slot, col, -1)

    # With ties the solver may skip a place (use k=1 with k=0 empty); since values are
    # non-increasing in k, moving UAVs down to the lowest free places cannot lose welfare.
    won = np.flatnonzero(slot >= 0)
    won = won[np.argsort(slot[won], kind="stable")]  # sorted by (area, place)
    area = s.area[slot[won]]
    rank = np.arange(won.size) - np.searchsorted(area, area, side="left")
    slot[won] = s.start[area] + rank
    return slot


def _areas(s: _Slots, slot: np.ndarray) -> np.ndarray:
    assignment = np.full(slot.size, -1)
    won = slot >= 0
    assignment[won] = s.area[slot[won]]
    return assignment


def _clarke_prices(gains: np.ndarray, slot: np.ndarray) -> np.ndarray:
    """Clarke-pivot payments W(N \\ {i}) - (W(N) - v_i) for an optimal slot assignment.

    Instead of re-solving U assignment problems (too slow for U = 200), use the classic
    result for the assignment game (Leonard 1983, JPE 91(3); Shapley & Shubik 1971): the
    VCG payment of a winner equals the *minimum* Walrasian price of the slot it wins, and a
    loser pays 0. Minimum Walrasian prices are the least p >= 0 with
        p_j >= p_a + v_ij - v_ia   for each winner i holding slot a (i must not envy slot j),
        p_j >= v_kj                for each loser k (k must not want slot j),
    i.e. longest-path distances in a graph with no positive cycles (the assignment is
    optimal), which Bellman-Ford finds in at most (#winners + 1) vectorised rounds.
    The tests cross-check this against brute force and against explicit re-solving.
    """
    n_uav, n_slot = gains.shape
    prices = np.zeros(n_uav)
    winners = np.flatnonzero(slot >= 0)
    if winners.size == 0:
        return prices
    held = slot[winners]

    p = np.zeros(n_slot)
    losers = slot < 0
    if losers.any():
        p = np.maximum(p, gains[losers].max(axis=0))
    envy = gains[winners] - gains[winners, held][:, None]  # (A, P): i's gain from moving to j
    for _ in range(winners.size + 1):
        new = np.maximum(p, (p[held][:, None] + envy).max(axis=0))
        if np.array_equal(new, p):
            break
        p = new
    prices[winners] = p[held]
    return prices


def vcg_assignment(values: ArrayLike, capacity: ArrayLike) -> np.ndarray:
    """Welfare-maximising area per UAV (-1 = unassigned), without computing prices.

    ``values``: (U, M) or (U, M, K), ``values[u, m, k]`` = u's value as the (k+1)-th UAV in
    area m, non-increasing in k. ``capacity``: int or int array (M,) of places per area.
    Exact: one ``linear_sum_assignment`` on a U x (sum(capacity) + U) matrix.
    """
    s = _slots(values, capacity)
    return _areas(s, _solve(s))


def vcg(values: ArrayLike, capacity: ArrayLike) -> AuctionResult:
    """Exact VCG auction: welfare-maximising assignment and Clarke-pivot payments.

    Same inputs as :func:`vcg_assignment` (and the same assignment). The price of UAV i is
    p_i = W(N \\ {i}) - (W(N) - v_i), W(S) being the optimal welfare with only the UAVs in S
    and v_i i's value in the chosen outcome; so 0 <= p_i <= v_i for winners, losers pay 0,
    and reporting true values is a dominant strategy (for any welfare-maximising tie-break).
    """
    s = _slots(values, capacity)
    slot = _solve(s)
    won = slot >= 0
    n_uav = slot.size
    values_won = np.zeros(n_uav)
    values_won[won] = s.gains[np.flatnonzero(won), slot[won]]
    assignment = _areas(s, slot)
    places = np.full(n_uav, -1)
    places[won] = slot[won] - s.start[assignment[won]]
    return AuctionResult(
        assignment=assignment,
        prices=_clarke_prices(s.gains, slot),
        welfare=float(values_won.sum()),
        values_won=values_won,
        places=places,
    )


def paper_greedy(values: ArrayLike) -> AuctionResult:
    """The paper's Alg. 2 as written (for comparison; not VCG).

    Each UAV independently takes its own argmax area over ``values[u, :]`` (ties to the lowest
    area index), with no capacity and even when every value is negative; 3-D values are read
    at place 0, i.e. every UAV is valued as if it were alone in its area (``places`` is 0).
    System utility U_N = sum of the UAVs' values at their chosen areas (``welfare``), and the
    price is Eq. 34 taken literally: p_u = U_N - U_{N \\ {u}}, with U_{N \\ {u}} the same sum
    without u. Since no UAV's choice depends on the others, this is exactly u's own value:
    a pay-as-bid rule, so shading bids pays off; and ignoring crowding makes the allocation
    suboptimal. Both failures are exhibited by ``GREEDY_COUNTEREXAMPLE``.
    """
    v = np.asarray(values, dtype=float)
    if v.ndim == 3:
        v = v[:, :, 0]
    if v.ndim != 2 or v.shape[1] == 0:
        raise ValueError(f"values must be (U, M) or (U, M, K) with M >= 1; got shape {v.shape}")
    assignment = np.argmax(v, axis=1)  # first maximum = lowest area index
    values_won = v[np.arange(v.shape[0]), assignment]
    total = values_won.sum()
    without = values_won.sum() - values_won  # U_{N \ {u}}: the others keep their choices
    return AuctionResult(
        assignment=assignment,
        prices=total - without,
        welfare=float(total),
        values_won=values_won,
        places=np.zeros(v.shape[0], dtype=int),
    )


# Three identical UAVs, two areas with three places each; the k-th UAV in an area adds
# little (area 0: 10, 4, 1; area 1: 8, 3, 1). The optimum spreads them: two in area 0 and
# one in area 1, welfare 10 + 4 + 8 = 22 (what vcg finds). paper_greedy reads only the
# first-place values, so all three crowd into area 0 (10 > 8): real welfare 10 + 4 + 1 = 15,
# while its own U_N claims 3 * 10 = 30. It is not truthful either: the price equals the bid,
# so UAV 0 reporting half its values still gets area 0 but pays 5 instead of 10.
GREEDY_COUNTEREXAMPLE: dict = {
    "values": np.array([[[10.0, 4.0, 1.0], [8.0, 3.0, 1.0]]] * 3),
    "capacity": 3,
    "optimal_welfare": 22.0,
    "greedy_welfare": 15.0,
}
GREEDY_COUNTEREXAMPLE["values"].setflags(write=False)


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


# --- estimation (Alg. 1) ---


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
    Returns S~ (E, U, M) weighted success counts, E~ (E, U, M) = E_fly + the sum of the chosen
    executions' energy over all the area's tasks (lines 17-18: line 18 sums E_{u,i} over every
    task of N_m, not only those that meet their deadline), and the mean execution time of one
    successful task (E, U, M), used for the capacity of a UAV.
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
    service = np.where(go_local, x_local, x_off)[:, None]                 # (E, 1, M, n)
    mean_x = (w * service).sum(axis=-1) / np.maximum(s_est, 1e-12)
    return s_est, e_est, mean_x


def place_values(s_est, e_est, mean_x, e_fly, stay_s, n_places, gamma1, gamma2, beta):
    """Bids b = beta (gamma2 S~ - gamma1 E~) for every place k of every area (model.md §8).

    The (k+1)-th UAV in an area adds the tasks the first k could not complete: each UAV
    completes at most `cap = stay_s / mean_x` tasks while it serves the area this epoch, so
    place k is credited with clip(S~ - k cap, 0, cap) tasks and their share of the energy.
    Returns (E, U, M, n_places), non-increasing in k.
    """
    cap = np.where(mean_x > 0, stay_s / np.maximum(mean_x, 1e-12), 0.0)[..., None]
    k = np.arange(n_places)
    s_k = np.clip(s_est[..., None] - k * cap, 0.0, cap)
    share = np.where(s_est[..., None] > 0, s_k / np.maximum(s_est[..., None], 1e-12), 0.0)
    e_k = e_fly[..., None] + share * (e_est - e_fly)[..., None]
    values = beta * (gamma2 * s_k - gamma1 * e_k)
    return np.minimum.accumulate(values, axis=-1)         # guard against rounding: non-increasing


# --- assigners used by the environment ---


def auction_values(env) -> np.ndarray:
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
    epoch_end = min(sc.slots, (env.t // sc.epoch_slots + 1) * sc.epoch_slots) * tau
    stay = np.maximum(epoch_end - (now + fly / speed), 0.0)
    # The area's tasks: what waits in its queue now, plus the arrivals expected before the next
    # auction (one row per slot, lambda_m tasks of the mean size and mean relative deadline).
    q_bits, q_arr, q_dl, q_w = env.queued_tasks()
    n_future = max(0, int(round(epoch_end / tau)) - env.t - 1)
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
    from lain.channel import abs_path_loss_db, db_to_linear, ground_gain, spectral_efficiency
    B = sc.n_tbs
    hor = np.linalg.norm(w.area_xy[:, None] - st[None, :, :2], axis=-1)      # (M, B + 1)
    dz = st[None, :, 2] - sc.uav_altitude_m
    gain = np.empty((M, B + 1))
    gain[:, :B] = ground_gain(np.hypot(hor[:, :B], dz[:, :B]), ch.g0_db)
    gain[:, B] = db_to_linear(-abs_path_loss_db(hor[:, B], dz[:, B], ch.carrier_hz, ch.los_a,
                                                ch.los_b, ch.zeta_los_db, ch.zeta_nlos_db))
    rate = ch.bandwidth_hz * spectral_efficiency(ch.tx_power_w, gain, w.noise_w)
    s_est, e_est, mean_x = estimate(
        fly, speed, p_fly, now, bits, arr, dl, wt, np.broadcast_to(rate, (E, M, B + 1)),
        w.node_hz[U:], w.node_kappa[U:], env.work[:, U:], w.node_hz[0], w.node_kappa[0],
        env.work[:, :U], ch.tx_power_w, t_.cycles_per_bit)
    places = asg.capacity or U
    return place_values(s_est, e_est, mean_x, p_fly * fly / speed, stay, places, asg.gamma1,
                        asg.gamma2, asg.beta)


def make_auction_assigner(name: str, scenario):
    """The env's assigner for `vcg` (exact welfare maximum) or `paper-greedy` (Alg. 2)."""
    places = scenario.assignment.capacity or scenario.n_uavs

    def assign(env) -> np.ndarray:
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
