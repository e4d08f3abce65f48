"""The actors as they act: in training's rollouts, in its validation, and as an offloader.

`Acting` holds the actors' weights as they are now, packed as arrays for the compiled path
(lain.marl.speed.compiled_acting); `decide_tasks` plays one slot of per-task decisions with it,
or with the torch actors themselves (`Acting(..., fast=False)`: the reference the compiled path
is tested against). `load_policy` turns a checkpoint into an offloader, `offloader(env, step)
-> actions` (n_envs, U, k_pull), that decides the slot's tasks the same way.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from lain.decisions import SlotDecisions, decide_slot, decision_dims
from lain.marl.actors import Sizes, sample_actions
from lain.marl.checkpoint import CheckpointError, read_checkpoint
from lain.marl.rollout import SlotRecord
from lain.marl.speed.compiled_acting import PackedActors, decide_slot_fast, pack_actors, slot_draws

__all__ = ["Acting", "decide_tasks", "LearnedOffloader", "load_policy", "policy_actions"]


class Acting:
    """The actors' weights as they are now, for acting: packed as arrays for the compiled path
    when first asked for. A snapshot: make a new one after the weights change. `fast=False`
    plays the torch reference path (tests compare the two)."""

    def __init__(self, actors, fast: bool = True):
        self.actors, self.fast = actors, fast
        self._packed = None

    @property
    def packed(self) -> PackedActors:
        if self._packed is None:
            with torch.no_grad():
                self._packed = pack_actors(self.actors)
        return self._packed

    @property
    def noise_dim(self) -> int:
        return self.actors[0].noise_dim


def decide_tasks(acting: Acting, observation: str, env, generator: torch.Generator | None,
                 deterministic: bool, sample_latent: bool | None = None) -> SlotRecord:
    """One slot of per-task decisions by the actors (lain.decisions): the slot's actions and
    per sub-step what a rollout stores. The slot's draws are made once at its start
    (slot_draws), so the compiled path and the torch reference (acting.fast False) draw the
    same numbers and decide the same. `sample_latent` (deterministic only): draw the diffusion
    latents instead of z_K = 0, and decode each to its most probable destination."""
    d = SlotDecisions(env)
    noise, uniform = slot_draws(generator, d.n_substeps, d.E, d.U, acting.noise_dim,
                                deterministic, sample_latent)
    if acting.fast:
        out = decide_slot_fast(d, acting.packed, observation, noise, uniform, deterministic)
    else:
        out = _decide_reference(d, acting.actors, observation, noise, uniform, deterministic)
    return SlotRecord(noise=noise, **out)


@torch.no_grad()
def _decide_reference(d: SlotDecisions, actors, observation: str, noise: np.ndarray,
                      uniform: np.ndarray, deterministic: bool) -> dict:
    """decide_tasks with each agent's torch actor on its own (E, obs_dim) rows."""
    rows: dict[str, list] = {k: [] for k in ("obs", "state", "allowed", "active", "actions")}

    def choose(j, obs, allowed, active, decisions):
        a = np.zeros((d.E, d.U), np.int64)
        for u, actor in enumerate(actors):
            logits = actor(torch.from_numpy(obs[:, u]), torch.from_numpy(noise[j, :, u])).logits
            a[:, u] = sample_actions(logits, torch.from_numpy(allowed[:, u])[..., None], None,
                                     deterministic,
                                     torch.from_numpy(uniform[j, :, u])[:, None])[:, 0].numpy()
        choice = np.where(active, a, 0)
        state = decisions.state(obs) if observation == "derived" else decisions.state_paper(j)
        for k, x in (("obs", obs), ("state", state), ("allowed", allowed),
                     ("active", active), ("actions", choice)):
            rows[k].append(x)
        return choice
    slot = decide_slot(d, choose, observation)
    return {"slot": slot, **{k: np.stack(v) for k, v in rows.items()}}


LATENTS = ("mode", "sampled")


class LearnedOffloader:
    def __init__(self, sizes: Sizes, actors: nn.ModuleList, deterministic: bool = True,
                 seed: int = 0, source: str = "checkpoint", latent: str = "mode"):
        if latent not in LATENTS:
            raise ValueError(f"latent: must be one of {LATENTS}, got {latent!r}")
        self.sizes, self.actors, self.deterministic = sizes, actors.eval(), deterministic
        self.sample_latent = latent == "sampled" or not deterministic
        self.acting = Acting(self.actors)                   # the weights are fixed
        self.generator = torch.Generator().manual_seed(seed)
        self.source = source

    def check(self, env) -> None:
        s, want = self.sizes, {"n_agents": self.sizes.n_agents, "obs_dim": self.sizes.obs_dim,
                               "k_pull": self.sizes.k_pull, "n_dest": self.sizes.n_dest}
        got = {k: int(getattr(env, k)) for k in want}
        got["obs_dim"] = decision_dims(env, s.observation)[0]   # a decision's observation
        if got != want:
            diff = ", ".join(f"{k} {want[k]} (trained) vs {got[k]} (this env)"
                             for k in want if want[k] != got[k])
            raise CheckpointError(f"{self.source}: a {s.method} policy trained for another "
                                  f"scenario size: {diff}")

    def __call__(self, env, step) -> np.ndarray:
        self.check(env)
        return policy_actions(self.acting, self.sizes, env, step, self.generator,
                              self.deterministic, self.sample_latent)


def policy_actions(acting: Acting, sizes: Sizes, env, step,
                   generator: torch.Generator | None, deterministic: bool,
                   sample_latent: bool | None = None) -> np.ndarray:
    """The slot's destinations (n_envs, U, k_pull): here, in training's validation and in
    evaluation alike. `sample_latent` (deterministic only): the diffusion latent drawn, not
    z_K = 0 (the paper's inference)."""
    return decide_tasks(acting, sizes.observation, env, generator, deterministic,
                        sample_latent).slot


def load_policy(checkpoint_path: str | Path, device: str = "cpu", deterministic: bool = True,
                seed: int = 0, latent: str = "mode") -> LearnedOffloader:
    """The actors of a lain.marl checkpoint as an offloader for lain.evaluate.

    deterministic=True: per task the most probable allowed destination; the diffusion actor
    uses the fixed latent z_K = 0 (the prior's mode), or with latent="sampled" a latent drawn
    from the prior and decoded to its most probable destination: the paper's inference.
    deterministic=False samples both, with its own generator seeded by `seed`.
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
