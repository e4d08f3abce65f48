"""The README: its Python quickstart runs as written, and its results block is the generated
figures/results.md (and, where results/ is here, what it says)."""
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from lain import readme
from lain.tables import claims_table
from lain.verdicts import Claim

ROOT = Path(__file__).resolve().parents[1]


def test_quickstart_runs():
    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Quickstart \(Python\)\s+```python\n(.*?)```", text, re.S).group(1)
    assert len(block.strip().splitlines()) <= 5
    scope: dict = {}
    exec(compile(block, "README quickstart", "exec"), scope)
    assert "params" in scope and "step" in scope


# --- the results block ----------------------------------------------------------------------------
def test_readme_results_block_is_the_generated_file():
    block = readme.readme_block((ROOT / "README.md").read_text())
    assert block == (ROOT / readme.BLOCK).read_text(), \
        "README.md's results block differs from figures/results.md: run `python -m lain.readme`"
    assert block.startswith(readme.SOURCE)
    assert "| claim" in block and "verdict" in block           # the claims table comes with it


def _locked_profile() -> str:
    """The profile of the report stage recorded in the committed dvc.lock."""
    cmd = yaml.safe_load((ROOT / "dvc.lock").read_text())["stages"]["report"]["cmd"]
    return re.search(r"-p profile (\S+)", cmd).group(1)


def _published_params():
    """The locked profile and its params, where the run's results are here (committed with it:
    results/, the curves in results/curves, tracked in git); skips where they are not."""
    from lain.config import load_params
    profile = _locked_profile()
    params = load_params(ROOT / "params.yaml", profile=profile)
    needed = [ROOT / "results" / s for s in params.sweeps] + [ROOT / "results" / "curves"]
    if not all(p.exists() for p in needed):
        pytest.skip("results/ is not here (no run published since it was tracked): the "
                    "README's block is compared with figures/results.md only")
    return profile, params


def test_generated_files_are_what_the_published_results_say():
    """A fresh clone rebuilds the claims and the README's block from the committed results,
    without the checkpoints."""
    profile, params = _published_params()
    report = readme.build(params, profile, ROOT / "results")
    assert report.block == (ROOT / readme.BLOCK).read_text()
    assert report.claims_md == (ROOT / "figures" / "claims.md").read_text()


def test_a_fresh_clone_draws_the_published_learners():
    """What the figure notebooks read (lain.results.sweep_results on results/) holds both
    learners at every point of Figs. 5-7, each training seed on every test episode: a fresh
    clone's notebooks draw them with no training."""
    from lain.results import sweep_results
    _, params = _published_params()
    seeds, episodes = len(params.experiments.seeds), params.evaluation.episodes
    for name, sweep in params.sweeps.items():
        df = sweep_results(params, name, ROOT / "results")
        for method in ("happo", "dhappo"):
            rows = df[df["method"] == method]
            assert sorted(rows["x"].unique()) == sorted(sweep.values), (name, method)
            per_point = rows.groupby("x").agg(seeds=("train_seed", "nunique"),
                                              rows=("episode", "size"))
            assert (per_point["seeds"] == seeds).all(), (name, method, per_point)
            assert (per_point["rows"] == seeds * episodes).all(), (name, method, per_point)


TEXT = "# T\n\nbefore\n\n<!-- results:begin -->\nold\n<!-- results:end -->\n\nafter\n"


def test_splice_replaces_the_block_only_and_is_idempotent():
    new = readme.splice(TEXT, "new\nlines\n")
    assert new == "# T\n\nbefore\n\n<!-- results:begin -->\nnew\nlines\n<!-- results:end -->\n" \
        "\nafter\n"
    assert readme.splice(new, "new\nlines\n") == new
    assert readme.readme_block(new) == "new\nlines\n"


@pytest.mark.parametrize("text, says", [
    ("no markers\n", "expected the marker <!-- results:begin --> once, found it 0 times"),
    (TEXT + readme.END + "\n", "expected the marker <!-- results:end --> once, found it 2"),
    ("<!-- results:end -->\n<!-- results:begin -->\n", "comes before"),
])
def test_splice_says_what_is_wrong_with_the_markers(text, says):
    with pytest.raises(ValueError, match=re.escape(says)):
        readme.splice(text, "x\n")


def test_the_command_checks_then_splices(tmp_path, capsys):
    md, block = tmp_path / "README.md", tmp_path / "results.md"
    md.write_text(TEXT)
    block.write_text("fresh\n")
    args = ["--readme", str(md), "--block", str(block)]
    assert readme.main(args + ["--check"]) == 1
    assert "differs" in capsys.readouterr().err and md.read_text() == TEXT
    assert readme.main(args) == 0
    assert readme.readme_block(md.read_text()) == "fresh\n"
    assert readme.main(args + ["--check"]) == 0
    block.unlink()
    assert readme.main(args) == 1 and "report stage writes it" in capsys.readouterr().err


def _point(x, values):
    rows = []
    for method, v in values.items():
        seeds = list(v) if np.ndim(v) else [None]
        for k, s in enumerate(seeds if np.ndim(v) else [None]):
            for e in range(2):
                rows.append({"method": method, "x": float(x), "env": e, "episode": 0,
                             "train_seed": None if s is None else k,
                             "completion_ratio": (v[k] if np.ndim(v) else v),
                             "avg_latency_s": 1.0, "energy_efficiency_bit_per_j": 1e5})
    return pd.DataFrame(rows)


def test_results_block_states_the_numbers_and_the_verdicts(params):
    x = params.sweeps["fig5"].default
    f5 = pd.concat([_point(x, {"dhappo": [.90, .91, .89], "happo": [.80, .81, .79],
                               "lb-rbo": .70, "random-mix": .75, "coord-greedy": .88}),
                    _point(10, {"dhappo": [.90, .91, .89], "happo": [.90, .91, .89],
                                "lb-rbo": .95, "coord-greedy": .9})], ignore_index=True)
    table = claims_table([Claim("a", "p", "o", "confirmed", "r"), Claim("b", "p", "o", "tie", "r"),
                          Claim("c", "p", "o", "tie", "r")])
    text = readme.results_block(params, "default", {"fig5": f5}, table)
    assert text.startswith(readme.SOURCE)
    assert f"Profile `default`: {len(params.experiments.seeds)} training seed" in text
    assert "D-HAPPO 90.0 ± 2.5%, HAPPO 80.0 ± 2.5%, LB-RBO 70.0%" in text
    # paired at the default: +10 pts on every seed over HAPPO; the better yardstick is the mixture
    assert "D-HAPPO - HAPPO +10.0 ± 0.0 pts (ahead)" in text
    assert "D-HAPPO - random mixture +15.0 ± 2.5 pts (ahead)" in text
    # two points: at 10 UAVs D-HAPPO ties HAPPO and is behind LB-RBO (-5 pts)
    assert "D-HAPPO - HAPPO +0.0 pts to +10.0 pts (1 ahead, 1 tied)" in text
    assert "D-HAPPO - the better yardstick -5.0 pts to +15.0 pts (1 ahead, 1 behind)" in text
    assert "1 confirmed, 2 tie, of 3." in text
    assert readme.markdown_table(table) in text
    assert "| a | p | o | confirmed | r |" in text.splitlines()


def test_markdown_table_by_hand():
    df = pd.DataFrame({"claim": ["x|y", "z"], "verdict": ["tie", "confirmed"]})
    assert readme.markdown_table(df) == ("| claim | verdict |\n|---|---|\n| x\\|y | tie |\n"
                                         "| z | confirmed |")


def test_the_qualitative_claims_are_one_line_of_the_block_and_rows_of_claims_md(params):
    paper = claims_table([Claim("a", "p", "o", "confirmed", "r")])
    qualitative = claims_table([Claim("q1", "p", "o", "tie", "r"),
                                Claim("q2", "p", "o", "not confirmed", "r"),
                                Claim("q3", "p", "o", "tie", "r")])
    text = readme.results_block(params, "default", {}, paper, qualitative)
    assert ("- **D-HAPPO's robustness, learning stability and decision diversity** (rows of "
            "figures/claims.md): 2 tie, 1 not confirmed.") in text.splitlines()
    assert "| q1 |" not in text and "| a | p | o | confirmed | r |" in text  # README kept short
    every = pd.concat([paper, qualitative], ignore_index=True)
    md = readme.claims_markdown("made-up", every, pd.DataFrame(), pd.DataFrame(),
                                robustness=pd.DataFrame({"shift": ["load_x1.3"],
                                                         "method": ["dhappo"]}))
    assert "| q2 " in md and "Robustness: the default policy's checkpoints" in md
    assert "Learning stability, per trained policy" not in md       # no table: no section
