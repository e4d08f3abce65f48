"""Rollout storage and GAE.

A rollout is T steps of n_envs parallel episodes, stored time-major (T, E, ...) as CPU tensors.
The diffusion actor's noise is stored with the actions so that the update re-evaluates every
policy on exactly the latent the action was drawn with.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch
from numba import njit
from torch import Tensor

__all__ = ["Rollout", "gae"]


@dataclass
class Rollout:
    obs: Tensor        # (T, E, U, obs_dim) float32
    state: Tensor      # (T, E, state_dim) float32
    allowed: Tensor    # (T, E, U, n_dest, k_pull) bool (destination axis moved before the slots)
    active: Tensor     # (T, E, U, k_pull) bool
    actions: Tensor    # (T, E, U, k_pull) int64
    noise: Tensor      # (T, E, U, noise_dim) float32 (noise_dim = 0 for the MLP actor)
    values: Tensor     # (T + 1, E[, U]) normalised V predictions; row T is the bootstrap V(s_T)
    rewards: Tensor    # (T, E[, U]): the team's reward, the mean over agents (model.md §7), or
                       # with a trailing agent axis each agent's own (training.credit 'agent')
    dones: Tensor      # (T, E) bool: step t ended the episode (a true terminal)
    slot_end: Tensor   # (T,) bool: step t is the last decision of its slot (always, but for
                       # per-task decisions, where a slot is several steps)

    @classmethod
    def empty(cls, T: int, E: int, U: int, obs_dim: int, state_dim: int, k_pull: int,
              n_dest: int, noise_dim: int, per_agent: bool = False) -> "Rollout":
        z = torch.zeros
        who = (U,) if per_agent else ()                  # a reward and a value per agent
        return cls(z(T, E, U, obs_dim), z(T, E, state_dim),
                   z(T, E, U, n_dest, k_pull, dtype=torch.bool),
                   z(T, E, U, k_pull, dtype=torch.bool),
                   z(T, E, U, k_pull, dtype=torch.int64), z(T, E, U, noise_dim),
                   z(T + 1, E, *who), z(T, E, *who), z(T, E, dtype=torch.bool),
                   torch.ones(T, dtype=torch.bool))

    @property
    def per_agent(self) -> bool:
        """Rewards and values per agent (training.credit 'agent')."""
        return self.rewards.dim() == 3

    def put_obs(self, t: int, step) -> None:
        """Store what the agents see at step t (an env Step)."""
        self.obs[t] = torch.from_numpy(np.asarray(step.obs, dtype=np.float32))
        self.state[t] = torch.from_numpy(np.asarray(step.state, dtype=np.float32))
        mask = torch.from_numpy(np.asarray(step.action_mask, dtype=bool))
        self.allowed[t] = mask.transpose(-1, -2)
        self.active[t] = torch.from_numpy(np.asarray(step.active, dtype=bool))

    def put_action(self, t: int, actions: Tensor, noise: Tensor) -> None:
        self.actions[t] = actions
        self.noise[t] = noise

    def put_outcome(self, t: int, step) -> None:
        """Store what step t led to: its reward (each agent's, or their mean) and whether it
        ended."""
        reward = torch.from_numpy(np.asarray(step.reward, dtype=np.float32))
        self.rewards[t] = reward if self.per_agent else reward.mean(-1)
        self.dones[t] = torch.from_numpy(np.asarray(step.done, dtype=bool))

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
