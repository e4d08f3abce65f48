"""The runs D-HAPPO's qualitative claims read (model.md §11; lain.claims judges them).

- `evaluate_shifted` (the evaluate_shifted stage, results/shifted.csv): the default policy's
  checkpoints, every learner and training seed, and the rules of SHIFT_RULES on the test
  episodes of the default setting under each shift of `robustness.shifts` (lain.robustness:
  conditions no run trained on). Evaluation only: nothing is trained.
- `evaluate_diversity` (the diversity stage, results/diversity.csv): the same checkpoints on
  the default setting's test episodes, each decision's action entropy and what D-HAPPO's
  latent adds to it (lain.tools.latent).

Apart from lain.evaluate_runs (the other evaluate stages' runs) so that the evaluate and report
stages do not run (and so do not depend on) lain.robustness or lain.tools.latent; lain.results
reads these files back.
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

import pandas as pd

from lain.config import Params
from lain.experiments import MODELS, policy_of

__all__ = ["LEARNERS", "SHIFT_RULES", "one_torch_thread", "evaluate_shifted",
           "evaluate_diversity"]

LEARNERS = ("dhappo", "happo")
# Played on the shifted conditions beside the learners: the paper's baselines and the
# coordinated greedy, whose drop is the shift's own cost to a policy that reads everything.
SHIFT_RULES = ("lb-rbo", "mu-so", "gm-sp", "coord-greedy")


def _default_checkpoints(params: Params, models_dir: str | Path, require_checkpoints: bool,
                         stage: str):
    """(learner, training seed, checkpoint) of the default setting's policy, every learner and
    seed whose checkpoint exists (require_checkpoints: a missing one is an error)."""
    policy = policy_of(params, "default")
    for name in LEARNERS:
        for seed in params.experiments.seeds:
            ckpt = Path(models_dir) / name / policy / str(seed) / "checkpoint.pt"
            if ckpt.exists():
                yield name, seed, ckpt
            elif require_checkpoints:
                raise FileNotFoundError(f"{stage}: no checkpoint {ckpt}")


@contextmanager
def one_torch_thread():
    """torch on one thread meanwhile: the nets are small and the stages run one per core, so a
    second thread only contends (a learner's play of 16 episodes took 1.6 s on one thread, 6.5
    s on two beside other work)."""
    import torch
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def evaluate_shifted(params: Params, models_dir: str | Path = MODELS,
                     require_checkpoints: bool = True):
    """The robustness claim's runs: the default policy's checkpoints (every learner and seed)
    and SHIFT_RULES on the test episodes (evaluation.seed, .episodes) of the default setting
    under each shift of `robustness.shifts` (lain.robustness.shifted_params: none a trained
    scenario), a `shift` column naming it. The drop is read against the default setting's own
    results (results/fig5, the same episodes) by lain.claims.robustness_claim."""
    from lain.evaluate import evaluate
    from lain.robustness import shift_names, shifted_params

    ev = params.evaluation
    checkpoints = list(_default_checkpoints(params, models_dir, require_checkpoints,
                                            "evaluate_shifted"))
    frames = []
    with one_torch_thread():
        for shift in shift_names(params):
            p = shifted_params(params, shift)
            for name, seed, ckpt in checkpoints:
                frames.append(evaluate(name, p, ev.episodes, ev.seed, checkpoint=ckpt)
                              .assign(train_seed=seed, shift=shift))
            frames += [evaluate(name, p, ev.episodes, ev.seed).assign(shift=shift)
                       for name in SHIFT_RULES]
    if not frames:
        return pd.DataFrame(columns=["method", "shift", "train_seed", "env", "episode",
                                     "completion_ratio"])
    return pd.concat(frames, ignore_index=True)


def evaluate_diversity(params: Params, models_dir: str | Path = MODELS,
                       require_checkpoints: bool = True):
    """The decision-diversity claim's measure: each default-policy checkpoint plays the default
    setting's test episodes deterministically, as the evaluate stage plays it, recording every
    decision (lain.tools.latent.DecisionRecorder); then per decision the entropy of its
    distribution over destinations (D-HAPPO's: the mixture over `diversity.latent_draws`
    latents) and what the latent adds (mutual information I(a; z | o)), pooled over the UAVs.
    One row per (method, train_seed), with the completion ratio of that play."""
    import torch

    from lain.evaluate import evaluate
    from lain.marl import load_policy
    from lain.tools.latent import DecisionRecorder
    from lain.methods import get

    ev, div = params.evaluation, params.diversity
    rows = []
    with one_torch_thread():
        for name, seed, ckpt in _default_checkpoints(params, models_dir, require_checkpoints,
                                                     "diversity"):
            recorder = DecisionRecorder(load_policy(ckpt))
            played = evaluate(recorder, params, ev.episodes, ev.seed, assigner=get(name).assigner)
            generator = torch.Generator().manual_seed(div.seed)
            rows.append({"method": name, "train_seed": seed, "setting": "default",
                         **recorder.measures(div.latent_draws, generator),
                         "completion_ratio": float(played.completion_ratio.mean())})
    return pd.DataFrame(rows, columns=["method", "train_seed", "setting", "decisions",
                                       "entropy", "mutual_information", "tv_deterministic",
                                       "argmax_flips", "draws", "completion_ratio"])
