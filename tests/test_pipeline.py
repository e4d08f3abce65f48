"""The smoke pipeline through dvc.yaml, in a scratch copy of the project.

Produces every figure file, a second `dvc repro` does nothing, rebuilt figures are
byte-identical, and a broken params.yaml stops the pipeline with the ConfigError message while
the earlier outputs stay as they were.
"""
import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _project_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.split()
    return [f for f in out if (ROOT / f).is_file()]


def _dvc(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}"}
    return subprocess.run([str(BIN / "dvc"), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=1800)


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.iterdir()) if p.suffix in (".pdf", ".png", ".md", ".csv")}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    work = tmp_path_factory.mktemp("pipeline")
    for f in _project_files():
        dst = work / f
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, dst)
    shutil.rmtree(work / "figures", ignore_errors=True)
    (work / "dvc.lock").unlink(missing_ok=True)          # the committed lock is the default run's
    subprocess.run([sys.executable, "-m", "lain.experiments", "smoke"], cwd=work, check=True)
    for args in (["config", "core.no_scm", "true"], ["config", "core.analytics", "false"]):
        assert _dvc(work, *args).returncode == 0
    run = _dvc(work, "repro")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return work


def test_every_figure_is_produced(smoke):
    for name in ("fig4", "fig5", "fig6", "fig7", "explore_map", "baselines_fig5"):
        for ext in (".pdf", ".png"):
            assert (smoke / "figures" / f"{name}{ext}").stat().st_size > 0
    claims = (smoke / "figures" / "claims.md").read_text()
    assert "| claim" in claims and "verdict" in claims
    # every output of every (expanded) stage exists
    lock = yaml.safe_load((smoke / "dvc.lock").read_text())["stages"]
    for name, stage in lock.items():
        for out in stage.get("outs", []):
            assert (smoke / out["path"]).exists(), f"{name}: {out['path']} missing"


def test_second_run_is_a_no_op(smoke):
    status = _dvc(smoke, "status")
    assert status.returncode == 0
    assert "up to date" in status.stdout.lower(), status.stdout
    again = _dvc(smoke, "repro")
    assert again.returncode == 0 and "Running stage" not in again.stdout, again.stdout


def test_figures_and_results_are_byte_identical_when_rebuilt(smoke):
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


def _changed_stages(cwd: Path) -> set[str]:
    import json
    status = _dvc(cwd, "status", "--json")
    assert status.returncode == 0, status.stderr[-2000:]
    return set(json.loads(status.stdout or "{}"))


def test_one_changed_sweep_value_reruns_only_what_depends_on_it(smoke):
    params, profile = smoke / "params.yaml", smoke / "profile.yaml"
    good, good_profile = params.read_text(), profile.read_text()
    try:
        assert "    sweeps.fig6.values: [1.1]\n" in good
        params.write_text(good.replace("    sweeps.fig6.values: [1.1]\n",
                                       "    sweeps.fig6.values: [0.9]\n"))
        subprocess.run([sys.executable, "-m", "lain.experiments", "smoke"], cwd=smoke, check=True)
        assert _dvc(smoke, "repro", "params").returncode == 0
        assert _changed_stages(smoke) == {
            "train@happo-fig6_0.9-0", "train@dhappo-fig6_0.9-0", "evaluate@fig6-0.9",
            "fig@fig6", "baselines", "report"}
    finally:
        params.write_text(good)
        profile.write_text(good_profile)
        assert _dvc(smoke, "repro", "params").returncode == 0
    assert _changed_stages(smoke) == set()
