"""What D-HAPPO's latent does to its decisions: `python -m lain.tools.latent OUT_DIR [key=value ...]`.

A D-HAPPO decision draws z_K ~ N(0, I), denoises it with the observation and decodes a
categorical over the destinations, so its policy for one decision is the mixture over z of
those categoricals: again a categorical over the same destinations, which HAPPO's head can
represent as well. The latent adds randomness beyond a categorical only if it is shared between
decisions, and it is drawn afresh for every one. What it does in a trained actor is measured
here, per decision, over `draws` latents:

- `mutual_information`: I(a; z | o) = H(mixture) - mean_z H(p_z), in nats: how much of the
  action's randomness comes from the latent rather than from the categorical itself (0: the
  latent changes nothing);
- `entropy`: H(mixture), the policy's whole randomness, for scale;
- `tv_deterministic`: the total variation between the mixture and p at z = 0 (what the
  deterministic policy evaluated on the test episodes plays);
- `argmax_flips`: how often the most likely destination under a drawn z is not the one at
  z = 0.

The CLI trains (or resumes) D-HAPPO in OUT_DIR with params.yaml and the overrides, then
measures on one update's worth of fresh training-stream episodes (never the test episodes).

The decision-diversity claim (the diversity stage, lain.claim_runs.evaluate_diversity) measures
the same on the test episodes instead: `DecisionRecorder` plays a checkpoint as its evaluation
does and keeps each decision's observation, `decision_measures` measures one agent's
decisions (HAPPO's too: an actor without a latent has a mutual information of 0) and
`pooled` pools the agents.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Callable

import torch
from torch import Tensor

__all__ = ["latent_information", "measure_checkpoint", "main", "MEASURES", "decision_measures",
           "pooled", "DecisionRecorder"]

MEASURES = ("entropy", "mutual_information", "tv_deterministic", "argmax_flips")


def _entropy(p: Tensor) -> Tensor:
    return -(p * p.clamp(min=1e-30).log()).sum(-1)


def latent_information(probs_of: Callable[[Tensor], Tensor], n: int, noise_dim: int,
                       draws: int, generator: torch.Generator) -> dict[str, float]:
    """probs_of(z) -> (n, D) action probabilities of n decisions given their latents z
    (n, noise_dim); the measures of the module docstring, averaged over the n decisions."""
    p0 = probs_of(torch.zeros(n, noise_dim))
    ps = torch.stack([probs_of(torch.randn(n, noise_dim, generator=generator))
                      for _ in range(draws)])                          # (draws, n, D)
    mix = ps.mean(0)
    h_mix, h_each = _entropy(mix), _entropy(ps).mean(0)
    return {"decisions": n, "draws": draws,
            "entropy": float(h_mix.mean()),
            "mutual_information": float((h_mix - h_each).clamp(min=0).mean()),
            "tv_deterministic": float(0.5 * (mix - p0).abs().sum(-1).mean()),
            "argmax_flips": float((ps.argmax(-1) != p0.argmax(-1)).float().mean())}


def _probs_of(actor, b) -> Callable[[Tensor], Tensor]:
    """z -> the actor's (n, D) probabilities on the batch's decisions (per-task decisions: one
    task slot, the last axis of (n, D, 1))."""
    from lain.marl.actors import masked_probs
    allowed = b.allowed.float()
    return lambda z: masked_probs(actor(b.obs, z).logits, allowed).flatten(1)


def decision_measures(actor, obs: Tensor, allowed: Tensor, draws: int,
                      generator: torch.Generator) -> dict[str, float]:
    """latent_information of one agent's decisions: obs (n, obs_dim), allowed (n, D) bool (per-
    task decisions). An actor without a latent (HAPPO's, noise_dim 0) needs one draw: its
    mixture is its categorical and the mutual information is 0."""
    from types import SimpleNamespace
    batch = SimpleNamespace(obs=obs, allowed=allowed[..., None])      # one task slot: (n, D, 1)
    with torch.no_grad():
        return latent_information(_probs_of(actor, batch), len(obs), actor.noise_dim,
                                  draws if actor.noise_dim else 1, generator)


def pooled(rows: list[dict[str, float]]) -> dict[str, float]:
    """Measures of several agents pooled over their decisions (each weighted by its count)."""
    total = sum(r["decisions"] for r in rows)
    if not total:
        return {"decisions": 0, **{k: float("nan") for k in MEASURES}}
    return {"decisions": total,
            **{k: sum(r[k] * r["decisions"] for r in rows) / total for k in MEASURES}}


class DecisionRecorder:
    """A per-task checkpoint's offloader (lain.marl.load_policy) that plays exactly as that
    offloader does (the same call, the same draws: the evaluate stages' play with its
    defaults) and keeps, per agent, the observation and the allowed destinations of every
    decision it makes (a UAV's active sub-steps), for `measures`. Each decision's own
    distribution is measured, so how play draws the latent (z = 0, or drawn) does not enter the measure, only which decisions are made."""

    def __init__(self, offloader):
        self.offloader = offloader
        n = offloader.sizes.n_agents
        self.obs: list[list] = [[] for _ in range(n)]
        self.allowed: list[list] = [[] for _ in range(n)]
        self.__name__ = offloader.sizes.method          # evaluate()'s method column

    def __call__(self, env, step):
        from lain.marl.acting import decide_tasks
        o = self.offloader
        o.check(env)                                    # as LearnedOffloader.__call__ plays
        out = decide_tasks(o.acting, o.sizes.observation, env, o.generator, o.deterministic,
                           o.sample_latent)
        for u in range(o.sizes.n_agents):
            active = out.active[:, :, u]                                      # (J, E)
            self.obs[u].append(out.obs[:, :, u][active])
            self.allowed[u].append(out.allowed[:, :, u][active])
        return out.slot

    def decisions(self) -> list[tuple[int, Tensor, Tensor]]:
        """(agent, obs (n, obs_dim), allowed (n, D)) of every agent that made decisions."""
        import numpy as np
        return [(u, torch.from_numpy(np.concatenate(o)), torch.from_numpy(np.concatenate(a)))
                for u, (o, a) in enumerate(zip(self.obs, self.allowed)) if o]

    def measures(self, draws: int, generator: torch.Generator) -> dict[str, float]:
        """The decisions recorded so far, every agent's own actor on its own, pooled."""
        rows = [decision_measures(self.offloader.actors[u], obs, allowed, draws, generator)
                for u, obs, allowed in self.decisions()]
        noise_dim = self.offloader.actors[0].noise_dim
        return {**pooled(rows), "draws": draws if noise_dim else 1}


def measure_checkpoint(params, out_dir: str | Path, seed: int = 0, draws: int = 32
                       ) -> dict[str, float]:
    """Train (or resume) D-HAPPO into out_dir, then measure its latent on one collected
    update's decisions of every agent, pooled."""
    from lain.marl.happo import AgentBatch
    from lain.marl.train import Runner, train
    res = train("dhappo", params, seed, out_dir, progress=True)
    runner = Runner("dhappo", params, seed)
    runner.load(res.checkpoint)
    ro, _ = runner.collect()
    gen = torch.Generator().manual_seed(seed)
    rows = []
    with torch.no_grad():
        for agent, actor in enumerate(runner.algo.actors):
            b = AgentBatch.of(ro, agent)
            if len(b) == 0:
                continue
            rows.append(latent_information(_probs_of(actor, b), len(b), actor.noise_dim, draws,
                                           gen))
    total = sum(r["decisions"] for r in rows)
    out = {k: sum(r[k] * r["decisions"] for r in rows) / total
           for k in ("entropy", "mutual_information", "tv_deterministic", "argmax_flips")}
    last = res.curve().dropna(subset=["val_completion_ratio"]).iloc[-1]
    return {"decisions": total, "draws": draws, "env_steps": int(last.env_steps),
            "val_completion_ratio": float(last.val_completion_ratio), **out}


def main(argv=None) -> int:
    from lain.config import ConfigError, load_params, parse_overrides
    ap = argparse.ArgumentParser(prog="python -m lain.tools.latent", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out_dir", type=Path, help="where D-HAPPO is trained (or resumed)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--draws", type=int, default=32, help="latents drawn per decision")
    ap.add_argument("overrides", nargs="*", metavar="key=value",
                    help="params.yaml overrides, e.g. scenario.n_uavs=8")
    args = ap.parse_intermixed_args(argv)
    try:
        params = load_params(overrides=parse_overrides(args.overrides))
    except ConfigError as exc:
        ap.error(str(exc))
    print(json.dumps(measure_checkpoint(params, args.out_dir, args.seed, args.draws)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
