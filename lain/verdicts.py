"""The verdict engine: an interval read against a claimed margin, and the pieces every claim and
table is built from (the rows compared, a claim's parts, how a number is written).

How a verdict is read (`judge`). Every "better", "faster", "best" and "gain of at least X"
claim is a paired difference with its 95% t-interval over training seeds: seed s of a learner
against the same test episodes of a rule, or against seed s of another learner or variant
(lain.stats.paired_units). A level claim ("> 90%") is the same rule on one method's interval.

    confirmed       the interval lies past the claimed margin, in the claimed direction
    tie             the interval covers the margin
    not confirmed   the interval lies short of the margin
    not resolved    a "faster" difference smaller than the validation spacing the curves were
                    measured at: the curves cannot tell it from no difference
    not comparable  an input is missing (the reason names it), one training seed only (no
                    interval), or the claim's scale depends on calibrated free parameters

A claim of several parts holds only if every part does; its verdict is the first found of: not
confirmed, not comparable, tie, not resolved, confirmed (PRECEDENCE).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from lain.experiments import CURVE_Y
from lain.stats import Interval, level, paired

CONFIRMED, TIE, NOT_CONFIRMED = "confirmed", "tie", "not confirmed"
NOT_RESOLVED, NOT_COMPARABLE = "not resolved", "not comparable"
# Which verdict a claim of several parts takes: the first of these among its parts.
PRECEDENCE = (NOT_CONFIRMED, NOT_COMPARABLE, TIE, NOT_RESOLVED, CONFIRMED)
LABELS = {"dhappo": "D-HAPPO", "happo": "HAPPO"}
# Fig. 4 is judged on the test episodes' reward, the quantity its curves draw.
FIG4_METRIC = "episode_reward"


@dataclass
class Claim:
    claim: str
    paper: str
    ours: str
    verdict: str
    reason: str


# --- numbers as the table shows them -----------------------------------------------------------
@dataclass(frozen=True)
class Unit:
    """How a quantity is written: value x scale, `digits` decimals, then the suffix."""
    scale: float
    suffix: str
    digits: int

    def __call__(self, v: float, signed: bool = False) -> str:
        if not np.isfinite(v):
            return "n/a"
        return f"{self.scale * v:{'+' if signed else ''},.{self.digits}f}{self.suffix}"

    def pm(self, iv: "Interval", signed: bool = False) -> str:
        """"mean ± half-width unit" ("+1.2 ± 0.4 pts")."""
        if iv.n == 0:
            return "n/a"
        if iv.n == 1:                                    # no interval: the value alone
            return self(iv.mean, signed)
        bare = Unit(self.scale, "", self.digits)
        return f"{bare(iv.mean, signed)} ± {bare(iv.half)}{self.suffix}"


PCT = Unit(100, "%", 1)            # a completion level
PTS = Unit(100, " pts", 1)         # a completion difference
POINTS = Unit(100, "", 1)          # completion in the learners table (its caption says points)
REL = Unit(100, "%", 1)            # a relative gain
SEC = Unit(1, " s", 2)
BITJ = Unit(1, " bit/J", 0)
REWARD = Unit(1, "", 1)
STEPS = Unit(1, " steps", 0)
METRIC_UNITS = {"completion_ratio": (PCT, PTS), "avg_latency_s": (SEC, SEC),
                "energy_efficiency_bit_per_j": (BITJ, BITJ), FIG4_METRIC: (REWARD, REWARD)}
NATS = Unit(1, " nats", 3)              # an entropy or a mutual information, per decision
OF_LEVEL = Unit(100, "%", 2)            # a spread over seeds, relative to the policy's level


# --- the rule ----------------------------------------------------------------------------------
def judge(iv: Interval, margin: float = 0.0, direction: str = "above", unit: Unit = REWARD,
          what: str = "values", signed: bool = True) -> tuple[str, str]:
    """(verdict, reason) of "the quantity is `direction` ("above" | "below") `margin`": confirmed
    if the 95% interval lies past the margin, tie if it covers it, not confirmed if it lies
    short of it; not comparable without values or with one replicate (no interval)."""
    if direction not in ("above", "below"):
        raise ValueError(f"direction: 'above' or 'below', got {direction!r}")
    if iv.n == 0:
        return NOT_COMPARABLE, f"no {what}"
    if iv.n < 2:
        return NOT_COMPARABLE, f"one training seed ({unit(iv.mean, signed)}): no interval"
    span = f"95% interval [{unit(iv.lo, signed)}, {unit(iv.hi, signed)}] over {iv.n} {iv.over}"
    above = direction == "above"
    past = iv.lo > margin if above else iv.hi < margin
    short = iv.hi < margin if above else iv.lo > margin
    if past:
        return CONFIRMED, f"{span} lies {direction} {unit(margin, signed)}"
    if short:
        return NOT_CONFIRMED, f"{span} lies {'below' if above else 'above'} {unit(margin, signed)}"
    return TIE, f"{span} covers {unit(margin, signed)}"


def judge_within(iv: Interval, low: float, high: float, unit: Unit) -> tuple[str, str]:
    """(verdict, reason) of "the quantity is within [low, high]": confirmed if the interval lies
    inside, not confirmed if it lies outside, tie if it crosses an end."""
    if iv.n < 2:
        return judge(iv, unit=unit)
    span = f"95% interval [{unit(iv.lo)}, {unit(iv.hi)}] over {iv.n} {iv.over}"
    band = f"[{unit(low)}, {unit(high)}]"
    if iv.lo >= low and iv.hi <= high:
        return CONFIRMED, f"{span} lies inside {band}"
    if iv.hi < low or iv.lo > high:
        return NOT_CONFIRMED, f"{span} lies outside {band}"
    return TIE, f"{span} crosses an end of {band}"


@dataclass(frozen=True)
class Part:
    """One judged part of a claim."""
    name: str
    verdict: str
    reason: str


def combine(parts: list[Part]) -> tuple[str, str]:
    """A claim of several parts holds only if every part does (PRECEDENCE)."""
    verdict = min((p.verdict for p in parts), key=PRECEDENCE.index)
    if len(parts) == 1:
        return verdict, f"{parts[0].name}: {parts[0].reason}"
    return verdict, "; ".join(f"{p.name}: {p.verdict}, {p.reason}" for p in parts)


def missing(name: str, what: str) -> Part:
    return Part(name, NOT_COMPARABLE, f"missing: {what}")


# --- the values compared -----------------------------------------------------------------------
def method_rows(df: pd.DataFrame | None, method: str, x: float | None = None) -> pd.DataFrame:
    """One method's rows of a results frame, at sweep value x if given (empty without any)."""
    if df is None or "method" not in df:
        return pd.DataFrame()
    d = df[df.method == method]
    return d[np.isclose(d.x, x)] if x is not None else d


def default_setting(results: dict[str, pd.DataFrame]) -> pd.DataFrame | None:
    """The default setting's rows (its test episodes), from the first sweep that holds it."""
    for df in results.values():
        if df is not None and "setting" in df and (df.setting == "default").any():
            return df[df.setting == "default"]
    return None


def shifts_in(shifted: pd.DataFrame) -> list[str]:
    """The shifts of results/shifted.csv, in the order it holds them."""
    return list(dict.fromkeys(shifted["shift"])) if "shift" in shifted else []


def level_part(df, method: str, x: float, metric: str, threshold: float, direction: str,
               name: str, where: str) -> Part:
    """`method`'s level at x `direction` `threshold` (its interval over seeds or episodes)."""
    d = method_rows(df, method, x)
    if d.empty:
        return missing(name, f"{LABELS.get(method, method)} {where}")
    return Part(name, *judge(level(d, metric), threshold, direction, METRIC_UNITS[metric][0],
                             signed=False))


def ahead_of_each(df, x: float, metric: str, method: str, others: tuple[str, ...],
                  margin: float, relative: bool, name: str, where: str) -> tuple[Part, str]:
    """`method` ahead of every one of `others` by `margin` at x (paired on the same episodes).
    Returns the part, decided by the comparison that holds least, and the `ours` text: the
    difference from the closest competitor (the smallest lead)."""
    unit = REL if relative else METRIC_UNITS[metric][1]
    mine = method_rows(df, method, x)
    if mine.empty:
        return missing(name, f"{LABELS.get(method, method)} {where}"), "n/a"
    present = [o for o in others if not method_rows(df, o, x).empty]
    if not present:
        return missing(name, f"{', '.join(LABELS.get(o, o) for o in others)} {where}"), "n/a"
    judged = []
    for o in present:
        iv = paired(mine, method_rows(df, o, x), metric, relative)
        judged.append((o, iv, *judge(iv, margin, "above", unit, f"pairs with {o}")))
    closest = min(judged, key=lambda j: j[1].mean if j[1].n else np.inf)
    decisive = min(judged, key=lambda j: (PRECEDENCE.index(j[2]),
                                          j[1].mean if j[1].n else np.inf))
    ours = f"{unit.pm(closest[1], True)} vs {closest[0]}"
    reason = f"vs {decisive[0]}: {decisive[3]}"
    if len(present) > 1:
        reason += f" (judged against each of {', '.join(present)})"
    return Part(name, decisive[2], reason), ours


def judged_claim(claim: str, paper: str, ours: str, parts: list[Part], note: str = "") -> Claim:
    """A claim whose verdict its parts decide (combine), a note after the reasons."""
    verdict, reason = combine(parts)
    return Claim(claim, paper, ours, verdict, reason + (f"; {note}" if note else ""))


def missing_claim(claim: str, paper: str, what: str) -> Claim:
    return Claim(claim, paper, "n/a", NOT_COMPARABLE, f"missing: {what}")


# --- training curves -----------------------------------------------------------------------------
def final_level(curve: pd.DataFrame) -> float:
    """Mean validation reward over the last fifth of a curve's validations, at least two (NaN
    with fewer than two)."""
    r = curve[CURVE_Y].to_numpy(float) if CURVE_Y in curve else np.array([])
    r = r[np.isfinite(r)]
    if r.size < 2:
        return float("nan")
    return float(r[-max(2, r.size // 5):].mean())


def steps_to(curve: pd.DataFrame, target: float, rising: bool = True) -> tuple[float, float]:
    """(env-steps of the first validation at or past `target`, the spacing to the validation
    before it): the crossing lies within that spacing before the steps returned. NaNs if the
    curve never gets there."""
    r = curve[CURVE_Y].to_numpy(float)
    s = curve.env_steps.to_numpy(float)
    hit = np.nonzero(r >= target if rising else r <= target)[0]
    if not hit.size:
        return float("nan"), float("nan")
    i = hit[0]
    return float(s[i]), float(s[i] - s[i - 1]) if i > 0 else 0.0


def common_target(groups: list[list[pd.DataFrame]], frac: float = 0.9) -> tuple[float, bool]:
    """The level every group reaches on average: `frac` of the way from the mean first
    validation to the least advanced group's mean final level. Returns (target, rising)."""
    curves = [c for g in groups for c in g if len(c)]
    start = float(np.mean([c[CURVE_Y].iloc[0] for c in curves])) if curves else float("nan")
    finals = [Interval.of([final_level(c) for c in g]).mean for g in groups]
    if not np.all(np.isfinite(finals)) or not np.isfinite(start):
        return float("nan"), True                    # a group without a final level
    rising = float(np.mean(finals)) >= start
    end = min(finals) if rising else max(finals)
    return start + frac * (end - start), rising


def by_seed(curves: list[pd.DataFrame], reference: list[pd.DataFrame]):
    """Pairs (curve, reference curve) of the same training seed (curve.attrs["seed"], set by
    lain.results; in list order where a curve has none)."""
    if all("seed" in c.attrs for c in [*curves, *reference]):
        ref = {r.attrs["seed"]: r for r in reference}
        return [(c, ref[c.attrs["seed"]]) for c in curves if c.attrs["seed"] in ref]
    return list(zip(curves, reference))


def higher_part(a: list[pd.DataFrame], b: list[pd.DataFrame], name: str) -> Part:
    """Final level of `a` minus that of `b`, paired by seed, above 0."""
    diff = [final_level(x) - final_level(y) for x, y in by_seed(a, b)]
    return Part(name, *judge(Interval.of(diff), 0.0, "above", REWARD,
                             "pairs of curves with two validations"))


def faster_part(a: list[pd.DataFrame], b: list[pd.DataFrame], target: float, rising: bool,
                name: str) -> Part:
    """Env-steps for `a` to reach `target` minus those of `b`, paired by seed, below 0; "not
    resolved" when the mean difference is within the validation spacing at the crossings
    (each crossing is known only to within that spacing)."""
    pairs = [(steps_to(x, target, rising), steps_to(y, target, rising)) for x, y in by_seed(a, b)]
    reached = [(sa, sb) for sa, sb in pairs if np.isfinite(sa[0]) and np.isfinite(sb[0])]
    note = (f"; {len(pairs) - len(reached)} of {len(pairs)} seed pairs did not both reach it"
            if len(reached) < len(pairs) else "")
    iv = Interval.of([sa[0] - sb[0] for sa, sb in reached])
    spacing = max([max(sa[1], sb[1]) for sa, sb in reached], default=float("nan"))
    at = f"to reach {REWARD(target)}"
    if iv.n >= 2 and (abs(iv.mean) < spacing or iv.mean == 0):
        return Part(name, NOT_RESOLVED,
                    f"{STEPS.pm(iv, True)} {at}, within the validation spacing of "
                    f"{STEPS(spacing)}: the curves cannot resolve it{note}")
    verdict, reason = judge(iv, 0.0, "below", STEPS, "seed pairs that both reach it")
    return Part(name, verdict, f"{reason} ({at}){note}")


def curve_spread(curves: list[pd.DataFrame]) -> tuple[float, float]:
    """(the SD over seeds of the final level, the mean over the validations after the first of
    the SD over seeds at each): NaNs with fewer than two seeds. The first validation is the
    untrained policy, whose spread is the initialisation's, not learning's; the curves are
    aligned by validation index (the seeds of one policy validate at the same env-steps)."""
    runs = [c for c in curves if CURVE_Y in c and len(c) > 1]
    if len(runs) < 2:
        return float("nan"), float("nan")
    finals = [final_level(c) for c in runs]
    length = min(len(c) for c in runs)
    ys = np.stack([c[CURVE_Y].to_numpy(float)[1:length] for c in runs])
    return float(np.std(finals, ddof=1)), float(np.std(ys, axis=0, ddof=1).mean())
