"""The runs' results: each evaluate stage's evaluation, and the runs and results read back.

Evaluating (evaluate_point, evaluate_fig4, evaluate_derived: trained checkpoints played on
the test episodes beside the baselines; D-HAPPO's qualitative claims' runs are lain.claim_runs)
and reading back (validation curves, results/ CSVs) live here, apart from the grid in
lain.experiments: training reads the grid, and so runs none of the evaluation (a change to
lain.methods or lain.evaluate does not touch the train stages). The evaluation is imported
inside the functions: reading curves or CSVs (the report) pays for neither torch nor the
compiled kernels.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from lain.config import Params
from lain.experiments import (CURVE_Y, FIG4_DEFAULT, MODELS, fig4_runs, policies, policy_of,
                              setting_name, setting_value, variant_params)

# --- the runs' validation curves (models/), read back -----------------------------------------
PANEL_KEY = {"activation": "activation", "actor_lr": "actor_lr", "hidden": "hidden",
             "latent_dim": "latent_dim"}


def _curves(folder: Path, seeds) -> list:
    """The validated rows of each seed's curve.csv (see CURVE_Y)."""
    out = []
    for s in seeds:
        f = folder / str(s) / "curve.csv"
        if f.exists():
            c = pd.read_csv(f)
            c = c[c[CURVE_Y].notna()].reset_index(drop=True) if CURVE_Y in c else c[:0]
            c.attrs["seed"] = int(s)                     # what paired comparisons match on
            out.append(c)
    return out


def curve_groups(params: Params, models_dir: str | Path = MODELS):
    """Training curves over seeds at the default setting: {"happo": [...], "dhappo": [...],
    "<learner>-derived": [...]} (models/<method>/default), and Fig. 4's runs by name ("default"
    and the variants: models/fig4/<name>); and the Fig. 4 panels: {panel: {run: the value it
    sets, e.g. "relu"}}, the default run first in every panel."""
    models = Path(models_dir)
    seeds = params.experiments.seeds
    from lain.methods import names
    curves = {m: _curves(models / m / "default", seeds) for m in sorted(names("learned"))}
    panels: dict[str, dict[str, str]] = {p: {} for p in PANEL_KEY}
    for run in fig4_runs(params):
        curves[run] = _curves(models / "fig4" / run, seeds)
        where = PANEL_KEY if run == FIG4_DEFAULT else (params.experiments.fig4[run].panel,)
        for panel in where:
            panels[panel][run] = _panel_value(variant_params(params, run), panel)
    return curves, panels


def policy_curves(params: Params, models_dir: str | Path = MODELS
                  ) -> dict[tuple[str, str], list]:
    """Every trained policy's validation curves over seeds: {(method, policy): [...]} for HAPPO
    and D-HAPPO and each policy of the profile (`default` first, then e.g. the Fig. 5
    policies), from models/<method>/<policy>: what the budget check reads."""
    from lain.marl.train import METHODS
    models, seeds = Path(models_dir), params.experiments.seeds
    return {(m, pol): _curves(models / m / pol, seeds) for m in METHODS for pol in policies(params)}


def _panel_value(run_params: Params, panel: str) -> str:
    from lain.config import learner_params
    v = getattr(learner_params(run_params, "dhappo").training, PANEL_KEY[panel])   # Fig. 4: D-HAPPO's
    return v if isinstance(v, str) else f"{v:g}"


def fig4_groups(params: Params, models_dir: str | Path = MODELS) -> dict:
    """{panel: {label: curves over seeds}}, labels being the varied value (e.g. "relu")."""
    curves, panels = curve_groups(params, models_dir)
    return {panel: {label: curves[run] for run, label in members.items()}
            for panel, members in panels.items()}


# --- the evaluate stages: the runs on the test episodes; results/ read back -------------------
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


FIG4_RESULTS = "fig4.csv"


def evaluate_fig4(params: Params, models_dir: str | Path = MODELS,
                  require_checkpoints: bool = True):
    """Fig. 4's runs on the default setting's test episodes (evaluation.seed, .episodes), from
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


DERIVED = ("happo-derived", "dhappo-derived")   # lain.methods: the learners on derived features
DERIVED_RESULTS = "derived.csv"


def evaluate_derived(params: Params, models_dir: str | Path = MODELS,
                     require_checkpoints: bool = True):
    """The learners trained on the derived features (models/<method>-derived/default/<seed>,
    trained as the default policy is) on the default setting's test episodes, the episodes
    every method of Figs. 5-7 plays there: what the learners table compares them on."""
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


# What D-HAPPO's qualitative claims read (lain.claim_runs writes them: the evaluate_shifted
# and diversity stages).
SHIFTED_RESULTS = "shifted.csv"
DIVERSITY_RESULTS = "diversity.csv"


def _read(results_dir: str | Path, name: str):
    f = Path(results_dir) / name
    return pd.read_csv(f) if f.exists() else None


def shifted_results(results_dir: str | Path = "results"):
    """results/shifted.csv (the evaluate_shifted stage), or None where it is absent."""
    return _read(results_dir, SHIFTED_RESULTS)


def diversity_results(results_dir: str | Path = "results"):
    """results/diversity.csv (the diversity stage), or None where it is absent."""
    return _read(results_dir, DIVERSITY_RESULTS)


def derived_results(results_dir: str | Path = "results"):
    """results/derived.csv (the evaluate_derived stage), or None where it is absent."""
    f = Path(results_dir) / DERIVED_RESULTS
    return pd.read_csv(f) if f.exists() else None


def fig4_results(results_dir: str | Path = "results"):
    """results/fig4.csv (the evaluate_fig4 stage), or None where it is absent."""
    f = Path(results_dir) / FIG4_RESULTS
    return pd.read_csv(f) if f.exists() else None


def sweep_results(params: Params, sweep: str, results_dir: str | Path = "results"):
    """The evaluate stages' results of one sweep (results/<sweep>/<setting>.csv, for this
    profile's values only); where none exist (a notebook run outside the pipeline), the
    heuristics' results computed now, so that the figure still draws."""
    from lain.evaluate import evaluate_sweep
    files = [Path(results_dir) / sweep / f"{setting_name(params, sweep, v)}.csv"
             for v in params.sweeps[sweep].values]
    found = [f for f in files if f.exists()]
    if found:
        return pd.concat([pd.read_csv(f) for f in found], ignore_index=True)
    print(f"no results in {Path(results_dir) / sweep}: drawing the heuristics only "
          "(run `dvc repro` for all methods)")
    return evaluate_sweep(params, sweep, ["gm-sp", "mu-so", "lb-rbo"], progress=False)
