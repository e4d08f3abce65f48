"""The paper's claims (model.md §11), each checked against our results: paper / ours / verdict.

Generated from the results files and training curves, never typed by hand; each verdict is read
by the rule of lain.verdicts (`judge`), on the intervals of lain.stats.

Margins are the paper's, as it states them: "+10%", "> 8%", "+6%" are relative gains (per
seed, the ratio of the means on the same episodes, minus 1); "> 90% (HAPPO ~85%)" asks D-HAPPO
above 90% and 5 points over HAPPO. A claim of several parts holds only if every part does.

D-HAPPO's qualitative claims (`dhappo_claims`: robustness, learning stability, decision
diversity; margin 0 against HAPPO) follow the same rule: a drop under a shift and an action
entropy paired by training seed, a spread over seeds paired by trained policy (its unit:
the policies, each trained independently; model.md §11).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from lain.experiments import CURVE_Y
from lain.method_info import figure_methods, get
from lain.stats import Interval, has_seed, level, mean_ci, paired, paired_units
from lain.tables import stability_table
from lain.verdicts import (BITJ, FIG4_METRIC, LABELS, NATS, NOT_COMPARABLE, OF_LEVEL, PCT,
                           PRECEDENCE, PTS, REWARD, SEC, STEPS, Claim, Part, ahead_of_each,
                           common_target, default_setting, faster_part, final_level, higher_part,
                           judge, judge_within, judged_claim, level_part, method_rows, missing,
                           missing_claim, shifts_in, steps_to)

# What D-HAPPO is compared with in the claims: the paper's baselines drawn in Figs. 5-7, and HAPPO.
BASELINES = tuple(m for m in figure_methods() if get(m).kind == "baseline") + ("happo",)


# --- Figs. 5-7 -----------------------------------------------------------------------------------
def _fig5_claims(f5: pd.DataFrame | None) -> list[Claim]:
    eta, c = "energy_efficiency_bit_per_j", "completion_ratio"
    claims = (("Energy efficiency at 10 UAVs", "> 22,000 bit/J"),
              ("Energy-efficiency gain over the second best at 10 UAVs", "~ +10%"),
              ("Completion at 10 UAVs (HAPPO ~85%)", "> 90% (HAPPO ~85%)"))
    d10 = method_rows(f5, "dhappo", 10)
    if d10.empty:
        return [missing_claim(name, paper, "D-HAPPO's Fig. 5 results at 10 UAVs")
                for name, paper in claims] + [_latency_falls(f5)]
    where = "at 10 UAVs"
    iv = level(d10, eta)
    out = [Claim(*claims[0], BITJ.pm(iv), NOT_COMPARABLE,
                 "bit/J scales with the calibrated load (tasks per slot) and hover power; ours is "
                 f"{'above' if iv.mean > 22000 else 'below'} 22,000")]
    others = tuple(m for m in BASELINES if m != "dhappo")
    part, ours = ahead_of_each(f5, 10, eta, "dhappo", others, 0.10, True,
                               "gain >= +10% over every other method", where)
    out.append(judged_claim(*claims[1], ours, [part]))
    above = level_part(f5, "dhappo", 10, c, 0.90, "above", "D-HAPPO > 90%", where)
    gap, gap_ours = ahead_of_each(f5, 10, c, "dhappo", ("happo",), 0.05, False,
                                  "D-HAPPO - HAPPO >= +5 pts (90% vs 85%)", where)
    out.append(judged_claim(*claims[2], f"{PCT.pm(level(d10, c))} (HAPPO "
                            f"{PCT.pm(level(method_rows(f5, 'happo', 10), c))}); paired "
                            f"{gap_ours}", [above, gap]))
    return out + [_latency_falls(f5)]


def _seed_means(d: pd.DataFrame, metric: str) -> pd.Series:
    return d.groupby("train_seed")[metric].mean() if has_seed(d) else pd.Series(dtype=float)


def _latency_falls(f5: pd.DataFrame | None) -> Claim:
    """~2.3 s at 2 UAVs falling to ~1.5 s at 10: the fall per training seed (the 10-UAV and the
    2-UAV policies of the same seed), and each end within 25% of the paper's."""
    lat = "avg_latency_s"
    l2, l10 = (_seed_means(method_rows(f5, "dhappo", x), lat) for x in (2, 10))
    name = "Latency from 2 to 10 UAVs"
    if l2.empty or l10.empty:
        gone = [f"{x} UAVs" for x, s in ((2, l2), (10, l10)) if s.empty]
        return missing_claim(name, "~2.3 s -> ~1.5 s",
                             f"D-HAPPO's Fig. 5 results at {' and '.join(gone)}")
    fall = (l10 - l2).dropna()
    parts = [Part("falling", *judge(Interval.of(fall), 0.0, "below", SEC, "seeds at both ends")),
             Part("2 UAVs ~2.3 s", *judge_within(Interval.of(l2), 0.75 * 2.3, 1.25 * 2.3, SEC)),
             Part("10 UAVs ~1.5 s", *judge_within(Interval.of(l10), 0.75 * 1.5, 1.25 * 1.5,
                                                  SEC))]
    return judged_claim(name, "~2.3 s -> ~1.5 s",
                        f"{SEC.pm(Interval.of(l2))} -> {SEC.pm(Interval.of(l10))}", parts,
                        "each end within 25% of the paper's")


def _fig6_claims(f6: pd.DataFrame | None) -> list[Claim]:
    c = "completion_ratio"
    name, paper = "Completion at 1.1 Mbit", "> 75%, > 8% over the best baseline"
    if method_rows(f6, "dhappo", 1.1).empty:
        return [missing_claim(name, paper, "D-HAPPO's Fig. 6 results at 1.1 Mbit")]
    above = level_part(f6, "dhappo", 1.1, c, 0.75, "above", "> 75%", "at 1.1 Mbit")
    gain, ours = ahead_of_each(f6, 1.1, c, "dhappo", BASELINES, 0.08, True,
                               "gain > +8% over every baseline", "at 1.1 Mbit")
    return [judged_claim(name, paper,
                         f"{PCT.pm(level(method_rows(f6, 'dhappo', 1.1), c))}; {ours}",
                         [above, gain])]


def _fig7_claims(f7: pd.DataFrame | None) -> list[Claim]:
    c, lat, top = "completion_ratio", "avg_latency_s", 1.8e7
    out = []
    name, paper = "Completion at 18 MHz", "> 90%, +6% over HAPPO"
    if method_rows(f7, "dhappo", top).empty:
        out.append(missing_claim(name, paper, "D-HAPPO's Fig. 7 results at 18 MHz"))
    else:
        above = level_part(f7, "dhappo", top, c, 0.90, "above", "> 90%", "at 18 MHz")
        gain, ours = ahead_of_each(f7, top, c, "dhappo", ("happo",), 0.06, True,
                                   "gain >= +6% over HAPPO", "at 18 MHz")
        out.append(judged_claim(name, paper,
                                f"{PCT.pm(level(method_rows(f7, 'dhappo', top), c))}; {ours}",
                                [above, gain]))
    name, paper = "Latency at every bandwidth", "< 2 s"
    d = method_rows(f7, "dhappo")
    if d.empty:
        out.append(missing_claim(name, paper, "D-HAPPO's Fig. 7 results"))
        return out
    xs = sorted(d.x.unique())
    parts = [level_part(f7, "dhappo", x, lat, 2.0, "below", f"{x / 1e6:g} MHz", "")
             for x in xs]
    worst = max(xs, key=lambda x: level(method_rows(f7, "dhappo", x), lat).mean)
    out.append(judged_claim(name, paper,
                            f"max {SEC.pm(level(method_rows(f7, 'dhappo', worst), lat))} "
                            f"(at {worst / 1e6:g} MHz)", parts))
    return out


def sweep_claims(results: dict[str, pd.DataFrame]) -> list[Claim]:
    """The claims of Figs. 5-7 on the test episodes: results = {"fig5": ..., "fig6": ...,
    "fig7": ...} (lain.results.sweep_results; a missing sweep reads "not comparable")."""
    return (_fig5_claims(results.get("fig5")) + _fig6_claims(results.get("fig6"))
            + _fig7_claims(results.get("fig7")))


def _convergence(curves: dict[str, list[pd.DataFrame]]) -> Claim:
    name, paper = "Better convergence than HAPPO (default setting)", "D-HAPPO higher and faster"
    d, h = curves.get("dhappo") or [], curves.get("happo") or []
    if not d or not h:
        gone = [LABELS[m] for m, c in (("dhappo", d), ("happo", h)) if not c]
        return missing_claim(name, paper, f"{' and '.join(gone)} training curves")
    target, rising = common_target([d, h])
    fd, fh = (Interval.of([final_level(c) for c in g]) for g in (d, h))
    parts = [higher_part(d, h, "higher (final, paired by seed)"),
             faster_part(d, h, target, rising, "faster (env-steps, paired by seed)")]
    return judged_claim(name, paper, f"final {REWARD.pm(fd)} vs {REWARD.pm(fh)}", parts,
                        "final = mean of the last fifth of the validations (at least two); the "
                        "level is 90% of the way from the first validation to the lower final")


# --- Fig. 4 --------------------------------------------------------------------------------------
def _panel_values(fig4: pd.DataFrame | None, members: list[str]) -> str:
    """The test-episode reward of each member present, and the best by mean."""
    shown = {m: level(method_rows(fig4, m), FIG4_METRIC) for m in members}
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
    present = [m for m in members if not method_rows(fig4, m).empty]
    mine = [m for m in claimed if m in present]
    others = [m for m in present if m not in claimed]
    if not mine:
        return missing(name, f"test-episode results of {' / '.join(claimed)}")
    if not others:
        return missing(name, "test-episode results of another variant of the panel")
    judged = []
    for c in mine:
        for o in others:
            iv = paired(method_rows(fig4, c), method_rows(fig4, o), FIG4_METRIC)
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
        out.append(judged_claim(claim, paper, _panel_values(fig4, list(members)), [part],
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
    out.append(judged_claim(claim, paper, ours, [part],
                            f"{_named(members)}; speed is read on the validation curves (only "
                            "the final checkpoint is kept for the test episodes)"))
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


# --- D-HAPPO's qualitative claims: robustness, learning stability, decision diversity ---------
# The paper's words (Sec. I and V) and how each is measured (model.md §11).
ROBUSTNESS = ("Robustness: D-HAPPO's drop under unseen conditions below HAPPO's",
              "improves robustness under uncertainties")
STABILITY = ("Learning stability: D-HAPPO's spread over seeds below HAPPO's",
             "learning stability")
DIVERSITY = ("Decision diversity: D-HAPPO's action entropy above HAPPO's",
             "more diverse decision-making")


def _per_seed(d: pd.DataFrame, other: pd.DataFrame, metric: str) -> pd.Series:
    """`d` minus `other` on the same episodes, one value per training seed of `d` that pairs
    (paired_units seed by seed), indexed by the seed."""
    out = {}
    for seed in sorted(d.train_seed.dropna().unique()) if has_seed(d) else []:
        units = paired_units(d[d.train_seed == seed], other[other.train_seed == seed], metric)
        if units.size:
            out[int(seed)] = float(units[0])
    return pd.Series(out, dtype=float)


def shift_drop_part(default: pd.DataFrame, shifted: pd.DataFrame, shift: str) -> tuple[Part, str]:
    """One shift: each learner's drop (default minus shifted completion, seed s on the same test
    episodes), and D-HAPPO's drop minus HAPPO's, paired by seed, below 0 (a smaller drop).
    Returns the part and the `ours` text."""
    c = "completion_ratio"
    here = shifted[shifted["shift"] == shift]
    drops = {m: _per_seed(method_rows(default, m), method_rows(here, m), c)
             for m in ("dhappo", "happo")}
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
        return missing_claim(*ROBUSTNESS, "the default setting's results")
    if shifted is None or shifted.empty or not shifts_in(shifted):
        return missing_claim(*ROBUSTNESS, "the shifted runs (results/shifted.csv)")
    judged = [shift_drop_part(default, shifted, s) for s in shifts_in(shifted)]
    return judged_claim(*ROBUSTNESS,
                        "drop, D-HAPPO vs HAPPO: " + "; ".join(o for _, o in judged),
                        [p for p, _ in judged],
                        "drop = default minus shifted completion, seed s on the same test "
                        "episodes; judged: D-HAPPO's drop minus HAPPO's, paired by seed, below 0; "
                        "every shift must hold")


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
    D-HAPPO's minus HAPPO's relative to the policy's level (lain.tables.stability_table),
    interval over the policies (each trained independently, its spreads from its own seeds)."""
    table = stability_table(groups)
    if table.empty:
        return missing_claim(*STABILITY, "training curves of both learners at any policy")
    parts = [_spread_part(table, "final: dhappo - happo", "final level's SD / level"),
             _spread_part(table, "curve: dhappo - happo", "curve's mean SD / level")]
    means = {k: Interval.of(table[k], "policies") for k in ("final: dhappo - happo",
                                                             "curve: dhappo - happo")}
    ours = (f"D-HAPPO - HAPPO, SD over seeds / level: final "
            f"{OF_LEVEL.pm(means['final: dhappo - happo'], True)}, curve "
            f"{OF_LEVEL.pm(means['curve: dhappo - happo'], True)} ({len(table)} policies)")
    return judged_claim(*STABILITY, ours, parts,
                        "SD over training seeds of the final level (mean of the last fifth of "
                        "the validations) and, averaged over the validations after the untrained "
                        "one, of the validation reward; the level = the mean of both learners' "
                        "finals (reward scales differ between policies); judged below 0, every "
                        "part must hold")


def _div_by_seed(div: pd.DataFrame, method: str, column: str = "entropy") -> pd.Series:
    d = div[div.method == method].dropna(subset=[column])
    return d.set_index(d.train_seed.astype(int))[column]


def diversity_claim(div: pd.DataFrame | None) -> Claim:
    """D-HAPPO's per-decision action entropy on the default setting's test episodes (its
    mixture over latents; lain.claim_runs.evaluate_diversity) above HAPPO's, paired by training
    seed; the latent's own part, I(a; z | o), shown beside it."""
    if div is None or div.empty:
        return missing_claim(*DIVERSITY, "the diversity measure (results/diversity.csv)")
    d, h = _div_by_seed(div, "dhappo"), _div_by_seed(div, "happo")
    if d.empty or h.empty:
        gone = [LABELS[m] for m, s in (("dhappo", d), ("happo", h)) if s.empty]
        return missing_claim(*DIVERSITY, f"{' and '.join(gone)} in results/diversity.csv")
    diff = (d - h).dropna()
    part = Part("entropy higher (paired by seed)",
                *judge(Interval.of(diff), 0.0, "above", NATS, "seed pairs"))
    mi = Interval.of(_div_by_seed(div, "dhappo", "mutual_information"))
    ours = (f"{NATS.pm(Interval.of(d))} vs {NATS.pm(Interval.of(h))} per decision; "
            f"the latent's I(a; z | o) {NATS.pm(mi)}")
    return judged_claim(*DIVERSITY, ours, [part],
                        "entropy of the policy's distribution over destinations at each decision "
                        "the deterministic policy makes on the test episodes (D-HAPPO: the "
                        "mixture over latents), mean per decision")


def dhappo_claims(results: dict[str, pd.DataFrame], shifted: pd.DataFrame | None,
                  groups: dict[tuple[str, str], list[pd.DataFrame]],
                  diversity: pd.DataFrame | None) -> list[Claim]:
    """The three qualitative claims: robustness (results/shifted.csv against the default
    setting's results), learning stability (every trained policy's curves,
    lain.results.policy_curves), decision diversity (results/diversity.csv)."""
    return [robustness_claim(results, shifted), stability_claim(groups),
            diversity_claim(diversity)]



# --- the budget study (results/budget.csv) -----------------------------------------------------
# "The default budget suffices": the largest budget's completion minus the default budget's, per
# learner, paired by seed, within this many points (a fraction) either way.
BUDGET_BAND = 0.005
BUDGET_SUFFICES = "The default budget suffices: {learner} at {hi}x minus 1x"
BUDGET_STANDING = "D-HAPPO above HAPPO at {hi}x the default budget"


def _factor_rows(budget: pd.DataFrame | None, method: str, factor: int) -> pd.DataFrame:
    if budget is None or "factor" not in budget:
        return pd.DataFrame()
    return budget[(budget.method == method) & (budget.factor == factor)]


def budget_claims(budget: pd.DataFrame | None) -> list[Claim]:
    """The budget study's rows, judged as every other row: per learner, completion at the
    largest factor minus at 1x, paired by seed, confirmed within +-BUDGET_BAND (judge_within);
    and D-HAPPO minus HAPPO at the largest factor, paired by seed, against 0 (ahead_of_each, as
    the Figs. 5-7 rows). Missing input (no results/budget.csv, no second factor): not
    comparable, the missing part named."""
    c = "completion_ratio"
    factors = sorted(budget.factor.dropna().unique()) if budget is not None and \
        "factor" in budget else []
    hi = int(factors[-1]) if factors else 8
    band = f"within ±{PTS(BUDGET_BAND)}"
    out = []
    for m in ("happo", "dhappo"):
        name = BUDGET_SUFFICES.format(learner=LABELS[m], hi=hi)
        lo_rows, hi_rows = _factor_rows(budget, m, 1), _factor_rows(budget, m, hi)
        if lo_rows.empty or hi_rows.empty or hi == 1:
            out.append(missing_claim(name, band, f"{LABELS[m]}'s budget study at 1x and a "
                                     "larger factor (results/budget.csv)"))
            continue
        iv = paired(hi_rows, lo_rows, c)
        part = Part(f"{hi}x - 1x {band}",
                    *judge_within(iv, -BUDGET_BAND, BUDGET_BAND, PTS))
        out.append(judged_claim(name, band, f"{PTS.pm(iv, True)} ({PCT.pm(level(lo_rows, c))} "
                                f"-> {PCT.pm(level(hi_rows, c))})", [part]))
    name = BUDGET_STANDING.format(hi=hi)
    at = pd.concat([_factor_rows(budget, m, hi) for m in ("happo", "dhappo")])
    if hi == 1 or method_rows(at, "dhappo").empty or method_rows(at, "happo").empty:
        out.append(missing_claim(name, "D-HAPPO above HAPPO", "both learners' budget study at "
                                 "a factor past 1x (results/budget.csv)"))
        return out
    part, ours = ahead_of_each(at.assign(x=float(hi)), float(hi), c, "dhappo", ("happo",), 0.0,
                               False, "D-HAPPO - HAPPO > 0", f"at {hi}x")
    out.append(judged_claim(name, "D-HAPPO above HAPPO", ours, [part]))
    return out
