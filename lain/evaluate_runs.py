"""The evaluate stages' runs: trained checkpoints and the other methods played on the test
episodes, written to results/ (notebooks/evaluate.ipynb: `evaluate_point`, one point of Figs.
5-7; notebooks/evaluate_runs.ipynb: `evaluate_fig4`, `evaluate_derived`, `evaluate_budget`).

lain.results reads these files back, evaluating nothing, for the figures and the report; D-HAPPO's
qualitative claims' runs are lain.claim_runs. The evaluation is imported inside the functions:
importing this module pays for neither torch nor the compiled kernels.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from lain.config import Params
from lain.experiments import (BUDGET_METHODS, MODELS, budget_keep, fig4_runs, policy_of,
                              setting_value)

__all__ = ["evaluate_point", "evaluate_fig4", "DERIVED", "evaluate_derived", "BUDGET_RULES",
           "evaluate_budget", "HEURISTICS", "heuristic_results"]


def evaluate_point(params: Params, sweep: str, setting: str, models_dir: str | Path = MODELS,
                   require_checkpoints: bool = True, with_references: bool = True):
    """One point of a sweep: every method Figs. 5-7 draw and those evaluated beside them
    (lain.methods.point_methods), tidy.

    Learned methods are evaluated once per training seed's checkpoint, on the same evaluation
    episodes as the baselines; their rows carry `train_seed`. The upper bound ("bound") is
    computed on the coordinated greedy's episodes. with_references=False: baselines and
    learned methods only.
    """
    from lain.bounds import evaluate_with_bound
    from lain.evaluate import evaluate
    from lain.methods import figure_methods, get, point_methods

    ev = params.evaluation
    value = setting_value(params, sweep, setting)
    p = params.sweep_setting(sweep, value)
    tag = dict(sweep=sweep, x=value, setting=setting)
    frames = []
    policy = policy_of(params, setting)
    for name in point_methods():
        kind = get(name).kind
        if kind == "learned":
            for seed in params.experiments.seeds:
                ckpt = Path(models_dir) / name / policy / str(seed) / "checkpoint.pt"
                if not ckpt.exists():
                    if require_checkpoints:
                        raise FileNotFoundError(f"evaluate: no checkpoint {ckpt}")
                    continue
                frames.append(evaluate(name, p, ev.episodes, ev.seed, checkpoint=ckpt)
                              .assign(train_seed=seed, **tag))
        elif kind == "baseline" or with_references:
            if name == "bound":
                continue                                   # comes with coord-greedy below
            if name == "coord-greedy" and "bound" in figure_methods():
                df = evaluate_with_bound(name, p, ev.episodes, ev.seed)
                bound = df[["env", "episode"]].assign(
                    method="bound", completion_ratio=df["bound_completion_ratio"],
                    energy_efficiency_bit_per_j=np.nan, avg_latency_s=np.nan)
                frames += [df.assign(**tag), bound.assign(**tag)]
            else:
                frames.append(evaluate(name, p, ev.episodes, ev.seed).assign(**tag))
    return pd.concat(frames, ignore_index=True)


def evaluate_fig4(params: Params, models_dir: str | Path = MODELS,
                  require_checkpoints: bool = True):
    """Fig. 4's runs (results/fig4.csv) on the default setting's test episodes (evaluation.seed, .episodes), from
    each run's final checkpoint: its default D-HAPPO (method "default") and every variant of
    the profile (method = the variant's name), one block of rows per training seed
    (`train_seed`).
    What Fig. 4's claims are judged on: the validation episodes chose the training settings."""
    from lain.evaluate import evaluate

    ev = params.evaluation
    models = Path(models_dir)
    runs = {v: models / "fig4" / v for v in fig4_runs(params)}
    frames = []
    for name, folder in runs.items():
        for seed in params.experiments.seeds:
            ckpt = folder / str(seed) / "checkpoint.pt"
            if not ckpt.exists():
                if require_checkpoints:
                    raise FileNotFoundError(f"evaluate_fig4: no checkpoint {ckpt}")
                continue
            frames.append(evaluate("dhappo", params, ev.episodes, ev.seed, checkpoint=ckpt)
                          .assign(method=name, train_seed=seed, setting="default"))
    if not frames:
        return pd.DataFrame(columns=["method", "train_seed", "env", "episode", "episode_reward",
                                     "completion_ratio"])
    return pd.concat(frames, ignore_index=True)


DERIVED = ("happo-derived", "dhappo-derived")   # lain.method_info: the learners on derived features


def evaluate_derived(params: Params, models_dir: str | Path = MODELS,
                     require_checkpoints: bool = True):
    """The learners trained on the derived features (models/<method>-derived/default/<seed>,
    trained as the default policy is) on the default setting's test episodes, the episodes
    every method of Figs. 5-7 plays there (results/derived.csv): what the observation table
    compares them on."""
    from lain.evaluate import evaluate
    ev = params.evaluation
    frames = []
    for name in DERIVED:
        for seed in params.experiments.seeds:
            ckpt = Path(models_dir) / name / "default" / str(seed) / "checkpoint.pt"
            if not ckpt.exists():
                if require_checkpoints:
                    raise FileNotFoundError(f"evaluate_derived: no checkpoint {ckpt}")
                continue
            frames.append(evaluate(name, params, ev.episodes, ev.seed, checkpoint=ckpt)
                          .assign(train_seed=seed, setting="default"))
    if not frames:
        return pd.DataFrame(columns=["method", "train_seed", "env", "episode",
                                     "completion_ratio"])
    return pd.concat(frames, ignore_index=True)


# The rules the budget study's learners are drawn beside (lain.method_info): the best fixed rule on
# the derived features and the same rule blind to the upload cap.
BUDGET_RULES = ("obs-rule", "cap-blind-rule")


def evaluate_budget(params: Params, models_dir: str | Path = MODELS,
                    require_checkpoints: bool = True):
    """The budget study (results/budget.csv): every kept checkpoint of every seed of HAPPO and
    D-HAPPO (models/budget/<method>/<seed>/checkpoint_<update>.pt, lain.experiments.budget_keep)
    on the default setting's test episodes, each row with its `train_seed`, `update`,
    `env_steps` and `factor` (of the default budget); and BUDGET_RULES on the same episodes
    (no train_seed, no env_steps)."""
    from lain.evaluate import evaluate
    from lain.marl.train import kept_checkpoint

    ev = params.evaluation
    factors = params.experiments.budget_study.factors
    frames = []
    for method in BUDGET_METHODS:
        keep = budget_keep(params, method)
        for seed in params.experiments.seeds:
            folder = Path(models_dir) / "budget" / method / str(seed)
            for factor, (update, steps) in zip(factors, keep.items()):
                ckpt = kept_checkpoint(folder, update)
                if not ckpt.exists():
                    if require_checkpoints:
                        raise FileNotFoundError(f"evaluate_budget: no checkpoint {ckpt}")
                    continue
                frames.append(evaluate(method, params, ev.episodes, ev.seed, checkpoint=ckpt)
                              .assign(train_seed=seed, update=update, env_steps=steps,
                                      factor=factor, setting="default"))
    for rule in BUDGET_RULES:
        frames.append(evaluate(rule, params, ev.episodes, ev.seed).assign(setting="default"))
    return pd.concat(frames, ignore_index=True)


# The rules a figure can draw without the pipeline's results (heuristic_results).
HEURISTICS = ("gm-sp", "mu-so", "lb-rbo")


def heuristic_results(params: Params, sweep: str):
    """The heuristics' results of one sweep computed now (lain.evaluate.evaluate_sweep), shaped
    as lain.results.sweep_results reads them: a figure without the pipeline's results."""
    from lain.evaluate import evaluate_sweep
    return evaluate_sweep(params, sweep, list(HEURISTICS), progress=False)
