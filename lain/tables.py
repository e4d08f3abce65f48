"""The tables the report prints beside the claims (figures/claims.md, the README's results):
the learners at every point of Figs. 5-7, under either observation, under the shifts, their
spread over seeds; and the claims themselves as a table. Numbers only, from lain.stats and
lain.verdicts: the claims are lain.claims.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from lain.stats import Interval, level, paired
from lain.verdicts import (METRIC_UNITS, NOT_COMPARABLE, POINTS, PTS, REL, SEC, Claim,
                           curve_spread, default_setting, final_level, judge, method_rows,
                           shifts_in)


# --- the learners at every point -----------------------------------------------------------------
# The yardsticks a learner is held to at each point: the better of these that the results hold.
YARDSTICKS = ("lb-rbo", "random-mix", "obs-rule")
REFERENCE = "coord-greedy"
# obs-rule seeing its features without the upload cap, what the paper's observation cannot compute:
# learner - obs-rule = (cap-blind - obs-rule: what the observation lacks) + (learner - cap-blind:
# what learning has not reached). A column of the learners table, not a yardstick of `better`.
CAP_BLIND = "cap-blind-rule"
NOT_RUN = "-"                      # the cap-blind columns where the results predate the rule
DIFFERENCES = (("dhappo - happo", "dhappo", "happo"), ("dhappo - better", "dhappo", None),
               ("happo - better", "happo", None))


def better_yardstick(df: pd.DataFrame, x: float, metric: str = "completion_ratio") -> str | None:
    """The yardstick of YARDSTICKS with the higher mean at x (None if the results hold none)."""
    means = {m: level(method_rows(df, m, x), metric).mean for m in YARDSTICKS}
    means = {m: v for m, v in means.items() if np.isfinite(v)}
    return max(means, key=means.get) if means else None


def point_difference(df: pd.DataFrame, x: float, a: str, b: str | None,
                     metric: str = "completion_ratio") -> tuple[Interval, str]:
    """`a` minus `b` at x, paired on the same episodes, and its verdict against 0."""
    if b is None:
        return Interval.of([]), NOT_COMPARABLE
    iv = paired(method_rows(df, a, x), method_rows(df, b, x), metric)
    return iv, judge(iv, 0.0, "above", METRIC_UNITS[metric][1])[0]


def learners_table(results: dict[str, pd.DataFrame], metric: str = "completion_ratio"
                   ) -> pd.DataFrame:
    """At every point of Figs. 5-7: each learner and the yardsticks (mean; a learner's ± is the
    95% interval over training seeds), and paired differences on the same test episodes (over
    training seeds; learner against learner seed by seed): D-HAPPO - HAPPO, and each learner
    minus the better of the yardsticks (YARDSTICKS, those present) at that point, each with
    its verdict against 0 (`judge`); then the cap-blind rule (CAP_BLIND) beside obs-rule and
    each learner minus it, the same way (NOT_RUN where the results do not hold it). Completion
    in points."""
    rows = []
    for sweep, df in results.items():
        if df is None or not (df.method.isin(["dhappo", "happo"])).any():
            continue
        shown = [m for m in (*YARDSTICKS, CAP_BLIND, REFERENCE)
                 if m == CAP_BLIND or (df.method == m).any()]
        for x in sorted(df.x.unique()):
            row = {"sweep": sweep, "x": x}
            for m in ("dhappo", "happo"):
                row[m] = POINTS.pm(level(method_rows(df, m, x), metric))
            for m in shown:
                mu = level(method_rows(df, m, x), metric).mean
                row[m] = (f"{100 * mu:.1f}" if np.isfinite(mu)
                          else NOT_RUN if m == CAP_BLIND else "n/a")
            better = better_yardstick(df, x, metric)
            for name, a, b in DIFFERENCES:
                iv, verdict = point_difference(df, x, a, b or better, metric)
                row[name] = POINTS.pm(iv, True)
                row[f"{name}: verdict"] = verdict
            run = not method_rows(df, CAP_BLIND, x).empty
            for a in ("dhappo", "happo"):
                name = f"{a} - {CAP_BLIND}"
                iv, verdict = point_difference(df, x, a, CAP_BLIND, metric)
                row[name] = POINTS.pm(iv, True) if run else NOT_RUN
                row[f"{name}: verdict"] = verdict if run else NOT_RUN
            row["better"] = better or "n/a"
            rows.append(row)
    return pd.DataFrame(rows)


def observation_table(results: dict[str, pd.DataFrame], derived: pd.DataFrame | None,
                      metric: str = "completion_ratio") -> pd.DataFrame:
    """At the default setting, on the test episodes every method plays there: each learner as
    trained (the paper observation) and on the derived per-task features (`<name>-derived`,
    lain.evaluate_runs.evaluate_derived), mean ± the 95% interval over training seeds; each
    minus the better yardstick and minus obs-rule (paired on the episodes), and the paper
    observation minus the derived features, seed by seed; each difference with its verdict
    against 0. Empty without the default setting's results."""
    here = [df[df.setting == "default"] for df in results.values()
            if df is not None and "setting" in df and (df.setting == "default").any()]
    if not here:
        return pd.DataFrame()
    df = here[0]
    x = float(df.x.iloc[0])
    if derived is not None and len(derived):
        df = pd.concat([df, derived.assign(x=x)], ignore_index=True)
    better = better_yardstick(df, x, metric)
    rows = []
    for method in ("dhappo", "happo", "dhappo-derived", "happo-derived"):
        if method_rows(df, method, x).empty:
            continue
        row = {"learner": method,
               "completion": POINTS.pm(level(method_rows(df, method, x), metric))}
        pairs = [(f"- {better or 'better'}", better), ("- obs-rule", "obs-rule")]
        if method.endswith("-derived"):
            pairs.append(("paper - derived", None))
        for name, other in pairs:
            if name == "paper - derived":
                base = method.removesuffix("-derived")
                iv, verdict = point_difference(df, x, base, method, metric)
            elif other is None or method_rows(df, other, x).empty:
                iv, verdict = Interval.of([]), NOT_COMPARABLE
            else:
                iv, verdict = point_difference(df, x, method, other, metric)
            row[name] = POINTS.pm(iv, True)
            row[f"{name}: verdict"] = verdict
        rows.append(row)
    return pd.DataFrame(rows)


# --- D-HAPPO's qualitative claims' inputs: the shifts, the spread over seeds -----------------
# robustness_table's columns: (label, metric, unit, relative)
SHIFT_TABLE_METRICS = (("completion", "completion_ratio", PTS, False),
                       ("latency", "avg_latency_s", SEC, False),
                       ("energy efficiency", "energy_efficiency_bit_per_j", REL, True))


def robustness_table(results: dict[str, pd.DataFrame], shifted: pd.DataFrame | None
                     ) -> pd.DataFrame:
    """Per shift and method: shifted minus default on the same test episodes, for completion
    (points), latency (s) and energy efficiency (relative), mean ± 95% interval over training
    seeds (a learner) or episodes (a rule). Empty without either input."""
    default = default_setting(results)
    if default is None or shifted is None or shifted.empty:
        return pd.DataFrame()
    rows = []
    for shift in shifts_in(shifted):
        here = shifted[shifted["shift"] == shift]
        for method in dict.fromkeys(here.method):
            row = {"shift": shift, "method": method}
            for label, metric, unit, relative in SHIFT_TABLE_METRICS:
                iv = paired(method_rows(here, method), method_rows(default, method), metric,
                            relative)
                row[label] = unit.pm(iv, True)
            rows.append(row)
    return pd.DataFrame(rows)


def stability_table(groups: dict[tuple[str, str], list[pd.DataFrame]]) -> pd.DataFrame:
    """Per trained policy with both learners' curves: each learner's spreads (curve_spread) and
    the policy's level (the mean of the two learners' mean final levels), and D-HAPPO's spread
    minus HAPPO's relative to that level: what lain.claims.stability_claim judges."""
    rows = []
    for policy in dict.fromkeys(p for _, p in groups):
        d, h = groups.get(("dhappo", policy)) or [], groups.get(("happo", policy)) or []
        if not d or not h:
            continue
        (fd, cd), (fh, ch) = curve_spread(d), curve_spread(h)
        lvl = abs(np.mean([Interval.of([final_level(c) for c in g]).mean for g in (d, h)]))
        rows.append({"policy": policy, "seeds": min(len(d), len(h)), "level": lvl,
                     "dhappo final sd": fd, "happo final sd": fh,
                     "dhappo curve sd": cd, "happo curve sd": ch,
                     "final: dhappo - happo": (fd - fh) / lvl if lvl else float("nan"),
                     "curve: dhappo - happo": (cd - ch) / lvl if lvl else float("nan")})
    return pd.DataFrame(rows)


# --- the claims --------------------------------------------------------------------------------
def claims_table(claims: list[Claim]) -> pd.DataFrame:
    """One row per claim: claim, paper, ours, verdict, reason."""
    return pd.DataFrame([c.__dict__ for c in claims])
