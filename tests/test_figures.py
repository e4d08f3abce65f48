"""Figures: shown inline when a notebook runs, saved byte-stable, drawn in display units.

The notebooks are read as their stages ran them (papermill) in the session's smoke build
(tests/conftest.py), so nothing is written into the repository.
"""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _images(nb: dict) -> list[int]:
    """Indices of the code cells' image outputs, one entry per image."""
    return [i for i, c in enumerate(nb["cells"]) if c["cell_type"] == "code"
            for o in c.get("outputs", []) if "image/png" in o.get("data", {})]


@pytest.mark.parametrize("name, n_figures", [("fig5", 1), ("explore", 2), ("budget", 1)])
def test_figure_notebook_shows_each_figure_once(smoke_build, name, n_figures):
    """The executed notebook of the stage (runs/NAME.ipynb, what papermill wrote) shows each
    figure it saved once: a figure saved and then shown again by the cell's end would be two."""
    build = smoke_build.path                          # read only: the shared build
    nb = json.loads((build / "runs" / f"{name}.ipynb").read_text(encoding="utf-8"))
    images = _images(nb)
    assert images, f"{name}: no cell output has image/png data"
    assert len(images) == n_figures, f"{name}: {len(images)} images for {n_figures} figures"
    saved = sorted(p.name for p in (build / "figures").glob(f"{name}*.png"))
    assert len(saved) == n_figures, saved


@pytest.mark.parametrize("mplbackend", [None, "svg"])
def test_import_keeps_the_matplotlib_backend(mplbackend):
    env = {k: v for k, v in os.environ.items() if k != "MPLBACKEND"}
    if mplbackend:
        env["MPLBACKEND"] = mplbackend
    code = ("import matplotlib; before = matplotlib.get_backend(); import lain.plots; "
            "after = matplotlib.get_backend(); print(before, after); assert before == after")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    if mplbackend:
        assert run.stdout.split() == [mplbackend, mplbackend]


@pytest.fixture()
def bandwidth_sweep():
    rng = np.random.default_rng(0)
    rows = [{"method": m, "x": x, "energy_efficiency_bit_per_j": 1e5 + 1e3 * i + rng.normal(0, 1e3),
             "completion_ratio": 0.5 + 0.1 * i, "avg_latency_s": 1.0 - 0.1 * i}
            for i, m in enumerate(["lb-rbo", "gm-sp", "bound"]) for x in (2e6, 1e7, 1.8e7)
            for _ in range(3)]
    return pd.DataFrame(rows)


def test_save_is_byte_identical_and_keeps_the_figure_open(tmp_path, bandwidth_sweep):
    import matplotlib.pyplot as plt

    from lain import plots
    plots.setup()
    fig = plots.sweep_panels(bandwidth_sweep, "x", "Bandwidth (Hz)", ["lb-rbo", "gm-sp", "bound"],
                             "bytes")
    try:
        a = plots.save(fig, tmp_path / "a" / "fig")
        assert plt.fignum_exists(fig.number), "save() closed the figure"
        b = plots.save(fig, tmp_path / "b" / "fig")
        assert [p.suffix for p in a] == [".pdf", ".png"]
        for pa, pb in zip(a, b):
            assert pa.stat().st_size > 0
            assert pa.read_bytes() == pb.read_bytes(), f"{pa.name} differs between two saves"
    finally:
        plt.close(fig)


def test_sweep_panels_draws_display_units(bandwidth_sweep):
    import matplotlib.pyplot as plt

    from lain import plots
    before = bandwidth_sweep.copy()
    fig = plots.sweep_panels(bandwidth_sweep, "x", "Bandwidth (Hz)", ["lb-rbo", "gm-sp"], "units")
    try:
        pd.testing.assert_frame_equal(bandwidth_sweep, before)   # the data stay in SI units
        energy = fig.axes[0]
        assert energy.get_xlabel() == "Bandwidth (MHz)"
        assert energy.get_ylabel() == "Energy efficiency (kbit/J)"
        line = energy.get_lines()[0]
        np.testing.assert_allclose(line.get_xdata(), [2, 10, 18])
        mean = bandwidth_sweep[bandwidth_sweep.method == "lb-rbo"].groupby("x")[
            "energy_efficiency_bit_per_j"].mean().to_numpy()
        np.testing.assert_allclose(line.get_ydata(), mean / 1000)
        # one legend for the row, outside the panels (no panel legend over the data)
        assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    finally:
        plt.close(fig)
    assert plots.sweep_label("Bandwidth (Hz)") == "bandwidth (MHz)"
    assert plots.sweep_label("Number of UAVs") == "the number of UAVs"
    assert plots.sweep_label("Mean task size (Mbit)") == "mean task size (Mbit)"


# The simulator and the learners: what drawing the figures and writing the report must not run.
SIMULATOR = {f"lain/{m}.py" for m in ("env", "world", "channel", "energy", "auction", "assigners",
                                      "baselines", "decisions", "decision_kernels", "obs_rule",
                                      "bounds", "evaluate", "pz", "methods")}


@pytest.mark.parametrize("stage", ["fig", "fig4", "budget", "report"])
def test_drawing_and_reporting_run_no_simulator_nor_learner(stage):
    """The figure and report stages read results (lain.results, lain.stats, lain.method_info):
    none of their code, imports inside functions included (lain.deps' walk), is the simulator's
    or the learners'."""
    from lain import deps
    ran = set(deps.stage_code()[stage])
    assert not ran & SIMULATOR, sorted(ran & SIMULATOR)
    assert not [f for f in ran if f.startswith("lain/marl/")], sorted(ran)


def test_a_sweep_without_results_draws_empty_and_reads_as_missing(params, tmp_path, capsys):
    """Outside the pipeline (no results/<sweep>), reading evaluates nothing: no rows, which the
    figure draws empty, the losses panel shows nothing of and the claims read as missing."""
    import matplotlib.pyplot as plt

    from lain import claims, plots
    from lain.results import sweep_results
    df = sweep_results(params, "fig6", tmp_path)
    assert df.empty and "no results in" in capsys.readouterr().out
    fig = plots.sweep_panels(df, "x", params.sweeps["fig6"].label, ["lb-rbo", "dhappo"], "empty")
    shares = plots.outcome_shares(df, ["lb-rbo"])
    losses = plots.losses_panel(shares, "empty")
    plt.close(fig)
    plt.close(losses)
    assert shares.empty and df.groupby(["method", "x"])[list(plots.METRICS)].mean().empty
    assert {c.verdict for c in claims.sweep_claims({"fig6": df})} == {"not comparable"}


@pytest.mark.parametrize("stage", ["fig", "fig4", "budget", "report"])
def test_drawing_and_reporting_read_the_published_results_not_the_checkpoints(stage):
    """What the figure and report stages read is under results/, which git tracks (the curves
    too: results/curves), so that a fresh clone without the checkpoints draws the run."""
    import yaml

    from lain import deps
    body = yaml.safe_load((deps.ROOT / "dvc.yaml").read_text())["stages"][stage]
    read = [d for d in body.get("do", body)["deps"] if not d.startswith(("lain/", "notebooks/"))]
    assert not [d for d in read if d.startswith("models")], read
    assert all(d.startswith(("results/", "runs/resolved/")) for d in read), read


def test_the_curves_are_published_without_the_checkpoints(tmp_path):
    """lain.curves copies every run's curve.csv, in models/' layout, and nothing else; a
    folder being written (hidden) is left out, and the output is replaced as a whole."""
    from lain.curves import publish_curves
    from lain.results import budget_curves
    models, out = tmp_path / "models", tmp_path / "results" / "curves"
    runs = {"happo/default/0": "update,env_steps,val_episode_reward\n0,0,1.5\n",
            "budget/dhappo/1": "update,env_steps,val_episode_reward\n0,0,2.5\n1,300,3.0\n"}
    for run, text in runs.items():
        (models / run).mkdir(parents=True)
        (models / run / "curve.csv").write_text(text)
        (models / run / "checkpoint.pt").write_bytes(b"\0" * 64)
    (models / "happo" / "default" / ".1.tmp").mkdir()
    (models / "happo" / "default" / ".1.tmp" / "curve.csv").write_text("half")
    (out / "stale").mkdir(parents=True)
    (out / "stale" / "curve.csv").write_text("from an earlier run")
    written = publish_curves(models, out)
    assert written == {f"{run}/curve.csv": text for run, text in sorted(runs.items())}
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == \
        sorted(written)
    from lain.config import load_params
    smoke = load_params("params.yaml", profile="smoke")
    seeds = list(smoke.experiments.seeds)
    curves = budget_curves(smoke, tmp_path / "results")       # read back as lain.results does
    assert [c.attrs["seed"] for c in curves["dhappo"]] == [1] * (1 in seeds)
