"""Plot helpers shared by the figure notebooks; byte-stable PDF/PNG saving."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import seaborn as sns  # noqa: E402

METRICS = {
    "energy_efficiency_bit_per_j": "Energy efficiency (bit/J)",
    "completion_ratio": "Task completion ratio",
    "avg_latency_s": "Average task latency (s)",
}
# One colour, marker, label and line style per method, fixed across figures.
STYLE = {
    "dhappo": ("tab:red", "o", "D-HAPPO (proposed)", "-"),
    "happo": ("tab:blue", "s", "HAPPO", "-"),
    "lb-rbo": ("tab:green", "^", "LB-RBO", "-"),
    "mu-so": ("tab:purple", "v", "MU-SO", "-"),
    "gm-sp": ("tab:brown", "x", "GM-SP", "-"),
    "vcg+lb-rbo": ("tab:olive", "P", "VCG + LB-RBO offloading", "-"),
    "coord-greedy": ("black", None, "coordinated greedy (reference)", "--"),
    "bound": ("gray", None, "upper bound (reference)", "--"),
    "random-mix": ("tab:gray", None, "random mixture (state-blind yardstick)", ":"),
}


def setup() -> None:
    sns.set_theme(style="whitegrid", context="paper")
    plt.rcParams.update({"svg.hashsalt": "lain", "figure.dpi": 100, "savefig.dpi": 150})


def mean_ci(values: np.ndarray) -> tuple[float, float]:
    """Mean and half-width of the 95% t-interval (0 for a single value)."""
    from scipy import stats
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size == 1:
        return float(v[0]), 0.0
    return float(v.mean()), float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))


def sweep_panels(df: pd.DataFrame, x: str, xlabel: str, methods: list[str], title: str):
    """Three panels (energy efficiency, completion, latency) vs `x`, mean and 95% interval."""
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, (metric, label) in zip(axes, METRICS.items()):
        for m in methods:
            d = df[df.method == m]
            if d.empty:
                continue
            g = d.groupby(x)[metric].apply(lambda s: mean_ci(s.to_numpy()))
            xs = np.array(g.index, float)
            mu = np.array([v[0] for v in g.values])
            hw = np.array([v[1] for v in g.values])
            color, marker, name, ls = STYLE.get(m, ("gray", ".", m, "-"))
            ax.plot(xs, mu, ls, color=color, marker=marker, label=name)
            ax.fill_between(xs, mu - hw, mu + hw, color=color, alpha=0.15, linewidth=0)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def save(fig, path_stem: str | Path) -> list[Path]:
    """Save PDF + PNG with no timestamps or tool versions, so rebuilds are byte-identical."""
    stem = Path(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    out = [stem.with_suffix(".pdf"), stem.with_suffix(".png")]
    fig.savefig(out[0], metadata={"CreationDate": None, "ModDate": None, "Producer": None,
                                  "Creator": None})
    fig.savefig(out[1], metadata={"Software": None})
    plt.close(fig)
    return out


def curve_band(curves: list[pd.DataFrame], x: str = "env_steps", y: str = "episode_reward",
               points: int = 50):
    """Mean and 95% band over seeds of training curves, on a common grid of `x`."""
    curves = [c for c in curves if len(c)]
    if not curves:
        return np.array([]), np.array([]), np.array([])
    hi = min(c[x].max() for c in curves)
    lo = max(c[x].min() for c in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([lo])
    ys = np.stack([np.interp(grid, c[x], c[y]) for c in curves])
    stats = [mean_ci(ys[:, i]) for i in range(grid.size)]
    return grid, np.array([s[0] for s in stats]), np.array([s[1] for s in stats])


def curves_panel(ax, groups: dict[str, list[pd.DataFrame]], title: str) -> None:
    """One Fig. 4 panel: a mean curve with a 95% band over seeds per group."""
    for i, (label, curves) in enumerate(groups.items()):
        gx, mu, hw = curve_band(curves)
        if gx.size == 0:
            continue
        ax.plot(gx, mu, color=f"C{i}", label=f"{label} (n={len(curves)})")
        ax.fill_between(gx, mu - hw, mu + hw, color=f"C{i}", alpha=0.15, linewidth=0)
    ax.set(title=title, xlabel="environment steps", ylabel="episode reward")
    if groups:
        ax.legend(fontsize=7)
