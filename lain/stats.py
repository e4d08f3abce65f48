"""Interval statistics: a mean and its 95% t-interval over independent replicates, and which
rows are the replicates (a learner's training seeds, a rule's episodes), alone or paired on the
same episodes. The claims, the tables and the figures take every interval from here.

numpy and scipy only: the results are read as DataFrames, but nothing here needs pandas itself.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["mean_ci", "has_seed", "unit_values", "Interval", "level", "paired_units", "paired"]


def mean_ci(values: np.ndarray) -> tuple[float, float]:
    """Mean and half-width of the 95% t-interval (0 for a single value)."""
    # Imported here: scipy's import is paid only where an interval is computed.
    from scipy import stats
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    if v.size == 1:
        return float(v[0]), 0.0
    return float(v.mean()), float(stats.t.ppf(0.975, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))


def has_seed(d: pd.DataFrame) -> bool:
    """Whether the rows are a learner's (they carry a `train_seed`)."""
    return "train_seed" in d and d.train_seed.notna().any()


def unit_values(d: pd.DataFrame, metric: str) -> np.ndarray:
    """The independent replicates of one method at one setting: for a learned method (rows
    with a `train_seed`) the mean over the evaluation episodes of each training seed, since the
    seeds are what is independent (its episodes are shared with every other method and seed);
    for the others, the episodes."""
    if has_seed(d):
        return d.groupby("train_seed")[metric].mean().to_numpy()
    return d[metric].to_numpy()


@dataclass(frozen=True)
class Interval:
    """Mean and 95% t half-width over `n` independent replicates (training seeds, or the
    episodes of a rule)."""
    mean: float
    half: float
    n: int
    over: str = "seeds"

    @classmethod
    def of(cls, values, over: str = "seeds") -> "Interval":
        v = np.asarray(values, float)
        v = v[np.isfinite(v)]
        mu, hw = mean_ci(v)
        return cls(mu, hw, int(v.size), over)

    @property
    def lo(self) -> float:
        return self.mean - self.half

    @property
    def hi(self) -> float:
        return self.mean + self.half


def level(d: pd.DataFrame, metric: str) -> Interval:
    """One method's mean and interval (over training seeds for a learner: unit_values)."""
    if d.empty or metric not in d:
        return Interval.of([])
    return Interval.of(unit_values(d, metric), "seeds" if has_seed(d) else "episodes")


def paired_units(d: pd.DataFrame, other: pd.DataFrame, metric: str,
                 relative: bool = False) -> np.ndarray:
    """`d` minus `other` on the same episodes (matched on env and episode, and on the training
    seed where both have one: seed s against seed s), one value per training seed of `d`: the
    mean difference, or with relative=True the ratio of the two means minus 1. One value per
    episode if `d` has no training seed. Empty if nothing pairs."""
    if d.empty or other.empty:
        return np.array([])
    key = [c for c in ("env", "episode") if c in d and c in other]
    seeded = has_seed(d) and has_seed(other)
    if seeded:
        key = ["train_seed"] + key
    o = other.groupby(key)[metric].mean().rename("_other")
    m = d.join(o, on=key).dropna(subset=[metric, "_other"])
    if m.empty:
        return np.array([])
    unit = m.groupby("train_seed") if has_seed(m) else m.groupby(key)
    mine, theirs = unit[metric].mean(), unit["_other"].mean()
    return ((mine / theirs - 1.0) if relative else (mine - theirs)).to_numpy(float)


def paired(d: pd.DataFrame, other: pd.DataFrame, metric: str, relative: bool = False
           ) -> Interval:
    """The interval of paired_units: over training seeds, or episodes for a rule."""
    return Interval.of(paired_units(d, other, metric, relative),
                       "seeds" if has_seed(d) else "episodes")
