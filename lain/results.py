"""The runs read back: the training runs' validation curves (results/curves, the curves stage's
copy of models/) and the evaluate stages' results (results/ CSVs), for the figures, the claims
and the report; all of it tracked in git, so that a fresh clone reads the published run.

Reading only: nothing here evaluates or trains, and nothing reaches the simulator or the
learners, so the figure and report stages run none of them. The evaluate stages' runs are
lain.evaluate_runs (and D-HAPPO's qualitative claims' runs lain.claim_runs), apart from the grid
in lain.experiments, which training reads.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from lain.config import Params
from lain.experiments import (BUDGET_METHODS, CURVE_Y, FIG4_DEFAULT, fig4_runs, policies,
                              setting_name, variant_params)
from lain.method_info import names
from lain.outcomes import OUTCOMES

# --- the runs' validation curves (results/curves: models/ without the checkpoints) ----------
CURVES = "curves"                  # under the results folder (lain.curves writes it)
PANEL_KEY = {"activation": "activation", "actor_lr": "actor_lr", "hidden": "hidden",
             "latent_dim": "latent_dim"}
# The learners trained at every policy, in lain.marl.train.METHODS' order (tests/test_methods.py
# holds the two equal): written here, as importing lain.marl.train would load the learners.
TRAINED = ("happo", "dhappo")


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


def curve_groups(params: Params, results_dir: str | Path = "results"):
    """Training curves over seeds at the default setting: {"happo": [...], "dhappo": [...],
    "<learner>-derived": [...]} (curves/<method>/default), and Fig. 4's runs by name ("default"
    and the variants: curves/fig4/<name>); and the Fig. 4 panels: {panel: {run: the value it
    sets, e.g. "relu"}}, the default run first in every panel."""
    models = Path(results_dir) / CURVES
    seeds = params.experiments.seeds
    curves = {m: _curves(models / m / "default", seeds) for m in sorted(names("learned"))}
    panels: dict[str, dict[str, str]] = {p: {} for p in PANEL_KEY}
    for run in fig4_runs(params):
        curves[run] = _curves(models / "fig4" / run, seeds)
        where = PANEL_KEY if run == FIG4_DEFAULT else (params.experiments.fig4[run].panel,)
        for panel in where:
            panels[panel][run] = _panel_value(variant_params(params, run), panel)
    return curves, panels


def policy_curves(params: Params, results_dir: str | Path = "results"
                  ) -> dict[tuple[str, str], list]:
    """Every trained policy's validation curves over seeds: {(method, policy): [...]} for HAPPO
    and D-HAPPO and each policy of the profile (`default` first, then e.g. the Fig. 5
    policies), from curves/<method>/<policy>: what the budget check reads."""
    models, seeds = Path(results_dir) / CURVES, params.experiments.seeds
    return {(m, pol): _curves(models / m / pol, seeds) for m in TRAINED
            for pol in policies(params)}


def budget_curves(params: Params, results_dir: str | Path = "results") -> dict[str, list]:
    """The budget study's validation curves over seeds, {method: [...]}, from
    curves/budget/<method>: each run's whole curve, to the largest factor."""
    models, seeds = Path(results_dir) / CURVES, params.experiments.seeds
    return {m: _curves(models / "budget" / m, seeds) for m in BUDGET_METHODS}


def _panel_value(run_params: Params, panel: str) -> str:
    from lain.config import learner_params
    v = getattr(learner_params(run_params, "dhappo").training, PANEL_KEY[panel])   # Fig. 4: D-HAPPO's
    return v if isinstance(v, str) else f"{v:g}"


def fig4_groups(params: Params, results_dir: str | Path = "results") -> dict:
    """{panel: {label: curves over seeds}}, labels being the varied value (e.g. "relu")."""
    curves, panels = curve_groups(params, results_dir)
    return {panel: {label: curves[run] for run, label in members.items()}
            for panel, members in panels.items()}


# --- the evaluate stages' results (results/), read back -------------------------------------
FIG4_RESULTS = "fig4.csv"          # lain.evaluate_runs.evaluate_fig4
DERIVED_RESULTS = "derived.csv"    # lain.evaluate_runs.evaluate_derived
BUDGET_RESULTS = "budget.csv"      # lain.evaluate_runs.evaluate_budget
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


def budget_results(results_dir: str | Path = "results"):
    """results/budget.csv (the evaluate_budget stage), or None where it is absent."""
    return _read(results_dir, BUDGET_RESULTS)


def fig4_results(results_dir: str | Path = "results"):
    """results/fig4.csv (the evaluate_fig4 stage), or None where it is absent."""
    f = Path(results_dir) / FIG4_RESULTS
    return pd.read_csv(f) if f.exists() else None


# What a sweep's results hold that the figures and the report read: a sweep without results
# reads as these columns without rows.
RESULT_COLUMNS = ("method", "sweep", "x", "setting", "env", "episode", "train_seed",
                  "completion_ratio", "avg_latency_s", "energy_efficiency_bit_per_j",
                  "episode_reward", *(f"share_{k}" for k in OUTCOMES))
TEXT_COLUMNS = ("method", "sweep", "setting")


def no_results() -> pd.DataFrame:
    """A sweep's results without a row: what the figures draw empty and the claims read as
    missing."""
    return pd.DataFrame({c: pd.Series(dtype=object if c in TEXT_COLUMNS else float)
                         for c in RESULT_COLUMNS})


def sweep_results(params: Params, sweep: str, results_dir: str | Path = "results"):
    """The evaluate stages' results of one sweep (results/<sweep>/<setting>.csv, for this
    profile's values only). Where none exist (a notebook run outside the pipeline), no rows
    (`no_results`): reading evaluates nothing; lain.evaluate_runs.heuristic_results plays the
    heuristics in their place."""
    files = [Path(results_dir) / sweep / f"{setting_name(params, sweep, v)}.csv"
             for v in params.sweeps[sweep].values]
    found = [f for f in files if f.exists()]
    if found:
        return pd.concat([pd.read_csv(f) for f in found], ignore_index=True)
    print(f"no results in {Path(results_dir) / sweep}: nothing to draw (run `dvc repro`, or "
          "lain.evaluate_runs.heuristic_results for the heuristics now)")
    return no_results()
