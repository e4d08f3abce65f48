"""Per-task decisions within a slot (training.decision: task; model.md §10).

The paper's action is "the offloading destination for the task currently assigned to UAV n":
one decision per task. Here a slot's pulled tasks are decided in sub-steps, in the order every
node admits them (lain/env.py `_admit`: task slot, then UAV index): at sub-step j every UAV
with a j-th task decides it, together, seeing that task and, per destination, what the tasks
admitted earlier in the slot left there (the node's compute queue, the uploads sharing its
band, whether the task would still be admitted). `SlotDecisions` keeps that admission state
with the env's own formulas, so what it says would be admitted is what the env admits.

`decision_layout` names the parts of one decision's observation; `SlotDecisions.observe(j)`
builds them for sub-step j, `admit(j, choices)` applies the choices in UAV order, and
`state(obs)` is the critic's view of the sub-step.
"""
from __future__ import annotations

import numpy as np

from lain.env import SIZE_REF, BatchedEnv, _layout

__all__ = ["DEST_FEATURES", "decision_layout", "decision_dims", "SlotDecisions", "decide_slot"]

# Per destination: usable; upload time at the share it would get, queue wait, compute time
# (all / tau); slack left at that completion / tau; would be admitted now; energy (J); the
# destination's kind (local, another UAV, a TBS, the ABS).
DEST_FEATURES = ("usable", "upload", "wait", "compute", "slack", "admissible", "energy",
                 "is_local", "is_uav", "is_tbs", "is_abs")
CLIP = 10.0          # the time features are capped at 10 slots (a queue that long is full)


def decision_layout(n_dest: int, n_agents: int) -> dict[str, slice]:
    """One decision's observation: the destinations' features (n_dest x DEST_FEATURES, row by
    row), the task (present, size / SIZE_REF, time to deadline / (tau x max relative
    deadline)), the sub-step (j / k_pull), this UAV's tasks this slot / k_pull, t / T, and the
    agent's one-hot id."""
    return _layout([("dest", n_dest * len(DEST_FEATURES)), ("task", 3), ("substep", 1),
                    ("uav_tasks", 1), ("time", 1), ("agent", n_agents)])


def decision_dims(env: BatchedEnv) -> tuple[int, int]:
    """(obs_dim, state_dim) of one decision of `env`'s scenario (`observe`, `state`)."""
    obs_dim = decision_layout(env.n_dest, env.n_agents)["agent"].stop
    return obs_dim, env.n_agents * obs_dim + 2 * env.n_nodes


class SlotDecisions:
    """The admission state of one slot of a BatchedEnv while its tasks are decided sub-step by
    sub-step. Made right after the env pulled (at a Step), before env.step."""

    def __init__(self, env: BatchedEnv):
        v = env.slot_view()
        sc, w = env.scenario, env.world
        E, U, K, D = env.n_envs, env.n_agents, env.k_pull, env.n_dest
        self.env, self.view = env, v
        self.tau, self.t0 = sc.slot_s, v.now_s
        self.node = np.broadcast_to(w.dest_node, (E, U, D))               # (E, U, D)
        self.remote = self.node != np.arange(U)[None, :, None]
        se = np.take_along_axis(v.se, self.node, axis=2)
        self.rate = sc.channel.bandwidth_hz * se                          # bit/s, whole band
        self.hz, self.kappa = w.node_hz[self.node], w.node_kappa[self.node]
        self.cycles_per_bit, self.p_tx = sc.task.cycles_per_bit, sc.channel.tx_power_w
        # Per (env, node): compute queue W (slot start + admitted compute), admitted uploads,
        # and the cap on their number (least (D - t0 - W_i - s_i) / u_i over admitted uploads).
        self.work = v.work_s.copy()
        self.n_up = np.zeros((E, env.n_nodes))
        self.cap = np.full((E, env.n_nodes), np.inf)
        self.n_substeps = max(1, int(v.active.sum(axis=2).max()))
        self.layout = decision_layout(D, U)
        kind = np.zeros((U, D, 4), np.float32)
        kind[:, 0, 0] = 1.0
        kind[:, 1:U, 1] = 1.0
        kind[:, U:U + sc.n_tbs, 2] = 1.0
        kind[:, U + sc.n_tbs:, 3] = 1.0
        self.kind = kind
        self.slack_norm = sc.slot_s * sc.task.deadline_slots_max
        self.time = env.t / sc.slots
        self.uav_tasks = v.active.sum(axis=2) / K                          # (E, U)
        self.eye = np.eye(U, dtype=np.float32)
        self.E, self.U, self.K, self.D = E, U, K, D
        self._e3 = np.arange(E)[:, None, None]

    def _candidates(self, j: int):
        """For task slot j of every (env, UAV), per destination: (base, upload, n_new, tcp,
        admissible), base = t0 + W + s as the env computes it."""
        v = self.view
        bits = v.bits[:, :, j, None]                                       # (E, U, 1)
        dl = v.deadline_s[:, :, j, None]
        work, n_up, cap = (x[self._e3, self.node] for x in (self.work, self.n_up, self.cap))
        serve = bits * self.cycles_per_bit / self.hz
        up = np.where(self.remote, bits / self.rate, 0.0)
        base = (work + serve) + self.t0
        n_new = n_up + self.remote
        tcp = base + n_new * up
        ok = (tcp <= dl) & (n_new <= cap) & v.avail
        return bits, dl, work, serve, up, base, n_new, tcp, ok

    def observe(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sub-step j: (obs (E, U, obs_dim) float32, allowed (E, U, D) bool, active (E, U))."""
        v, L, tau = self.view, self.layout, self.tau
        E, U, D = self.E, self.U, self.D
        active = v.active[:, :, j]
        bits, dl, work, serve, up, base, n_new, tcp, ok = self._candidates(j)
        f = np.empty((E, U, D, len(DEST_FEATURES)), np.float32)
        f[..., 0] = v.avail
        f[..., 1] = np.minimum(n_new * up / tau, CLIP)
        f[..., 2] = np.minimum(work / tau, CLIP)
        f[..., 3] = np.minimum(serve / tau, CLIP)
        f[..., 4] = np.clip((dl - tcp) / tau, -CLIP, CLIP)
        f[..., 5] = ok
        f[..., 6] = self.kappa * self.hz ** 2 * bits * self.cycles_per_bit + self.p_tx * n_new * up
        f[..., 7:] = self.kind
        f *= active[..., None, None]
        obs = np.zeros((E, U, L["agent"].stop), np.float32)
        obs[..., L["dest"]] = f.reshape(E, U, -1)
        slack = np.where(active, dl[..., 0] - self.t0, 0.0) / self.slack_norm
        obs[..., L["task"]] = np.stack([active, bits[..., 0] / SIZE_REF, slack], -1)
        obs[..., L["substep"]] = j / self.K
        obs[..., L["uav_tasks"]] = self.uav_tasks[..., None]
        obs[..., L["time"]] = self.time
        obs[..., L["agent"]] = self.eye
        allowed = (v.avail & active[..., None]).copy()
        allowed[..., 0] = True                              # local: always (inactive: only it)
        return obs, allowed, active

    def state(self, obs: np.ndarray) -> np.ndarray:
        """The critic's view of a sub-step: every agent's decision observation, every node's
        queue W / tau and admitted uploads / k_pull."""
        E = self.E
        return np.concatenate([obs.reshape(E, -1), np.minimum(self.work / self.tau, CLIP),
                               self.n_up / self.K], axis=1).astype(np.float32)

    def admit(self, j: int, choices: np.ndarray) -> np.ndarray:
        """Apply sub-step j's choices (E, U) in UAV order with the env's admission rule; returns
        which were admitted (E, U). Inactive task slots change nothing."""
        v = self.view
        active = v.active[:, :, j]
        e = np.arange(self.E)
        admitted = np.zeros((self.E, self.U), bool)
        for u in range(self.U):         # against the queues as the earlier UAVs left them
            c = choices[:, u]
            n, remote = self.node[e, u, c], self.remote[e, u, c]
            bits, dl = v.bits[:, u, j], v.deadline_s[:, u, j]
            up = np.where(remote, bits / self.rate[e, u, c], 0.0)
            w_after = self.work[e, n] + bits * self.cycles_per_bit / self.hz[e, u, c]
            base = w_after + self.t0
            n_new = self.n_up[e, n] + (up > 0)
            adm = active[:, u] & (base + n_new * up <= dl) & (n_new <= self.cap[e, n])
            with np.errstate(divide="ignore", invalid="ignore"):
                own_cap = np.where(up > 0, (dl - base) / up, np.inf)
            i = np.flatnonzero(adm)
            self.cap[e[i], n[i]] = np.minimum(self.cap[e[i], n[i]], own_cap[i])
            self.work[e[i], n[i]] = w_after[i]
            self.n_up[e[i], n[i]] = n_new[i]
            admitted[:, u] = adm
        return admitted


def decide_slot(env: BatchedEnv, choose) -> np.ndarray:
    """A slot's actions (E, U, k_pull) decided in sub-steps: `choose(j, obs, allowed, active,
    decisions)` returns sub-step j's destinations (E, U)."""
    d = SlotDecisions(env)
    out = np.zeros((d.E, d.U, d.K), np.int64)
    for j in range(d.n_substeps):
        obs, allowed, active = d.observe(j)
        c = np.where(active, choose(j, obs, allowed, active, d), 0)
        d.admit(j, c)
        out[:, :, j] = c
    return out
