"""The tools that choose training settings and explain D-HAPPO against HAPPO: the paired
comparison of `python -m lain.bench learn` outputs (lain.tools.study) and the latent's share of a
decision's randomness (lain.tools.latent), on hand-made inputs."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from lain.tools.latent import latent_information
from lain.tools.study import compare, completion_at, table

pytestmark = pytest.mark.no_kernels


def result(plateaus: dict[int, float], curves: dict[int, list[float]], obs_rule=0.9) -> dict:
    """A `bench learn --json` output: validations every 1,500 env-steps (NaN between)."""
    steps = [0, 750, 1500, 2250, 3000]
    return {"references": {"obs-rule": obs_rule},
            "rows": [{"method": "happo", "seed": s, "plateau_completion": p,
                      "steps_to_plateau": 1500.0, "value_ev": 0.5}
                     for s, p in plateaus.items()],
            "curves": {f"happo/{s}": {"env_steps": steps, "val_completion_ratio": c}
                       for s, c in curves.items()}}


def test_completion_at_reads_the_last_validation_up_to_the_mark():
    curve = {"env_steps": [0, 750, 1500, 2250], "val_completion_ratio": [0.5, math.nan, 0.7,
                                                                          math.nan]}
    assert completion_at(curve, 1500) == 0.7
    assert completion_at(curve, 2250) == 0.7          # no validation since 1,500
    assert completion_at(curve, 1000) == 0.5
    assert math.isnan(completion_at(curve, 3000))     # the run is shorter than the mark


def test_compare_pairs_the_settings_seed_by_seed():
    nan = math.nan
    base = result({0: 0.80, 1: 0.84}, {0: [0.5, nan, 0.7, nan, 0.80],
                                       1: [0.5, nan, 0.6, nan, 0.84]})
    other = result({0: 0.83, 1: 0.89}, {0: [0.5, nan, 0.8, nan, 0.83],
                                        1: [0.5, nan, 0.7, nan, 0.89]})
    rows = compare({"team": base, "agent": other}, marks=(1500, 3000))
    assert [r["setting"] for r in rows] == ["team", "agent"]
    mu, hw = rows[1]["plateau"]
    assert mu == pytest.approx(0.86)
    # paired differences 0.03 and 0.05: mean 0.04, half-width t(0.975, 1) * sd / sqrt(2)
    from scipy import stats
    d_mu, d_hw = rows[1]["plateau_diff"]
    assert d_mu == pytest.approx(0.04)
    assert d_hw == pytest.approx(stats.t.ppf(0.975, 1) * np.std([0.03, 0.05], ddof=1) / 2 ** 0.5)
    assert rows[1][1500][0] == pytest.approx(0.75)
    assert rows[1]["1500_diff"][0] == pytest.approx(0.1)  # 0.1 at either seed
    assert rows[0]["plateau_diff"] == (0.0, 0.0)         # the baseline against itself
    text = table(rows, (1500, 3000))
    assert text.splitlines()[0].startswith("| setting | at 1,500 | at 3,000 | plateau |")
    assert "86.0 ± " in text and "(+4.0 ± " in text
    assert "latent drawn" not in text                    # HAPPO: no latent to draw


def test_compare_reads_the_final_policy_with_its_latent_drawn():
    nan = math.nan
    runs = {}
    for name, finals in (("decision", (0.80, 0.82)), ("agent", (0.84, 0.88))):
        r = result({0: 0.8, 1: 0.8}, {0: [0.5, nan, 0.7, nan, 0.8], 1: [0.5, nan, 0.7, nan, 0.8]})
        for row, f in zip(r["rows"], finals):
            row.update(method="dhappo", final_completion=0.8, final_sampled_completion=f)
        r["curves"] = {k.replace("happo/", "dhappo/"): v for k, v in r["curves"].items()}
        runs[name] = r
    rows = compare(runs, method="dhappo", marks=(3000,))
    assert rows[1]["sampled"][0] == pytest.approx(0.86)
    assert rows[1]["sampled_diff"][0] == pytest.approx(0.05)    # +0.04 and +0.06, paired
    assert rows[1]["final_diff"] == (0.0, 0.0)
    head = table(rows, (3000,)).splitlines()[0]
    assert "| plateau | final, z = 0 | final, latent drawn | to plateau |" in head


def test_latent_information_by_hand():
    g = torch.Generator().manual_seed(0)
    # the latent ignored: no information, the mixture is p itself
    fixed = torch.tensor([[0.2, 0.8], [0.5, 0.5]])
    out = latent_information(lambda z: fixed, 2, 3, 8, g)
    assert out["mutual_information"] == pytest.approx(0.0, abs=1e-7)
    assert out["tv_deterministic"] == pytest.approx(0.0, abs=1e-7)
    assert out["argmax_flips"] == 0.0
    h = -(0.2 * math.log(0.2) + 0.8 * math.log(0.8) + 2 * 0.5 * math.log(0.5)) / 2
    assert out["entropy"] == pytest.approx(h, rel=1e-6)

    # the latent's sign picks the destination outright: a fair coin from the latent alone,
    # every component certain, so I(a; z | o) = ln 2; at z = 0 the first destination
    def by_sign(z):
        first = (z[:, 0] <= 0).float()
        return torch.stack([first, 1 - first], -1)
    out = latent_information(by_sign, 1, 1, 4000, g)
    assert out["mutual_information"] == pytest.approx(math.log(2), abs=1e-3)
    assert out["entropy"] == pytest.approx(math.log(2), abs=1e-3)
    assert out["tv_deterministic"] == pytest.approx(0.5, abs=0.03)
    assert out["argmax_flips"] == pytest.approx(0.5, abs=0.03)
