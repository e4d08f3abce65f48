r"""An upper bound on what any offloading policy could have completed in one finished episode.

Reference line, not a method: for one episode (its tasks, and how many UAVs the assigner had
inside each area at each slot) a linear program whose optimum is at least the number (or the
bits) of tasks that *any* offloading policy completes on that episode. Solved with HiGHS
(`scipy.optimize.linprog`). `episode_bounds(env)` adapts an env's ledger to the LP core
`completion_lp`, which takes plain arrays.

What is fixed independently of the offloading policy
----------------------------------------------------
- the tasks: arrival slot a_i, deadline D_i (s), size d_i (bit), cycles c d_i, area m_i
  (the ledger's columns);
- n_in[s, m], the UAVs inside area m when slot s's tasks are pulled (`inside_counts()`); the
  dispatch capacity of (s, m) is k_pull * n_in[s, m];
- the node speeds f_n (`env.world.node_hz`): the U UAV CPUs (each a node whether or not the
  UAV is inside an area), the TBSs, the ABS. Nodes start idle at t = 0.
(n_in depends on the assigner; the vcg assigner reads the nodes' backlog, so n_in may differ
between offloaders: compare a policy with the bound of *its own* episode, as `episode_bounds`
does. On the default scenario's evaluation episodes every vcg method had the same n_in.)

Which tasks are dispatched when: two variants (`pull=`)
--------------------------------------------------------
- ``"fifo"`` (default): the env's pull rule (lain/env.py `_pull`) is a function of the tasks and
  n_in alone: at slot s, area m hands out the first min(k_pull n_in[s, m], #valid) tasks of its
  queue (arrived by s, not yet pulled, deadline > s tau) in arrival order, whatever the
  offloader did. Replaying it (`fifo_dispatch_slots`) fixes each task's dispatch slot s_i (or
  "never"); its release is r_i = s_i tau. `episode_bounds` checks the replay against the
  ledger's dispatched set (succeeded + late) and refuses to go on if they differ.
- ``"any"``: valid for any pull rule that respects the capacity: dispatch variables y_{i,s} in
  [0, 1] for the slots s with a_i <= s < T, s tau < D_i and n_in[s, m_i] > 0, with
  sum_{i in m} y_{i,s} <= k_pull n_in[s, m] and sum_s y_{i,s} <= 1; release r_i = the first
  such slot. The fifo bound is <= the any bound (the replayed pull is one feasible y).

The relaxation
--------------
Nodes are grouped: the nodes of one speed f_g without upload terms are pooled (n_g of them: the
UAV CPUs; the TBSs; the ABS); p_{ig} = c d_i / f_g is task i's compute time there; u_{ig} >= 0
a lower bound on its upload time there (0 unless bandwidth=True, below), which moves its
compute deadline to D_{ig} = D_i - u_{ig}. Time is cut at every release and deadline,
0 = t_0 < t_1 < ... (intervals I_k = [t_k, t_{k+1}), length L_k). Variables v_{igk} >= 0: the
fraction of task i computed on group g during I_k, defined for the I_k from r_i up to the one
holding D_{ig} (D_{ig} rounded up to a breakpoint: a relaxation) and only for groups with
p_{ig} + u_{ig} <= D_i - r_i. Maximise sum v (tasks) or sum d_i v (bits)
subject to

  (task)      sum_{g,k} v_{igk} <= 1                      (<= sum_s y_{i,s} for pull="any")
  (node)      sum_i p_{ig} v_{igk} <= n_g L_k             for every group g and interval k
  (bounds)    0 <= v_{igk} <= min(1, L_k / p_{ig})
  (dispatch)  pull="any" only, as above.

Why every feasible schedule satisfies it (validity)
---------------------------------------------------
In the env (Eq. 19-20) a task dispatched at slot s to node n gets t_cp = s tau + up_i + W_i +
p_{in}, W_i the node's compute queue when its turn comes and up_i >= u_{in} its upload at its
share, and it succeeds iff t_cp <= D_i. Admission adds p_{in} to W_n: in the node's work
timeline the task is computed on c_i = [s tau + W_i, s tau + W_i + p_{in}]. As W_n only
decreases with time (by tau per slot, floored at 0) and each admitted task starts where the
one before it ended, the intervals c_i of one node are disjoint; each starts no earlier than
its dispatch time s tau >= r_i (fifo: = r_i; any: s is an allowed slot) and ends at
t_cp - up_i <= D_i - u_{in}. A late task occupies nothing. Given any policy's run, set, for
each succeeded task i on node n (group g), v_{igk} = |c_i cap I_k| / p_{in}, and 0 for the
other groups and for late or never dispatched tasks. Then
  - sum_{g,k} v_{igk} = 1 for a succeeded task, 0 else, and v is 0 outside [r_i, D_{ig}];
  - p v_{igk} = |c_i cap I_k|, the c_i on one node are disjoint, so the (node) row of g and k
    is <= sum_{n in g} L_k = n_g L_k;
  - v_{igk} p <= L_k, v <= 1, and a task with p + u > D_i - r_i cannot succeed in g;
  - (any) a succeeded task was dispatched once, at an allowed slot, within the capacity: y is
    the indicator of its dispatch slot.
So the policy's (count, bits) is the objective of a feasible point, and the LP optimum bounds
it. Equivalently the (node) rows are the per-node window conditions "the work of the tasks
released no earlier than a and due no later than b that run on n fits in (b - a) f_n cycles"
for every window [a, b] between breakpoints (Hall's theorem on the bipartite task-interval
flow; contiguous release-deadline windows make contiguous windows sufficient): the tightest
member of that window family, without enumerating windows. Pooling the n_g identical nodes of a
group loses nothing: a pooled point splits evenly over the group's nodes into a per-node point.
Tasks completing after the last slot count (t_cp is known at dispatch): the breakpoints reach
the last deadline.

bandwidth=True (tighter when uploads are long)
----------------------------------------------
Upload terms to the TBSs and the ABS: u_{in} = d_i / (B se_max(m_i, n)), se_max the best
spectral efficiency from any point of area m_i's disc (`station_se_max`): the dispatching UAV
is inside the task's area, and the real upload d_i n_up / (B se) >= u_{in}. A node with upload
terms forms its own group. Uploads to other UAVs get no term (two UAVs can be ~1 m apart). The
sharing of the band (n_up > 1) is not modelled: it would make a task's compute deadline depend
on how many others succeed, which is not linear.

Not modelled (each only loosens the bound): the UAV-to-UAV range (the LP lets any UAV's CPU
serve any area), uploads to UAVs, bandwidth sharing, non-preemption (a task runs on one node in
one piece) and integrality.

Size and time on a default episode: `python -m lain.bench bound` (docs/benchmarks.md).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import pandas as pd
import scipy.sparse as sp
from scipy.optimize import linprog

__all__ = ["LPBound", "completion_lp", "fifo_dispatch_slots", "episode_bounds",
           "evaluate_with_bound", "station_se_max"]

_EPS = 1e-9                       # seconds: slack for float round-off in the feasibility tests


@dataclass(frozen=True)
class LPBound:
    """Optimum of the relaxation (see the module docstring)."""
    tasks: float             # max sum of v: bound on the number of succeeded tasks
    bits: float              # max sum of d v: bound on the succeeded bits
    done: np.ndarray         # (n,) per-task fraction completed in the tasks-optimal point
    n_vars: int
    n_rows: int
    nnz: int
    seconds: float           # building + both solves


def fifo_dispatch_slots(arrival_slot, deadline_s, area, capacity, slot_s: float) -> np.ndarray:
    """Replay of the env's FIFO pull (lain/env.py `_pull`): the dispatch slot of every task, -1
    if never pulled. Tasks of an area must be given in arrival order (ties in queue order).

    capacity: (T, M) tasks area m hands out at slot s (k_pull x UAVs inside)."""
    arrival_slot = np.asarray(arrival_slot, np.int64)
    deadline_s = np.asarray(deadline_s, float)
    area = np.asarray(area, np.int64)
    cap = np.asarray(capacity, np.int64)
    T, M = cap.shape
    out = np.full(arrival_slot.size, -1, np.int64)
    for m in range(M):
        idx = np.flatnonzero(area == m)
        if idx.size == 0:
            continue
        arr, dl = arrival_slot[idx], deadline_s[idx]
        if (np.diff(arr) < 0).any():
            raise ValueError("fifo_dispatch_slots: an area's tasks must be in arrival order")
        hi_of = np.searchsorted(arr, np.arange(T), side="right")     # arrived by slot s
        head = 0
        for s in np.flatnonzero(cap[:, m] > 0):
            hi = hi_of[s]
            if hi <= head:
                continue
            valid = np.flatnonzero(dl[head:hi] > s * slot_s) + head
            take = valid[:cap[s, m]]
            if take.size:
                out[idx[take]] = s
                head = take[-1] + 1
    return out


class _Coo:
    """Rows of a sparse A_ub built block by block."""

    def __init__(self):
        self.r, self.c, self.v, self.b, self.n_rows = [], [], [], [], 0

    def rows(self, b) -> int:
        first = self.n_rows
        self.b.append(np.asarray(b, float))
        self.n_rows += len(self.b[-1])
        return first

    def add(self, rows, cols, vals) -> None:
        rows, cols = np.asarray(rows, np.int64), np.asarray(cols, np.int64)
        self.r.append(rows)
        self.c.append(cols)
        self.v.append(np.broadcast_to(np.asarray(vals, float), rows.shape))

    def matrix(self, n_cols: int):
        return (sp.csr_matrix((np.concatenate(self.v), (np.concatenate(self.r),
                                                        np.concatenate(self.c))),
                              shape=(self.n_rows, n_cols)), np.concatenate(self.b))


def _ranges(lo, hi):
    """For ranges [lo_j, hi_j): (owner j of each element, element value)."""
    lo, hi = np.asarray(lo, np.int64), np.asarray(hi, np.int64)
    span = np.maximum(hi - lo, 0)
    own = np.repeat(np.arange(lo.size), span)
    return own, np.arange(own.size) - np.repeat(np.cumsum(span) - span, span) + lo[own]


def completion_lp(release_s, deadline_s, cycles, node_hz, size_bits=None, *, upload_s=None,
                  area=None, capacity=None, slot_s: float | None = None) -> LPBound:
    """The LP of the module docstring on plain arrays.

    release_s: (n,) earliest start of each task (pull="fifo": its dispatch time; with
      `capacity`: its arrival time). deadline_s, cycles (c d), size_bits: (n,). node_hz: (N,)
      the speed of every node (identical speeds without upload terms are pooled).
    upload_s: (n, N) optional lower bound on each task's upload time to each node (0 where
      none is known): its compute there must end that much before its deadline.
    With `capacity` ((T, M), tasks per slot and area), `area` ((n,)) and `slot_s`, dispatch is
      a variable (pull="any").
    """
    r = np.asarray(release_s, float)
    dl = np.asarray(deadline_s, float)
    cyc = np.asarray(cycles, float)
    n = r.size
    bits = np.ones(n) if size_bits is None else np.asarray(size_bits, float)
    node_hz = np.asarray(node_hz, float)
    up = np.zeros((n, node_hz.size)) if upload_s is None else np.asarray(upload_s, float)
    t_start = time.perf_counter()
    # Groups: identical nodes without upload terms pooled; a node with upload terms alone.
    has_up = (up > 0).any(axis=0)
    pool_hz, pool_n = np.unique(node_hz[~has_up], return_counts=True)
    single = np.flatnonzero(has_up)
    g_hz = np.concatenate([pool_hz, node_hz[single]])
    g_cnt = np.concatenate([pool_n, np.ones(single.size)])
    G = g_hz.size
    u = np.concatenate([np.zeros((n, pool_hz.size)), up[:, single]], axis=1)      # (n, G)
    p = cyc[:, None] / g_hz[None, :]                # compute time: what occupies a node
    # Dispatch slots (pull="any"): allowed (task, slot) pairs; release = first allowed slot.
    if capacity is not None:
        cap = np.asarray(capacity, float)
        T = cap.shape[0]
        ar = np.asarray(area, np.int64)
        s0 = np.ceil(r / slot_s - 1e-9).astype(np.int64)
        s_hi = np.minimum(np.ceil(dl / slot_s - 1e-9).astype(np.int64), T)   # s tau < D
        y_i, y_s = _ranges(s0, s_hi)
        keep = cap[y_s, ar[y_i]] > 0
        y_i, y_s = y_i[keep], y_s[keep]
        first = np.full(n, np.inf)
        np.minimum.at(first, y_i, y_s * slot_s)
        r = np.maximum(r, first)                      # inf: never dispatchable
    ok_task = np.isfinite(r) & (dl > r)
    r0 = np.where(ok_task, r, 0.0)
    fits = ok_task[:, None] & (p + u <= (dl - r0)[:, None] + _EPS)   # the task alone fits
    pi, pg = np.nonzero(fits)
    d_pair = dl[pi] - u[pi, pg]                     # compute deadline in group g
    # Breakpoints at releases and deadlines; a (task, group) may use the intervals from its
    # release up to the one holding its compute deadline D - u (rounding that deadline up to
    # the next breakpoint only loosens the bound, and keeps the grid as coarse as without u).
    bp = np.unique(np.concatenate([[0.0], r0[ok_task], dl[ok_task]]))
    L = np.diff(bp)
    K = L.size
    pair, vk = _ranges(np.searchsorted(bp, r0[pi]), np.searchsorted(bp, d_pair - _EPS))
    vi, vg = pi[pair], pg[pair]
    nv = vi.size
    A = _Coo()
    cols = nv
    # (task) rows
    t_row = A.rows(np.zeros(n) if capacity is not None else np.ones(n))
    A.add(t_row + vi, np.arange(nv), 1.0)
    # (node) rows
    n_row = A.rows((g_cnt[:, None] * L[None, :]).ravel())
    A.add(n_row + vg * K + vk, np.arange(nv), p[vi, vg])
    ub = [np.minimum(1.0, L[vk] / p[vi, vg])]
    if capacity is not None:
        ny, M = y_i.size, cap.shape[1]
        cy = cols + np.arange(ny)
        A.add(t_row + y_i, cy, -1.0)
        A.add(A.rows(np.ones(n)) + y_i, cy, 1.0)
        A.add(A.rows(cap.ravel()) + y_s * M + ar[y_i], cy, 1.0)
        ub.append(np.ones(ny))
        cols += ny
    Am, b = A.matrix(cols)
    ub = np.concatenate(ub)
    bounds = np.column_stack([np.zeros(cols), ub])
    eligible = np.zeros(n, bool)
    eligible[pi] = True                    # a task that fits alone in some group
    out, done = {}, np.zeros(n)
    for what, w in (("tasks", np.ones(nv)), ("bits", bits[vi] / 1e6)):   # bits in Mbit
        if nv == 0:
            out[what] = 0.0
            continue
        if what == "bits" and np.all(done[eligible] >= 1 - 1e-9):
            # The tasks optimum completes every eligible task: that point is feasible for the
            # bits LP and reaches its trivial maximum (all eligible bits): no second solve.
            out[what] = float(bits[eligible].sum())
            continue
        res = linprog(-np.concatenate([w, np.zeros(cols - nv)]), A_ub=Am, b_ub=b,
                      bounds=bounds, method="highs")
        if res.status != 0:
            raise RuntimeError(f"completion_lp: HiGHS did not solve the {what} LP: {res.message}")
        out[what] = -res.fun * (1e6 if what == "bits" else 1.0)
        if what == "tasks":
            done = np.bincount(vi, weights=res.x[:nv], minlength=n)
    return LPBound(tasks=float(out["tasks"]), bits=float(out["bits"]), done=done,
                   n_vars=int(Am.shape[1]), n_rows=int(Am.shape[0]), nnz=int(Am.nnz),
                   seconds=time.perf_counter() - t_start)


# --- adapting an env's finished episodes -------------------------------------------------------
_DISPATCHED = ("succeeded", "late", "rejected")


def station_se_max(scenario, world) -> np.ndarray:
    """(M, B + 1): an upper bound on log2(1 + SNR) from any point of area m (at the UAV
    altitude) to each TBS and the ABS. A task of area m is dispatched by a UAV inside m's disc
    (the env pulls only for UAVs inside), and both channel models lose gain with the horizontal
    distance (TBS: G0 d^-2; ABS: free-space loss grows with d and the LoS probability falls with
    the elevation angle, the NLoS excess being the larger, zeta_NL >= zeta_L), so the disc's
    point nearest to the station has the best channel. Where zeta_NL < zeta_L this argument
    fails and the ABS gets +inf (no upload term)."""
    from lain.channel import spectral_efficiency, station_gain
    ch, B = scenario.channel, scenario.n_tbs
    st = world.station_xyz
    hor = np.linalg.norm(world.area_xy[:, None] - st[None, :, :2], axis=-1)
    hor = np.maximum(hor - world.area_r[:, None], 0.0)
    gain = station_gain(hor, st[:, 2] - scenario.uav_altitude_m, ch, B)
    se = spectral_efficiency(ch.tx_power_w, gain, world.noise_w)
    if ch.zeta_nlos_db < ch.zeta_los_db:
        se[:, B] = np.inf
    return se


def _episode_lp(g: pd.DataFrame, ins: pd.DataFrame, env, pull: str,
                bandwidth: bool = False) -> LPBound:
    sc = env.scenario
    tau, T, M, U = sc.slot_s, sc.slots, env.n_areas, env.n_agents
    g = g.sort_values(["area", "task_id"], kind="stable")
    cap = np.zeros((T, M), np.int64)
    cap[ins.slot.to_numpy(), ins.area.to_numpy()] = env.k_pull * ins.n_inside.to_numpy()
    arrival_slot = np.rint(g.arrival_s.to_numpy() / tau).astype(np.int64)
    dl = g.deadline_s.to_numpy()
    area = g.area.to_numpy()
    size = g.size_bits.to_numpy()
    cycles = size * g.cycles_per_bit.to_numpy()
    upload = None
    if bandwidth:                 # full-band upload lower bounds to the TBSs and the ABS
        upload = np.zeros((size.size, env.n_nodes))
        se = station_se_max(sc, env.world)[area]                          # (n, B + 1)
        upload[:, U:] = size[:, None] / (sc.channel.bandwidth_hz * se)
    if pull == "fifo":
        s = fifo_dispatch_slots(arrival_slot, dl, area, cap, tau)
        dispatched = g.status.isin(_DISPATCHED).to_numpy()
        if not np.array_equal(s >= 0, dispatched):
            raise RuntimeError("episode_bounds: the FIFO pull replay does not match the ledger's"
                               " dispatched tasks (did the env's pull rule change?); use "
                               "pull='any'")
        keep = s >= 0
        return completion_lp(s[keep] * tau, dl[keep], cycles[keep], env.world.node_hz,
                             size[keep], upload_s=None if upload is None else upload[keep])
    if pull == "any":
        return completion_lp(arrival_slot * tau, dl, cycles, env.world.node_hz, size,
                             upload_s=upload, area=area, capacity=cap, slot_s=tau)
    raise ValueError(f"pull: unknown {pull!r}; allowed: fifo, any")


def episode_bounds(env, pull: str = "fifo", bandwidth: bool = False) -> pd.DataFrame:
    """One row per finished episode of `env` (built with ledger=True): the bound beside what
    the env's policy achieved, and the optimality gap (bound - achieved) / bound.

    pull: "fifo" (the env's pull rule replayed) or "any" (any pull within the dispatch
    capacity). bandwidth=True adds the upload terms to the TBSs and the ABS: each task's
    compute there ends at least a full-band upload before its deadline."""
    led, ins, met = env.ledger(), env.inside_counts(), env.metrics()
    if led.empty:
        return pd.DataFrame()
    ins_by = dict(iter(ins.groupby(["env", "episode"])))
    rows = []
    for key, g in led.groupby(["env", "episode"]):
        b = _episode_lp(g, ins_by[key], env, pull, bandwidth)
        ok = g.status == "succeeded"
        rows.append({"env": key[0], "episode": key[1], "n_tasks": len(g),
                     "bound_tasks": b.tasks, "bound_bits": b.bits,
                     "bound_completion_ratio": b.tasks / max(len(g), 1),
                     "n_succeeded_ledger": int(ok.sum()),
                     "bits_succeeded_ledger": float(g.size_bits[ok].sum()),
                     "lp_vars": b.n_vars, "lp_rows": b.n_rows, "lp_nnz": b.nnz,
                     "lp_seconds": b.seconds})
    out = pd.DataFrame(rows)
    out = out.merge(met[["env", "episode", "n_succeeded", "bits_succeeded", "completion_ratio"]],
                    on=["env", "episode"], how="left")
    with np.errstate(invalid="ignore", divide="ignore"):
        out["gap"] = (out.bound_tasks - out.n_succeeded) / out.bound_tasks
        out["gap_bits"] = (out.bound_bits - out.bits_succeeded) / out.bound_bits
    out["pull"], out["bandwidth"] = pull, bandwidth
    return out


def evaluate_with_bound(method: str, params, episodes: int = 8, seed: int = 0,
                        pull: str = "fifo", bandwidth: bool = False, **kwargs) -> pd.DataFrame:
    """`lain.evaluate.evaluate(..., ledger=True)` with the bound of each episode merged in
    (bound_tasks, bound_bits, bound_completion_ratio, gap, gap_bits)."""
    from lain.evaluate import evaluate
    df = evaluate(method, params, episodes, seed, ledger=True, **kwargs)
    env = df.attrs["env"]
    b = episode_bounds(env, pull, bandwidth)
    # no solve times: results files must be the same bytes on every run (bench_bound times it)
    cols = ["env", "episode", "bound_tasks", "bound_bits", "bound_completion_ratio", "gap",
            "gap_bits", "lp_vars", "lp_rows"]
    out = df.merge(b[cols], on=["env", "episode"], how="left")
    out.attrs["env"] = env
    return out
