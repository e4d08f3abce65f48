"""The paper's claims (model.md §11), each checked against our results: paper / ours / verdict.

Generated from the results files and training curves, never typed by hand. A numeric claim
whose scale depends on this reproduction's calibrated free parameters (load, reward weights)
is reported but judged "not comparable"; relative claims (orderings, gains) are judged.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from lain.experiments import CURVE_Y
from lain.methods import figure_methods, get
from lain.plots import mean_ci, paired_difference, unit_values

# What D-HAPPO is compared with in the claims: the paper's baselines drawn in Figs. 5-7, and HAPPO.
BASELINES = tuple(m for m in figure_methods() if get(m).kind == "baseline") + ("happo",)


@dataclass
class Claim:
    claim: str
    paper: str
    ours: str
    verdict: str
    reason: str


def _fmt(mu: float, hw: float, pct: bool = False) -> str:
    if not np.isfinite(mu):
        return "n/a"
    if pct:
        return f"{100 * mu:.1f}% ± {100 * hw:.1f}"
    return f"{mu:,.3g} ± {hw:,.2g}"


def _at(df: pd.DataFrame, method: str, x: float, metric: str) -> tuple[float, float]:
    d = df[(df.method == method) & np.isclose(df.x, x)]
    return mean_ci(unit_values(d, metric)) if len(d) else (float("nan"), float("nan"))


def _paired(df: pd.DataFrame, method: str, other: str, x: float, metric: str) -> str:
    """"<method> - <other> = mean ± 95% half-width" on the same episodes (over training seeds)."""
    at = np.isclose(df.x, x)
    mu, hw = paired_difference(df[(df.method == method) & at], df[(df.method == other) & at],
                               metric)
    scale, unit = (100, " pts") if metric == "completion_ratio" else (1, "")
    return (f"paired {method} - {other}: {scale * mu:+.1f} ± {scale * hw:.1f}{unit}"
            if np.isfinite(mu) else f"paired {method} - {other}: n/a")


def _gain(df: pd.DataFrame, x: float, metric: str, against: tuple[str, ...]) -> tuple[float, str]:
    """Relative gain of D-HAPPO over the best of `against` at x (mean values)."""
    ours = _at(df, "dhappo", x, metric)[0]
    others = {m: _at(df, m, x, metric)[0] for m in against}
    others = {m: v for m, v in others.items() if np.isfinite(v)}
    if not np.isfinite(ours) or not others:
        return float("nan"), "n/a"
    best = max(others, key=others.get)
    return ours / others[best] - 1.0, best


def _missing(claim: str, paper: str) -> Claim:
    return Claim(claim, paper, "n/a", "not comparable", "no result for this setting/method")


def sweep_claims(results: dict[str, pd.DataFrame]) -> list[Claim]:
    out = []
    f5, f6, f7 = (results.get(k) for k in ("fig5", "fig6", "fig7"))
    if f5 is not None and (f5.method == "dhappo").any():
        mu, hw = _at(f5, "dhappo", 10, "energy_efficiency_bit_per_j")
        out.append(Claim("Energy efficiency at 10 UAVs", "> 22,000 bit/J", _fmt(mu, hw),
                         "not comparable",
                         "bit/J scales with the calibrated load (tasks per slot) and hover power;"
                         f" ours is {'above' if mu > 22000 else 'below'} 22,000"))
        g, best = _gain(f5, 10, "energy_efficiency_bit_per_j", BASELINES)
        out.append(Claim("Energy-efficiency gain over the second best at 10 UAVs", "~ +10%",
                         f"{100 * g:+.1f}% vs {best} "
                         f"({_paired(f5, 'dhappo', best, 10, 'energy_efficiency_bit_per_j')} bit/J)"
                         if best != "n/a" else "n/a",
                         "confirmed" if g >= 0.05 else "not confirmed",
                         "confirmed if D-HAPPO leads by at least half the claimed margin"))
        mu, hw = _at(f5, "dhappo", 10, "completion_ratio")
        hmu, hhw = _at(f5, "happo", 10, "completion_ratio")
        ok = mu > 0.9 and abs(hmu - 0.85) <= 0.05
        out.append(Claim("Completion at 10 UAVs (HAPPO ~85%)", "> 90% (HAPPO ~85%)",
                         f"{_fmt(mu, hw, True)} (HAPPO {_fmt(hmu, hhw, True)})",
                         "confirmed" if ok else "not confirmed", "D-HAPPO > 90% and HAPPO 80-90%"))
        l2, _ = _at(f5, "dhappo", 2, "avg_latency_s")
        l10, _ = _at(f5, "dhappo", 10, "avg_latency_s")
        ok = np.isfinite(l2) and np.isfinite(l10) and l10 < l2 and abs(l2 / 2.3 - 1) <= 0.25 \
            and abs(l10 / 1.5 - 1) <= 0.25
        out.append(Claim("Latency from 2 to 10 UAVs", "~2.3 s -> ~1.5 s",
                         f"{l2:.2f} s -> {l10:.2f} s", "confirmed" if ok else "not confirmed",
                         "falling, each end within 25% of the paper's"))
    else:
        out += [_missing("Fig. 5 claims (10 UAVs)", "eta > 22,000 bit/J, completion > 90%")]
    if f6 is not None and (f6.method == "dhappo").any():
        mu, hw = _at(f6, "dhappo", 1.1, "completion_ratio")
        g, best = _gain(f6, 1.1, "completion_ratio", BASELINES)
        ok = mu > 0.75 and g >= 0.08
        out.append(Claim("Completion at 1.1 Mbit", "> 75%, > 8% over the best baseline",
                         f"{_fmt(mu, hw, True)}, {100 * g:+.1f}% vs {best}"
                         + (f" ({_paired(f6, 'dhappo', best, 1.1, 'completion_ratio')})"
                            if best != "n/a" else ""),
                         "confirmed" if ok else "not confirmed", "both parts must hold"))
    else:
        out.append(_missing("Completion at 1.1 Mbit", "> 75%, > 8% over the best baseline"))
    if f7 is not None and (f7.method == "dhappo").any():
        top = float(f7.x.max())
        mu, hw = _at(f7, "dhappo", top, "completion_ratio")
        g, _ = _gain(f7, top, "completion_ratio", ("happo",))
        ok = mu > 0.9 and g >= 0.06
        out.append(Claim(f"Completion at {top / 1e6:g} MHz", "> 90%, +6% over HAPPO",
                         f"{_fmt(mu, hw, True)}, {100 * g:+.1f}% vs HAPPO "
                         f"({_paired(f7, 'dhappo', 'happo', top, 'completion_ratio')})",
                         "confirmed" if ok else "not confirmed", "both parts must hold"))
        lat = [_at(f7, "dhappo", x, "avg_latency_s")[0] for x in sorted(f7.x.unique())]
        ok = all(np.isfinite(lat)) and max(lat) < 2.0
        out.append(Claim("Latency at every bandwidth", "< 2 s", f"max {max(lat):.2f} s",
                         "confirmed" if ok else "not confirmed", "every bandwidth of the sweep"))
    else:
        out.append(_missing("Fig. 7 claims", "> 90% at 18 MHz, latency < 2 s"))
    return out


def _final(curve: pd.DataFrame) -> float:
    """Mean validation reward over the last fifth of a curve."""
    n = max(1, len(curve) // 5)
    return float(curve[CURVE_Y].iloc[-n:].mean())


def _steps_to(curve: pd.DataFrame, frac: float = 0.9) -> float:
    """Environment steps at which the curve first reaches `frac` of its final level
    (measured from its first value, so negative rewards work too)."""
    r = curve[CURVE_Y].to_numpy()
    start, end = r[0], _final(curve)
    target = start + frac * (end - start)
    hit = np.nonzero((r >= target) if end >= start else (r <= target))[0]
    return float(curve.env_steps.iloc[hit[0]]) if hit.size else float("nan")


def curve_claims(curves: dict[str, list[pd.DataFrame]], panels: dict[str, list[str]]) -> list[Claim]:
    """curves: group name -> curves over seeds ("happo", "dhappo", and Fig. 4 variant names);
    panels: Fig. 4 panel -> the variant names in it (with "dhappo" as its default member)."""
    out = []
    if curves.get("dhappo") and curves.get("happo"):
        d = [_final(c) for c in curves["dhappo"]]
        h = [_final(c) for c in curves["happo"]]
        ds = [_steps_to(c) for c in curves["dhappo"]]
        hs = [_steps_to(c) for c in curves["happo"]]
        (dm, dh), (hm, hh) = mean_ci(np.array(d)), mean_ci(np.array(h))
        (dsm, _), (hsm, _) = mean_ci(np.array(ds)), mean_ci(np.array(hs))
        ok = dm >= hm and dsm <= hsm
        out.append(Claim("Better convergence than HAPPO (default setting)",
                         "D-HAPPO higher and faster",
                         f"final {dm:.1f} ± {dh:.1f} vs {hm:.1f} ± {hh:.1f}; 90% at "
                         f"{dsm:,.0f} vs {hsm:,.0f} steps",
                         "confirmed" if ok else "not confirmed",
                         f"final = mean of the last fifth; over {len(d)} and {len(h)} seeds"))
    else:
        out.append(_missing("Better convergence than HAPPO", "D-HAPPO higher and faster"))

    def best_of(panel: str, key) -> tuple[str, dict]:
        vals = {v: np.mean([key(c) for c in curves[v]]) for v in panels.get(panel, [])
                if curves.get(v)}
        vals = {k: v for k, v in vals.items() if np.isfinite(v)}
        return (max(vals, key=vals.get) if vals else "n/a"), vals

    act, vals = best_of("activation", _final)
    tanh_relu = [vals.get(k, np.nan) for k in ("dhappo", "act_relu")]
    out.append(Claim("Fig. 4a: tanh and ReLU rewards", "near 50, best",
                     f"tanh {tanh_relu[0]:.1f}, relu {tanh_relu[1]:.1f}; best {act}",
                     "not comparable", "the reward's scale depends on alpha, gamma and the load;"
                     f" ordering: {'tanh/relu best' if act in ('dhappo', 'act_relu') else 'another is best'}"))
    for panel, claim, paper, want in (
            ("actor_lr", "Fig. 4b: best actor learning rate", "5e-4", ("dhappo",)),
            ("hidden", "Fig. 4c: best hidden size", "128 / 256", ("dhappo", "hid_256"))):
        best, vals = best_of(panel, _final)
        out.append(Claim(claim, paper, f"{best} (final rewards: "
                         + ", ".join(f"{k} {v:.1f}" for k, v in vals.items()) + ")",
                         "confirmed" if best in want else ("not comparable" if best == "n/a"
                                                           else "not confirmed"),
                         "'dhappo' is the default (tanh, 5e-4, 128, latent 32)"))
    fastest, vals = best_of("latent_dim", lambda c: -_steps_to(c))
    out.append(Claim("Fig. 4d: fastest latent dimensions", "32 / 64",
                     f"{fastest} (steps to 90%: "
                     + ", ".join(f"{k} {-v:,.0f}" for k, v in vals.items()) + ")",
                     "confirmed" if fastest in ("dhappo", "lat_64") else
                     ("not comparable" if fastest == "n/a" else "not confirmed"),
                     "'dhappo' is latent 32"))
    return out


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
        level, mean_band = mean_ci(tail.mean(axis=1))

        def verdict(width: float) -> str:
            return "n/a (one seed)" if len(runs) < 2 else "yes" if abs(move) < width else "no"
        rows.append({"method": m, "seeds": len(runs), "updates": length, "last_fifth": n,
                     "last_fifth_mean": level, "move": move, "band_95": band,
                     "flattened": verdict(band), "mean_band_95": mean_band,
                     "within_mean_band": verdict(mean_band)})
    return pd.DataFrame(rows)


YARDSTICKS = ("lb-rbo", "random-mix", "coord-greedy")


def learners_table(results: dict[str, pd.DataFrame], metric: str = "completion_ratio"
                   ) -> pd.DataFrame:
    """At every point of Figs. 5-7: each learner and the yardsticks (mean; a learner's ± is the
    95% interval over training seeds), and paired differences on the same test episodes
    (over training seeds): D-HAPPO - HAPPO, and each learner minus the better of LB-RBO and
    the random mixture at that point. Completion in points."""
    rows = []
    for sweep, df in results.items():
        if df is None or not (df.method.isin(["dhappo", "happo"])).any():
            continue
        for x in sorted(df.x.unique()):
            row = {"sweep": sweep, "x": x}
            for m in ("dhappo", "happo") + YARDSTICKS:
                mu, hw = _at(df, m, x, metric)
                row[m] = (f"{100 * mu:.1f} ± {100 * hw:.1f}" if m in ("dhappo", "happo")
                          else f"{100 * mu:.1f}") if np.isfinite(mu) else "n/a"
            better = max(("lb-rbo", "random-mix"), key=lambda m: _at(df, m, x, metric)[0])
            at = np.isclose(df.x, x)
            for name, (a, b) in (("dhappo - happo", ("dhappo", "happo")),
                                 ("dhappo - better", ("dhappo", better)),
                                 ("happo - better", ("happo", better))):
                mu, hw = paired_difference(df[(df.method == a) & at], df[(df.method == b) & at],
                                           metric)
                row[name] = f"{100 * mu:+.1f} ± {100 * hw:.1f}" if np.isfinite(mu) else "n/a"
            row["better"] = better
            rows.append(row)
    return pd.DataFrame(rows)


def claims_table(claims: list[Claim]) -> pd.DataFrame:
    return pd.DataFrame([c.__dict__ for c in claims])
