"""The rollout a training update learns from, the reward its decisions are credited with, and GAE.

A rollout holds one episode of each of the n_envs parallel episodes, one step per sub-step of
per-task decisions (lain.decisions: every UAV's j-th task of a slot decided together), stored
time-major (T, E, ...) as CPU tensors. The diffusion actor's noise is stored with the actions so
that the update re-evaluates every policy on exactly the latent the action was drawn with.

The reward: the env rewards each pulled task once the slot is admitted, -alpha E + gamma S of
that task (Eq. 38; lain/env.py `BatchedEnv._dispatch`, `Step.task_reward`). The decision of
sub-step j is credited with the reward of the task it decided (`credited_rewards`):
training.credit 'agent', each UAV its own (the paper's R_n; 0 where it decided none), or 'team',
the mean over the UAVs.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from numba import njit
from torch import Tensor

__all__ = ["Rollout", "SlotRecord", "credited_rewards", "gae"]


@dataclass
class SlotRecord:
    """One slot of per-task decisions (lain.marl.acting.decide_tasks): the slot's actions and,
    per sub-step j of its J, what a rollout stores."""
    slot: np.ndarray       # (E, U, k_pull) int64: the destination of every pulled task
    obs: np.ndarray        # (J, E, U, obs_dim) float32: each decision's observation
    state: np.ndarray      # (J, E, state_dim) float32: the critic's view of the sub-step
    allowed: np.ndarray    # (J, E, U, n_dest) bool
    active: np.ndarray     # (J, E, U) bool: the UAV decided a task at this sub-step
    actions: np.ndarray    # (J, E, U) int64 (0 where inactive)
    noise: np.ndarray      # (J, E, U, noise_dim) float32 (noise_dim 0 for the MLP actor)


def credited_rewards(task_reward: np.ndarray, n_substeps: int, per_agent: bool) -> np.ndarray:
    """The reward of each decision of a slot's J sub-steps from the env's per-task rewards
    (E, U, k_pull): (J, E, U), each UAV's own (training.credit 'agent'), or (J, E), the mean
    over the UAVs (team)."""
    own = task_reward[:, :, :n_substeps]                                    # (E, U, J)
    return own.transpose(2, 0, 1) if per_agent else own.mean(axis=1).T


@dataclass
class Rollout:
    obs: Tensor        # (T, E, U, obs_dim) float32
    state: Tensor      # (T, E, state_dim) float32
    allowed: Tensor    # (T, E, U, n_dest, 1) bool (destination axis before the decision's)
    active: Tensor     # (T, E, U, 1) bool
    actions: Tensor    # (T, E, U, 1) int64
    noise: Tensor      # (T, E, U, noise_dim) float32 (noise_dim = 0 for the MLP actor)
    values: Tensor     # (T + 1, E[, U]) normalised V predictions; row T is the bootstrap V(s_T)
    rewards: Tensor    # (T, E[, U]): credited_rewards, the team's (mean over agents), or with
                       # a trailing agent axis each agent's own (training.credit 'agent')
    dones: Tensor      # (T, E) bool: step t ended the episode (a true terminal)
    slot_end: Tensor   # (T,) bool: step t is the last decision of its slot

    @classmethod
    def of_slots(cls, slots: list[SlotRecord], rewards: list[np.ndarray],
                 dones: list[np.ndarray], values: Tensor) -> "Rollout":
        """The episode's slots in order, each with its credited rewards (J, E[, U]) and
        whether it ended the episode (E,); `values`: V of every step (T, E[, U])."""
        cat = lambda name: torch.from_numpy(np.concatenate([getattr(r, name) for r in slots]))  # noqa: E731
        done, end = [], []
        for r, d in zip(slots, dones):
            J = r.actions.shape[0]
            step_done = np.zeros((J, d.shape[0]), bool)
            step_done[-1] = d
            done.append(step_done)
            end.append(np.arange(J) == J - 1)
        # the episode has ended (every env at once), so the bootstrap row is never used
        bootstrap = torch.zeros(1, *values.shape[1:])
        return cls(obs=cat("obs"), state=cat("state"), allowed=cat("allowed")[..., None],
                   active=cat("active")[..., None], actions=cat("actions")[..., None],
                   noise=cat("noise"), values=torch.cat([values, bootstrap]),
                   rewards=torch.from_numpy(np.concatenate(rewards)),
                   dones=torch.from_numpy(np.concatenate(done)),
                   slot_end=torch.from_numpy(np.concatenate(end)))

    @property
    def per_agent(self) -> bool:
        """Rewards and values per agent (training.credit 'agent')."""
        return self.rewards.dim() == 3

    def to(self, device) -> "Rollout":
        return Rollout(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})


def gae(rewards: Tensor, values: Tensor, dones: Tensor, gamma: float | Tensor, lam: float
        ) -> tuple[Tensor, Tensor]:
    """Generalised advantage estimation, time-major.

    rewards: (T, E) or (T, E, U), one reward per agent; dones: (T, E); values: rewards' shape
    with T + 1 rows, denormalised, values[T] = V(s_T) for a rollout cut before the episode
    ends. gamma: one discount, or one per step (T,): from step t to t + 1. A done at step t is a
    true terminal (the state carries the time): nothing is bootstrapped across it, and the next
    row belongs to a new episode. Each agent's advantage is the recursion on its own rewards
    and values.
    Returns (advantages, returns), each rewards' shape. The backward recursion runs compiled (a
    per-task rollout has ~3,000 steps; a Python loop of tensor ops cost ~0.1 s of an update).
    """
    if rewards.dim() == 3:                 # per agent: every (env, agent) its own column
        T, E, U = rewards.shape
        adv, ret = gae(rewards.reshape(T, E * U), values.reshape(T + 1, E * U),
                       dones.repeat_interleave(U, dim=1), gamma, lam)
        return adv.view(T, E, U), ret.view(T, E, U)
    T = rewards.shape[0]
    g = gamma.to(rewards.dtype) if torch.is_tensor(gamma) else torch.full((T,), gamma,
                                                                         dtype=rewards.dtype)
    np_ = lambda x: np.ascontiguousarray(x.detach().cpu().numpy())        # noqa: E731
    adv = _gae(np_(rewards), np_(values.to(rewards.dtype)), np_(dones.bool()), np_(g),
               np.float32(lam) if rewards.dtype == torch.float32 else float(lam))
    adv = torch.from_numpy(adv).to(rewards.device)
    return adv, adv + values[:-1]


@njit(cache=True, error_model="numpy")
def _gae(rewards, values, dones, gamma, lam):
    T, E = rewards.shape
    adv = np.empty_like(rewards)
    last = np.zeros(E, rewards.dtype)
    for t in range(T - 1, -1, -1):
        g = gamma[t]
        for e in range(E):
            live = rewards.dtype.type(0.0) if dones[t, e] else rewards.dtype.type(1.0)
            delta = rewards[t, e] + g * values[t + 1, e] * live - values[t, e]
            last[e] = delta + g * lam * live * last[e]
            adv[t, e] = last[e]
    return adv
