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
        self._e2, self._u2 = np.arange(E)[:, None], np.arange(U)[None, :]
        self._earlier = np.tri(U, k=-1, dtype=bool)[None]                 # [u, u'] = u' < u

    def _candidates(self, j: int):
        """For task slot j of every (env, UAV), per destination: the task's bits and deadline,
        the queue W, compute time s, full-band upload time u, uploads n_new counting it,
        completion t_cp = t0 + W + s + n_new u as the env computes it, and admissibility."""
        v = self.view
        bits = v.bits[:, :, j, None]                                       # (E, U, 1)
        dl = v.deadline_s[:, :, j, None]
        work, n_up, cap = (x[self._e3, self.node] for x in (self.work, self.n_up, self.cap))
        serve = bits * self.cycles_per_bit / self.hz
        up = np.where(self.remote, bits / self.rate, 0.0)
        n_new = n_up + self.remote
        tcp = ((work + serve) + self.t0) + n_new * up
        ok = (tcp <= dl) & (n_new <= cap) & v.avail
        return bits, dl, work, serve, up, n_new, tcp, ok

    def observe(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sub-step j: (obs (E, U, obs_dim) float32, allowed (E, U, D) bool, active (E, U))."""
        v, L, tau = self.view, self.layout, self.tau
        E, U, D = self.E, self.U, self.D
        active = v.active[:, :, j]
        bits, dl, work, serve, up, n_new, tcp, ok = self._candidates(j)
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
        which were admitted (E, U). Inactive task slots change nothing.

        Only tasks sent to the same node of the same env depend on each other. So the tasks are
        taken in rounds: round r holds, at every (env, node), the r-th active task sent there
        in UAV order. The tasks of a round touch distinct queues and are decided at once, and
        the rounds keep each queue's UAV order: the same result as one UAV after another, in
        as many rounds as the busiest node has tasks (usually far fewer than U)."""
        v = self.view
        active = v.active[:, :, j]
        eu = (self._e2, self._u2, choices)
        node, remote = self.node[eu], self.remote[eu]                       # (E, U)
        bits, dl = v.bits[:, :, j], v.deadline_s[:, :, j]
        up = np.where(remote, bits / self.rate[eu], 0.0)
        serve = bits * self.cycles_per_bit / self.hz[eu]
        # the earlier active UAVs of the same env that chose the same node
        rank = ((node[:, :, None] == node[:, None, :]) & active[:, None, :]
                & self._earlier).sum(axis=2)
        admitted = np.zeros((self.E, self.U), bool)
        for r in range(int(rank[active].max(initial=-1)) + 1):
            e, u = np.nonzero(active & (rank == r))
            n, up_i, dl_i = node[e, u], up[e, u], dl[e, u]
            w_after = self.work[e, n] + serve[e, u]
            base = w_after + self.t0
            n_new = self.n_up[e, n] + (up_i > 0)
            adm = (base + n_new * up_i <= dl_i) & (n_new <= self.cap[e, n])
            with np.errstate(divide="ignore", invalid="ignore"):
                own_cap = np.where(up_i > 0, (dl_i - base) / up_i, np.inf)
            e, n = e[adm], n[adm]
            self.cap[e, n] = np.minimum(self.cap[e, n], own_cap[adm])
            self.work[e, n] = w_after[adm]
            self.n_up[e, n] = n_new[adm]
            admitted[e, u[adm]] = True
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
