"""Per-task decisions within a slot (model.md §10): the admission rule, what a decision sees,
and the slot's admission state: the numpy reference, whose compiled twin is
lain.decision_kernels (held equal bit for bit by tests/test_admission.py and test_fast.py).

The admission rule (`candidates`, `commit`; model.md §3) is the one the env, the sub-steps
below, the rules and the coordinated greedy apply; the env's FIFO pass calls its compiled
form, lain.decision_kernels.admit_task.

The paper's action is "the offloading destination for the task currently assigned to UAV n":
one decision per task. Here a slot's pulled tasks are decided in sub-steps, in the order every
node admits them (lain/env.py `_admit`: task slot, then UAV index): at sub-step j every UAV
with a j-th task decides it, together, seeing that task and, per destination, what the tasks
admitted earlier in the slot left there (the node's compute queue, the uploads sharing its
band, whether the task would still be admitted). `SlotDecisions` keeps that admission state
with the env's own formulas, so what it says would be admitted is what the env admits.

Two observations of the same decision (training.observation; model.md §10):
- `derived` (`decision_layout`, `DEST_FEATURES`, `SlotDecisions.observe(j)`): per destination
  what the env's own completion and admission formulas say the task would meet there (its
  upload time at the share it would get, the slack left, whether it would be admitted, the
  energy of the choice). What a user's own rule reads (`decide_slot`), and the input of the
  `obs-rule` yardstick: a fixed rule on it already scores what a learner scores.
- `paper` (`paper_layout`, `PAPER_DEST_FEATURES`, `SlotDecisions.observe_paper(j)`): the raw
  quantities of Eq. 36 and Sec. III ("channel conditions, queue states, and computational
  resource availability"): per destination the link's rate alone on its band, the distance to
  it, its compute queue W and the uploads the slot admitted there so far, its CPU speed and
  kind; the task's size and time to deadline; the UAV's position and its area's waiting tasks.
  Nothing the env computes with its completion or admission formulas: a network can compute
  the greedy's quantities from these, and has to learn to.

`SlotDecisions.observe(j)` / `observe_paper(j)` build sub-step j's observation, `admit(j,
choices)` applies the choices in UAV order, and `state(obs)` is the critic's view of the
sub-step (under either observation).
"""
from __future__ import annotations

import numpy as np

from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    from lain.env import BatchedEnv

__all__ = ["DEST_FEATURES", "PAPER_DEST_FEATURES", "OBSERVATIONS", "decision_layout",
           "paper_layout", "paper_state_layout", "layout_of", "decision_dims", "SlotDecisions",
           "decide_slot", "Candidates", "candidates", "commit", "RATE_REF", "SIZE_REF",
           "named_slices"]

# The observations' fixed scales (these and lain.env.obs_layout): a link rate of 200 Mbit/s
# (10 MHz at log2(1 + SNR) = 20, the range of the default scenario) and a task of 1 Mbit read
# as 1.
RATE_REF = 2.0e8
SIZE_REF = 1.0e6

# Per destination: usable; upload time at the share it would get, queue wait, compute time
# (all / tau); slack left at that completion / tau; would be admitted now; energy (J); the
# destination's kind (local, another UAV, a TBS, the ABS).
DEST_FEATURES = ("usable", "upload", "wait", "compute", "slack", "admissible", "energy",
                 "is_local", "is_uav", "is_tbs", "is_abs")
CLIP = 10.0          # the time features are capped at 10 slots (a queue that long is full)
# The paper's observation, per destination: usable (in range); the link's rate alone on its band
# B log2(1 + SNR) / RATE_REF (0 for local); the 3-D distance to it / region; its compute queue W
# / tau (capped at CLIP) and the uploads admitted there this slot / k_pull, both counting the
# slot's earlier admissions; its CPU speed / CPU_REF; its kind.
PAPER_DEST_FEATURES = ("usable", "rate", "distance", "queue", "uploads", "cpu",
                       "is_local", "is_uav", "is_tbs", "is_abs")
CPU_REF = 1.0e9      # CPU speeds read in GHz (2, 3 and 4 in the default scenario)
OBSERVATIONS = ("derived", "paper")


# --- the admission rule (model.md §3, Eq. 19-20) -----------------------------------------------
# Does a task sent to a node's FIFO queue still meet its deadline, and every upload admitted
# there before it? A node's queue holds, within one slot, its compute queue W (seconds of work:
# the slot start's plus the compute s = d c / f of the tasks admitted so far), the number n of
# uploads admitted to it (they share its band: each gets B / n), and a cap on that number (the
# least (D_i - t0 - W_i - s_i) / u_i over its admitted uploads: one more upload would make one
# of them late). A task of compute time s and full-band upload time u (0 when it runs where it
# is) would finish at
#     t_cp = ((W + s) + t0) + n' u,      n' = n + [u > 0],
# and is admitted iff t_cp <= its deadline and n' <= cap. Admitting it adds s to W, sets n to
# n' and lowers the cap to (deadline - (W + s + t0)) / u if it uploads. `candidates` and
# `commit` are the rule in numpy over arrays of tasks (a sub-step's decisions, the coordinated
# greedy); lain.decision_kernels.admit_task is its compiled twin, one task at a time (the env's
# FIFO pass, the compiled sub-steps), equal bit for bit (tests/test_admission.py).
class Candidates(NamedTuple):
    """What the queues would make of tasks sent to them (arrays of the tasks' shape)."""
    t_cp: np.ndarray       # completion time, counting the task's own upload share
    ok: np.ndarray         # admitted: t_cp <= deadline and n' <= cap
    w_after: np.ndarray    # the compute queue W + s once the task is admitted
    n_new: np.ndarray      # uploads at the node counting this one, n'
    own_cap: np.ndarray    # the cap its admission sets: (deadline - base) / u, inf if local


def candidates(work, n_up, cap, serve, up, deadline, t0: float) -> Candidates:
    """The rule, numpy: each task's outcome at its queue's state (`work` W, `n_up` n, `cap`),
    arrays broadcast together; nothing is changed. `cap` inf: the deadline test alone."""
    w_after = work + serve
    base = w_after + t0
    n_new = n_up + (up > 0)
    t_cp = base + n_new * up
    with np.errstate(divide="ignore", invalid="ignore"):
        own_cap = np.where(up > 0, (deadline - base) / up, np.inf)
    return Candidates(t_cp, (t_cp <= deadline) & (n_new <= cap), w_after, n_new, own_cap)


def commit(work, n_up, cap, where: tuple, c: Candidates, take) -> None:
    """Admit the candidates `c[take]` (a boolean or index selection of c's arrays) into the
    queues at `where` (an index into work / n_up / cap per candidate, e.g. (env, node)), in
    place. The queues at `where` must be distinct: one task per queue at a time."""
    idx = tuple(np.asarray(x)[take] for x in where)
    cap[idx] = np.minimum(cap[idx], c.own_cap[take])
    work[idx] = c.w_after[take]
    n_up[idx] = c.n_new[take]


def named_slices(widths) -> dict[str, slice]:
    """{name: slice} of consecutive blocks of the given (name, width) pairs."""
    out, c = {}, 0
    for name, n in widths:
        out[name] = slice(c, c + n)
        c += n
    return out


def decision_layout(n_dest: int, n_agents: int) -> dict[str, slice]:
    """One decision's observation: the destinations' features (n_dest x DEST_FEATURES, row by
    row), the task (present, size / SIZE_REF, time to deadline / (tau x max relative
    deadline)), the sub-step (j / k_pull), this UAV's tasks this slot / k_pull, t / T, and the
    agent's one-hot id."""
    return named_slices([("dest", n_dest * len(DEST_FEATURES)), ("task", 3), ("substep", 1),
                    ("uav_tasks", 1), ("time", 1), ("agent", n_agents)])


def paper_layout(n_dest: int, n_agents: int) -> dict[str, slice]:
    """One decision's paper observation: the destinations' raw rows (n_dest x
    PAPER_DEST_FEATURES, row by row), the task (present, size / SIZE_REF, time to deadline /
    (tau x max relative deadline)), the UAV's position (x, y) / region, its area's valid waiting
    tasks / k_pull, the sub-step (j / k_pull), this UAV's tasks this slot / k_pull, t / T, and
    the agent's one-hot id."""
    return named_slices([("dest", n_dest * len(PAPER_DEST_FEATURES)), ("task", 3), ("position", 2),
                    ("area_waiting", 1), ("substep", 1), ("uav_tasks", 1), ("time", 1),
                    ("agent", n_agents)])


def paper_state_layout(n_nodes: int, n_dest: int, n_agents: int) -> dict[str, slice]:
    """The critic's state under the paper observation, each raw quantity once: every node's
    compute queue W / tau (capped at CLIP), uploads admitted this slot / k_pull and CPU speed /
    CPU_REF; every (UAV, destination) link: usable, rate / RATE_REF, distance / region; every
    UAV: its task now (present, size / SIZE_REF, time to deadline / (tau x max relative
    deadline)), position (x, y) / region, its area's waiting tasks / k_pull, its tasks this
    slot / k_pull; the sub-step j / k_pull and t / T."""
    return named_slices([("node_queue", n_nodes), ("node_uploads", n_nodes), ("node_cpu", n_nodes),
                    ("links", n_agents * n_dest * 3), ("uavs", n_agents * 7), ("substep", 1),
                    ("time", 1)])


def layout_of(observation: str, n_dest: int, n_agents: int) -> dict[str, slice]:
    """The layout of `observation` ('derived' | 'paper')."""
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation: must be one of {OBSERVATIONS}, got {observation!r}")
    return (decision_layout if observation == "derived" else paper_layout)(n_dest, n_agents)


def decision_dims(env: BatchedEnv, observation: str = "derived") -> tuple[int, int]:
    """(obs_dim, state_dim) of one decision of `env`'s scenario under `observation`: the
    critic's state is, derived, every agent's observation, then every node's W / tau and
    admitted uploads / k_pull (`SlotDecisions.state`); paper, `paper_state_layout`."""
    obs_dim = layout_of(observation, env.n_dest, env.n_agents)["agent"].stop
    if observation == "paper":
        return obs_dim, paper_state_layout(env.n_nodes, env.n_dest, env.n_agents)["time"].stop
    return obs_dim, env.n_agents * obs_dim + 2 * env.n_nodes


class SlotDecisions:
    """The admission state of one slot of a BatchedEnv while its tasks are decided sub-step by
    sub-step. Made right after the env pulled (at a Step), before env.step.

    cap_blind: the derived observation's `admissible` leaves out the upload cap (whether one
    more upload would make one admitted earlier at the node miss its deadline), the one
    admission input the paper's observation does not hold (the cap-blind rule, lain.obs_rule).
    Only what `observe` shows changes: `admit` applies the cap either way, as the env does."""

    def __init__(self, env: BatchedEnv, cap_blind: bool = False):
        v = env.slot_view()
        sc, w = env.scenario, env.world
        E, U, K, D = env.n_envs, env.n_agents, env.k_pull, env.n_dest
        self.env, self.view = env, v
        self.cap_blind = bool(cap_blind)
        self.tau, self.t0 = sc.slot_s, v.now_s
        self.node = np.broadcast_to(w.dest_node, (E, U, D))               # (E, U, D)
        self.remote = self.node != np.arange(U)[None, :, None]
        se = np.take_along_axis(v.se, self.node, axis=2)
        self.rate = sc.channel.bandwidth_hz * se                          # bit/s, whole band
        self.hz, self.kappa = w.node_hz[self.node], w.node_kappa[self.node]
        self.env_node_hz = w.node_hz                                       # (N,)
        self.cycles_per_bit, self.p_tx = sc.task.cycles_per_bit, sc.channel.tx_power_w
        # Per (env, node): compute queue W (slot start + admitted compute), admitted uploads,
        # and the cap on their number (least (D - t0 - W_i - s_i) / u_i over admitted uploads).
        self.work = v.work_s.copy()
        self.n_up = np.zeros((E, env.n_nodes))
        self.cap = np.full((E, env.n_nodes), np.inf)
        self.n_substeps = max(1, int(v.active.sum(axis=2).max()))
        self.layout = decision_layout(D, U)
        self.paper_layout = paper_layout(D, U)
        kind = np.zeros((U, D, 4), np.float32)
        kind[:, 0, 0] = 1.0
        kind[:, 1:U, 1] = 1.0
        kind[:, U:U + sc.n_tbs, 2] = 1.0
        kind[:, U + sc.n_tbs:, 3] = 1.0
        self.kind = kind
        self.slack_norm = sc.slot_s * sc.task.deadline_slots_max
        self.region, self.cpu = sc.region_m, self.hz / CPU_REF
        self.rate_obs = np.where(self.remote, self.rate / RATE_REF, 0.0)
        self.dist = _node_distances(env)                                   # (E, U, D) m
        self.time = env.t / sc.slots
        self.uav_tasks = v.active.sum(axis=2) / K                          # (E, U)
        self.eye = np.eye(U, dtype=np.float32)
        self.E, self.U, self.K, self.D = E, U, K, D
        self._e3 = np.arange(E)[:, None, None]
        self._e2, self._u2 = np.arange(E)[:, None], np.arange(U)[None, :]
        self._earlier = np.tri(U, k=-1, dtype=bool)[None]                 # [u, u'] = u' < u

    def _candidates(self, j: int):
        """For task slot j of every (env, UAV), per destination: the task's bits and deadline,
        the queue W, compute time s, full-band upload time u, and what admission would make
        of it there (`candidates`; admissible without the upload cap if
        cap_blind, and only where the destination is usable)."""
        v = self.view
        bits = v.bits[:, :, j, None]                                       # (E, U, 1)
        dl = v.deadline_s[:, :, j, None]
        work, n_up, cap = (x[self._e3, self.node] for x in (self.work, self.n_up, self.cap))
        serve = bits * self.cycles_per_bit / self.hz
        up = np.where(self.remote, bits / self.rate, 0.0)
        c = candidates(work, n_up, np.inf if self.cap_blind else cap, serve, up, dl, self.t0)
        return bits, dl, work, serve, up, c._replace(ok=c.ok & v.avail)

    def observe(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sub-step j: (obs (E, U, obs_dim) float32, allowed (E, U, D) bool, active (E, U))."""
        v, L, tau = self.view, self.layout, self.tau
        E, U, D = self.E, self.U, self.D
        active = v.active[:, :, j]
        bits, dl, work, serve, up, c = self._candidates(j)
        n_new, tcp, ok = c.n_new, c.t_cp, c.ok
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
        self._common(obs, L, j, active)
        return obs, self._allowed(active), active

    def observe_paper(self, j: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sub-step j under the paper observation (`paper_layout`): (obs, allowed, active) as
        `observe`. The queue and upload columns count the slot's earlier admissions."""
        v, L = self.view, self.paper_layout
        E, U, D = self.E, self.U, self.D
        active = v.active[:, :, j]
        work, n_up = (x[self._e3, self.node] for x in (self.work, self.n_up))
        f = np.empty((E, U, D, len(PAPER_DEST_FEATURES)), np.float32)
        f[..., 0] = v.avail
        f[..., 1] = self.rate_obs
        f[..., 2] = self.dist / self.region
        f[..., 3] = np.minimum(work / self.tau, CLIP)
        f[..., 4] = n_up / self.K
        f[..., 5] = self.cpu
        f[..., 6:] = self.kind
        f *= active[..., None, None]
        obs = np.zeros((E, U, L["agent"].stop), np.float32)
        obs[..., L["dest"]] = f.reshape(E, U, -1)
        self._common(obs, L, j, active)
        obs[..., L["position"]] = v.pos / self.region
        obs[..., L["area_waiting"]] = v.area_waiting[..., None] / self.K
        return obs, self._allowed(active), active

    def _common(self, obs: np.ndarray, L: dict, j: int, active: np.ndarray) -> None:
        """The parts both observations share: the task, the sub-step, the UAV's tasks this
        slot, t / T and the agent's id."""
        v = self.view
        bits, dl = v.bits[:, :, j], v.deadline_s[:, :, j]
        slack = np.where(active, dl - self.t0, 0.0) / self.slack_norm
        obs[..., L["task"]] = np.stack([active, bits / SIZE_REF, slack], -1)
        obs[..., L["substep"]] = j / self.K
        obs[..., L["uav_tasks"]] = self.uav_tasks[..., None]
        obs[..., L["time"]] = self.time
        obs[..., L["agent"]] = self.eye

    def _allowed(self, active: np.ndarray) -> np.ndarray:
        allowed = (self.view.avail & active[..., None]).copy()
        allowed[..., 0] = True                              # local: always (inactive: only it)
        return allowed

    def state(self, obs: np.ndarray) -> np.ndarray:
        """The critic's view of a sub-step under the derived observation: every agent's
        decision observation, every node's queue W / tau and admitted uploads / k_pull."""
        E = self.E
        return np.concatenate([obs.reshape(E, -1), np.minimum(self.work / self.tau, CLIP),
                               self.n_up / self.K], axis=1).astype(np.float32)

    def state_paper(self, j: int) -> np.ndarray:
        """The critic's view of sub-step j under the paper observation (`paper_state_layout`):
        the raw quantities once each, not every agent's copy of them (E, state_dim)."""
        v, E, U, K, N = self.view, self.E, self.U, self.K, self.work.shape[1]
        L = paper_state_layout(N, self.D, U)
        active = v.active[:, :, j]
        out = np.zeros((E, L["time"].stop), np.float32)
        out[:, L["node_queue"]] = np.minimum(self.work / self.tau, CLIP)
        out[:, L["node_uploads"]] = self.n_up / K
        out[:, L["node_cpu"]] = self.env_node_hz / CPU_REF
        links = np.stack([v.avail, self.rate_obs, self.dist / self.region], -1)
        out[:, L["links"]] = links.reshape(E, -1)
        slack = np.where(active, v.deadline_s[:, :, j] - self.t0, 0.0) / self.slack_norm
        uav = np.stack([active, v.bits[:, :, j] / SIZE_REF, slack, v.pos[..., 0] / self.region,
                        v.pos[..., 1] / self.region, v.area_waiting / K, self.uav_tasks], -1)
        out[:, L["uavs"]] = uav.reshape(E, -1)
        out[:, L["substep"]] = j / K
        out[:, L["time"]] = self.time
        return out

    def admit(self, j: int, choices: np.ndarray) -> np.ndarray:
        """Apply sub-step j's choices (E, U) in UAV order with the env's admission rule
        (`candidates`, `commit`); returns which were admitted (E, U). Inactive task slots change
        nothing.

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
            n = node[e, u]
            c = candidates(self.work[e, n], self.n_up[e, n], self.cap[e, n], serve[e, u],
                           up[e, u], dl[e, u], self.t0)
            commit(self.work, self.n_up, self.cap, (e, n), c, c.ok)
            admitted[e[c.ok], u[c.ok]] = True
        return admitted


def decide_slot(env: BatchedEnv | SlotDecisions, choose, observation: str = "derived"
                ) -> np.ndarray:
    """A slot's actions (E, U, k_pull) decided in sub-steps: `choose(j, obs, allowed, active,
    decisions)` returns sub-step j's destinations (E, U); `obs` is the `observation` ('derived',
    the default, or 'paper'). `env`: the env at a Step, or the slot's SlotDecisions already
    made (unused)."""
    d = env if isinstance(env, SlotDecisions) else SlotDecisions(env)
    layout_of(observation, d.D, d.U)                        # an unknown name stops here
    observe = d.observe if observation == "derived" else d.observe_paper
    out = np.zeros((d.E, d.U, d.K), np.int64)
    for j in range(d.n_substeps):
        obs, allowed, active = observe(j)
        c = np.where(active, choose(j, obs, allowed, active, d), 0)
        d.admit(j, c)
        out[:, :, j] = c
    return out


def _node_distances(env: BatchedEnv) -> np.ndarray:
    """(E, U, D) 3-D distance from each UAV to the node of each of its destinations (0 for
    local): the other UAVs fly at the same altitude, the stations at their own heights."""
    w, sc = env.world, env.scenario
    pos = env.pos
    U = env.n_agents
    d_uu = np.sqrt(((pos[:, :, None] - pos[:, None]) ** 2).sum(axis=-1))
    st = w.station_xyz
    hor2 = ((pos[:, :, None] - st[None, None, :, :2]) ** 2).sum(axis=-1)
    d_st = np.sqrt(hor2 + (st[None, None, :, 2] - sc.uav_altitude_m) ** 2)
    to_node = np.concatenate([d_uu, d_st], axis=2)                          # (E, U, N)
    node = np.broadcast_to(w.dest_node, (env.n_envs, U, env.n_dest))
    return np.take_along_axis(to_node, node, axis=2)
