"""lain.claims, lain.verdicts and lain.tables: every verdict from intervals (a claim that confirms,
one that ties on noisy seeds, one with missing input), the learners table, the budget's flattening
check, and Table II. The intervals themselves: tests/test_stats.py."""
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from lain import claims as cl
from lain import tables as tb
from lain import verdicts as vd
from lain.claims import best_part, budget_check, curve_claims, flattening, sweep_claims
from lain.experiments import CURVE_Y
from lain.plots import paired_band
from lain.stats import Interval, mean_ci, paired_units
from lain.tables import learners_table
from lain.verdicts import faster_part, final_level, judge, steps_to

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

SEEDS = (0, 1, 2)
EPISODES = 4
T2 = stats.t.ppf(0.975, 2)            # three seeds: the t quantile of every 95% interval here


# --- synthetic results, shaped as the evaluate stages write them ---------------------------------
def point(x, values, metric="completion_ratio", episodes=EPISODES, base=None):
    """Rows of one sweep point. values: method -> a number (a rule: the same on each episode, up
    to the shared episode offsets) or, for a learner, a list with one value per training seed.
    Every episode e adds 0.001 e to every method (paired differences are unaffected)."""
    base = base or {"completion_ratio": 0.8, "avg_latency_s": 1.0,
                    "energy_efficiency_bit_per_j": 1e5, "episode_reward": 100.0}
    rows = []
    for method, v in values.items():
        per_seed = list(v) if np.ndim(v) else None
        for k, s in enumerate(SEEDS[:len(per_seed)] if per_seed else [None]):
            for e in range(episodes):
                row = {"method": method, "x": float(x), "seed": 1000, "env": e, "episode": 0,
                       "train_seed": s, **base}
                row[metric] = (per_seed[k] if per_seed else v) + 0.001 * e
                rows.append(row)
    return pd.DataFrame(rows)


def frame(*points):
    return pd.concat(points, ignore_index=True)


def claim(claims, name):
    (c,) = [c for c in claims if c.claim.startswith(name)]
    return c


def rules(v):
    return {m: v for m in ("lb-rbo", "mu-so", "gm-sp")}


# --- the rule -------------------------------------------------------------------------------------
def test_judge_reads_the_interval_against_the_margin():
    iv = Interval.of([0.06, 0.07, 0.08])                  # 0.07 ± T2 * 0.01 / sqrt(3)
    assert iv.half == pytest.approx(T2 * 0.01 / np.sqrt(3))
    assert judge(iv, 0.0)[0] == "confirmed"
    assert judge(iv, 0.2)[0] == "not confirmed"           # wholly short of the margin
    verdict, reason = judge(iv, 0.07)                      # the margin inside the interval
    assert verdict == "tie" and "covers" in reason and "over 3 seeds" in reason
    assert judge(iv, 0.2, "below")[0] == "confirmed"
    assert judge(iv, 0.0, "below")[0] == "not confirmed"


def test_judge_needs_an_interval():
    assert judge(Interval.of([]))[0] == "not comparable"
    verdict, reason = judge(Interval.of([0.5]))
    assert verdict == "not comparable" and "one training seed" in reason
    assert judge(Interval.of([np.nan, np.nan]))[0] == "not comparable"   # NaN is not a value


def test_a_claim_of_several_parts_takes_the_first_failing_verdict():
    P = vd.Part
    assert vd.combine([P("a", "confirmed", ""), P("b", "tie", "")])[0] == "tie"
    assert vd.combine([P("a", "not comparable", ""), P("b", "not confirmed", "")])[0] == \
        "not confirmed"
    assert vd.combine([P("a", "tie", ""), P("b", "not comparable", "")])[0] == "not comparable"
    assert vd.combine([P("a", "confirmed", ""), P("b", "not resolved", "")])[0] == "not resolved"


# --- Fig. 5 at 10 UAVs ----------------------------------------------------------------------------
def fig5(dhappo, happo, others=0.5, metric="completion_ratio", xs=(10,)):
    return frame(*(point(x, {"dhappo": dhappo, "happo": happo, **rules(others)}, metric)
                   for x in xs))


def test_energy_efficiency_level_is_not_comparable_and_says_so_when_missing():
    f5 = fig5([2e5] * 3, [1e5] * 3, 1e5, "energy_efficiency_bit_per_j")
    c = claim(sweep_claims({"fig5": f5}), "Energy efficiency at 10")
    assert c.verdict == "not comparable" and "above 22,000" in c.reason
    c = claim(sweep_claims({"fig5": fig5([.9] * 3, [.8] * 3, xs=(6,))}), "Energy efficiency at 10")
    assert c.verdict == "not comparable" and "missing" in c.reason and "10 UAVs" in c.reason


@pytest.mark.parametrize("dhappo, verdict", [
    ([1.15e5, 1.16e5, 1.14e5], "confirmed"),       # +15% ± 2.5 over the best other (1e5)
    ([1.05e5, 1.25e5, 1.15e5], "tie"),             # +15% on average, interval [-10%, +40%]
    ([1.05e5, 1.06e5, 1.04e5], "not confirmed"),   # +5%: short of the paper's +10%, not half of it
])
def test_energy_efficiency_gain_needs_the_full_margin(dhappo, verdict):
    f5 = fig5(dhappo, [1e5] * 3, 0.9e5, "energy_efficiency_bit_per_j")
    c = claim(sweep_claims({"fig5": f5}), "Energy-efficiency gain")
    assert c.verdict == verdict
    assert "vs happo" in c.ours and "+10.0%" in c.reason


def test_energy_efficiency_gain_without_dhappo_is_not_comparable():
    f5 = fig5([1e5] * 3, [1e5] * 3, 0.9e5, "energy_efficiency_bit_per_j")
    c = claim(sweep_claims({"fig5": f5[f5.method != "dhappo"]}), "Energy-efficiency gain")
    assert c.verdict == "not comparable" and "D-HAPPO" in c.reason


@pytest.mark.parametrize("dhappo, happo, verdict", [
    ([.95, .96, .94], [.85, .86, .84], "confirmed"),
    ([.91, .97, .94], [.85] * 3, "tie"),            # both parts: intervals cover 90% and +5 pts
    ([.95, .96, .94], [.95, .96, .94], "not confirmed"),   # above 90%, but no gap to HAPPO
    ([.85, .86, .84], [.75, .76, .74], "not confirmed"),   # the gap, but below 90%
])
def test_completion_at_10_uavs_compares_dhappo_with_happo(dhappo, happo, verdict):
    c = claim(sweep_claims({"fig5": fig5(dhappo, happo)}), "Completion at 10 UAVs")
    assert c.verdict == verdict
    assert "D-HAPPO > 90%" in c.reason and "D-HAPPO - HAPPO >= +5 pts" in c.reason


def test_completion_at_10_uavs_without_happo_is_not_comparable():
    f5 = fig5([.95, .96, .94], [.85] * 3)
    c = claim(sweep_claims({"fig5": f5[f5.method != "happo"]}), "Completion at 10 UAVs")
    assert c.verdict == "not comparable" and "missing: HAPPO at 10 UAVs" in c.reason


def latency(at2, at10):
    return frame(point(2, {"dhappo": at2, "happo": at2}, "avg_latency_s"),
                 point(10, {"dhappo": at10, "happo": at10}, "avg_latency_s"))


@pytest.mark.parametrize("at2, at10, verdict", [
    ([2.3, 2.31, 2.29], [1.5, 1.52, 1.48], "confirmed"),
    ([2.3, 2.3, 2.3], [1.0, 1.9, 1.6], "tie"),       # falls by 0.8 s on average, interval covers 0
    ([1.5, 1.5, 1.5], [1.0, 1.02, 0.98], "not confirmed"),   # falls, but 2 UAVs is 35% off 2.3 s
])
def test_latency_from_2_to_10_uavs(at2, at10, verdict):
    c = claim(sweep_claims({"fig5": latency(at2, at10)}), "Latency from 2 to 10")
    assert c.verdict == verdict


def test_latency_from_2_to_10_uavs_names_the_missing_end():
    f5 = latency([2.3] * 3, [1.5] * 3)
    c = claim(sweep_claims({"fig5": f5[f5.x == 10]}), "Latency from 2 to 10")
    assert c.verdict == "not comparable" and "2 UAVs" in c.reason


# --- Figs. 6 and 7 --------------------------------------------------------------------------------
@pytest.mark.parametrize("dhappo, verdict", [
    ([.86, .87, .85], "confirmed"),            # +14.7% over the best baseline (0.75 + offsets)
    ([.78, .92, .86], "tie"),                  # +14.7% on average: the interval covers +8%
    ([.77, .775, .765], "not confirmed"),      # +2.5%: above 75% but short of +8%
])
def test_completion_at_1_1_mbit(dhappo, verdict):
    f6 = point(1.1, {"dhappo": dhappo, "happo": [.7] * 3, "lb-rbo": .75, "mu-so": .6,
                     "gm-sp": .3})
    c = claim(sweep_claims({"fig6": f6}), "Completion at 1.1 Mbit")
    assert c.verdict == verdict
    assert "vs lb-rbo" in c.ours                # the closest competitor


def test_completion_at_1_1_mbit_missing():
    c = claim(sweep_claims({}), "Completion at 1.1 Mbit")
    assert c.verdict == "not comparable" and "Fig. 6" in c.reason
    f6 = point(0.9, {"dhappo": [.9] * 3, "happo": [.7] * 3})
    assert claim(sweep_claims({"fig6": f6}), "Completion at 1.1").verdict == "not comparable"


@pytest.mark.parametrize("dhappo, verdict", [
    ([.97, .98, .96], "confirmed"),            # +7.8% over HAPPO's 0.90
    ([.92, 1.0, .98], "tie"),
    ([.93, .94, .92], "not confirmed"),        # +3.3%
])
def test_completion_at_18_mhz(dhappo, verdict):
    f7 = point(1.8e7, {"dhappo": dhappo, "happo": [.90, .91, .89], **rules(.5)})
    c = claim(sweep_claims({"fig7": f7}), "Completion at 18 MHz")
    assert c.verdict == verdict and "vs happo" in c.ours


def test_completion_at_18_mhz_missing():
    f7 = point(1.4e7, {"dhappo": [.97] * 3, "happo": [.9] * 3})
    c = claim(sweep_claims({"fig7": f7}), "Completion at 18 MHz")
    assert c.verdict == "not comparable" and "18 MHz" in c.reason


@pytest.mark.parametrize("worst, verdict", [([1.9, 1.91, 1.89], "confirmed"),
                                            ([1.5, 2.3, 1.9], "tie"),
                                            ([2.1, 2.11, 2.09], "not confirmed")])
def test_latency_claim_is_judged_on_every_bandwidth(worst, verdict):
    f7 = frame(point(1e7, {"dhappo": [0.5] * 3}, "avg_latency_s"),
               point(1.8e7, {"dhappo": worst}, "avg_latency_s"))
    c = claim(sweep_claims({"fig7": f7}), "Latency at every bandwidth")
    assert c.verdict == verdict and "at 18 MHz" in c.ours


def test_one_training_seed_gives_no_verdict():
    f7 = point(1.8e7, {"dhappo": [.99], "happo": [.5]})
    c = claim(sweep_claims({"fig7": f7}), "Completion at 18 MHz")
    assert c.verdict == "not comparable" and "one training seed" in c.reason


# --- training curves ------------------------------------------------------------------------------
def curve(rewards, seed=None, step=1600):
    r = np.asarray(rewards, float)
    c = pd.DataFrame({"env_steps": step * np.arange(len(r)), CURVE_Y: r})
    if seed is not None:
        c.attrs["seed"] = seed
    return c


def curves(rows):
    return [curve(r, seed=s) for s, r in zip(SEEDS, rows)]


def test_final_is_the_mean_of_the_last_fifth_at_least_two():
    assert final_level(curve(range(10))) == pytest.approx(8.5)       # last 2 of 10
    assert final_level(curve(range(20))) == pytest.approx(17.5)      # last 4 of 20
    assert final_level(curve([1, 2, 3])) == pytest.approx(2.5)       # at least two
    assert np.isnan(final_level(curve([3])))                         # one validation: none


def test_steps_to_a_level_and_the_spacing_it_is_known_to():
    c = curve([0, 2, 5, 8, 9, 10, 10])
    assert steps_to(c, 9.0) == (4 * 1600, 1600)
    assert steps_to(c, 0.0) == (0, 0)
    assert np.isnan(steps_to(c, 11.0)[0])
    down = curve([0, -2, -5, -8, -9])
    assert steps_to(down, -9.0, rising=False) == (4 * 1600, 1600)


FAST = [[0, 90, 100, 100, 100, 100], [0, 91, 101, 100, 101, 101], [0, 89, 99, 99, 99, 100]]
SLOW = [[0, 10, 30, 60, 92, 99], [0, 12, 28, 61, 95, 98], [0, 11, 31, 59, 93, 99]]


def test_convergence_confirmed_when_higher_and_faster():
    d = curves([[v + 5 * (i > 0) for i, v in enumerate(r)] for r in FAST])
    c = curve_claims({"dhappo": d, "happo": curves(SLOW)}, {})[0]
    assert c.verdict == "confirmed", c.reason
    assert "higher" in c.reason and "faster" in c.reason


def test_convergence_ties_on_noisy_finals():
    noisy = curves([[0, 90, 100, 104, 104, 104], [0, 90, 100, 96, 96, 96],
                    [0, 90, 100, 101, 101, 101]])
    steady = curves([[0, 90, 100, 100, 100, 100]] * 3)
    c = curve_claims({"dhappo": noisy, "happo": steady}, {})[0]
    assert c.verdict == "tie", c.reason                     # final +0.3 ± 10: covers 0
    assert "higher (final, paired by seed): tie" in c.reason


def test_faster_cannot_be_resolved_within_the_validation_spacing():
    # both reach the level at their first validation after the untrained policy
    a = curves([[0, 95, 100, 100, 101, 101]] * 3)
    b = curves([[0, 94, 99, 99, 100, 100]] * 3)
    part = faster_part(a, b, 90.0, True, "faster")
    assert part.verdict == "not resolved" and "validation spacing of 1,600 steps" in part.reason
    c = curve_claims({"dhappo": a, "happo": b}, {})[0]
    assert c.verdict == "not resolved"                     # higher holds, faster is unresolved


def test_faster_is_judged_by_seed_pairs_once_resolved():
    part = faster_part(curves(FAST), curves(SLOW), 90.0, True, "faster")
    assert part.verdict == "confirmed"                     # 1 vs 4 validations on every seed
    part = faster_part(curves(SLOW), curves(FAST), 90.0, True, "faster")
    assert part.verdict == "not confirmed"
    # -3, +3 and -3 validations: -1,600 steps on average, resolved, but the interval covers 0
    mixed = curves([FAST[0], SLOW[1], FAST[0]])
    assert faster_part(mixed, curves([SLOW[0], FAST[1], SLOW[2]]), 90.0, True, "f").verdict \
        == "tie"


def test_convergence_missing_curves_or_validations():
    c = curve_claims({"dhappo": curves(FAST)}, {})[0]
    assert c.verdict == "not comparable" and "HAPPO training curves" in c.reason
    short = [curve([5.0], seed=s) for s in SEEDS]          # one validation each: no final
    c = curve_claims({"dhappo": short, "happo": short}, {})[0]
    assert c.verdict == "not comparable"


def test_fig4_differences_are_paired_by_seed():
    ref = [curve([0, 1, 2], seed=0), curve([10, 11, 12], seed=1)]
    # given in the other order: matched on the seed, so the differences are +1 and +3
    var = [curve([13, 14, 15], seed=1), curve([1, 2, 3], seed=0)]
    grid, mu, hw = paired_band(var, ref, points=3)
    np.testing.assert_allclose(grid, [0, 1600, 3200])
    np.testing.assert_allclose(mu, [2.0, 2.0, 2.0])
    np.testing.assert_allclose(hw, mean_ci(np.array([1.0, 3.0]))[1])


# --- Fig. 4 on the test episodes ----------------------------------------------------------------
LR = {"actor_lr": {"dhappo": "0.0005", "lr_1e-4": "0.0001", "lr_1e-3": "0.001"}}


def fig4(values):
    return point(0, values, vd.FIG4_METRIC)


def fig4_claim(values, panels=LR, name="Fig. 4b", curves_=None):
    return claim(curve_claims(curves_ or {}, panels, None if values is None else fig4(values)),
                 name)


def test_best_of_a_panel_beats_every_other_variant():
    c = fig4_claim({"dhappo": [110, 111, 109], "lr_1e-4": [100, 101, 99],
                    "lr_1e-3": [105, 106, 104]})
    assert c.verdict == "confirmed" and "dhappo best by mean" in c.ours
    assert "dhappo - lr_1e-3" in c.reason                  # the closest comparison decides


def test_best_of_a_panel_pairs_seed_with_seed():
    # the seeds differ by 40 in level, but on every seed dhappo leads lr_1e-3 by exactly 2
    c = fig4_claim({"dhappo": [122, 142, 162], "lr_1e-4": [100, 120, 140],
                    "lr_1e-3": [120, 140, 160]})
    assert c.verdict == "confirmed"


def test_best_of_a_panel_ties_are_ties():
    tied = {"dhappo": [110, 111, 109], "lr_1e-4": [100] * 3, "lr_1e-3": [110, 111, 109]}
    assert fig4_claim(tied).verdict == "tie"                # no default-first tie breaking
    noisy = {"dhappo": [115, 104, 111], "lr_1e-4": [100] * 3, "lr_1e-3": [105, 106, 104]}
    assert fig4_claim(noisy).verdict == "tie"              # ahead by 5 on average, covers 0
    worse = {"dhappo": [100, 101, 99], "lr_1e-4": [90] * 3, "lr_1e-3": [105, 106, 104]}
    c = fig4_claim(worse)
    assert c.verdict == "not confirmed" and "lr_1e-3 best by mean" in c.ours


def test_best_of_a_panel_missing():
    assert fig4_claim(None).verdict == "not comparable"    # no results/fig4.csv
    c = fig4_claim({"dhappo": [110, 111, 109]})             # the default alone in its panel
    assert c.verdict == "not comparable" and "another variant" in c.reason


def test_fig4a_needs_tanh_and_relu_each_ahead_and_fig4c_notes_what_was_not_run():
    act = {"activation": {"dhappo": "tanh", "act_relu": "relu", "act_sigmoid": "sigmoid"}}
    ok = {"dhappo": [110, 111, 109], "act_relu": [108, 109, 107], "act_sigmoid": [100] * 3}
    c = fig4_claim(ok, act, "Fig. 4a")
    assert c.verdict == "confirmed" and "not comparable" in c.reason   # the level is not judged
    tied = {**ok, "act_relu": [100, 101, 99]}
    assert fig4_claim(tied, act, "Fig. 4a").verdict == "tie"
    hid = {"hidden": {"dhappo": "128", "hid_64": "64"}}
    c = fig4_claim({"dhappo": [110, 111, 109], "hid_64": [100] * 3}, hid, "Fig. 4c")
    assert c.verdict == "confirmed" and "not run: 256" in c.reason


def test_fig4d_fastest_is_read_on_the_curves():
    lat = {"latent_dim": {"dhappo": "32", "lat_8": "8", "lat_64": "64"}}
    c = fig4_claim(None, lat, "Fig. 4d", {"dhappo": curves(FAST), "lat_64": curves(FAST),
                                          "lat_8": curves(SLOW)})
    assert c.verdict == "confirmed", c.reason
    c = fig4_claim(None, lat, "Fig. 4d", {m: curves(FAST) for m in lat["latent_dim"]})
    assert c.verdict == "not resolved"
    c = fig4_claim(None, lat, "Fig. 4d", {"lat_8": curves(SLOW)})
    assert c.verdict == "not comparable"


def test_best_part_is_the_same_rule_as_judge():
    f = fig4({"dhappo": [110, 111, 109], "lr_1e-4": [100, 101, 99]})
    part = best_part(f, ["dhappo", "lr_1e-4"], ("dhappo",), "best")
    iv = Interval.of(paired_units(f[f.method == "dhappo"], f[f.method == "lr_1e-4"],
                                  vd.FIG4_METRIC))
    assert iv.mean == pytest.approx(10) and iv.half == pytest.approx(0)
    assert part.verdict == judge(iv)[0] == "confirmed"


# --- the learners at every point ------------------------------------------------------------------
def test_learners_table_pairs_on_the_same_episodes_by_hand():
    """Two episodes, two training seeds: D-HAPPO beats HAPPO by 2 points on every episode of
    seed 0 and by 4 on seed 1, so the paired difference is 3 ± t(1) * 1.41 / 1.41; the better
    yardstick is the random mixture (0.70 > 0.60)."""
    rows = []
    for seed, gap in ((0, 0.02), (1, 0.04)):
        for ep in (0, 1):
            rows.append({"method": "happo", "train_seed": seed, "env": ep, "episode": 0,
                         "x": 6.0, "completion_ratio": 0.80 + 0.01 * ep})
            rows.append({"method": "dhappo", "train_seed": seed, "env": ep, "episode": 0,
                         "x": 6.0, "completion_ratio": 0.80 + 0.01 * ep + gap})
    for ep in (0, 1):
        for m, c in (("lb-rbo", 0.60), ("random-mix", 0.70), ("coord-greedy", 0.90)):
            rows.append({"method": m, "env": ep, "episode": 0, "x": 6.0,
                         "completion_ratio": c})
    t = learners_table({"fig5": pd.DataFrame(rows)}).iloc[0]
    half = stats.t.ppf(0.975, 1) * np.std([2.0, 4.0], ddof=1) / np.sqrt(2)
    assert t["dhappo - happo"] == f"+3.0 ± {half:.1f}"
    assert t["dhappo - happo: verdict"] == "tie"             # 3 ± 12.7 covers 0
    assert t["better"] == "random-mix" and t["lb-rbo"] == "60.0" and t["coord-greedy"] == "90.0"
    assert t["happo - better"] == f"+10.5 ± {0.0:.1f}"       # 0.805 - 0.70 on both seeds
    assert t["happo - better: verdict"] == "confirmed"
    assert "obs-rule" not in t                               # not in these results: skipped


def test_learners_table_holds_the_learners_to_the_better_yardstick_present():
    # seed means 0.80, 0.81, 0.79 with the episode offsets; obs-rule 0.85
    seeds = [.7985, .8085, .7885]
    f = point(6, {"dhappo": seeds, "happo": seeds, "lb-rbo": .6, "random-mix": .7,
                  "obs-rule": .8485, "coord-greedy": .9})
    t = learners_table({"fig5": f}).iloc[0]
    assert t["better"] == "obs-rule" and t["obs-rule"] == "85.0"
    assert t["dhappo - better"] == "-5.0 ± 2.5"
    assert t["dhappo - better: verdict"] == "not confirmed"  # [-7.5, -2.5]: below 0
    assert t["dhappo - happo: verdict"] == "tie"             # exactly 0 on every seed


def test_learners_table_sets_each_learner_against_the_cap_blind_rule():
    """The cap-blind rule beside obs-rule: its level, and each learner minus it paired on the
    episodes (seed means 0.80, 0.81, 0.79 against 0.86: -6.0 ± T2 * 1 / sqrt(3)). It is no
    yardstick of `better`, above obs-rule (0.85) though it is here."""
    seeds = [.7985, .8085, .7885]
    f = point(6, {"dhappo": seeds, "happo": [s + .07 for s in seeds], "obs-rule": .8485,
                  "cap-blind-rule": .8585, "coord-greedy": .9})
    t = learners_table({"fig5": f}).iloc[0]
    assert t["cap-blind-rule"] == "86.0" and t["better"] == "obs-rule"
    cols = list(t.index)
    assert cols.index("cap-blind-rule") == cols.index("obs-rule") + 1
    assert t["dhappo - cap-blind-rule"] == f"-6.0 ± {T2 * 1.0 / np.sqrt(3):.1f}"
    assert t["dhappo - cap-blind-rule: verdict"] == "not confirmed"    # [-8.5, -3.5]
    assert t["happo - cap-blind-rule"] == f"+1.0 ± {T2 * 1.0 / np.sqrt(3):.1f}"
    assert t["happo - cap-blind-rule: verdict"] == "tie"               # [-1.5, +3.5]
    assert t["dhappo - better"] == "-5.0 ± 2.5"                          # still obs-rule
    # results from before the rule: its columns say so, the rest is unchanged
    old = learners_table({"fig5": f[f.method != "cap-blind-rule"]}).iloc[0]
    for c in ("cap-blind-rule", "dhappo - cap-blind-rule", "dhappo - cap-blind-rule: verdict",
              "happo - cap-blind-rule", "happo - cap-blind-rule: verdict"):
        assert old[c] == "-"
    assert old.drop([c for c in cols if "cap-blind" in c]).equals(
        t.drop([c for c in cols if "cap-blind" in c]))


# --- the budget's flattening check ---------------------------------------------------------------
def test_flattening_by_hand():
    a = curve([0, 5, 9, 10, 10, 12, 11, 10, 12, 13])
    b = curve([0, 4, 8, 9, 11, 10, 12, 12, 10, 15])
    row = flattening({"happo": [a, b]}, methods=("happo",)).iloc[0]
    # last fifth of 10 updates: updates 9-10; seed means 11 and 14 -> move 3
    assert row.last_fifth == 2 and row.updates == 10 and row.seeds == 2
    assert row.move == pytest.approx(3.0)
    t = stats.t.ppf(0.975, 1)
    # the curve's band at updates 9 and 10: seeds (12, 10) and (13, 15), each t * 1
    assert row.band_95 == pytest.approx(t)
    assert row.flattened == "yes"                                  # 3 < 12.7
    # the stricter yardstick: both seeds' last-fifth means are 12.5, so no spread at all
    assert row.last_fifth_mean == pytest.approx(12.5)
    assert row.mean_band_95 == pytest.approx(0.0)
    assert row.within_mean_band == "no"


def test_a_rising_curve_has_not_flattened():
    a = curve([0, 1, 2, 3, 4, 5, 6, 7, 8, 20])
    b = curve([0, 1, 2, 3, 4, 5, 6, 7, 8, 21])
    row = flattening({"dhappo": [a, b]}).iloc[0]
    assert row.move == pytest.approx(12.5) and row.flattened == "no"


def test_one_seed_cannot_be_checked_and_missing_methods_are_skipped():
    table = flattening({"dhappo": [curve([1, 2, 3, 4])]})
    assert list(table.method) == ["dhappo"]
    assert table.iloc[0].flattened == "n/a (one seed)"


def test_budget_check_has_a_row_per_trained_policy():
    rising = [curve([0, 1, 2, 3, 4, 5, 6, 7, 8, 20]), curve([0, 1, 2, 3, 4, 5, 6, 7, 8, 21])]
    level = [curve([0, 5, 9, 10, 10, 12, 11, 10, 12, 13]),
             curve([0, 4, 8, 9, 11, 10, 12, 12, 10, 15])]
    table = budget_check({("happo", "default"): level, ("happo", "fig5_8"): rising,
                          ("dhappo", "fig5_8"): []})
    assert list(table.columns[:2]) == ["method", "policy"]
    assert list(zip(table.method, table.policy)) == [("happo", "default"), ("happo", "fig5_8")]
    assert list(table.flattened) == ["yes", "no"]
    assert table.move.tolist() == pytest.approx([3.0, 12.5])
    assert budget_check({("happo", "default"): []}).empty


# --- Table II -----------------------------------------------------------------------------------
def test_table2_by_hand(params):
    from lain.config import with_overrides
    from lain.table2 import table2
    p = with_overrides(params, {"scenario.channel.bandwidth_hz": 2.0e7,
                                "scenario.task.size_mean_mbit": 0.6,
                                "scenario.task.size_rel_halfwidth": 0.5,
                                "scenario.cpu.tbs_hz": 3.5e9,
                                "training.actor_lr": 1.0e-4, "training.minibatch_size": 256})
    t = table2(p).set_index("parameter")
    expected = {   # parameter: (paper, this run, same)
        "f_c": ("2.4", "2.4", True), "N_G": ("-114", "-114", True),
        "B": ("10", "20", False), "H": ("30", "30", True), "v_max": ("15", "15", True),
        "p_stop": ("10", "10", True), "p_max": ("60", "60", True),
        "d": ("0.5, 1", "0.3, 0.9", False), "c": ("300", "300", True),
        "f_u, f_b, f_h": ("2, 3, 4", "2, 3.5, 4", False), "kappa_u": ("1e-28", "1e-28", True),
        "Learning rate": ("0.0001", "0.0001", True), "Batch size": ("128", "256", False)}
    for name, (paper, ours, same) in expected.items():
        row = t.loc[name]
        assert (row["paper (Table II)"], row["this run"], row["same"]) == (paper, ours, same), name
    assert t.loc["P_fly", "paper (Table II)"] == "35"
    from lain.energy import airframe_hover_power_w
    assert t.loc["P_fly", "this run"] == f"{airframe_hover_power_w(p.scenario.flight):.4g}"
    assert list(t.unit[["f_c", "B", "d", "c"]]) == ["GHz", "MHz", "Mbit", "cycles/bit"]
    assert len(t) == 14


def test_the_observation_table_pairs_each_observation_on_the_default_episodes():
    """At the default setting: paper and derived learners against the better yardstick and
    obs-rule on the same episodes, and paper minus derived seed by seed."""
    df = point(6, {"dhappo": [0.92, 0.925, 0.93], "happo": [0.88, 0.89, 0.90],
                   "lb-rbo": 0.75, "random-mix": 0.80, "obs-rule": 0.89}).assign(
        setting="default", sweep="fig5")
    derived = point(6, {"dhappo-derived": [0.90, 0.905, 0.91],
                        "happo-derived": [0.80, 0.81, 0.82]}).drop(columns="x")
    t = tb.observation_table({"fig5": df}, derived).set_index("learner")
    assert list(t.index) == ["dhappo", "happo", "dhappo-derived", "happo-derived"]
    assert t.loc["dhappo", "- obs-rule"] == f"+3.5 ± {100 * T2 * 0.005 / np.sqrt(3):.1f}"
    assert t.loc["dhappo", "- obs-rule: verdict"] == "confirmed"
    assert t.loc["happo", "- obs-rule: verdict"] == "tie"
    assert t.loc["dhappo-derived", "paper - derived"] == "+2.0 ± 0.0"
    assert t.loc["dhappo-derived", "paper - derived: verdict"] == "confirmed"
    assert t.loc["happo-derived", "paper - derived: verdict"] == "confirmed"
    assert t.loc["happo-derived", "- obs-rule: verdict"] == "not confirmed"
    assert "paper - derived" not in t.loc["dhappo"].dropna().index
    assert tb.observation_table({"fig5": df}, None).learner.tolist() == ["dhappo", "happo"]
    assert tb.observation_table({"fig5": df.assign(setting="fig5_4")}, derived).empty


def test_a_cell_without_meaning_prints_a_dash_not_nan():
    """figures/claims.md's tables: the learners as trained have no `paper - derived` (NaN in the
    frame), a budget figure can be missing; each prints `-`."""
    from lain import readme
    df = point(6, {"dhappo": [0.92, 0.925, 0.93], "happo": [0.88, 0.89, 0.90],
                   "obs-rule": 0.89}).assign(setting="default", sweep="fig5")
    derived = point(6, {"dhappo-derived": [0.90, 0.905, 0.91]}).drop(columns="x")
    obs = tb.observation_table({"fig5": df}, derived)
    assert obs["paper - derived"].isna().sum() == 2                # dhappo, happo
    flat = pd.DataFrame({"policy": ["default", "fig5_8"], "move": [1.25, np.nan]})
    claims = pd.DataFrame({"claim": ["c"], "ours": [None], "verdict": ["tie"]})
    text = readme.claims_markdown("made-up", claims, flat, learners_table({"fig5": df}), obs)
    rows = {ln.split("|")[1].strip(): [c.strip() for c in ln.split("|")[2:-1]]
            for ln in text.splitlines() if ln.startswith("| ")}
    cells = [c.lower() for r in rows.values() for c in r]
    assert "nan" not in cells and "none" not in cells
    assert rows["dhappo"][-2:] == ["-", "-"] and rows["happo"][-2:] == ["-", "-"]
    assert rows["dhappo-derived"][-1] == "confirmed"
    assert rows["default"] == ["1.2"] and rows["fig5_8"] == ["-"]        # floatfmt kept
    assert rows["c"] == ["-", "tie"]
    assert readme.markdown_table(claims) == ("| claim | ours | verdict |\n|---|---|---|\n"
                                             "| c | - | tie |")


def test_fig4a_in_the_default_profile_judges_tanh_and_relu_against_the_other_three(tmp_path):
    """The default profile runs all five of the paper's activations; the claim holds only if
    tanh (the default run) and ReLU are each ahead of sigmoid, SELU and leaky ReLU."""
    from lain.config import load_params
    from lain.results import curve_groups
    _, panels = curve_groups(load_params("params.yaml", profile="default"), tmp_path)
    act = panels["activation"]
    assert act == {"default": "tanh", "act_relu": "relu", "act_sigmoid": "sigmoid",
                   "act_selu": "selu", "act_leaky_relu": "leaky_relu"}
    ok = {"default": [110, 111, 109], "act_relu": [108, 109, 107], "act_sigmoid": [100] * 3,
          "act_selu": [104, 105, 103], "act_leaky_relu": [106, 107, 105]}
    c = fig4_claim(ok, {"activation": act}, "Fig. 4a")
    assert c.verdict == "confirmed" and "act_relu - act_leaky_relu" in c.reason
    assert "act_selu = selu, act_leaky_relu = leaky_relu" in c.reason
    close = {**ok, "act_leaky_relu": [108, 110, 106]}     # as good as ReLU: not the two best
    c = fig4_claim(close, {"activation": act}, "Fig. 4a")
    assert c.verdict == "tie" and "act_leaky_relu" in c.reason


# --- D-HAPPO's qualitative claims: robustness, learning stability, decision diversity -----------
DEFAULT_C = [0.90, 0.91, 0.89]                  # each learner's completion per seed, unshifted


def shifted_runs(drops, shift="load_x1.3"):
    """Rows as results/shifted.csv holds them: each learner's completion per seed under `shift`,
    its default completion minus `drops` (method -> per-seed drops), and a rule."""
    d = point(6, {m: [c - x for c, x in zip(DEFAULT_C, v)] for m, v in drops.items()}
              | {"lb-rbo": 0.6})
    return d.drop(columns="x").assign(shift=shift)


DEFAULT_RESULTS = {"fig5": point(6, {"dhappo": DEFAULT_C, "happo": DEFAULT_C, "lb-rbo": 0.7})
                   .assign(setting="default")}


@pytest.mark.parametrize("dhappo, happo, verdict", [
    ([.05, .04, .06], [.10, .10, .11], "confirmed"),       # -0.05 ± 0.025: a smaller drop
    ([.05, .10, .06], [.10, .05, .06], "tie"),             # 0 ± 0.06: covers 0
    ([.10, .11, .09], [.05, .05, .04], "not confirmed"),   # D-HAPPO drops more
])
def test_robustness_reads_dhappos_drop_minus_happos_by_seed(dhappo, happo, verdict):
    c = cl.robustness_claim(DEFAULT_RESULTS, shifted_runs({"dhappo": dhappo, "happo": happo}))
    assert c.claim == cl.ROBUSTNESS[0] and c.verdict == verdict, c.reason
    assert c.reason.startswith("load_x1.3: 95% interval")
    mean = lambda v: 100 * np.mean(v)                                    # noqa: E731
    assert f"load_x1.3 {mean(dhappo):+.1f} ±" in c.ours and f"vs {mean(happo):+.1f} ±" in c.ours


def test_robustness_must_hold_under_every_shift():
    good = shifted_runs({"dhappo": [.05, .04, .06], "happo": [.10, .10, .11]})
    even = shifted_runs({"dhappo": [.05, .10, .06], "happo": [.10, .05, .06]}, "layout_rot90")
    c = cl.robustness_claim(DEFAULT_RESULTS, pd.concat([good, even], ignore_index=True))
    assert c.verdict == "tie", c.reason
    assert "load_x1.3: confirmed" in c.reason and "layout_rot90: tie" in c.reason


def test_robustness_by_hand_and_its_table():
    runs = shifted_runs({"dhappo": [.05, .04, .06], "happo": [.10, .10, .11]})
    diff = np.array([.05, .04, .06]) - np.array([.10, .10, .11])        # -0.05, -0.06, -0.05
    lo, hi = diff.mean() - T2 * diff.std(ddof=1) / np.sqrt(3), diff.mean() + T2 * diff.std(
        ddof=1) / np.sqrt(3)
    c = cl.robustness_claim(DEFAULT_RESULTS, runs)
    assert f"[{100 * lo:+.1f} pts, {100 * hi:+.1f} pts] over 3 seeds lies below +0.0 pts" in \
        c.reason
    table = tb.robustness_table(DEFAULT_RESULTS, runs).set_index("method")
    assert table.loc["happo", "completion"].startswith("-10.3 ±")   # shifted - default
    assert table.loc["lb-rbo", "completion"] == "-10.0 ± 0.0 pts"   # over its episodes
    assert list(table.columns) == ["shift", "completion", "latency", "energy efficiency"]


def test_robustness_missing_inputs_are_not_comparable():
    runs = shifted_runs({"dhappo": [.05, .04, .06], "happo": [.10, .10, .11]})
    for results, shifted, says in (
            (DEFAULT_RESULTS, None, "missing: the shifted runs (results/shifted.csv)"),
            ({}, runs, "missing: the default setting's results"),
            (DEFAULT_RESULTS, runs[runs.method != "happo"],
             "load_x1.3: missing: HAPPO at the default setting and under it")):
        c = cl.robustness_claim(results, shifted)
        assert c.verdict == "not comparable" and says in c.reason, c.reason
    one = {"fig5": DEFAULT_RESULTS["fig5"].query("train_seed == 0")}
    c = cl.robustness_claim(one, runs)
    assert c.verdict == "not comparable" and "one training seed" in c.reason


def spread_curves(offsets, level=100.0, points=6):
    """One curve per seed, flat at level + offset after the untrained first validation: the SD
    over seeds of the final level and of every later validation is the offsets' SD."""
    return curves([[0.0] + [level + o] * (points - 1) for o in offsets])


def stability_groups(happo_scales, dhappo_scale=1.0):
    """Policy p: D-HAPPO's offsets (-1, 0, 1) x dhappo_scale, HAPPO's x happo_scales[p]."""
    out = {}
    for p, scale in enumerate(happo_scales):
        out[("dhappo", f"p{p}")] = spread_curves([-dhappo_scale, 0, dhappo_scale])
        out[("happo", f"p{p}")] = spread_curves([-scale, 0, scale])
    return out


@pytest.mark.parametrize("happo_scales, verdict", [
    ([3.0, 2.5, 3.5], "confirmed"),       # (1 - 3) / 100 = -2% of the level ± 1.2
    ([3.0, 0.2, 0.5], "tie"),             # -2, +0.8, +0.5% of the level: covers 0
    ([0.2, 0.3, 0.1], "not confirmed"),   # D-HAPPO's spread the larger at every policy
])
def test_stability_reads_the_spread_difference_over_policies(happo_scales, verdict):
    c = cl.stability_claim(stability_groups(happo_scales))
    assert c.claim == cl.STABILITY[0] and c.verdict == verdict, c.reason
    assert "final level's SD" in c.reason and "curve's mean SD" in c.reason
    assert "over 3 policies" in c.reason


def test_stability_by_hand():
    table = tb.stability_table(stability_groups([3.0, 2.5, 3.5])).set_index("policy")
    assert table.loc["p0", "dhappo final sd"] == pytest.approx(1.0)          # SD of (-1, 0, 1)
    assert table.loc["p0", "happo curve sd"] == pytest.approx(3.0)
    assert table.loc["p0", "level"] == pytest.approx(100.0)
    assert table["final: dhappo - happo"].tolist() == pytest.approx([-0.02, -0.015, -0.025])
    c = cl.stability_claim(stability_groups([3.0, 2.5, 3.5]))
    assert "final -2.00 ± 1.24%" in c.ours


def test_stability_without_an_interval_is_not_comparable():
    one_seed = {k: v[:1] for k, v in stability_groups([3.0, 2.5]).items()}
    c = cl.stability_claim(one_seed)
    assert c.verdict == "not comparable" and "0 trained policies with two training seeds" in \
        c.reason
    one_policy = cl.stability_claim(stability_groups([3.0]))
    assert one_policy.verdict == "not comparable" and "1 trained policy" in one_policy.reason
    missing_ = cl.stability_claim({("dhappo", "p0"): spread_curves([-1, 0, 1])})
    assert missing_.verdict == "not comparable" and "missing" in missing_.reason


def diversity_rows(dhappo, happo, mi=0.001):
    return pd.DataFrame([{"method": m, "train_seed": s, "entropy": h, "decisions": 100,
                          "mutual_information": mi if m == "dhappo" else 0.0}
                         for m, v in (("dhappo", dhappo), ("happo", happo))
                         for s, h in zip(SEEDS, v)])


@pytest.mark.parametrize("dhappo, happo, verdict", [
    ([1.20, 1.21, 1.19], [1.00, 1.02, 0.98], "confirmed"),
    ([1.10, 0.90, 1.00], [1.00, 1.00, 1.00], "tie"),
    ([0.80, 0.81, 0.79], [1.00, 1.02, 0.98], "not confirmed"),
])
def test_diversity_reads_the_entropy_difference_by_seed(dhappo, happo, verdict):
    c = cl.diversity_claim(diversity_rows(dhappo, happo))
    assert c.claim == cl.DIVERSITY[0] and c.verdict == verdict, c.reason
    assert c.ours.startswith(f"{np.mean(dhappo):.3f} ± ") and "I(a; z | o) 0.001 ± 0.000" \
        in c.ours


def test_diversity_pairs_seed_with_seed():
    # the same entropies, HAPPO's seeds listed in another order: still seed s against seed s
    rows = diversity_rows([1.20, 1.21, 1.19], [1.00, 1.02, 0.98])
    c = cl.diversity_claim(rows.iloc[::-1].reset_index(drop=True))
    diff = np.array([.20, .19, .21])
    half = T2 * diff.std(ddof=1) / np.sqrt(3)
    assert f"[{diff.mean() - half:+.3f} nats, {diff.mean() + half:+.3f} nats]" in c.reason


def test_diversity_missing_inputs_are_not_comparable():
    rows = diversity_rows([1.2, 1.2, 1.2], [1.0, 1.0, 1.0])
    for div, says in ((None, "results/diversity.csv"),
                      (rows[rows.method == "dhappo"], "missing: HAPPO in results/diversity.csv")):
        c = cl.diversity_claim(div)
        assert c.verdict == "not comparable" and says in c.reason, c.reason
    c = cl.diversity_claim(rows[rows.train_seed == 0])
    assert c.verdict == "not comparable" and "one training seed" in c.reason


def test_the_three_qualitative_claims_in_order():
    claims = cl.dhappo_claims(DEFAULT_RESULTS, None, {}, None)
    assert [c.claim for c in claims] == [cl.ROBUSTNESS[0], cl.STABILITY[0], cl.DIVERSITY[0]]
    assert {c.verdict for c in claims} == {"not comparable"}
