"""lain.claims: the verdicts follow the numbers, and the budget's flattening check."""
import numpy as np
import pandas as pd
import pytest
from scipy import stats

from lain.claims import _final, _steps_to, flattening, sweep_claims
from lain.experiments import CURVE_Y
from lain.plots import mean_ci, paired_band, paired_difference, unit_values


def curve(rewards, step=1600):
    r = np.asarray(rewards, float)
    return pd.DataFrame({"env_steps": step * np.arange(1, len(r) + 1), CURVE_Y: r})


def test_final_is_the_mean_of_the_last_fifth():
    assert _final(curve(range(10))) == pytest.approx(8.5)       # last 2 of 10
    assert _final(curve([1, 2, 3])) == 3.0                       # at least one update


def test_steps_to_ninety_percent_of_the_final_level():
    # from 0 to a final level of 10 (last 2 of 10 updates): 9 is first reached at update 5
    c = curve([0, 2, 5, 8, 9, 10, 10, 10, 10, 10])
    assert _steps_to(c) == 5 * 1600
    down = curve([0, -2, -5, -8, -9, -10, -10, -10, -10, -10])   # falling curves work too
    assert _steps_to(down) == 5 * 1600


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


def results(dhappo_completion, others_completion, latency=1.0):
    rows = []
    for x in (0.3, 1.1):
        for m in ("gm-sp", "mu-so", "lb-rbo", "happo", "dhappo"):
            for ep in range(3):
                rows.append({"method": m, "x": x, "episode": ep,
                             "completion_ratio": dhappo_completion if m == "dhappo"
                             else others_completion,
                             "energy_efficiency_bit_per_j": 1e4, "avg_latency_s": latency})
    return pd.DataFrame(rows)


@pytest.mark.parametrize("ours, theirs, verdict", [(0.90, 0.80, "confirmed"),
                                                   (0.80, 0.78, "not confirmed"),
                                                   (0.70, 0.60, "not confirmed")])
def test_the_task_size_claim_needs_both_parts(ours, theirs, verdict):
    # > 75% completion at 1.1 Mbit and >= 8% over the best baseline
    (claim,) = [c for c in sweep_claims({"fig6": results(ours, theirs)})
                if c.claim == "Completion at 1.1 Mbit"]
    assert claim.verdict == verdict
    assert f"{100 * (ours / theirs - 1):+.1f}%" in claim.ours


@pytest.mark.parametrize("latency, verdict", [(1.9, "confirmed"), (2.1, "not confirmed")])
def test_latency_claim_is_judged_on_every_bandwidth(latency, verdict):
    f7 = results(0.9, 0.8, latency).assign(x=lambda d: d.x * 1e7)
    f7.loc[(f7.x < 1e7) & (f7.method == "dhappo"), "avg_latency_s"] = 0.5
    (claim,) = [c for c in sweep_claims({"fig7": f7}) if c.claim == "Latency at every bandwidth"]
    assert claim.verdict == verdict


def test_intervals_are_over_training_seeds_and_differences_paired():
    # two training seeds x three shared episodes; the baseline on the same three episodes
    ours = pd.DataFrame({"train_seed": [0, 0, 0, 1, 1, 1], "env": [0, 1, 2] * 2,
                         "episode": 0, "completion_ratio": [.8, .7, .9, .6, .5, .7]})
    base = pd.DataFrame({"env": [0, 1, 2], "episode": 0, "completion_ratio": [.7, .6, .8]})
    np.testing.assert_allclose(unit_values(ours, "completion_ratio"), [0.8, 0.6])  # seed means
    np.testing.assert_allclose(unit_values(base, "completion_ratio"), [.7, .6, .8])  # episodes
    # per seed the paired differences are +0.1 (each episode) and -0.1: mean 0, t over 2 seeds
    mu, hw = paired_difference(ours, base, "completion_ratio")
    assert mu == pytest.approx(0.0, abs=1e-12)
    assert hw == pytest.approx(mean_ci(np.array([0.1, -0.1]))[1])
    # pairs are matched on (env, episode), not on row order
    shuffled = base.iloc[::-1]
    assert paired_difference(ours, shuffled, "completion_ratio")[0] == pytest.approx(0.0, abs=1e-12)


def test_fig4_differences_are_paired_by_seed():
    def run(seed, rewards):
        c = curve(rewards)
        c.attrs["seed"] = seed
        return c
    ref = [run(0, [0, 1, 2]), run(1, [10, 11, 12])]
    # given in the other order: matched on the seed, so the differences are +1 and +3
    var = [run(1, [13, 14, 15]), run(0, [1, 2, 3])]
    grid, mu, hw = paired_band(var, ref, points=3)
    np.testing.assert_allclose(grid, [1600, 3200, 4800])
    np.testing.assert_allclose(mu, [2.0, 2.0, 2.0])
    np.testing.assert_allclose(hw, mean_ci(np.array([1.0, 3.0]))[1])


def test_learners_table_pairs_on_the_same_episodes_by_hand():
    """Two episodes, two training seeds: D-HAPPO beats HAPPO by 2 points on every episode of
    seed 0 and by 4 on seed 1, so the paired difference is 3 ± t(1) * 1.41 / 1.41; the better
    yardstick is the random mixture (0.70 > 0.60)."""
    from lain.claims import learners_table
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
    assert t["better"] == "random-mix" and t["lb-rbo"] == "60.0" and t["coord-greedy"] == "90.0"
    assert t["happo - better"] == f"+10.5 ± {0.0:.1f}"         # 0.805 - 0.70 on both seeds
