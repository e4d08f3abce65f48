"""The batched IAGCN simulator (model.md §1-7): n_envs episodes advanced together with numpy arrays.

One step is one slot of every episode. Order of events in a slot t (time t0 = t * tau):
  1. the tasks each UAV pulled at t0 are dispatched to the destinations in `actions`; each
     task's completion time is known at once (Eq. 14, 19); it succeeds iff it is admitted
     (model.md §3), otherwise it is dropped at dispatch, `late` (its own t_cp > deadline) or
     `rejected` (it would meet its deadline, but its share of the band would make an upload
     admitted before it at that node late), and uses no node, bandwidth or energy;
  2. nodes work for tau seconds, UAVs fly toward their assigned area (flight energy, Eq. 4-6);
  3. at an epoch boundary the assigner reassigns UAVs to areas (large timescale);
  4. tasks arrived by the next slot are queued; every UAV inside its assigned area (Eq. 8) pulls
     up to k_pull tasks from the head of that area's FIFO queue, skipping expired ones.
All episodes have the same length and end together; a finished episode resets itself.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Union

import numpy as np
import pandas as pd
from numba import njit

from lain.assigners import Assigner, EpochView, nearest_area, resolve_assigner
from lain.channel import ground_gain, spectral_efficiency, station_gain
from lain.config import Scenario
from lain.decision_kernels import EXACT, admit_task
from lain.decisions import RATE_REF, SIZE_REF, named_slices
from lain.outcomes import OUTCOMES   # where tasks end: the metrics' share_* columns
from lain.world import TaskDraw, World, draw_tasks

__all__ = ["BatchedEnv", "Step", "SlotView", "STATUS", "OUTCOMES", "Assigner", "nearest_area", "run", "obs_layout"]

# Task states; WAITING becomes EXPIRED or PENDING when the episode ends. An expired task is
# also `unserved` (ledger column) when no UAV was inside its area while it could be pulled.
WAITING, SUCCEEDED, LATE, REJECTED, EXPIRED, PENDING = range(6)
STATUS = ("waiting", "succeeded", "late", "rejected", "expired", "pending")


@dataclass
class Step:
    obs: np.ndarray          # (E, U, obs_dim) float32
    state: np.ndarray        # (E, state_dim) float32
    action_mask: np.ndarray  # (E, U, k_pull, n_dest) bool; an empty task slot allows only 0
    active: np.ndarray       # (E, U, k_pull) bool: the slot holds a task
    reward: np.ndarray       # (E, U) float32, reward of the step that produced this Step
    done: np.ndarray         # (E,) bool: that step ended the episode (obs is the next one's)
    task_reward: np.ndarray | None = None   # (E, U, k_pull) float32: that step's reward per
                             # pulled task, -alpha E + gamma S (Eq. 38); sums to `reward`


@dataclass
class SlotView:
    """A read-only snapshot of one slot for rule-based offloaders and references."""
    now_s: float
    active: np.ndarray       # (E, U, K) the slot holds a task
    bits: np.ndarray         # (E, U, K) task sizes (0 where empty)
    deadline_s: np.ndarray   # (E, U, K) (-inf where empty)
    se: np.ndarray           # (E, U, N) log2(1 + SNR) from each UAV to each node
    work_s: np.ndarray       # (E, N) remaining work of each node at the slot start
    avail: np.ndarray        # (E, U, D) action usable (local, UAVs in range, stations)
    dest_node: np.ndarray    # (U, D) node of action a for UAV u
    node_hz: np.ndarray      # (N,)
    node_kappa: np.ndarray   # (N,)
    pos: np.ndarray          # (E, U, 2)
    area_waiting: np.ndarray  # (E, U) valid tasks left in the UAV's area queue after the pull


def obs_layout(n_areas: int, n_dest: int, k_pull: int) -> dict[str, slice]:
    """The named parts of an agent's observation, in order (the one place it is written):
    position (x, y) / region; inside its assigned area; t / T; its area's valid waiting tasks /
    k_pull; assigned area one-hot (M); per destination: usable (the mask), the link's rate alone
    on its band, B log2(1 + SNR) / RATE_REF (0 for local), the node's remaining work W / tau
    capped at 10; per task slot: present, size / SIZE_REF, time to deadline / (tau x max relative
    deadline). Rate and size are on fixed scales, not the scenario's, so that one policy can serve
    settings of other bandwidths and task sizes and tell them apart. The critic's state is
    every agent's observation, then every node's W / tau, every area's waiting tasks / k_pull
    and t / T (`BatchedEnv.state_layout`)."""
    return named_slices([("position", 2), ("inside", 1), ("time", 1), ("area_waiting", 1),
                    ("area", n_areas), ("dest_usable", n_dest), ("dest_rate", n_dest),
                    ("dest_work", n_dest), ("task_present", k_pull), ("task_size", k_pull),
                    ("task_slack", k_pull)])


def run(env: "BatchedEnv", offloader, progress: bool = False, episode: int = 0) -> pd.DataFrame:
    """One episode of every env in the batch with `offloader` ((env, step) -> actions): episode
    number `episode` (default 0, so repeated calls, on any env of the same scenario and seed,
    play the same episodes). Returns that episode's metrics rows (one per env)."""
    from tqdm.auto import tqdm
    step = env.reset(episode)
    for _ in tqdm(range(env.scenario.slots), disable=not progress, desc="evaluate", leave=False):
        step = env.step(offloader(env, step))
    return env.metrics().tail(env.n_envs).reset_index(drop=True)   # the episode just played


class BatchedEnv:
    """n_envs episodes of one scenario. See the module docstring for a slot's order of events."""

    def __init__(self, scenario: Scenario, n_envs: int = 1, seed: int = 0,
                 assigner: Union[str, Assigner, None] = None, ledger: bool = False,
                 masked: str = "raise", episode_ids=None):
        """masked: what a masked destination in `actions` does. "raise" (default): ValueError
        naming the env, UAV, task slot and the allowed destinations. "local": the choice is
        replaced by 0 (local, always allowed) and counted per (env, UAV) in `masked_replaced`
        (empty task slots included: they allow only 0). The PettingZoo wrapper uses "local".

        episode_ids: which episode stream each env plays (default: env i plays stream i).
        Episodes are drawn per (seed, stream, episode), so `np.tile(np.arange(16), C)` plays
        the same 16 episodes C times side by side (e.g. C candidate rules compared on the same
        episodes in one batch)."""
        if n_envs < 1:
            raise ValueError(f"n_envs: must be >= 1, got {n_envs}")
        ids = np.arange(n_envs) if episode_ids is None else np.asarray(episode_ids, np.int64)
        if ids.shape != (n_envs,) or (ids < 0).any():
            raise ValueError(f"episode_ids: must be {n_envs} non-negative integers, got "
                             f"shape {ids.shape}")
        self.episode_ids = ids
        if masked not in ("raise", "local"):
            raise ValueError(f"masked: must be 'raise' or 'local', got {masked!r}")
        self.masked = masked
        self.scenario = sc = scenario
        self.world = World.from_scenario(sc)
        self.n_envs, self.seed, self.keep_ledger = int(n_envs), int(seed), bool(ledger)
        self.assigner = resolve_assigner(assigner, sc)
        self.n_agents, self.k_pull, self.n_dest = sc.n_uavs, sc.k_pull, sc.n_dest
        self.n_areas, self.n_nodes = sc.n_areas, sc.n_nodes
        self.obs_layout = obs_layout(self.n_areas, self.n_dest, self.k_pull)
        self.obs_dim = self.obs_layout["task_slack"].stop
        self.state_layout = named_slices([("observations", self.n_agents * self.obs_dim),
                                          ("node_work", self.n_nodes),
                                          ("area_waiting", self.n_areas), ("time", 1)])
        self.state_dim = self.state_layout["time"].stop
        self.episode = -1
        self._metrics: list[pd.DataFrame] = []
        self._ledgers: list[pd.DataFrame] = []
        self._insides: list[pd.DataFrame] = []
        self._slack_norm = sc.slot_s * sc.task.deadline_slots_max

    # --- episode boundaries ---------------------------------------------------------------
    def reset(self, episode: int | None = None) -> Step:
        """Start an episode of every env: the next one, or episode number `episode` (episodes
        are drawn per (seed, env index, episode), so the same number gives the same episodes)."""
        if episode is not None:
            if episode < 0:
                raise ValueError(f"episode: must be >= 0, got {episode}")
            self.episode = int(episode) - 1
        self._start_episode()
        self._task_reward = np.zeros((self.n_envs, self.n_agents, self.k_pull), np.float32)
        return self._observe(np.zeros((self.n_envs, self.n_agents), np.float32),
                             np.zeros(self.n_envs, bool))

    def _start_episode(self) -> None:
        sc, E, U, M = self.scenario, self.n_envs, self.n_agents, self.n_areas
        self.episode += 1
        self.tasks: TaskDraw = draw_tasks(sc, self.seed, self.episode_ids, self.episode)
        C = self.tasks.size_bits.shape[2]
        if self.keep_ledger:                              # per-task outcome, for ledger()
            self.status = np.zeros((E, M, C), np.int8)
            self.dest = np.full((E, M, C), -1, np.int16)
            self.dispatcher = np.full((E, M, C), -1, np.int16)
            self.t_cp = np.full((E, M, C), np.nan)
            self.dispatch_s = np.full((E, M, C), np.nan)
        self.inside_log = np.zeros((E, sc.slots, M), np.int16)   # UAVs inside each area
        self.head = np.zeros((E, M), np.int64)
        self.pos = self.tasks.start_xy.copy()
        self.work = np.zeros((E, self.n_nodes))        # remaining work W(t), seconds
        self.t = 0
        self._se = None                                   # channel cache, filled by _channel
        self._moved = np.ones(E, bool)
        self._e = np.arange(E)
        self.acc = {k: np.zeros(E) for k in ("energy_fly_j", "energy_proc_j", "n_succeeded",
                                             "bits_succeeded", "latency_sum_s", "episode_reward",
                                             "n_late", "n_rejected")}
        self._earlier = np.tril(np.ones((U, U), bool), k=-1)      # u' < u
        self._eye_m = np.eye(M, dtype=np.float32)
        self.target = np.zeros((E, U), np.int64)
        self.target = self.assigner(self.epoch_view())
        self._pull()

    def _finish_episode(self) -> None:
        sc, tk = self.scenario, self.tasks
        end = sc.slots * sc.slot_s
        # Never dispatched: before the head an area's tasks were pulled or skipped as expired;
        # from the head on they wait: pending if their deadline is still ahead, else expired.
        i = np.arange(tk.size_bits.shape[2])[None, None]
        queued = (i >= self.head[..., None]) & (i < tk.n_tasks[..., None])
        n_pending = (queued & (tk.deadline_s > end)).sum(axis=(1, 2))
        a = self.acc
        n_tasks = tk.n_tasks.sum(axis=1)
        n_expired = n_tasks - a["n_succeeded"] - a["n_late"] - a["n_rejected"] - n_pending
        real = i < tk.n_tasks[..., None]
        unserved = real & self._unserved_window() & (tk.deadline_s <= end)
        n_unserved = unserved.sum(axis=(1, 2))
        if self.keep_ledger:
            waiting = real & (self.status == WAITING)
            self.status[waiting & (tk.deadline_s <= end)] = EXPIRED
            self.status[waiting & (tk.deadline_s > end)] = PENDING
            self.unserved = unserved
        energy = a["energy_fly_j"] + a["energy_proc_j"]
        n_succ = a["n_succeeded"]
        with np.errstate(invalid="ignore", divide="ignore"):
            row = {
                "env": self._e, "episode": np.full(self.n_envs, self.episode), "seed": self.seed,
                "n_tasks": n_tasks, "n_succeeded": n_succ.astype(np.int64),
                "n_late": a["n_late"].astype(np.int64),
                "n_rejected": a["n_rejected"].astype(np.int64),
                "n_expired": n_expired.astype(np.int64), "n_unserved": n_unserved,
                "n_pending": n_pending,
                "bits_succeeded": a["bits_succeeded"], "energy_fly_j": a["energy_fly_j"],
                "energy_proc_j": a["energy_proc_j"], "energy_j": energy,
                "energy_efficiency_bit_per_j": a["bits_succeeded"] / energy,
                "completion_ratio": n_succ / np.maximum(n_tasks, 1),
                "avg_latency_s": np.where(n_succ > 0, a["latency_sum_s"] / np.maximum(n_succ, 1),
                                          np.nan),
                "episode_reward": a["episode_reward"],
            }
            counts = (n_succ, a["n_late"], a["n_rejected"], n_unserved, n_expired - n_unserved,
                      n_pending)
            row.update({f"share_{k}": c / np.maximum(n_tasks, 1)
                        for k, c in zip(OUTCOMES, counts)})
        self._metrics.append(pd.DataFrame(row))
        if self.keep_ledger:
            self._ledgers.append(self._ledger_frame())
            E, T, M = self.inside_log.shape
            e, t, m = np.meshgrid(self._e, np.arange(T), np.arange(M), indexing="ij")
            self._insides.append(pd.DataFrame({
                "env": e.ravel(), "episode": self.episode, "slot": t.ravel(), "area": m.ravel(),
                "n_inside": self.inside_log.ravel()}))

    def _unserved_window(self) -> np.ndarray:
        """(E, M, C) bool: no UAV was inside the task's area at any slot at which it could be
        pulled (from its arrival slot to the last slot that starts before its deadline)."""
        sc, tk = self.scenario, self.tasks
        return _no_uav_in_window(tk.arrival_slot, tk.deadline_s, self.inside_log, sc.slot_s)

    # --- the slot -------------------------------------------------------------------------
    def step(self, actions) -> Step:
        chosen = self._check_actions(actions)
        reward = self._dispatch(chosen)
        self._advance()
        done = self.t >= self.scenario.slots
        if done:
            self._finish_episode()
            self._start_episode()
        else:
            if self.t % self.scenario.epoch_slots == 0:
                self.target = self.assigner(self.epoch_view())
            self._pull()
        return self._observe(reward, np.full(self.n_envs, done))

    def _check_actions(self, actions) -> np.ndarray:
        """The chosen action index of every pulled task (1-D, in pull order), validated."""
        a = np.asarray(actions)
        shape = (self.n_envs, self.n_agents, self.k_pull)
        if a.shape != shape:
            raise ValueError(f"actions: expected shape {shape}, got {a.shape}")
        if not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions: expected integers, got {a.dtype}")
        if a.size and (a.min() < 0 or a.max() >= self.n_dest):
            raise ValueError(f"actions: destinations must be in [0, {self.n_dest})")
        if self.masked == "local":
            allowed = np.take_along_axis(self._mask, a[..., None].astype(np.int64), axis=3)[..., 0]
            self.masked_replaced = (~allowed).sum(axis=2)
            a = np.where(allowed, a, 0)
        chosen = a.reshape(-1)[self._act_idx].astype(np.int64)
        ok = self._avail.reshape(-1)[self._act_eu * self.n_dest + chosen]
        if not ok.all():
            i = self._act_idx[np.flatnonzero(~ok)[0]]
            e, u, j = np.unravel_index(i, shape)
            allowed = np.flatnonzero(self._mask[e, u, j]).tolist()
            raise ValueError(f"actions: env {e}, UAV {u}, task slot {j} at slot {self.t}: "
                             f"destination {a[e, u, j]} is masked (allowed: {allowed}); "
                             "BatchedEnv(..., masked='local') replaces masked choices by local")
        return chosen

    def _dispatch(self, chosen: np.ndarray) -> np.ndarray:
        """Completion time, success and energy of every pulled task; FIFO per node (model.md §3).

        Works on 1-D arrays over the pulled tasks only (in (env, UAV, task slot) order).
        """
        sc, w = self.scenario, self.world
        E, U, N = self.n_envs, self.n_agents, self.n_nodes
        e, u, eu = self._act_e, self._act_u, self._act_eu
        node = w.dest_node.reshape(-1)[u * self.n_dest + chosen]
        key = e * N + node                                   # (env, node) queue id
        se = self._se.reshape(-1)[eu * N + node]
        bits = self._act_bits
        cycles = bits * sc.task.cycles_per_bit
        serve = cycles / w.node_hz[node]                     # d c / f: the task's compute time
        # Upload time with the node's whole band; with n admitted uploads each takes n times it.
        full_up = np.where(node != u, bits / (sc.channel.bandwidth_hz * se), 0.0)
        t0 = self.t * sc.slot_s
        # Eq. 20: a node's queue is compute only; an admitted task adds its d c / f to W.
        self.work = self.work.copy()
        t_cp, ok, n_up = _admit(self._act_idx, E, U, self.k_pull, key, full_up, serve,
                                self._act_deadline, t0, self.work.reshape(-1))
        upload = full_up * n_up[key]
        # Energy of succeeded tasks only (late ones are dropped at dispatch and cost nothing).
        energy = np.where(ok, w.node_kappa[node] * w.node_hz[node] ** 2 * cycles
                          + sc.channel.tx_power_w * upload, 0.0)
        e_agent = np.bincount(eu, weights=energy, minlength=E * U).reshape(E, U)
        s_agent = np.bincount(eu, weights=ok, minlength=E * U).reshape(E, U)
        reward = (-sc.reward.alpha * e_agent + sc.reward.gamma * s_agent).astype(np.float32)
        per_task = np.zeros(E * U * self.k_pull, np.float32)
        per_task[self._act_idx] = -sc.reward.alpha * energy + sc.reward.gamma * ok
        self._task_reward = per_task.reshape(E, U, self.k_pull)
        late = ~ok & (t_cp > self._act_deadline)
        if self.keep_ledger:
            ti = self._act_task
            self.status.reshape(-1)[ti] = np.where(ok, SUCCEEDED, np.where(late, LATE, REJECTED))
            self.dest.reshape(-1)[ti] = node
            self.dispatcher.reshape(-1)[ti] = u
            self.t_cp.reshape(-1)[ti] = t_cp
            self.dispatch_s.reshape(-1)[ti] = t0
        a = self.acc
        a["energy_proc_j"] += e_agent.sum(axis=1)
        n_ok = s_agent.sum(axis=1)
        a["n_succeeded"] += n_ok
        n_late = np.bincount(e, weights=late, minlength=E)
        a["n_late"] += n_late
        a["n_rejected"] += np.bincount(e, minlength=E) - n_ok - n_late
        a["bits_succeeded"] += np.bincount(e, weights=np.where(ok, bits, 0.0), minlength=E)
        a["latency_sum_s"] += np.bincount(e, weights=np.where(ok, t_cp - self._act_arrival, 0.0),
                                          minlength=E)
        a["episode_reward"] += reward.mean(axis=1)
        return reward

    def _advance(self) -> None:
        """Nodes work tau seconds; UAVs fly straight toward their area, then hover (model.md §8)."""
        sc, w = self.scenario, self.world
        tau = sc.slot_s
        self.work = np.maximum(self.work - tau, 0.0)
        goal = self._goal_point()
        delta = goal - self.pos
        dist = np.sqrt((delta ** 2).sum(axis=-1))
        step = np.minimum(dist, w.speed * tau)
        move_t = step / w.speed
        f = sc.flight
        self.acc["energy_fly_j"] += (tau * w.p_hov_w + move_t * (w.speed / f.v_max)
                                     * (f.p_max_w - f.p_stop_w)).sum(axis=1)
        moving = step > 0
        if moving.any():
            frac = np.divide(step, dist, out=np.zeros_like(dist), where=moving)
            self.pos = self.pos + delta * frac[..., None]
            self._moved = moving.any(axis=1)
        else:
            self._moved = np.zeros(self.n_envs, bool)
        self.t += 1

    def _goal_point(self) -> np.ndarray:
        """The nearest point of the assigned disc (just inside its rim): stop once inside."""
        c = self.world.area_xy[self.target]
        r = self.world.area_r[self.target] * (1 - 1e-9)
        d = self.pos - c
        dist = np.sqrt((d ** 2).sum(axis=-1))
        scale = np.where(dist > r, r / np.maximum(dist, 1e-12), 1.0)
        return c + d * scale[..., None]

    def inside(self) -> np.ndarray:
        """(E, U) bool: the UAV is inside its assigned area (Eq. 8, z^r = 1)."""
        c = self.world.area_xy[self.target]
        r = self.world.area_r[self.target]
        return ((self.pos - c) ** 2).sum(axis=-1) <= r ** 2

    def epoch_view(self) -> EpochView:
        """What an assigner reads at an epoch boundary (lain.assigners.EpochView)."""
        return EpochView(self.scenario, self.world, self.t, self.pos, self.work, self.target,
                         self.queued_tasks)

    def slot_view(self) -> "SlotView":
        """What a rule-based offloader may read at this slot (dense (E, U, K) task arrays)."""
        E, U, K = self.n_envs, self.n_agents, self.k_pull
        bits = np.zeros(E * U * K)
        dl = np.full(E * U * K, -np.inf)
        bits[self._act_idx], dl[self._act_idx] = self._act_bits, self._act_deadline
        return SlotView(now_s=self.t * self.scenario.slot_s, active=self._active,
                        bits=bits.reshape(E, U, K), deadline_s=dl.reshape(E, U, K),
                        se=self._se, work_s=self.work, avail=self._avail,
                        dest_node=self.world.dest_node, node_hz=self.world.node_hz,
                        node_kappa=self.world.node_kappa, pos=self.pos,
                        area_waiting=np.take_along_axis(self._queue_len, self.target, axis=1))

    def _waiting(self):
        """Every area queue's index range now and which tasks in it are valid (not expired).

        An area's queue is the index range [start, hi) of its arrival-ordered tasks (hi: arrived
        by t0; start: past the last task pulled and past tasks too old to be valid). Returns
        (start (E*M,), flat task index (E*M, width), valid (E*M, width))."""
        sc, tk = self.scenario, self.tasks
        E, M = self.n_envs, self.n_areas
        C = tk.size_bits.shape[2]
        fi = tk.first_idx
        lo = fi[:, :, max(self.t - sc.task.deadline_slots_max + 1, 0)]   # older ones expired
        hi = fi[:, :, self.t + 1].reshape(-1)
        start = np.maximum(self.head, lo).reshape(-1)
        width = max(1, int((hi - start).max()))
        idx = start[:, None] + np.arange(width)
        flat = np.arange(E * M)[:, None] * C + np.minimum(idx, C - 1)
        valid = (idx < hi[:, None]) & (tk.deadline_s.reshape(-1)[flat] > self.t * sc.slot_s)
        return start, flat, valid

    def queued_tasks(self, max_n: int | None = None):
        """The valid tasks waiting in each area's queue now (arrived, not pulled, not expired),
        oldest first: (bits, arrival_s, deadline_s, weight), each (E, M, n), weight 1 for a task
        and 0 for padding. n is the longest queue's count (every waiting task), or max_n: then
        each area's first max_n."""
        sc, tk = self.scenario, self.tasks
        E, M = self.n_envs, self.n_areas
        _, flat, valid = self._waiting()
        rank = np.cumsum(valid, axis=1) - 1
        n = max(1, int(valid.sum(axis=1).max()) if max_n is None else int(max_n))
        r, c = np.nonzero(valid & (rank < n))
        ti = flat[r, c]
        out = np.zeros((4, E * M, n))
        out[:, r, rank[r, c]] = (tk.size_bits.reshape(-1)[ti],
                                 tk.arrival_slot.reshape(-1)[ti] * sc.slot_s,
                                 tk.deadline_s.reshape(-1)[ti], np.ones(ti.size))
        return tuple(x.reshape(E, M, n) for x in out)

    # --- pulling tasks from the area queues ------------------------------------------------
    def _pull(self) -> None:
        """Every UAV inside its area takes up to k_pull valid tasks from the queue's head.

        Tasks in a queue's range whose deadline has passed are skipped (they expire). UAVs of
        one area take consecutive blocks of k_pull valid tasks in UAV index order.
        """
        tk, sc = self.tasks, self.scenario
        E, U, M, K = self.n_envs, self.n_agents, self.n_areas, self.k_pull
        fi = tk.first_idx
        lo = fi[:, :, max(self.t - sc.task.deadline_slots_max + 1, 0)]   # older ones expired
        inside = self.inside()
        active = np.zeros((E, U, K), bool)
        task = np.zeros((E, U, K), np.int64)
        self._queue_len = np.zeros((E, M))
        _pull_queues(np.maximum(self.head, lo), fi[:, :, self.t + 1], tk.deadline_s,
                     self.t * sc.slot_s, self.target, inside, self.head, active, task,
                     self._queue_len, self.inside_log[:, self.t])
        act_idx = np.flatnonzero(active)
        eu = act_idx // K
        self._act_task = task.reshape(-1)[act_idx]                        # flat (e, m, i)
        self._active, self._act_idx = active, act_idx
        self._act_e, self._act_eu, self._act_u = act_idx // (U * K), eu, eu % U
        ti = self._act_task
        self._act_bits = tk.size_bits.reshape(-1)[ti]
        self._act_deadline = tk.deadline_s.reshape(-1)[ti]
        self._act_arrival = tk.arrival_slot.reshape(-1)[ti] * sc.slot_s
        self._channel()

    def _channel(self) -> None:
        """Per UAV and node: spectral efficiency (Eq. 9-12) and availability for this slot.

        Recomputed only for the envs where a UAV moved (hovering keeps the channel)."""
        sc, w = self.scenario, self.world
        ch = sc.channel
        U, B = self.n_agents, sc.n_tbs
        envs = np.flatnonzero(self._moved) if self._se is not None else self._e
        if envs.size == 0:
            return
        xy = self.pos[envs]
        d_uu = np.sqrt(((xy[:, :, None] - xy[:, None]) ** 2).sum(axis=-1))   # same altitude
        st = w.station_xyz
        hor = np.sqrt(((xy[:, :, None] - st[None, None, :, :2]) ** 2).sum(axis=-1))
        dz = st[None, None, :, 2] - sc.uav_altitude_m
        gain = np.empty((envs.size, U, self.n_nodes))
        gain[:, :, :U] = ground_gain(d_uu, ch.g0_db)
        gain[:, :, U:] = station_gain(hor, dz, ch, B)
        if self._se is None:
            self._se = np.empty((self.n_envs, U, self.n_nodes))
            self._avail = np.ones((self.n_envs, U, self.n_dest), bool)
        self._se[envs] = spectral_efficiency(ch.tx_power_w, gain, w.noise_w)
        # Availability per action index: local always, other UAVs within range, stations always.
        reach = d_uu <= sc.uav_range_m
        self._avail[envs, :, 1:U] = np.take_along_axis(
            reach, np.broadcast_to(w.dest_node[:, 1:U], (envs.size, U, U - 1)), axis=2)

    # --- observation ------------------------------------------------------------------------
    def _observe(self, reward: np.ndarray, done: np.ndarray) -> Step:
        """Per-agent features, scaled to about [0, 1] (`obs_layout`; docs/model.md §10)."""
        sc, w = self.scenario, self.world
        E, U, K, D = self.n_envs, self.n_agents, self.k_pull, self.n_dest
        tau = sc.slot_s
        # obs lives inside the state buffer (state = all observations + global extras).
        state = np.empty((E, self.state_dim), np.float32)
        L, G = self.obs_layout, self.state_layout
        obs = state[:, G["observations"]].reshape(E, U, self.obs_dim)
        obs[:, :, L["position"]] = self.pos / sc.region_m
        obs[:, :, L["inside"]] = self.inside()[..., None]
        obs[:, :, L["time"]] = self.t / sc.slots
        obs[:, :, L["area_waiting"]] = np.take_along_axis(self._queue_len, self.target,
                                                          axis=1)[..., None] / K
        obs[:, :, L["area"]] = self._eye_m[self.target]
        obs[:, :, L["dest_usable"]] = self._avail
        se = np.take_along_axis(self._se, np.broadcast_to(w.dest_node, (E, U, D)), axis=2)
        se[:, :, 0] = 0.0                                             # local: no link
        obs[:, :, L["dest_rate"]] = se * (sc.channel.bandwidth_hz / RATE_REF)
        obs[:, :, L["dest_work"]] = np.minimum(self.work[:, w.dest_node] / tau, 10.0)
        task = np.zeros((3, E * U * K), np.float32)
        task[0, self._act_idx] = 1.0
        task[1, self._act_idx] = self._act_bits / SIZE_REF
        task[2, self._act_idx] = (self._act_deadline - self.t * tau) / self._slack_norm
        task = task.reshape(3, E, U, K)
        for i, name in enumerate(("task_present", "task_size", "task_slack")):
            obs[:, :, L[name]] = task[i]
        state[:, G["node_work"]] = np.minimum(self.work / tau, 10.0)
        state[:, G["area_waiting"]] = self._queue_len / K
        state[:, G["time"]] = self.t / sc.slots
        mask = self._active[..., None] & self._avail[:, :, None, :]
        mask[..., 0] = True                                           # local is always allowed
        self._mask = mask
        return Step(obs, state, mask, self._active, reward, done, self._task_reward)

    # --- results -----------------------------------------------------------------------------
    def metrics(self) -> pd.DataFrame:
        """One row per finished episode (energy efficiency, completion ratio, latency, ...)."""
        if not self._metrics:
            return pd.DataFrame(columns=["env", "episode", "energy_efficiency_bit_per_j",
                                         "completion_ratio", "avg_latency_s", "energy_j"])
        return pd.concat(self._metrics, ignore_index=True)

    def ledger(self) -> pd.DataFrame:
        """One row per task of every finished episode (requires ledger=True)."""
        if not self.keep_ledger:
            raise RuntimeError("ledger: this env was made with ledger=False")
        if not self._ledgers:
            return pd.DataFrame()
        return pd.concat(self._ledgers, ignore_index=True)

    def inside_counts(self) -> pd.DataFrame:
        """Per finished episode, slot and area: how many UAVs were inside it (ledger=True)."""
        if not self.keep_ledger:
            raise RuntimeError("inside_counts: this env was made with ledger=False")
        return pd.concat(self._insides, ignore_index=True) if self._insides else pd.DataFrame()

    def node_names(self) -> list[str]:
        U, B = self.n_agents, self.scenario.n_tbs
        return [f"uav{i}" for i in range(U)] + [f"tbs{b}" for b in range(B)] + ["abs"]

    def _ledger_frame(self) -> pd.DataFrame:
        tk, sc = self.tasks, self.scenario
        E, M, C = self.status.shape
        real = np.arange(C)[None, None] < tk.n_tasks[..., None]
        e, m, i = np.nonzero(real)
        names = np.array(self.node_names() + ["none"])
        dest = self.dest[e, m, i]
        disp = self.dispatcher[e, m, i]
        return pd.DataFrame({
            "env": e, "episode": self.episode, "area": m,
            "task_id": (np.cumsum(tk.n_tasks, axis=1) - tk.n_tasks)[e, m] + i,   # per episode
            "arrival_s": tk.arrival_slot[e, m, i] * sc.slot_s, "deadline_s": tk.deadline_s[e, m, i],
            "size_bits": tk.size_bits[e, m, i], "cycles_per_bit": sc.task.cycles_per_bit,
            "dispatcher": names[np.where(disp >= 0, disp, len(names) - 1)],
            "destination": names[np.where(dest >= 0, dest, len(names) - 1)],
            "dispatch_s": self.dispatch_s[e, m, i], "t_cp_s": self.t_cp[e, m, i],
            "status": np.array(STATUS)[self.status[e, m, i]],
            "unserved": self.unserved[e, m, i],
        })


@njit(**EXACT)
def _admit(act_idx, E, U, K, key, full_up, serve, deadline, t0, work):
    """FIFO admission per node with bandwidth shares that agree with it (model.md §3, Eq. 19-20).

    The pulled tasks (1-D, in (env, UAV, task slot) order; act_idx their flat (e, u, j) index)
    join their node's queue (`key`: env * N + node) in (task slot, UAV index) order: every UAV's
    first task, then every UAV's second, ... With n uploads admitted at the node, each has the
    share B / n, so task j's completion is
        t_cp_j = t0 + n u_j + W_j + s_j        (Eq. 19; u_j = d_j / (B se_j), 0 if local)
    with W_j the node's compute queue when its turn comes (Eq. 20: W at the slot start plus the
    compute s_i = d_i c / f of the tasks admitted before it; uploads do not occupy the CPU).
    Task j is admitted iff, counting it, it and every upload admitted before it still meet their
    deadlines: t_cp_j <= D_j and n' u_i + (t0 + W_i + s_i) <= D_i for those i, n' = n + [j
    uploads] (earlier tasks' W does not change, only their share shrinks); the second condition
    is kept per queue as a cap on n, the least (D_i - t0 - W_i - s_i) / u_i over its admitted
    uploads. So the admitted set is consistent with its shares: every admitted task meets its
    deadline with the final n (each admission re-checked all earlier ones at that n, and later
    local tasks leave n alone), and a rejected task could not join the admitted tasks before it,
    at the share it would get, without one of them (or itself) missing its deadline (the shares
    only shrink as n grows). A rejected task's recorded t_cp is the one it would have had.

    The rule itself is lain.decision_kernels.admit_task; this is the order it is applied in.
    Queues are independent, so one pass over the tasks in (env, task slot, UAV) order keeps each
    queue's order. `work` (E * N) is updated in place with the admitted compute. Returns
    (t_cp, admitted, admitted uploads per queue)."""
    n = key.size
    Q = work.size
    t_cp, ok = np.empty(n), np.zeros(n, np.bool_)
    n_adm = np.zeros(Q)
    cap = np.full(Q, np.inf)
    base = np.empty(n)
    pos = np.full(E * U * K, -1, np.int64)              # (e, u, j) -> its place in the arrays
    for i in range(n):
        pos[act_idx[i]] = i
    for e in range(E):
        for j in range(K):
            for u in range(U):
                i = pos[(e * U + u) * K + j]
                if i < 0:
                    continue
                t_cp[i], base[i], _, ok[i] = admit_task(key[i], serve[i], full_up[i],
                                                        deadline[i], t0, work, n_adm, cap, True)
    for i in range(n):                  # the final share count of the admitted tasks' queue
        if ok[i]:
            t_cp[i] = base[i] + n_adm[key[i]] * full_up[i]
    return t_cp, ok, n_adm


@njit(cache=True, error_model="numpy")
def _pull_queues(start, hi, deadline, now, target, inside, head, active, task, left,
                 n_inside):
    """BatchedEnv._pull per area queue: the valid tasks of [start, hi) (deadline after now),
    oldest first, go to the UAVs inside the area in UAV order, k_pull each. Writes the pulled
    tasks (active, flat task index (E, U, K)), the queue's new head (past the last task
    pulled), its valid tasks left and the number of UAVs inside (E, M)."""
    E, U, K = active.shape
    M, C = deadline.shape[1], deadline.shape[2]
    valid = np.empty(C, np.int64)
    for e in range(E):
        for m in range(M):
            n = 0
            for i in range(start[e, m], hi[e, m]):
                if deadline[e, m, i] > now:
                    valid[n] = i
                    n += 1
            taken = 0
            uavs = 0
            for u in range(U):
                if not inside[e, u] or target[e, u] != m:
                    continue
                uavs += 1
                for k in range(K):
                    if taken == n:
                        break
                    active[e, u, k] = True
                    task[e, u, k] = (e * M + m) * C + valid[taken]
                    taken += 1
            if taken > 0:
                head[e, m] = valid[taken - 1] + 1
            left[e, m] = n - taken
            n_inside[e, m] = uavs


@njit(cache=True, error_model="numpy")
def _no_uav_in_window(arrival, deadline, inside_log, tau):
    """(E, M, C): no UAV inside the task's area from its arrival slot to the last slot that
    starts before its deadline (padding: arrival T, deadline -inf: an empty window)."""
    E, M, C = arrival.shape
    T = inside_log.shape[1]
    cs = np.zeros((T + 1, M), np.int64)
    out = np.zeros((E, M, C), np.bool_)
    for e in range(E):
        for t in range(T):
            for m in range(M):
                cs[t + 1, m] = cs[t, m] + inside_log[e, t, m]
        for m in range(M):
            for i in range(C):
                first = min(arrival[e, m, i], T)
                dl = deadline[e, m, i]
                due = int(np.ceil((dl if np.isfinite(dl) else 0.0) / tau - 1e-9))
                last = min(max(due, first), T)
                out[e, m, i] = cs[last, m] == cs[first, m]
    return out
