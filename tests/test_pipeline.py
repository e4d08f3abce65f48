"""The smoke pipeline through dvc.yaml, in a scratch copy of the project (built once per session
by the dispatcher, tests/conftest.py; a test that runs dvc works in a private copy of it).

Produces every figure file, a second `dvc repro` does nothing, figures rebuilt by plain
`dvc repro` are byte-identical to the dispatcher's, and a broken params.yaml stops the pipeline
with the ConfigError message while the earlier outputs stay as they were.
"""
import hashlib
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import _dvc, changed_stages


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir()) if p.suffix in (".pdf", ".png", ".md", ".csv")}


def test_every_figure_is_produced(smoke_build):
    smoke = smoke_build.path                         # read only: the shared build
    for name in ("fig4", "fig5", "fig6", "fig7", "budget", "explore_map", "baselines_fig5"):
        for ext in (".pdf", ".png"):
            assert (smoke / "figures" / f"{name}{ext}").stat().st_size > 0
    claims = (smoke / "figures" / "claims.md").read_text()
    assert "| claim" in claims and "verdict" in claims
    # every output of every (expanded) stage exists
    lock = yaml.safe_load((smoke / "dvc.lock").read_text())["stages"]
    for name, stage in lock.items():
        for out in stage.get("outs", []):
            assert (smoke / out["path"]).exists(), f"{name}: {out['path']} missing"


def test_the_budget_study_runs_at_smoke_size(smoke_build):
    """Every seed of both learners at every factor's env-steps (smoke: 1x and 2x of 200), the
    two rules beside them, the kept checkpoints and whole curves, and its rows in the report."""
    import pandas as pd
    from lain.claims import BUDGET_STANDING, BUDGET_SUFFICES
    from lain.config import load_params
    from lain.evaluate_runs import BUDGET_RULES
    from lain.experiments import budget_keep
    smoke = smoke_build.path                         # read only: the shared build
    params = load_params(smoke / "params.yaml", profile="smoke")
    factors = params.experiments.budget_study.factors
    assert factors == (1, 2)
    df = pd.read_csv(smoke / "results" / "budget.csv")
    assert set(df.method) == {"happo", "dhappo", *BUDGET_RULES}
    for m in ("happo", "dhappo"):
        keep = budget_keep(params, m)
        d = df[df.method == m]
        assert sorted(d.env_steps.unique()) == sorted(keep.values()) == [200, 400]
        assert sorted(d.factor.unique()) == list(factors)
        for steps, at in d.groupby("env_steps"):
            assert set(at.train_seed) == set(params.experiments.seeds)
            assert len(at) == params.evaluation.episodes * len(params.experiments.seeds)
        for s in params.experiments.seeds:
            run = smoke / "models" / "budget" / m / str(s)
            assert sorted(p.name for p in run.glob("checkpoint_*.pt")) == \
                sorted(f"checkpoint_{u}.pt" for u in keep)
            assert pd.read_csv(run / "curve.csv").env_steps.max() == max(keep.values())
    for r in BUDGET_RULES:
        assert len(df[df.method == r]) == params.evaluation.episodes
    for ext in (".pdf", ".png"):
        assert (smoke / "figures" / f"budget{ext}").stat().st_size > 0
    claims = (smoke / "figures" / "claims.md").read_text()
    for name in (BUDGET_SUFFICES.format(learner="HAPPO", hi=2),
                 BUDGET_SUFFICES.format(learner="D-HAPPO", hi=2), BUDGET_STANDING.format(hi=2)):
        assert f"| {name} " in claims
    assert "Does more training change the standing?" in (smoke / "figures" /
                                                         "results.md").read_text()


def test_dhappo_qualitative_claims_are_measured_and_rows_of_the_claims_table(smoke_build):
    import pandas as pd
    from lain.claim_runs import SHIFT_RULES
    from lain.claims import DIVERSITY, ROBUSTNESS, STABILITY
    from lain.config import load_params
    smoke = smoke_build.path                         # read only: the shared build
    params = load_params(smoke / "params.yaml", profile="smoke")
    seeds = set(params.experiments.seeds)
    # robustness: every learner's seed and every rule, under every shift, on the test episodes
    shifted = pd.read_csv(smoke / "results" / "shifted.csv")
    assert list(dict.fromkeys(shifted["shift"])) == list(params.robustness.shifts)
    for _, here in shifted.groupby("shift"):
        assert set(here.method) == {"dhappo", "happo", *SHIFT_RULES}
        assert set(here[here.method == "dhappo"].train_seed) == seeds
        assert len(here[here.method == "lb-rbo"]) == params.evaluation.episodes
    # diversity: the recorded play is the evaluate stage's play of the same checkpoints
    div = pd.read_csv(smoke / "results" / "diversity.csv")
    default = pd.read_csv(smoke / "results" / "fig5" / "default.csv")
    for _, row in div.iterrows():
        played = default[(default.method == row.method) & (default.train_seed == row.train_seed)]
        assert row.completion_ratio == pytest.approx(played.completion_ratio.mean())
        assert row.decisions > 0 and 0 < row.entropy <= np.log(params.scenario.n_dest)
    assert set(div.method) == {"dhappo", "happo"}
    assert (div[div.method == "happo"].mutual_information == 0).all()
    assert (div[div.method == "dhappo"].mutual_information >= 0).all()
    # the claims table: a row each (one training seed in smoke: no interval, not comparable)
    claims = (smoke / "figures" / "claims.md").read_text()
    for name, _ in (ROBUSTNESS, STABILITY, DIVERSITY):
        (row,) = [ln for ln in claims.splitlines() if ln.startswith(f"| {name}")]
        assert "| not comparable |" in row, row
    assert "D-HAPPO's robustness, learning stability and decision diversity" in \
        (smoke / "figures" / "results.md").read_text()


def test_second_run_is_a_no_op(smoke):
    status = _dvc(smoke, "status")
    assert status.returncode == 0
    assert "up to date" in status.stdout.lower(), status.stdout
    again = _dvc(smoke, "repro")
    assert again.returncode == 0 and "Running stage" not in again.stdout, again.stdout


@pytest.mark.slow(stages=3)
def test_figures_and_results_are_byte_identical_when_rebuilt(smoke):
    # the build is the dispatcher's (workers of a Dask cluster); this rebuild is plain
    # `dvc repro` (JOBS=1): the heuristics' figures and one evaluate point, the same bytes
    before = _digests(smoke / "figures"), _digests(smoke / "results" / "fig6")
    run = _dvc(smoke, "repro", "--single-item", "--force", "explore", "baselines",
               "evaluate@fig6-1.1")
    assert run.returncode == 0, run.stderr[-2000:]
    assert (_digests(smoke / "figures"), _digests(smoke / "results" / "fig6")) == before


def test_broken_params_stop_with_config_error(smoke):
    before = _digests(smoke / "figures")
    params = smoke / "params.yaml"
    good = params.read_text()
    try:
        params.write_text(good.replace("n_uavs: 6 ", "n_uavs: -2 "))
        run = _dvc(smoke, "repro")
        assert run.returncode != 0
        assert "scenario.n_uavs: must be >= 1, got -2" in run.stdout + run.stderr
        assert _digests(smoke / "figures") == before
    finally:
        params.write_text(good)


@pytest.mark.parametrize("old, new, stale", [
    # a UAV count has its own policy: only its runs and point
    ("    sweeps.fig5.values: [2, 6]\n", "    sweeps.fig5.values: [4, 6]\n",
     {"train@happo-fig5_4-0", "train@dhappo-fig5_4-0", "evaluate@fig5-4", "fig@fig5"}),
    # a task size is played by the six-UAV policy, trained over it: that policy and the runs on
    # the derived features (trained as it is) rerun; Fig. 4 trains on the default setting alone
    ("    sweeps.fig6.values: [1.1]\n", "    sweeps.fig6.values: [0.9]\n",
     {"train@happo-default-0", "train@dhappo-default-0", "train_derived@happo-0",
      "train_derived@dhappo-0", "evaluate@fig6-0.9", "fig@fig6"}),
])
def test_one_changed_sweep_value_reruns_only_what_depends_on_it(smoke, old, new, stale):
    params, profile = smoke / "params.yaml", smoke / "profile.yaml"
    good, good_profile = params.read_text(), profile.read_text()
    try:
        assert old in good
        params.write_text(good.replace(old, new))
        subprocess.run([sys.executable, "-m", "lain.experiments", "smoke"], cwd=smoke, check=True)
        assert _dvc(smoke, "repro", "params").returncode == 0
        assert changed_stages(smoke) == stale | {"baselines", "report"}
    finally:
        params.write_text(good)
        profile.write_text(good_profile)
        assert _dvc(smoke, "repro", "params").returncode == 0
    assert changed_stages(smoke) == set()


def test_python_bytecode_beside_the_code_leaves_the_stages_up_to_date(smoke):
    # importing lain writes lain/__pycache__; the stages depend on lain/ (.dvcignore)
    cache = smoke / "lain" / "__pycache__"
    cache.mkdir(exist_ok=True)
    junk = cache / "junk.cpython-311.pyc"
    junk.write_bytes(b"\0" * 16)
    try:
        assert changed_stages(smoke) == set()
    finally:
        junk.unlink()
