"""A trained checkpoint as an offloader: `offloader(env, step) -> actions` (n_envs, U, k_pull).

A per-slot policy (training.decision: slot) reads only step.obs and step.action_mask (active
slots need no special care: an empty slot allows only destination 0, and the env ignores
inactive slots). A per-task policy (decision: task) decides the slot's tasks in sub-steps
(lain.decisions), each decision reading its task and what the slot's earlier admissions left
at each destination.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from lain.decisions import decision_dims
from lain.marl.acting import Acting, decide_tasks
from lain.marl.actors import StackedActors, act_all, draw_latents
from lain.marl.checkpoint import CheckpointError, read_checkpoint
from lain.marl.happo import Sizes

__all__ = ["LearnedOffloader", "load_policy", "step_actions", "policy_actions"]


LATENTS = ("mode", "sampled")


class LearnedOffloader:
    def __init__(self, sizes: Sizes, actors: nn.ModuleList, deterministic: bool = True,
                 seed: int = 0, source: str = "checkpoint", latent: str = "mode"):
        if latent not in LATENTS:
            raise ValueError(f"latent: must be one of {LATENTS}, got {latent!r}")
        self.sizes, self.actors, self.deterministic = sizes, actors.eval(), deterministic
        self.sample_latent = latent == "sampled" or not deterministic
        self.acting = Acting(self.actors, latent_share=sizes.latent_share)   # weights fixed
        self.generator = torch.Generator().manual_seed(seed)
        self.source = source

    def check(self, env) -> None:
        s, want = self.sizes, {"n_agents": self.sizes.n_agents, "obs_dim": self.sizes.obs_dim,
                               "k_pull": self.sizes.k_pull, "n_dest": self.sizes.n_dest}
        got = {k: int(getattr(env, k)) for k in want}
        if s.decision == "task":                    # a decision's observation, not the slot's
            got["obs_dim"] = decision_dims(env, s.observation)[0]
        if got != want:
            diff = ", ".join(f"{k} {want[k]} (trained) vs {got[k]} (this env)"
                             for k in want if want[k] != got[k])
            raise CheckpointError(f"{self.source}: a {s.method} policy trained for another "
                                  f"scenario size: {diff}")

    def __call__(self, env, step) -> np.ndarray:
        self.check(env)
        return policy_actions(self.acting, self.sizes, env, step, self.generator,
                              self.deterministic, self.sample_latent)


def step_actions(acting: StackedActors, step, generator: torch.Generator | None,
                 deterministic: bool, latent_share: str = "decision",
                 sample_latent: bool | None = None) -> np.ndarray:
    """The actors' destinations (n_envs, U, k_pull) for an env Step: what an evaluated policy
    sees (step.obs, step.action_mask), here and in training's validation."""
    obs = torch.from_numpy(np.asarray(step.obs, dtype=np.float32))
    allowed = torch.from_numpy(np.asarray(step.action_mask, dtype=bool)).transpose(-1, -2)
    noise = None
    if deterministic and sample_latent and acting.noise_dim:
        noise = draw_latents(generator, 1, *obs.shape[:2], acting.noise_dim, latent_share)[0]
    return act_all(acting, obs, allowed, generator, deterministic, noise,
                   latent_share=latent_share)[0].cpu().numpy()


def policy_actions(acting: Acting, sizes: Sizes, env, step,
                   generator: torch.Generator | None, deterministic: bool,
                   sample_latent: bool | None = None) -> np.ndarray:
    """The slot's destinations (n_envs, U, k_pull) under either decision design: here, in
    training's validation and in evaluation alike. `sample_latent` (deterministic only): the
    diffusion latent drawn, not z_K = 0 (the paper's inference)."""
    if sizes.decision == "slot":
        return step_actions(acting.stacked, step, generator, deterministic,
                            acting.latent_share, sample_latent)
    return decide_tasks(acting, sizes.observation, env, generator, deterministic,
                        sample_latent)["slot"]


def load_policy(checkpoint_path: str | Path, device: str = "cpu", deterministic: bool = True,
                seed: int = 0, latent: str = "mode") -> LearnedOffloader:
    """The actors of a lain.marl checkpoint as an offloader for lain.evaluate.

    deterministic=True: per task slot the most probable allowed destination; the diffusion actor
    uses the fixed latent z_K = 0 (the prior's mode), or with latent="sampled" a latent drawn
    from the prior (shared as it was in training) and decoded to its most probable destination:
    the paper's inference. deterministic=False samples both, with its own generator seeded by
    `seed`.
    """
    ck = read_checkpoint(checkpoint_path)
    try:
        sizes = Sizes(**ck["sizes"])
        actors = nn.ModuleList(sizes.make_actor() for _ in range(sizes.n_agents))
        for actor, sd in zip(actors, ck["algo"]["actors"], strict=True):
            actor.load_state_dict(sd)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{checkpoint_path}: cannot rebuild the actors "
                              f"({type(exc).__name__}: {exc})") from None
    return LearnedOffloader(sizes, actors.to(device), deterministic, seed, str(checkpoint_path),
                            latent)
