"""The paper's claims (model.md §11), each checked against our results: paper / ours / verdict.

Generated from the results files and training curves, never typed by hand.

How a verdict is read (`judge`). Every "better", "faster", "best" and "gain of at least X"
claim is a paired difference with its 95% t-interval over training seeds: seed s of a learner
against the same test episodes of a rule, or against seed s of another learner or variant
(`paired_units`). A level claim ("> 90%") is the same rule on one method's interval.

    confirmed       the interval lies past the claimed margin, in the claimed direction
    tie             the interval covers the margin
    not confirmed   the interval lies short of the margin
    not resolved    a "faster" difference smaller than the validation spacing the curves were
                    measured at: the curves cannot tell it from no difference
    not comparable  an input is missing (the reason names it), one training seed only (no
                    interval), or the claim's scale depends on calibrated free parameters

Margins are the paper's, as it states them: "+10%", "> 8%", "+6%" are relative gains (per
seed, the ratio of the means on the same episodes, minus 1); "> 90% (HAPPO ~85%)" asks D-HAPPO
above 90% and 5 points over HAPPO. A claim of several parts holds only if every part does; its
verdict is the first found of: not confirmed, not comparable, tie, not resolved, confirmed.

D-HAPPO's qualitative claims (`dhappo_claims`: robustness, learning stability, decision
diversity; margin 0 against HAPPO) follow the same rule: a drop under a shift and an action
entropy paired by training seed, a spread over seeds paired by trained policy (its unit:
the policies, each trained independently; model.md §11).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from lain.experiments import CURVE_Y
from lain.methods import figure_methods, get
from lain.plots import mean_ci, unit_values

# What D-HAPPO is compared with in the claims: the paper's baselines drawn in Figs. 5-7, and HAPPO.
BASELINES = tuple(m for m in figure_methods() if get(m).kind == "baseline") + ("happo",)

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


# --- the rule ----------------------------------------------------------------------------------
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
def _has_seed(d: pd.DataFrame) -> bool:
    return "train_seed" in d and d.train_seed.notna().any()


def _rows(df: pd.DataFrame | None, method: str, x: float | None = None) -> pd.DataFrame:
    if df is None or "method" not in df:
        return pd.DataFrame()
    d = df[df.method == method]
    return d[np.isclose(d.x, x)] if x is not None else d


def level(d: pd.DataFrame, metric: str) -> Interval:
    """One method's mean and interval (over training seeds for a learner: unit_values)."""
    if d.empty or metric not in d:
        return Interval.of([])
    return Interval.of(unit_values(d, metric), "seeds" if _has_seed(d) else "episodes")


def paired_units(d: pd.DataFrame, other: pd.DataFrame, metric: str,
                 relative: bool = False) -> np.ndarray:
    """`d` minus `other` on the same episodes (matched on env and episode, and on the training
    seed where both have one: seed s against seed s), one value per training seed of `d`: the
    mean difference, or with relative=True the ratio of the two means minus 1. One value per
    episode if `d` has no training seed. Empty if nothing pairs."""
    if d.empty or other.empty:
        return np.array([])
    key = [c for c in ("env", "episode") if c in d and c in other]
    seeded = _has_seed(d) and _has_seed(other)
    if seeded:
        key = ["train_seed"] + key
    o = other.groupby(key)[metric].mean().rename("_other")
    m = d.join(o, on=key).dropna(subset=[metric, "_other"])
    if m.empty:
        return np.array([])
    unit = m.groupby("train_seed") if _has_seed(m) else m.groupby(key)
    mine, theirs = unit[metric].mean(), unit["_other"].mean()
    return ((mine / theirs - 1.0) if relative else (mine - theirs)).to_numpy(float)


def paired(d: pd.DataFrame, other: pd.DataFrame, metric: str, relative: bool = False
           ) -> Interval:
    return Interval.of(paired_units(d, other, metric, relative),
                       "seeds" if _has_seed(d) else "episodes")


def _level_part(df, method: str, x: float, metric: str, threshold: float, direction: str,
                name: str, where: str) -> Part:
    d = _rows(df, method, x)
    if d.empty:
        return missing(name, f"{LABELS.get(method, method)} {where}")
    return Part(name, *judge(level(d, metric), threshold, direction, METRIC_UNITS[metric][0],
                             signed=False))


def _ahead_of_each(df, x: float, metric: str, method: str, others: tuple[str, ...],
                   margin: float, relative: bool, name: str, where: str) -> tuple[Part, str]:
    """`method` ahead of every one of `others` by `margin` at x (paired on the same episodes).
    Returns the part, decided by the comparison that holds least, and the `ours` text: the
    difference from the closest competitor (the smallest lead)."""
    unit = REL if relative else METRIC_UNITS[metric][1]
    mine = _rows(df, method, x)
    if mine.empty:
        return missing(name, f"{LABELS.get(method, method)} {where}"), "n/a"
    present = [o for o in others if not _rows(df, o, x).empty]
    if not present:
        return missing(name, f"{', '.join(LABELS.get(o, o) for o in others)} {where}"), "n/a"
    judged = []
    for o in present:
        iv = paired(mine, _rows(df, o, x), metric, relative)
        judged.append((o, iv, *judge(iv, margin, "above", unit, f"pairs with {o}")))
    closest = min(judged, key=lambda j: j[1].mean if j[1].n else np.inf)
    decisive = min(judged, key=lambda j: (PRECEDENCE.index(j[2]),
                                          j[1].mean if j[1].n else np.inf))
    ours = f"{unit.pm(closest[1], True)} vs {closest[0]}"
    reason = f"vs {decisive[0]}: {decisive[3]}"
    if len(present) > 1:
        reason += f" (judged against each of {', '.join(present)})"
    return Part(name, decisive[2], reason), ours


def _claim(claim: str, paper: str, ours: str, parts: list[Part], note: str = "") -> Claim:
    verdict, reason = combine(parts)
    return Claim(claim, paper, ours, verdict, reason + (f"; {note}" if note else ""))


# --- Figs. 5-7 -----------------------------------------------------------------------------------
def _missing_claim(claim: str, paper: str, what: str) -> Claim:
    return Claim(claim, paper, "n/a", NOT_COMPARABLE, f"missing: {what}")


def _fig5_claims(f5: pd.DataFrame | None) -> list[Claim]:
    eta, c = "energy_efficiency_bit_per_j", "completion_ratio"
    claims = (("Energy efficiency at 10 UAVs", "> 22,000 bit/J"),
              ("Energy-efficiency gain over the second best at 10 UAVs", "~ +10%"),
              ("Completion at 10 UAVs (HAPPO ~85%)", "> 90% (HAPPO ~85%)"))
    d10 = _rows(f5, "dhappo", 10)
    if d10.empty:
        return [_missing_claim(name, paper, "D-HAPPO's Fig. 5 results at 10 UAVs")
                for name, paper in claims] + [_latency_falls(f5)]
    where = "at 10 UAVs"
    iv = level(d10, eta)
    out = [Claim(*claims[0], BITJ.pm(iv), NOT_COMPARABLE,
                 "bit/J scales with the calibrated load (tasks per slot) and hover power; ours is "
                 f"{'above' if iv.mean > 22000 else 'below'} 22,000")]
    others = tuple(m for m in BASELINES if m != "dhappo")
    part, ours = _ahead_of_each(f5, 10, eta, "dhappo", others, 0.10, True,
                                "gain >= +10% over every other method", where)
    out.append(_claim(*claims[1], ours, [part]))
    above = _level_part(f5, "dhappo", 10, c, 0.90, "above", "D-HAPPO > 90%", where)
    gap, gap_ours = _ahead_of_each(f5, 10, c, "dhappo", ("happo",), 0.05, False,
                                   "D-HAPPO - HAPPO >= +5 pts (90% vs 85%)", where)
    out.append(_claim(*claims[2], f"{PCT.pm(level(d10, c))} (HAPPO "
                      f"{PCT.pm(level(_rows(f5, 'happo', 10), c))}); paired {gap_ours}",
                      [above, gap]))
    return out + [_latency_falls(f5)]


def _seed_means(d: pd.DataFrame, metric: str) -> pd.Series:
    return d.groupby("train_seed")[metric].mean() if _has_seed(d) else pd.Series(dtype=float)


def _latency_falls(f5: pd.DataFrame | None) -> Claim:
    """~2.3 s at 2 UAVs falling to ~1.5 s at 10: the fall per training seed (the 10-UAV and the
    2-UAV policies of the same seed), and each end within 25% of the paper's."""
    lat = "avg_latency_s"
    l2, l10 = (_seed_means(_rows(f5, "dhappo", x), lat) for x in (2, 10))
    name = "Latency from 2 to 10 UAVs"
    if l2.empty or l10.empty:
        gone = [f"{x} UAVs" for x, s in ((2, l2), (10, l10)) if s.empty]
        return _missing_claim(name, "~2.3 s -> ~1.5 s",
                              f"D-HAPPO's Fig. 5 results at {' and '.join(gone)}")
    fall = (l10 - l2).dropna()
    parts = [Part("falling", *judge(Interval.of(fall), 0.0, "below", SEC, "seeds at both ends")),
             Part("2 UAVs ~2.3 s", *judge_within(Interval.of(l2), 0.75 * 2.3, 1.25 * 2.3, SEC)),
             Part("10 UAVs ~1.5 s", *judge_within(Interval.of(l10), 0.75 * 1.5, 1.25 * 1.5,
                                                  SEC))]
    return _claim(name, "~2.3 s -> ~1.5 s",
                  f"{SEC.pm(Interval.of(l2))} -> {SEC.pm(Interval.of(l10))}", parts,
                  "each end within 25% of the paper's")


def _fig6_claims(f6: pd.DataFrame | None) -> list[Claim]:
    c = "completion_ratio"
    name, paper = "Completion at 1.1 Mbit", "> 75%, > 8% over the best baseline"
    if _rows(f6, "dhappo", 1.1).empty:
        return [_missing_claim(name, paper, "D-HAPPO's Fig. 6 results at 1.1 Mbit")]
    above = _level_part(f6, "dhappo", 1.1, c, 0.75, "above", "> 75%", "at 1.1 Mbit")
    gain, ours = _ahead_of_each(f6, 1.1, c, "dhappo", BASELINES, 0.08, True,
                                "gain > +8% over every baseline", "at 1.1 Mbit")
    return [_claim(name, paper, f"{PCT.pm(level(_rows(f6, 'dhappo', 1.1), c))}; {ours}",
                   [above, gain])]


def _fig7_claims(f7: pd.DataFrame | None) -> list[Claim]:
    c, lat, top = "completion_ratio", "avg_latency_s", 1.8e7
    out = []
    name, paper = "Completion at 18 MHz", "> 90%, +6% over HAPPO"
    if _rows(f7, "dhappo", top).empty:
        out.append(_missing_claim(name, paper, "D-HAPPO's Fig. 7 results at 18 MHz"))
    else:
        above = _level_part(f7, "dhappo", top, c, 0.90, "above", "> 90%", "at 18 MHz")
        gain, ours = _ahead_of_each(f7, top, c, "dhappo", ("happo",), 0.06, True,
                                    "gain >= +6% over HAPPO", "at 18 MHz")
        out.append(_claim(name, paper, f"{PCT.pm(level(_rows(f7, 'dhappo', top), c))}; {ours}",
                          [above, gain]))
    name, paper = "Latency at every bandwidth", "< 2 s"
    d = _rows(f7, "dhappo")
    if d.empty:
        out.append(_missing_claim(name, paper, "D-HAPPO's Fig. 7 results"))
        return out
    xs = sorted(d.x.unique())
    parts = [_level_part(f7, "dhappo", x, lat, 2.0, "below", f"{x / 1e6:g} MHz", "")
             for x in xs]
    worst = max(xs, key=lambda x: level(_rows(f7, "dhappo", x), lat).mean)
    out.append(_claim(name, paper, f"max {SEC.pm(level(_rows(f7, 'dhappo', worst), lat))} "
                      f"(at {worst / 1e6:g} MHz)", parts))
    return out


def sweep_claims(results: dict[str, pd.DataFrame]) -> list[Claim]:
    """The claims of Figs. 5-7 on the test episodes: results = {"fig5": ..., "fig6": ...,
    "fig7": ...} (lain.results.sweep_results; a missing sweep reads "not comparable")."""
    return (_fig5_claims(results.get("fig5")) + _fig6_claims(results.get("fig6"))
            + _fig7_claims(results.get("fig7")))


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


def _by_seed(curves: list[pd.DataFrame], reference: list[pd.DataFrame]):
    """Pairs (curve, reference curve) of the same training seed (curve.attrs["seed"], set by
    lain.results; in list order where a curve has none)."""
    if all("seed" in c.attrs for c in [*curves, *reference]):
        ref = {r.attrs["seed"]: r for r in reference}
        return [(c, ref[c.attrs["seed"]]) for c in curves if c.attrs["seed"] in ref]
    return list(zip(curves, reference))


def higher_part(a: list[pd.DataFrame], b: list[pd.DataFrame], name: str) -> Part:
    """Final level of `a` minus that of `b`, paired by seed, above 0."""
    diff = [final_level(x) - final_level(y) for x, y in _by_seed(a, b)]
    return Part(name, *judge(Interval.of(diff), 0.0, "above", REWARD,
                             "pairs of curves with two validations"))


def faster_part(a: list[pd.DataFrame], b: list[pd.DataFrame], target: float, rising: bool,
                name: str) -> Part:
    """Env-steps for `a` to reach `target` minus those of `b`, paired by seed, below 0; "not
    resolved" when the mean difference is within the validation spacing at the crossings
    (each crossing is known only to within that spacing)."""
    pairs = [(steps_to(x, target, rising), steps_to(y, target, rising)) for x, y in _by_seed(a, b)]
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


def _convergence(curves: dict[str, list[pd.DataFrame]]) -> Claim:
    name, paper = "Better convergence than HAPPO (default setting)", "D-HAPPO higher and faster"
    d, h = curves.get("dhappo") or [], curves.get("happo") or []
    if not d or not h:
        gone = [LABELS[m] for m, c in (("dhappo", d), ("happo", h)) if not c]
        return _missing_claim(name, paper, f"{' and '.join(gone)} training curves")
    target, rising = common_target([d, h])
    fd, fh = (Interval.of([final_level(c) for c in g]) for g in (d, h))
    parts = [higher_part(d, h, "higher (final, paired by seed)"),
             faster_part(d, h, target, rising, "faster (env-steps, paired by seed)")]
    return _claim(name, paper, f"final {REWARD.pm(fd)} vs {REWARD.pm(fh)}", parts,
                  "final = mean of the last fifth of the validations (at least two); the level "
                  "is 90% of the way from the first validation to the lower final")


# --- Fig. 4 --------------------------------------------------------------------------------------
def _panel_values(fig4: pd.DataFrame | None, members: list[str]) -> str:
    """The test-episode reward of each member present, and the best by mean."""
    shown = {m: level(_rows(fig4, m), FIG4_METRIC) for m in members}
    shown = {m: iv for m, iv in shown.items() if iv.n}
    if not shown:
        return "n/a"
    best = max(shown, key=lambda m: shown[m].mean)
    return f"{best} best by mean (" + ", ".join(f"{m} {REWARD.pm(iv)}"
                                                 for m, iv in shown.items()) + ")"


def best_part(fig4: pd.DataFrame | None, members: list[str], claimed: tuple[str, ...],
              name: str) -> Part:
    """Each claimed member better than each other member of the panel: the test-episode reward
    of seed s minus that of the other's seed s on the same episodes, interval above 0. Ties are
    ties: the default variant is not preferred."""
    present = [m for m in members if not _rows(fig4, m).empty]
    mine = [m for m in claimed if m in present]
    others = [m for m in present if m not in claimed]
    if not mine:
        return missing(name, f"test-episode results of {' / '.join(claimed)}")
    if not others:
        return missing(name, "test-episode results of another variant of the panel")
    judged = []
    for c in mine:
        for o in others:
            iv = paired(_rows(fig4, c), _rows(fig4, o), FIG4_METRIC)
            judged.append((f"{c} - {o}", iv, *judge(iv, 0.0, "above", REWARD,
                                                   f"seed pairs of {c} and {o}")))
    decisive = min(judged, key=lambda j: (PRECEDENCE.index(j[2]), j[1].mean if j[1].n else 0))
    absent = [m for m in claimed if m not in present]
    note = f"; not run: {', '.join(absent)}" if absent else ""
    return Part(name, decisive[2], f"{decisive[0]} {REWARD.pm(decisive[1], True)}: "
                f"{decisive[3]} (each claimed variant against each other){note}")


def fastest_part(curves: dict[str, list[pd.DataFrame]], members: list[str],
                 claimed: tuple[str, ...], name: str) -> Part:
    """Each claimed member faster than each other member (faster_part), to a level every member
    reaches on average (common_target)."""
    present = [m for m in members if curves.get(m)]
    mine = [m for m in claimed if m in present]
    others = [m for m in present if m not in claimed]
    if not mine:
        return missing(name, f"training curves of {' / '.join(claimed)}")
    if not others:
        return missing(name, "training curves of another variant of the panel")
    target, rising = common_target([curves[m] for m in present])
    parts = [faster_part(curves[c], curves[o], target, rising, f"{c} - {o}")
             for c in mine for o in others]
    decisive = min(parts, key=lambda p: PRECEDENCE.index(p.verdict))
    return Part(name, decisive.verdict, f"{decisive.name}: {decisive.reason}")


# (panel, claim, paper, the values the paper finds best, a note on what is not judged)
FIG4_CLAIMS = (
    ("activation", "Fig. 4a: tanh and ReLU rewards", "near 50, best", ("tanh", "relu"),
     "the level (near 50) is not comparable: the reward's scale depends on alpha, gamma and the "
     "load"),
    ("actor_lr", "Fig. 4b: best actor learning rate", "5e-4", ("0.0005",), ""),
    ("hidden", "Fig. 4c: best hidden size", "128 / 256", ("128", "256"), ""),
)
FIG4_FASTEST = ("latent_dim", "Fig. 4d: fastest latent dimensions", "32 / 64", ("32", "64"))


def _with_value(members: dict[str, str], values: tuple[str, ...]) -> tuple[str, ...]:
    """The panel's runs that set one of `values` (members: run -> the value it sets)."""
    return tuple(m for m, v in members.items() if v in values)


def _named(members: dict[str, str]) -> str:
    return ", ".join(f"{m} = {v}" for m, v in members.items())


def fig4_claims(curves: dict[str, list[pd.DataFrame]], panels: dict[str, dict[str, str]],
                fig4: pd.DataFrame | None) -> list[Claim]:
    """Fig. 4's orderings. "Best" on the test episodes, from each run's final checkpoint
    (results/fig4.csv: episodes no training setting was chosen on); "fastest" on the validation
    curves, the only record of how fast a run got there. panels: {panel: {run: its value}}."""
    out = []
    for panel, claim, paper, values, note in FIG4_CLAIMS:
        members = panels.get(panel, {})
        part = best_part(fig4, list(members), _with_value(members, values),
                         "best on the test episodes")
        absent = [v for v in values if v not in members.values()]
        out.append(_claim(claim, paper, _panel_values(fig4, list(members)), [part],
                          "; ".join(x for x in (note, _named(members), absent and
                                                f"not run: {', '.join(absent)}") if x)))
    panel, claim, paper, values = FIG4_FASTEST
    members = panels.get(panel, {})
    part = fastest_part(curves, list(members), _with_value(members, values),
                        "fastest (validation curves)")
    run = [m for m in members if curves.get(m)]
    ours = "n/a"
    if run:
        target, rising = common_target([curves[m] for m in run])
        ours = f"steps to {REWARD(target)}: " + ", ".join(
            f"{m} {STEPS.pm(Interval.of([steps_to(c, target, rising)[0] for c in curves[m]]))}"
            for m in run)
    out.append(_claim(claim, paper, ours, [part],
                      f"{_named(members)}; speed is read on the validation curves (only the "
                      "final checkpoint is kept for the test episodes)"))
    return out


def curve_claims(curves: dict[str, list[pd.DataFrame]], panels: dict[str, list[str]],
                 fig4: pd.DataFrame | None = None) -> list[Claim]:
    """curves: group name -> curves over seeds ("happo", "dhappo", and Fig. 4's runs: "default"
    and the variant names); panels: Fig. 4 panel -> {run: the value it sets}
    (lain.results.curve_groups); fig4: the runs on the test episodes
    (lain.results.fig4_results)."""
    return [_convergence(curves)] + fig4_claims(curves, panels, fig4)


def flattening(curves: dict[str, list[pd.DataFrame]],
               methods: tuple[str, ...] = ("happo", "dhappo")) -> pd.DataFrame:
    """The budget's flattening check, one row per method's default-setting curves.

    On the validation curves (CURVE_Y), over the last fifth of the validated updates (at least
    two), `move` is how much the seed-mean reward
    changes from the first to the last of them. The criterion compares it with the curve's 95%
    band as drawn (the t-interval over seeds at each update), averaged over the last fifth:
    `flattened` if |move| < band_95. `mean_band_95`, the 95% half-width over seeds of the
    last-fifth mean, is the stricter yardstick, shown beside it. One seed has no band.
    """
    rows = []
    for m in methods:
        runs = curves.get(m) or []
        if not runs:
            continue
        length = min(len(c) for c in runs)
        n = max(2, length // 5)
        tail = np.stack([c[CURVE_Y].to_numpy()[:length][-n:] for c in runs])
        mean_tail = tail.mean(axis=0)
        move = float(mean_tail[-1] - mean_tail[0])
        band = float(np.mean([mean_ci(tail[:, i])[1] for i in range(n)]))
        level_, mean_band = mean_ci(tail.mean(axis=1))

        def verdict(width: float) -> str:
            return "n/a (one seed)" if len(runs) < 2 else "yes" if abs(move) < width else "no"
        rows.append({"method": m, "seeds": len(runs), "updates": length, "last_fifth": n,
                     "last_fifth_mean": level_, "move": move, "band_95": band,
                     "flattened": verdict(band), "mean_band_95": mean_band,
                     "within_mean_band": verdict(mean_band)})
    return pd.DataFrame(rows)


def budget_check(groups: dict[tuple[str, str], list[pd.DataFrame]]) -> pd.DataFrame:
    """`flattening` for every trained policy: {(method, policy): curves over seeds}, one row
    each (a `policy` column after `method`), those without curves left out."""
    rows = [flattening({m: runs}, (m,)).assign(policy=pol)
            for (m, pol), runs in groups.items() if runs]
    if not rows:
        return pd.DataFrame()
    out = pd.concat(rows, ignore_index=True)
    return out[["method", "policy", *[c for c in out if c not in ("method", "policy")]]]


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
    means = {m: level(_rows(df, m, x), metric).mean for m in YARDSTICKS}
    means = {m: v for m, v in means.items() if np.isfinite(v)}
    return max(means, key=means.get) if means else None


def point_difference(df: pd.DataFrame, x: float, a: str, b: str | None,
                     metric: str = "completion_ratio") -> tuple[Interval, str]:
    """`a` minus `b` at x, paired on the same episodes, and its verdict against 0."""
    if b is None:
        return Interval.of([]), NOT_COMPARABLE
    iv = paired(_rows(df, a, x), _rows(df, b, x), metric)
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
                row[m] = POINTS.pm(level(_rows(df, m, x), metric))
            for m in shown:
                mu = level(_rows(df, m, x), metric).mean
                row[m] = (f"{100 * mu:.1f}" if np.isfinite(mu)
                          else NOT_RUN if m == CAP_BLIND else "n/a")
            better = better_yardstick(df, x, metric)
            for name, a, b in DIFFERENCES:
                iv, verdict = point_difference(df, x, a, b or better, metric)
                row[name] = POINTS.pm(iv, True)
                row[f"{name}: verdict"] = verdict
            run = not _rows(df, CAP_BLIND, x).empty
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
    lain.results.evaluate_derived), mean ± the 95% interval over training seeds; each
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
        if _rows(df, method, x).empty:
            continue
        row = {"learner": method, "completion": POINTS.pm(level(_rows(df, method, x), metric))}
        pairs = [(f"- {better or 'better'}", better), ("- obs-rule", "obs-rule")]
        if method.endswith("-derived"):
            pairs.append(("paper - derived", None))
        for name, other in pairs:
            if name == "paper - derived":
                base = method.removesuffix("-derived")
                iv, verdict = point_difference(df, x, base, method, metric)
            elif other is None or _rows(df, other, x).empty:
                iv, verdict = Interval.of([]), NOT_COMPARABLE
            else:
                iv, verdict = point_difference(df, x, method, other, metric)
            row[name] = POINTS.pm(iv, True)
            row[f"{name}: verdict"] = verdict
        rows.append(row)
    return pd.DataFrame(rows)


# --- D-HAPPO's qualitative claims: robustness, learning stability, decision diversity ---------
# The paper's words (Sec. I and V) and how each is measured (model.md §11).
ROBUSTNESS = ("Robustness: D-HAPPO's drop under unseen conditions below HAPPO's",
              "improves robustness under uncertainties")
STABILITY = ("Learning stability: D-HAPPO's spread over seeds below HAPPO's",
             "learning stability")
DIVERSITY = ("Decision diversity: D-HAPPO's action entropy above HAPPO's",
             "more diverse decision-making")
NATS = Unit(1, " nats", 3)              # an entropy or a mutual information, per decision
OF_LEVEL = Unit(100, "%", 2)            # a spread over seeds, relative to the policy's level
# robustness_table's columns: (label, metric, unit, relative)
SHIFT_TABLE_METRICS = (("completion", "completion_ratio", PTS, False),
                       ("latency", "avg_latency_s", SEC, False),
                       ("energy efficiency", "energy_efficiency_bit_per_j", REL, True))


def default_setting(results: dict[str, pd.DataFrame]) -> pd.DataFrame | None:
    """The default setting's rows (its test episodes), from the first sweep that holds it."""
    for df in results.values():
        if df is not None and "setting" in df and (df.setting == "default").any():
            return df[df.setting == "default"]
    return None


def _per_seed(d: pd.DataFrame, other: pd.DataFrame, metric: str) -> pd.Series:
    """`d` minus `other` on the same episodes, one value per training seed of `d` that pairs
    (paired_units seed by seed), indexed by the seed."""
    out = {}
    for seed in sorted(d.train_seed.dropna().unique()) if _has_seed(d) else []:
        units = paired_units(d[d.train_seed == seed], other[other.train_seed == seed], metric)
        if units.size:
            out[int(seed)] = float(units[0])
    return pd.Series(out, dtype=float)


def _shift_names(shifted: pd.DataFrame) -> list[str]:
    return list(dict.fromkeys(shifted["shift"])) if "shift" in shifted else []


def shift_drop_part(default: pd.DataFrame, shifted: pd.DataFrame, shift: str) -> tuple[Part, str]:
    """One shift: each learner's drop (default minus shifted completion, seed s on the same test
    episodes), and D-HAPPO's drop minus HAPPO's, paired by seed, below 0 (a smaller drop).
    Returns the part and the `ours` text."""
    c = "completion_ratio"
    here = shifted[shifted["shift"] == shift]
    drops = {m: _per_seed(_rows(default, m), _rows(here, m), c) for m in ("dhappo", "happo")}
    gone = [LABELS[m] for m, s in drops.items() if s.empty]
    if gone:
        return missing(shift, f"{' and '.join(gone)} at the default setting and under it"), \
            f"{shift}: n/a"
    diff = (drops["dhappo"] - drops["happo"]).dropna()
    part = Part(shift, *judge(Interval.of(diff), 0.0, "below", PTS, "seed pairs"))
    return part, (f"{shift} {PTS.pm(Interval.of(drops['dhappo']), True)} vs "
                  f"{PTS.pm(Interval.of(drops['happo']), True)}")


def robustness_claim(results: dict[str, pd.DataFrame], shifted: pd.DataFrame | None) -> Claim:
    """D-HAPPO's completion drops less than HAPPO's under every shift of `robustness.shifts`
    (results/shifted.csv: the default policy's checkpoints on shifted conditions no run trained
    on), each drop against the default setting's own results on the same test episodes."""
    default = default_setting(results)
    if default is None:
        return _missing_claim(*ROBUSTNESS, "the default setting's results")
    if shifted is None or shifted.empty or not _shift_names(shifted):
        return _missing_claim(*ROBUSTNESS, "the shifted runs (results/shifted.csv)")
    judged = [shift_drop_part(default, shifted, s) for s in _shift_names(shifted)]
    return _claim(*ROBUSTNESS, "drop, D-HAPPO vs HAPPO: " + "; ".join(o for _, o in judged),
                  [p for p, _ in judged],
                  "drop = default minus shifted completion, seed s on the same test episodes; "
                  "judged: D-HAPPO's drop minus HAPPO's, paired by seed, below 0; every shift "
                  "must hold")


def robustness_table(results: dict[str, pd.DataFrame], shifted: pd.DataFrame | None
                     ) -> pd.DataFrame:
    """Per shift and method: shifted minus default on the same test episodes, for completion
    (points), latency (s) and energy efficiency (relative), mean ± 95% interval over training
    seeds (a learner) or episodes (a rule). Empty without either input."""
    default = default_setting(results)
    if default is None or shifted is None or shifted.empty:
        return pd.DataFrame()
    rows = []
    for shift in _shift_names(shifted):
        here = shifted[shifted["shift"] == shift]
        for method in dict.fromkeys(here.method):
            row = {"shift": shift, "method": method}
            for label, metric, unit, relative in SHIFT_TABLE_METRICS:
                iv = paired(_rows(here, method), _rows(default, method), metric, relative)
                row[label] = unit.pm(iv, True)
            rows.append(row)
    return pd.DataFrame(rows)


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


def stability_table(groups: dict[tuple[str, str], list[pd.DataFrame]]) -> pd.DataFrame:
    """Per trained policy with both learners' curves: each learner's spreads (curve_spread) and
    the policy's level (the mean of the two learners' mean final levels), and D-HAPPO's spread
    minus HAPPO's relative to that level."""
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


def _spread_part(table: pd.DataFrame, column: str, name: str) -> Part:
    values = table[column].dropna() if column in table else pd.Series(dtype=float)
    if values.size < 2:
        return Part(name, NOT_COMPARABLE,
                    f"{values.size} trained polic{'y' if values.size == 1 else 'ies'} with two "
                    "training seeds or more of both learners: no interval over policies")
    return Part(name, *judge(Interval.of(values, "policies"), 0.0, "below", OF_LEVEL,
                             "policies"))


def stability_claim(groups: dict[tuple[str, str], list[pd.DataFrame]]) -> Claim:
    """D-HAPPO's validation curves spread less over training seeds than HAPPO's, at the trained
    policies (lain.results.policy_curves): the final level's SD and the curve's mean SD, each
    D-HAPPO's minus HAPPO's relative to the policy's level, interval over the policies (each
    trained independently, its spreads from its own seeds)."""
    table = stability_table(groups)
    if table.empty:
        return _missing_claim(*STABILITY, "training curves of both learners at any policy")
    parts = [_spread_part(table, "final: dhappo - happo", "final level's SD / level"),
             _spread_part(table, "curve: dhappo - happo", "curve's mean SD / level")]
    means = {k: Interval.of(table[k], "policies") for k in ("final: dhappo - happo",
                                                             "curve: dhappo - happo")}
    ours = (f"D-HAPPO - HAPPO, SD over seeds / level: final "
            f"{OF_LEVEL.pm(means['final: dhappo - happo'], True)}, curve "
            f"{OF_LEVEL.pm(means['curve: dhappo - happo'], True)} ({len(table)} policies)")
    return _claim(*STABILITY, ours, parts,
                  "SD over training seeds of the final level (mean of the last fifth of the "
                  "validations) and, averaged over the validations after the untrained one, of "
                  "the validation reward; the level = the mean of both learners' finals (reward "
                  "scales differ between policies); judged below 0, every part must hold")


def _div_by_seed(div: pd.DataFrame, method: str, column: str = "entropy") -> pd.Series:
    d = div[div.method == method].dropna(subset=[column])
    return d.set_index(d.train_seed.astype(int))[column]


def diversity_claim(div: pd.DataFrame | None) -> Claim:
    """D-HAPPO's per-decision action entropy on the default setting's test episodes (its
    mixture over latents; lain.claim_runs.evaluate_diversity) above HAPPO's, paired by training
    seed; the latent's own part, I(a; z | o), shown beside it."""
    if div is None or div.empty:
        return _missing_claim(*DIVERSITY, "the diversity measure (results/diversity.csv)")
    d, h = _div_by_seed(div, "dhappo"), _div_by_seed(div, "happo")
    if d.empty or h.empty:
        gone = [LABELS[m] for m, s in (("dhappo", d), ("happo", h)) if s.empty]
        return _missing_claim(*DIVERSITY, f"{' and '.join(gone)} in results/diversity.csv")
    diff = (d - h).dropna()
    part = Part("entropy higher (paired by seed)",
                *judge(Interval.of(diff), 0.0, "above", NATS, "seed pairs"))
    mi = Interval.of(_div_by_seed(div, "dhappo", "mutual_information"))
    ours = (f"{NATS.pm(Interval.of(d))} vs {NATS.pm(Interval.of(h))} per decision; "
            f"the latent's I(a; z | o) {NATS.pm(mi)}")
    return _claim(*DIVERSITY, ours, [part],
                  "entropy of the policy's distribution over destinations at each decision the "
                  "deterministic policy makes on the test episodes (D-HAPPO: the mixture over "
                  "latents), mean per decision")


def dhappo_claims(results: dict[str, pd.DataFrame], shifted: pd.DataFrame | None,
                  groups: dict[tuple[str, str], list[pd.DataFrame]],
                  diversity: pd.DataFrame | None) -> list[Claim]:
    """The three qualitative claims: robustness (results/shifted.csv against the default
    setting's results), learning stability (every trained policy's curves,
    lain.results.policy_curves), decision diversity (results/diversity.csv)."""
    return [robustness_claim(results, shifted), stability_claim(groups),
            diversity_claim(diversity)]


def claims_table(claims: list[Claim]) -> pd.DataFrame:
    return pd.DataFrame([c.__dict__ for c in claims])
