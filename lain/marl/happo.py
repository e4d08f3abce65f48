"""HAPPO (Zhong, Kuba et al., JMLR 2024), the sequential update; D-HAPPO differs only in the actor.

One update, as in HARL's on-policy HA runner:
  1. GAE with the (denormalised) centralised V: on the team reward, or (training.credit 'agent')
     on each agent's own reward with the critic's value head of that agent.
  2. A fresh random order of the agents. The factor M starts at 1 for every sample.
  3. For each agent in that order: its old log-probs on the whole batch; `ppo_epochs` epochs of
     minibatch steps on the clipped surrogate weighted by M (Eq. 42-43), plus the entropy bonus
     (and, for the diffusion actor, the auxiliary L_diff); then M *= new / old probability of
     this agent's actions on the whole batch (`next_factor`).
  4. The critic: clipped Huber value loss on normalised returns.
A sample is one sub-step of one episode (lain.decisions): an agent that decided no task there
is left out of that sample's losses, entropy and minibatches (HARL's active masks), and its
factor contribution is 1.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from lain.config import Training
from lain.marl.acting import Acting
from lain.marl.actors import Sizes, slot_log_prob_and_entropy
from lain.marl.critic import ValueNorm, VCritic, value_loss
from lain.marl.rollout import Rollout, gae
from lain.marl.speed.flat import FlatParams

__all__ = ["HAPPO", "Sizes", "AgentBatch", "agent_ratio", "happo_actor_loss", "next_factor",
           "minibatches", "explained_variance"]


# --- the formulas of HAPPO, kept short on purpose ---------------------------------------------
def agent_ratio(logp: Tensor, old_logp: Tensor, active: Tensor) -> Tensor:
    """This agent's new/old probability ratio per sample from its log-probs (n, 1) of the task
    it decided (`active` 1: every sample of an AgentBatch decided one)."""
    return torch.exp(((logp - old_logp) * active).sum(-1))


def happo_actor_loss(ratio: Tensor, adv: Tensor, factor: Tensor, clip: float) -> Tensor:
    """Eq. 42: -E[min(r A, clip(r) A) * M], r this agent's new/old ratio, M the compound
    factor of the agents updated before it (M > 0, so it factors out of the min)."""
    surr = torch.min(ratio * adv, ratio.clamp(1.0 - clip, 1.0 + clip) * adv)
    return -(factor * surr).mean()


def next_factor(factor: Tensor, idx: Tensor, ratio: Tensor) -> Tensor:
    """Eq. 43: M^{i_1:m+1} = M^{i_1:m} * pi_new^{i_m} / pi_old^{i_m} on the whole batch. `idx`
    are the samples where agent i_m acted; elsewhere its ratio is 1 and M is unchanged."""
    out = factor.clone()
    out[idx] = out[idx] * ratio
    return out


def explained_variance(values: Tensor, returns: Tensor) -> float:
    """1 - Var(returns - V) / Var(returns) of the values predicted at collection: how much of
    the returns the critic foresaw (1 exact, 0 no better than their mean, NaN constant)."""
    var = returns.var(unbiased=False)
    return float(1 - (returns - values).var(unbiased=False) / var) if var > 0 else float("nan")


def minibatches(n: int, size: int, rng: np.random.Generator) -> tuple[Tensor, list[slice]]:
    """One epoch: a permutation of range(n) and its split into ceil(n / size) nearly equal
    consecutive parts (each <= size). Callers permute their tensors once per epoch and slice."""
    perm = torch.from_numpy(rng.permutation(n))
    edges = np.cumsum([0] + [len(p) for p in np.array_split(np.arange(n), -(-n // size))]) \
        if n else [0]
    return perm, [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


@dataclass
class AgentBatch:
    """One agent's samples where it decided a task."""
    idx: Tensor        # (n,) positions in the flattened (T * E) batch
    obs: Tensor        # (n, obs_dim)
    allowed: Tensor    # (n, n_dest, 1) bool
    active: Tensor     # (n, 1) float
    actions: Tensor    # (n, 1)
    noise: Tensor      # (n, noise_dim)

    @classmethod
    def of(cls, ro: Rollout, agent: int) -> "AgentBatch":
        active = ro.active[:, :, agent].reshape(-1, ro.active.shape[-1])
        idx = active.any(-1).nonzero().squeeze(-1)
        # one gather, no copy first (index_select: ~3x faster than x[idx] on CPU)
        rows = lambda x: x.select(2, agent).flatten(0, 1).index_select(0, idx)   # noqa: E731
        return cls(idx, rows(ro.obs), rows(ro.allowed), active[idx].float(), rows(ro.actions),
                   rows(ro.noise))

    def __len__(self) -> int:
        return int(self.idx.numel())


EVAL_CHUNK = 1024   # samples per forward pass of HAPPO.evaluate


class HAPPO:
    def __init__(self, sizes: Sizes, cfg: Training, device: torch.device | str = "cpu"):
        self.sizes, self.cfg, self.device = sizes, cfg, torch.device(device)
        s = sizes
        self.actors = nn.ModuleList(s.make_actor() for _ in range(s.n_agents)
                                    ).to(self.device)       # one actor per agent: no sharing
        self.critic = VCritic(s.state_dim, s.hidden, s.activation,
                              s.n_agents if cfg.credit == "agent" else None).to(self.device)
        self.value_norm = ValueNorm().to(self.device) if cfg.value_norm else None
        self.actor_flat = [FlatParams(a) for a in self.actors]
        self.critic_flat = FlatParams(self.critic)
        # torch's Adam on each network's single flat tensor (HARL's opti_eps 1e-5)
        self.actor_opts = [torch.optim.Adam([f.param], lr=cfg.actor_lr, eps=1e-5)
                           for f in self.actor_flat]
        self.critic_opt = torch.optim.Adam([self.critic_flat.param], lr=cfg.critic_lr, eps=1e-5)
        self.trace: list | None = None   # tests: set to [] to record (agent, factor it was given)
        self._acting = None          # the actors' snapshot for acting (Acting), made again
                                     # after every change of their weights
        self.fast_acting = True      # tests: False plays the torch reference path

    @property
    def noise_dim(self) -> int:
        return self.actors[0].noise_dim

    # --- acting ------------------------------------------------------------------------------
    def acting(self) -> Acting:
        """The actors' weights for acting, as they are now (a new snapshot after an update;
        `fast_acting` False: the torch reference path)."""
        if self._acting is None:
            self._acting = Acting(self.actors, fast=self.fast_acting)
        return self._acting

    @torch.no_grad()
    def values(self, state: Tensor) -> Tensor:
        return self.critic(state.to(self.device))

    @torch.no_grad()
    def evaluate(self, agent: int, b: AgentBatch) -> tuple[Tensor, Tensor | None]:
        """Log-probs (n, 1) of the agent's actions, and the diffusion latent z_0, in
        chunks of EVAL_CHUNK samples: the whole batch's intermediates (n x hidden floats each,
        megabytes) leave the cache, and 1,024 at a time took 0.56x as long (6.5k samples of
        D-HAPPO on B). A sample's values do not depend on the chunk it is in."""
        actor, logp, latent = self.actors[agent], [], []
        for s in range(0, max(len(b), 1), EVAL_CHUNK):      # an empty batch: one empty chunk
            part = slice(s, s + EVAL_CHUNK)
            out = actor(b.obs[part], b.noise[part])
            logp.append(slot_log_prob_and_entropy(out.logits, b.allowed[part], b.actions[part])[0])
            latent.append(out.latent)
        return torch.cat(logp), (torch.cat(latent) if latent[0] is not None else None)

    # --- learning ----------------------------------------------------------------------------
    def advantages(self, ro: Rollout) -> tuple[Tensor, Tensor, Tensor]:
        """GAE of a rollout: (advantages, returns), each of ro.rewards' shape ((T, E), or
        (T, E, U) with each agent's own reward), and the denormalised values (T + 1, ...)."""
        cfg = self.cfg
        values = self.value_norm.denormalize(ro.values) if self.value_norm else ro.values
        # discount per step: gamma from a slot's last decision to the next slot, substep_gamma
        # between the decisions of one slot
        gamma = torch.where(ro.slot_end, cfg.gamma, cfg.substep_gamma).to(values.dtype)
        adv, returns = gae(ro.rewards, values, ro.dones, gamma, cfg.gae_lambda)
        return adv, returns, values

    def update(self, ro: Rollout, rng: np.random.Generator, generator: torch.Generator) -> dict:
        self._acting = None                              # the weights change below
        ro = ro.to(self.device)
        adv, returns, values = self.advantages(ro)
        n = ro.dones.numel()                             # samples: (step, env) pairs
        adv = adv.reshape(n, -1)                         # one column, or one per agent
        factor = torch.ones(n, device=self.device)
        info = {"policy_loss": [], "entropy": [], "diffusion_loss": [], "first_ratio_dev": []}
        for agent in map(int, rng.permutation(self.sizes.n_agents)):  # fresh order every update
            b = AgentBatch.of(ro, agent)
            if len(b) == 0:
                continue
            a = adv[b.idx, agent if ro.per_agent else 0]
            a = (a - a.mean()) / (a.std(unbiased=False) + 1e-5)   # HARL: over active samples
            old_logp, old_latent = self.evaluate(agent, b)
            if self.trace is not None:
                self.trace.append((agent, factor.clone()))
            self._train_actor(agent, b, a, factor[b.idx], old_logp, old_latent, rng,
                              generator, info)
            new_logp, _ = self.evaluate(agent, b)
            factor = next_factor(factor, b.idx, agent_ratio(new_logp, old_logp, b.active))
        info["value_ev"] = [explained_variance(values[:-1], returns)]
        per_sample = (n, -1) if ro.per_agent else (n,)     # the critic's output shape
        info["value_loss"] = self._train_critic(ro.state.reshape(n, -1),
                                                ro.values[:-1].reshape(per_sample),
                                                returns.reshape(per_sample), rng)
        out = {k: float(np.mean(v)) if len(v) else float("nan") for k, v in info.items()}
        out["first_ratio_dev"] = max(info["first_ratio_dev"], default=float("nan"))
        out["log_factor_abs"] = float(factor.log().abs().mean())   # how far M moved from 1
        return out

    def _train_actor(self, agent: int, b: AgentBatch, adv: Tensor, factor: Tensor,
                     old_logp: Tensor, old_latent: Tensor | None, rng: np.random.Generator,
                     generator: torch.Generator, info: dict) -> None:
        cfg, actor, opt, flat = self.cfg, self.actors[agent], self.actor_opts[agent], \
            self.actor_flat[agent]
        w_diff = cfg.diffusion_loss_weight if old_latent is not None else 0.0
        allowed = b.allowed.float()
        latent = old_latent if old_latent is not None else old_logp
        data = (b.obs, b.noise, allowed, b.actions, b.active, old_logp, adv, factor, latent)
        for epoch in range(cfg.ppo_epochs):
            perm, parts = minibatches(len(b), cfg.minibatch_size, rng)
            perm = perm.to(self.device)
            shuffled = [x.index_select(0, perm) for x in data]
            for k, part in enumerate(parts):
                obs, noise, allow, actions, active, old, a, m, z0 = (x[part] for x in shuffled)
                out = actor(obs, noise)
                slot_logp, slot_ent = slot_log_prob_and_entropy(out.logits, allow, actions)
                ratio = agent_ratio(slot_logp, old, active)
                policy_loss = happo_actor_loss(ratio, a, m, cfg.clip)
                ent = (slot_ent * active).sum(-1)     # entropy of the decision's distribution
                if epoch == 0 and k == 0:     # same weights, same noise: must be exactly 1
                    info["first_ratio_dev"].append((ratio - 1).abs().max().item())
                ent = ent.mean()
                loss = policy_loss - cfg.entropy_coef * ent
                if w_diff > 0:
                    l_diff = actor.aux_loss(out, z0, a.clamp(min=0), generator)
                    loss = loss + w_diff * l_diff
                    info["diffusion_loss"].append(l_diff.item())
                flat.zero_grad()
                loss.backward()
                flat.clip_grad_norm(cfg.max_grad_norm)
                opt.step()
                info["policy_loss"].append(policy_loss.item())
                info["entropy"].append(ent.item())

    def _train_critic(self, state: Tensor, old_values: Tensor, returns: Tensor,
                      rng: np.random.Generator) -> list[float]:
        cfg, vn, flat = self.cfg, self.value_norm, self.critic_flat
        losses = []
        for _ in range(cfg.ppo_epochs):
            perm, parts = minibatches(len(returns), cfg.minibatch_size, rng)
            perm = perm.to(self.device)
            shuffled = [x.index_select(0, perm) for x in (state, old_values, returns)]
            for part in parts:
                s, old, target = (x[part] for x in shuffled)
                if vn is not None:       # HARL updates the normaliser with every minibatch
                    vn.update(target)
                    target = vn.normalize(target)
                loss = value_loss(self.critic(s), old, target, cfg.clip, cfg.huber_delta)
                flat.zero_grad()
                loss.backward()
                flat.clip_grad_norm(cfg.max_grad_norm)
                self.critic_opt.step()
                losses.append(loss.item())
        return losses

    # --- state for checkpoints ---------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"actors": [a.state_dict() for a in self.actors],
                "critic": self.critic.state_dict(),
                "value_norm": self.value_norm.state_dict() if self.value_norm else None,
                "actor_opts": [o.state_dict() for o in self.actor_opts],
                "critic_opt": self.critic_opt.state_dict()}

    def load_state_dict(self, sd: dict) -> None:
        self._acting = None
        for a, s in zip(self.actors, sd["actors"], strict=True):
            a.load_state_dict(s)
        self.critic.load_state_dict(sd["critic"])
        if self.value_norm is not None:
            self.value_norm.load_state_dict(sd["value_norm"])
        for o, s in zip(self.actor_opts, sd["actor_opts"], strict=True):
            o.load_state_dict(s)
        self.critic_opt.load_state_dict(sd["critic_opt"])
