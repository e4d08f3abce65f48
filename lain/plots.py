"""Plot helpers shared by the figure notebooks; byte-stable PDF/PNG saving.

No backend is chosen here: Jupyter and papermill kernels use the inline backend (figures left
open at the end of a cell are shown once, then closed), and a plain script keeps matplotlib's
own choice (Agg where there is no display). `save` writes the files (atomically) and leaves the
figure open. `setup` (every figure's theme) lives in lain.theme, which needs no method registry.
The intervals drawn are lain.stats'; each method's look is its entry in lain.method_info.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from matplotlib.ticker import FuncFormatter

from lain.atomic import save_figure
from lain.experiments import CURVE_Y
from lain.method_info import METHODS
from lain.outcomes import OUTCOMES
from lain.stats import mean_ci, unit_values  # plots.mean_ci: a notebook's own intervals
from lain.theme import setup  # noqa: F401  (plots.setup(): every figure's theme)

METRICS = {
    "energy_efficiency_bit_per_j": "Energy efficiency (kbit/J)",
    "completion_ratio": "Task completion ratio",
    "avg_latency_s": "Average task latency (s)",
}
# Display scale of a metric (the results stay in SI units): bit/J drawn as kbit/J.
METRIC_SCALE = {"energy_efficiency_bit_per_j": 1e-3}
# Display units of a sweep's x axis, by the unit its label ends with: (shown unit, scale).
X_UNITS = {"(Hz)": ("(MHz)", 1e-6)}


def style(method: str) -> tuple:
    """(colour, marker, label, line style) of a method: its entry in lain.method_info (where
    lain.methods.register writes too), the one place a method's look is written; an
    unregistered name is drawn grey."""
    m = METHODS.get(method)
    return m.style if m is not None else ("gray", ".", method, "-")


def x_units(xlabel: str) -> tuple[str, float]:
    """The axis label and value scale a sweep's x values are drawn with: "Bandwidth (Hz)" is
    drawn as "Bandwidth (MHz)" with the values x 1e-6; other labels unchanged (scale 1)."""
    for unit, (shown, scale) in X_UNITS.items():
        if xlabel.endswith(unit):
            return xlabel[: -len(unit)] + shown, scale
    return xlabel, 1.0


def sweep_label(xlabel: str) -> str:
    """The sweep's axis label for a title ("Heuristics vs ..."): display units, lower-case first
    word, acronyms and units kept ("Number of UAVs" -> "the number of UAVs")."""
    label = x_units(xlabel)[0]
    first, _, rest = label.partition(" ")
    if first.istitle():
        first = first.lower()
    label = f"{first} {rest}".strip()
    return f"the {label}" if first == "number" else label


def sweep_panels(df: pd.DataFrame, x: str, xlabel: str, methods: list[str], title: str, *,
                 x_scale: float | None = None, legend_ncol: int = 4):
    """Three panels (energy efficiency, completion, latency) vs `x`, mean and 95% interval
    (over training seeds for a learned method, over episodes for the others: `unit_values`).

    The x values are drawn in the display units of `xlabel` (`x_units`; `x_scale` overrides the
    scale) and the metrics in those of `METRICS` / `METRIC_SCALE`; `df` is not changed. One
    legend for the row, below the panels, so that it hides no data."""
    shown_xlabel, scale = x_units(xlabel)
    if x_scale is not None:
        scale = x_scale
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.0), layout="constrained")
    handles: dict[str, object] = {}   # method -> a line drawn with data, for the legend
    ticks = np.unique(np.asarray(df[x], float)) * scale   # the sweep's values, as drawn
    ticks = ticks[np.isfinite(ticks)]
    for ax, (metric, label) in zip(axes, METRICS.items()):
        yscale = METRIC_SCALE.get(metric, 1.0)
        for m in methods:
            d = df[df.method == m]
            if d.empty:
                continue
            g = d.groupby(x)[[c for c in d.columns if c != x]].apply(
                lambda s: mean_ci(unit_values(s, metric)))
            xs = np.array(g.index, float) * scale
            mu = np.array([v[0] for v in g.values]) * yscale
            hw = np.array([v[1] for v in g.values]) * yscale
            color, marker, name, ls = style(m)
            (line,) = ax.plot(xs, mu, ls, color=color, marker=marker, label=name)
            ax.fill_between(xs, mu - hw, mu + hw, color=color, alpha=0.15, linewidth=0)
            if np.isfinite(mu).any():
                handles.setdefault(m, line)
        if 0 < ticks.size <= 12:                          # a tick at each swept value
            ax.set_xticks(ticks)
            ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax.set_xlabel(shown_xlabel)
        ax.set_ylabel(label)
    if handles:
        shown = [m for m in methods if m in handles]
        fig.legend([handles[m] for m in shown], [handles[m].get_label() for m in shown],
                   loc="outside lower center", ncol=min(legend_ncol, len(shown)), fontsize=8,
                   frameon=False)
    fig.suptitle(title)
    return fig


OUTCOME_LABELS = {"succeeded": "succeeded", "late": "late (t_cp > deadline)",
                  "rejected": "rejected at admission", "expired_unserved": "expired, no UAV came",
                  "expired_waiting": "expired, left waiting", "pending": "pending at the end"}
OUTCOME_COLORS = {"succeeded": "tab:green", "late": "tab:orange", "rejected": "gold",
                  "expired_unserved": "tab:red", "expired_waiting": "lightcoral",
                  "pending": "lightgray"}


def outcome_shares(df: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """Mean share of tasks in each outcome (the metrics' `share_*` columns, lain.outcomes)
    per method, in `methods` order (methods without rows, or without the columns, left out)."""
    cols = [f"share_{k}" for k in OUTCOMES]
    d = df[df.method.isin(methods)].dropna(subset=cols)
    out = d.groupby("method")[cols].mean().rename(columns=lambda c: c[len("share_"):])
    return out.reindex([m for m in methods if m in out.index])


def losses_panel(shares: pd.DataFrame, title: str):
    """Where tasks are lost: one stacked horizontal bar per method (rows of `outcome_shares`)."""
    fig, ax = plt.subplots(figsize=(9, 0.45 * len(shares) + 1.6), layout="constrained")
    left = np.zeros(len(shares))
    y = np.arange(len(shares))
    for k in shares.columns:
        ax.barh(y, shares[k], left=left, color=OUTCOME_COLORS[k], label=OUTCOME_LABELS[k])
        left += shares[k].to_numpy()
    ax.set_yticks(y, [style(m)[2] for m in shares.index])
    ax.invert_yaxis()
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of the episode's tasks")
    fig.legend(loc="outside lower center", ncol=3, fontsize=8, frameon=False)
    ax.set_title(title)
    return fig


def save(fig, path_stem: str | Path) -> list[Path]:
    """Save PDF + PNG with no timestamps or tool versions, so rebuilds are byte-identical.

    The figure stays open: in a notebook it is shown at the end of the cell (inline backend),
    once; close it with `plt.close(fig)` after an explicit `display(fig)`."""
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = [stem.with_suffix(".pdf"), stem.with_suffix(".png")]
    save_figure(fig, out[0], metadata={"CreationDate": None, "ModDate": None, "Producer": None,
                                       "Creator": None})
    save_figure(fig, out[1], metadata={"Software": None})
    return out


def curve_band(curves: list[pd.DataFrame], x: str = "env_steps", y: str = CURVE_Y,
               points: int = 50):
    """Mean and 95% band over seeds of training curves (by default the validation reward,
    lain.experiments.CURVE_Y), on a common grid of `x`."""
    curves = [c for c in curves if len(c)]
    if not curves:
        return np.array([]), np.array([]), np.array([])
    hi = min(c[x].max() for c in curves)
    lo = max(c[x].min() for c in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    ys = np.stack([np.interp(grid, c[x], c[y]) for c in curves])
    stats = [mean_ci(ys[:, i]) for i in range(grid.size)]
    return grid, np.array([s[0] for s in stats]), np.array([s[1] for s in stats])


def paired_band(curves: list[pd.DataFrame], reference: list[pd.DataFrame], x: str = "env_steps",
                y: str = CURVE_Y, points: int = 50):
    """Mean and 95% band over seeds of `curves` minus `reference`, paired by seed (the i-th
    curve of each: same seed, so the same training episodes and validation episodes), on a
    common grid of `x`. Empty if there is no pair."""
    if all("seed" in c.attrs for c in [*curves, *reference]):     # lain.results sets it
        ref = {r.attrs["seed"]: r for r in reference}
        pairs = [(c, ref[c.attrs["seed"]]) for c in curves if c.attrs["seed"] in ref]
    else:
        pairs = list(zip(curves, reference))
    pairs = [(c, r) for c, r in pairs if len(c) and len(r)]
    if not pairs:
        return np.array([]), np.array([]), np.array([])
    hi = min(min(c[x].max(), r[x].max()) for c, r in pairs)
    lo = max(max(c[x].min(), r[x].min()) for c, r in pairs)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    d = np.stack([np.interp(grid, c[x], c[y]) - np.interp(grid, r[x], r[y]) for c, r in pairs])
    stats = [mean_ci(d[:, i]) for i in range(grid.size)]
    return grid, np.array([s[0] for s in stats]), np.array([s[1] for s in stats])


def difference_panel(ax, groups: dict[str, list[pd.DataFrame]], reference: str,
                     title: str) -> None:
    """Under a Fig. 4 panel: each group minus the `reference` group, paired by seed, with its
    95% band over seeds (a band that excludes 0 is a difference the seeds support)."""
    ax.axhline(0.0, color="0.5", lw=0.8)
    for i, (label, curves) in enumerate(groups.items()):
        if label == reference:
            continue
        gx, mu, hw = paired_band(curves, groups[reference])
        if gx.size == 0:
            continue
        ax.plot(gx, mu, color=f"C{i}", label=f"{label} - {reference}")
        ax.fill_between(gx, mu - hw, mu + hw, color=f"C{i}", alpha=0.15, linewidth=0)
    ax.set(title=title, xlabel="environment steps", ylabel="reward difference (paired by seed)")
    if len(groups) > 1:
        ax.legend(fontsize=7)


def curves_panel(ax, groups: dict[str, list[pd.DataFrame]], title: str) -> None:
    """One Fig. 4 panel: a mean curve with a 95% band over seeds per group."""
    for i, (label, curves) in enumerate(groups.items()):
        gx, mu, hw = curve_band(curves)
        if gx.size == 0:
            continue
        ax.plot(gx, mu, color=f"C{i}", label=f"{label} (n={len(curves)})")
        ax.fill_between(gx, mu - hw, mu + hw, color=f"C{i}", alpha=0.15, linewidth=0)
    ax.set(title=title, xlabel="environment steps",
           ylabel="episode reward (validation episodes)")
    if groups:
        ax.legend(fontsize=7)


def budget_panels(results: pd.DataFrame | None, curves: dict[str, list[pd.DataFrame]],
                  rules: tuple[str, ...]):
    """The budget study (figures/budget): left, completion on the test episodes against the
    env-steps trained (log axis), each learner's mean and 95% interval over its seeds' means,
    the rules as horizontal lines; right, the runs' validation completion to the largest
    budget, mean and 95% band over seeds. Empty panels where nothing was run."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    c = "completion_ratio"
    if results is not None and not results.empty:
        for m in curves:
            d = results[results.method == m]
            if d.empty:
                continue
            steps = sorted(d.env_steps.unique())
            stats = [mean_ci(unit_values(d[d.env_steps == s], c)) for s in steps]
            colour, marker, label, _ = style(m)
            left.errorbar(steps, [s[0] for s in stats], yerr=[s[1] for s in stats],
                          color=colour, marker=marker, capsize=3, label=label)
        for r in rules:
            d = results[results.method == r]
            if d.empty:
                continue
            colour, _, label, line = style(r)
            left.axhline(float(d[c].mean()), color=colour, ls=line, label=label)
        left.set_xscale("log")
        kept = sorted(results.env_steps.dropna().unique()) if "env_steps" in results else []
        if kept:                                  # the kept budgets, written out
            left.set_xticks(kept, [f"{s:,.0f}" for s in kept])
            left.minorticks_off()
        left.legend(fontsize=7)
    left.set(title="Completion against the training budget (test episodes)",
             xlabel="environment steps trained", ylabel=METRICS[c])
    for m, runs in curves.items():
        gx, mu, hw = curve_band(runs, y="val_completion_ratio")
        if gx.size == 0:
            continue
        colour, _, label, _ = style(m)
        right.plot(gx, mu, color=colour, label=f"{label} (n={len(runs)})")
        right.fill_between(gx, mu - hw, mu + hw, color=colour, alpha=0.15, linewidth=0)
    if any(len(r) for r in curves.values()):
        right.legend(fontsize=7)
    right.set(title="Validation curves to the largest budget", xlabel="environment steps",
              ylabel="completion ratio (validation episodes)")
    for ax, empty in ((left, results is None or results.empty),
                      (right, not any(len(r) for r in curves.values()))):
        if empty:                                  # say so, rather than draw a blank panel
            ax.text(0.5, 0.5, "not run here (the budget study's stages)", ha="center",
                    va="center", transform=ax.transAxes, color="0.4")
    fig.tight_layout()
    return fig
