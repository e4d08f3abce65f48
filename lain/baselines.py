"""Rule-based offloaders (paper Sec. V, model.md §9) and sanity policies.

An offloader maps (env, step) to actions (E, U, k_pull); the assigners they are paired with are
in lain/assigners.py, and the pairs are named in lain/methods.py. Baselines may read the env's
slot snapshot (`env.slot_view()`); each threshold and weight comes from params.yaml and was set
once from the paper's wording, never tuned against the learned methods.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pandas as pd

from lain.config import Params
from lain.decisions import Candidates, candidates, commit
from lain.env import BatchedEnv, Step, run

Offloader = Callable[[BatchedEnv, Step], np.ndarray]


# --- sanity offloaders: one fixed destination, or random ------------------------------------
def all_local(env: BatchedEnv, step: Step) -> np.ndarray:
    return np.zeros(step.active.shape, np.int64)


def all_abs(env: BatchedEnv, step: Step) -> np.ndarray:
    return np.full(step.active.shape, env.n_dest - 1, np.int64)


def _nearest_tbs_action(env: BatchedEnv) -> np.ndarray:
    """(E, U) action index of each UAV's nearest TBS (actions U..U+B-1)."""
    st = env.world.station_xyz[:env.scenario.n_tbs, :2]
    d = np.linalg.norm(env.pos[:, :, None] - st[None, None], axis=-1)
    return env.n_agents + d.argmin(axis=-1)


def all_nearest_tbs(env: BatchedEnv, step: Step) -> np.ndarray:
    return np.broadcast_to(_nearest_tbs_action(env)[..., None], step.active.shape).copy()


class RandomMasked:
    """Uniform over the allowed destinations of each task slot (seeded)."""

    def __init__(self, seed: int = 0):
        self.rng = np.random.default_rng(seed)

    def __call__(self, env: BatchedEnv, step: Step) -> np.ndarray:
        score = self.rng.random(step.action_mask.shape) * step.action_mask
        return score.argmax(axis=-1)


class RandomMix:
    """A state-independent yardstick, not a method: each task runs locally with probability
    p_local, else at a destination drawn uniformly from its allowed remote ones (seeded)."""

    def __init__(self, p_local: float, seed: int = 0):
        self.p_local = float(p_local)
        self.rng = np.random.default_rng(seed)

    def __call__(self, env: BatchedEnv, step: Step) -> np.ndarray:
        remote = step.action_mask[..., 1:]
        pick = 1 + (self.rng.random(remote.shape) * remote).argmax(axis=-1)
        go = (self.rng.random(step.active.shape) >= self.p_local) & remote.any(axis=-1)
        return np.where(step.active & go, pick, 0)


def best_mix_p(params: Params, episodes: int | None = None) -> tuple[float, pd.DataFrame]:
    """random-mix's p_local: the candidate of `baselines.random_mix.p_local` with the highest
    mean completion on the validation episodes (`evaluation.validation_seed`, never the test
    seed). Returns (p, one row per candidate)."""
    ev = params.evaluation
    rows = []
    for p in params.baselines.random_mix.p_local:
        env = BatchedEnv(params.scenario, n_envs=episodes or ev.episodes,
                         seed=ev.validation_seed, assigner="vcg")
        m = run(env, RandomMix(p, ev.validation_seed))
        rows.append({"p_local": p, "completion_ratio": m.completion_ratio.mean()})
    table = pd.DataFrame(rows)
    return float(table.p_local[table.completion_ratio.idxmax()]), table


@dataclass(frozen=True)
class MuSoOffloader:
    """Static rule: a task larger than the threshold goes to the nearest TBS if that is within
    `tbs_distance_m`, else to the ABS; smaller tasks run locally. Blind to queues and channels.
    The paper's wording is relative ("computation-intensive tasks"): lain.methods sets the
    threshold to the scenario's mean task size, so it follows Fig. 6's size sweep."""
    size_threshold_bits: float
    tbs_distance_m: float

    def __call__(self, env: BatchedEnv, step: Step) -> np.ndarray:
        v = env.slot_view()
        st = env.world.station_xyz[:env.scenario.n_tbs, :2]
        d = np.linalg.norm(env.pos[:, :, None] - st[None, None], axis=-1)
        remote = np.where(d.min(axis=-1) <= self.tbs_distance_m, env.n_agents + d.argmin(-1),
                          env.n_dest - 1)
        return np.where(v.bits > self.size_threshold_bits, remote[..., None], 0).astype(np.int64)


# --- LB-RBO ---------------------------------------------------------------------------------
def lb_rbo_offloader(env: BatchedEnv, step: Step) -> np.ndarray:
    """Each UAV sends its tasks one by one to the allowed node with the least expected
    completion time (Eq. 19-20): the node's remaining work at the slot start, plus the compute
    of this UAV's own earlier choices there in the slot, plus the task's upload (its own
    uploads to that node share the bandwidth) and compute. It cannot see the other UAVs'
    choices in the same slot (model.md §9)."""
    v = env.slot_view()
    sc = env.scenario
    E, U, K, D = env.n_envs, env.n_agents, env.k_pull, env.n_dest
    node = np.broadcast_to(v.dest_node, (E, U, D))
    own = np.arange(U)[None, :, None] == node
    base = np.take_along_axis(np.broadcast_to(v.work_s[:, None, :], (E, U, env.n_nodes)),
                              node, axis=2)                                  # (E, U, D)
    se = np.take_along_axis(v.se, node, axis=2)
    hz = v.node_hz[node]
    extra = np.zeros((E, U, D))
    n_up = np.zeros((E, U, D))
    out = np.zeros((E, U, K), np.int64)
    e_i, u_i = np.meshgrid(np.arange(E), np.arange(U), indexing="ij")
    for j in range(K):
        bits = v.bits[:, :, j, None]
        upload = np.where(own, 0.0, bits * (n_up + 1) / (sc.channel.bandwidth_hz * se))
        finish = base + extra + upload + bits * sc.task.cycles_per_bit / hz
        finish = np.where(v.avail, finish, np.inf)
        choice = finish.argmin(axis=2)
        act = v.active[:, :, j]
        out[:, :, j] = np.where(act, choice, 0)
        pick = (e_i[act], u_i[act], choice[act])
        extra[pick] += v.bits[:, :, j][act] * sc.task.cycles_per_bit / hz[pick]   # compute only
        n_up[pick] += ~own[pick]
    return out


# --- coord-greedy: a centralised reference (not a competitor) ---------------------------------
def coord_greedy(env: BatchedEnv, step: Step) -> np.ndarray:
    """Centralised greedy REFERENCE: it sees every UAV's tasks and choices in the slot, which no
    decentralised agent does. Deterministic (no randomness).

    Order: the slot's tasks are decided one at a time in (task slot, UAV index) order, the
    env's FIFO order at every node (lain/env.py `_admit`), so each decision joins the end of its
    node's queue. For each task, the allowed destination that the env would admit it at
    (lain.decisions.candidates, with every queue as the slot's earlier choices left it) with the earliest
    finish wins (ties within 1 ns: least energy); a task no destination would admit runs
    "local", where it is dropped as late without using bandwidth. These are the env's own
    formulas and admission rule, so what coord-greedy admits the env admits.
    """
    v = env.slot_view()
    sc = env.scenario
    E, U, K, N = env.n_envs, env.n_agents, env.k_pull, env.n_nodes
    t0, band, cpb, p_tx = v.now_s, sc.channel.bandwidth_hz, sc.task.cycles_per_bit, \
        sc.channel.tx_power_w
    work = v.work_s.copy()                                      # the queues as choices fill them
    n_up, cap = np.zeros((E, N)), np.full((E, N), np.inf)
    out = np.zeros((E, U, K), np.int64)
    ei = np.arange(E)
    for j in range(K):
        if not v.active[:, :, j].any():
            break                                                # active slots are a prefix
        for u in range(U):
            act = v.active[:, u, j]
            if not act.any():
                continue
            nodes = v.dest_node[u]                               # (D,) node of each action
            remote = nodes != u
            hz, kap = v.node_hz[nodes], v.node_kappa[nodes]
            se, avail = v.se[:, u, nodes], v.avail[:, u]         # (E, D)
            bits, dl = v.bits[:, u, j, None], v.deadline_s[:, u, j, None]
            up = np.where(remote, bits / (band * se), 0.0)       # full-band upload time
            svc = bits * cpb / hz
            c = candidates(work[:, nodes], n_up[:, nodes], cap[:, nodes], svc, up, dl, t0)
            ok = avail & c.ok
            f = np.where(ok, c.t_cp, np.inf)
            tie = ok & (f <= f.min(axis=1, keepdims=True) + 1e-9)
            energy = kap * hz ** 2 * bits * cpb + p_tx * c.n_new * up
            choice = np.where(tie, energy, np.inf).argmin(axis=1)
            adm = act & ok.any(axis=1)
            out[:, u, j] = np.where(adm, choice, 0)
            e, ch = ei[adm], choice[adm]
            chosen = Candidates(*(x[e, ch] for x in c))
            commit(work, n_up, cap, (e, nodes[ch]), chosen, slice(None))
    return out


# --- naive earliest finish: what coord-greedy's counting is compared with ----------------------
def naive_earliest_finish(env: BatchedEnv, step: Step) -> np.ndarray:
    """Each task to the allowed destination with the earliest finish given only the slot-start
    backlog: t0 + W_n + d / (B se) + c d / f_n, as if it were the only upload (nothing counted:
    every UAV herds to the same best node). For the comparison with coord-greedy only."""
    v = env.slot_view()
    sc = env.scenario
    E, U, K, D = env.n_envs, env.n_agents, env.k_pull, env.n_dest
    node = np.broadcast_to(v.dest_node, (E, U, D))
    own = np.arange(U)[None, :, None] == node
    work = np.take_along_axis(np.broadcast_to(v.work_s[:, None, :], (E, U, env.n_nodes)), node, 2)
    se = np.take_along_axis(v.se, node, axis=2)
    bits = v.bits[..., None]                                                 # (E, U, K, 1)
    upload = np.where(own[:, :, None], 0.0, bits / (sc.channel.bandwidth_hz * se[:, :, None]))
    finish = work[:, :, None] + upload + bits * sc.task.cycles_per_bit / v.node_hz[node][:, :, None]
    finish = np.where(v.avail[:, :, None], finish, np.inf)
    return np.where(v.active, finish.argmin(axis=-1), 0).astype(np.int64)
