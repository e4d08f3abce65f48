"""lain.stats: the 95% t-interval, the replicates it is over (training seeds or episodes), and
paired differences on the same episodes; numpy and scipy only."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from lain.stats import Interval, level, mean_ci, paired, paired_units, unit_values

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]


def test_mean_ci_by_hand():
    mu, hw = mean_ci(np.array([1.0, 2.0, 6.0]))
    assert mu == pytest.approx(3.0)
    assert hw == pytest.approx(stats.t.ppf(0.975, 2) * np.std([1, 2, 6], ddof=1) / np.sqrt(3))
    assert mean_ci([4.0, np.nan]) == (4.0, 0.0)                  # one finite value: no width
    assert all(np.isnan(mean_ci([])))
    iv = Interval.of([1.0, 2.0, 6.0, np.nan], "episodes")
    assert (iv.mean, iv.half, iv.n, iv.over) == (mu, hw, 3, "episodes")
    assert (iv.lo, iv.hi) == (mu - hw, mu + hw)


def test_paired_units_pair_seed_with_seed_and_episode_with_episode():
    # a learner against a rule: per seed, the mean over the rule's same episodes
    ours = pd.DataFrame({"method": "a", "train_seed": [0, 0, 0, 1, 1, 1], "env": [0, 1, 2] * 2,
                         "episode": 0, "completion_ratio": [.8, .7, .9, .6, .5, .7]})
    base = pd.DataFrame({"method": "b", "train_seed": np.nan, "env": [2, 1, 0], "episode": 0,
                         "completion_ratio": [.8, .6, .7]})
    np.testing.assert_allclose(paired_units(ours, base, "completion_ratio"), [0.1, -0.1])
    assert paired(ours, base, "completion_ratio").mean == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(paired_units(ours, base, "completion_ratio", relative=True),
                               [0.8 / 0.7 - 1, 0.6 / 0.7 - 1])
    # a learner against a learner: seed s against seed s, not against the other's seed mean
    other = ours.assign(method="c",
                        completion_ratio=ours.completion_ratio - np.repeat([.1, -.3], 3))
    np.testing.assert_allclose(paired_units(ours, other, "completion_ratio"), [0.1, -0.3])
    assert paired_units(ours, other[other.train_seed == 5], "completion_ratio").size == 0


def test_intervals_are_over_training_seeds():
    ours = pd.DataFrame({"train_seed": [0, 0, 1, 1], "completion_ratio": [.8, .6, .5, .7]})
    np.testing.assert_allclose(unit_values(ours, "completion_ratio"), [0.7, 0.6])
    assert level(ours, "completion_ratio").n == 2


def test_a_rules_interval_is_over_its_episodes():
    rule = pd.DataFrame({"env": [0, 1, 2], "episode": 0, "completion_ratio": [.5, .6, .7]})
    iv = level(rule, "completion_ratio")
    assert (iv.n, iv.over) == (3, "episodes") and iv.mean == pytest.approx(0.6)
    other = rule.assign(completion_ratio=rule.completion_ratio - [.1, .2, .3])
    assert paired(rule, other, "completion_ratio").over == "episodes"
    np.testing.assert_allclose(paired_units(rule, other, "completion_ratio"), [.1, .2, .3])
    assert level(rule.iloc[:0], "completion_ratio").n == 0


def test_importing_the_statistics_loads_no_pandas_nor_the_rest_of_lain():
    code = ("import sys, lain.stats; lain.stats.mean_ci([1.0, 2.0]); "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('pandas', 'matplotlib', 'torch') "
            "or (m.startswith('lain.') and m != 'lain.stats')]; assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
