"""The actors as they act: a snapshot of their weights, and one slot of per-task decisions.

`Acting` holds the actors' weights in the two forms acting uses: packed as arrays for the
compiled fast path (lain.marl.fast), or batched over agents for the torch reference
(StackedActors). `decide_tasks` plays one slot of per-task decisions (training.decision: task)
with either; training's rollouts, its validation and the evaluation of a checkpoint all call it.
"""
from __future__ import annotations

import numpy as np
import torch

from lain.decisions import SlotDecisions, decide_slot
from lain.marl.actors import StackedActors, act_all
from lain.marl.fast import PackedActors, decide_slot_fast, pack_actors, slot_draws

__all__ = ["Acting", "decide_tasks"]


class Acting:
    """The actors' weights as they are now, for acting: packed as arrays for the compiled
    fast path (lain.marl.fast), or batched over agents for the torch reference
    (StackedActors), each made when first asked for. A snapshot: make a new one after the
    weights change. `fast=False` plays the reference path (tests compare the two).
    `latent_share`: which decisions one diffusion latent serves (training.latent_share)."""

    def __init__(self, actors, fast: bool = True, latent_share: str = "decision"):
        self.actors, self.fast, self.latent_share = actors, fast, latent_share
        self._packed = self._stacked = None

    @property
    def packed(self) -> PackedActors:
        if self._packed is None:
            self._packed = pack_actors(self.actors)
        return self._packed

    @property
    def stacked(self) -> StackedActors:
        if self._stacked is None:
            self._stacked = StackedActors(self.actors)
        return self._stacked

    @property
    def noise_dim(self) -> int:
        return self.actors[0].noise_dim


def decide_tasks(acting: Acting, observation: str, env, generator: torch.Generator | None,
                 deterministic: bool, sample_latent: bool | None = None) -> dict:
    """One slot of per-task decisions (training.decision: task) by the actors: the slot's
    actions ("slot", (E, U, k_pull)) and per sub-step what a rollout stores (obs, state,
    allowed, active, actions, noise; lain.marl.fast.decide_slot_fast). The slot's draws are
    made once at its start (slot_draws), so the fast path and the torch reference
    (acting.fast False: lain.decisions.decide_slot with StackedActors) draw the same numbers
    and decide the same. `sample_latent` (deterministic only): draw the diffusion latents
    (shared as acting.latent_share says) instead of z_K = 0, and decode each to its most
    probable destination."""
    d = SlotDecisions(env)
    noise, uniform = slot_draws(generator, d.n_substeps, d.E, d.U, acting.noise_dim,
                                deterministic, acting.latent_share, sample_latent)
    if acting.fast:
        out = decide_slot_fast(d, acting.packed, observation, noise, uniform, deterministic)
    else:
        out = _decide_reference(d, acting.stacked, observation, noise, uniform, deterministic)
    out["noise"] = noise
    return out


def _decide_reference(d: SlotDecisions, stacked: StackedActors, observation: str,
                      noise: np.ndarray, uniform: np.ndarray, deterministic: bool) -> dict:
    rows: dict[str, list] = {k: [] for k in ("obs", "state", "allowed", "active", "actions")}

    def choose(j, obs, allowed, active, decisions):
        a = act_all(stacked, torch.from_numpy(obs), torch.from_numpy(allowed)[..., None], None,
                    deterministic, torch.from_numpy(noise[j]),
                    torch.from_numpy(uniform[j])[..., None])[0][..., 0].cpu().numpy()
        choice = np.where(active, a, 0)
        state = decisions.state(obs) if observation == "derived" else decisions.state_paper(j)
        for k, x in (("obs", obs), ("state", state), ("allowed", allowed),
                     ("active", active), ("actions", choice)):
            rows[k].append(x)
        return choice
    slot = decide_slot(d, choose, observation)
    return {"slot": slot, **{k: np.stack(v) for k, v in rows.items()}}
