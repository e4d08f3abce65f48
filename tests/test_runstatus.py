"""The README's status paragraph: which run the committed results are (the run record the
dispatcher writes) and what `dvc status` says changed since; `python -m lain.readme --check`
fails where the committed paragraph is not what they imply."""
import json
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

from lain import readme, runstatus

ROOT = Path(__file__).resolve().parents[1]

# What `dvc status --json` prints, trimmed: a fresh clone's absent outputs, and real changes.
ABSENT_ONLY = {
    "train@happo-default-0": [{"changed deps": {"runs/resolved/policies/default.json": "deleted"}},
                              {"changed outs": {"models/happo/default/0": "not in cache"}}],
    "fig@fig5": [{"changed deps": {"results/fig5": "deleted"}}],
    "evaluate@fig5-default": [{"changed outs": {"results/fig5/default.csv": "not in cache"}}],
    # a fresh clone's results/ holds only its .gitignore: "modified", but by absent outputs
    "report": [{"changed deps": {"results": "modified", "models/happo": "deleted"}}],
}
CHANGED = {
    **ABSENT_ONLY,
    "params": [{"changed deps": {"lain/config.py": "modified",
                                 "params.yaml": {"training": "modified", "scenario": "new"}}},
               {"changed outs": {"runs/resolved": "not in cache"}}],
    "evaluate@fig5-2": [{"changed deps": {"lain": "modified", "lain/marl": "modified",
                                          "models/happo/fig5_2": "deleted"}}],
    "table2": ["changed command"],
    "report": [{"changed deps": {"results": "modified"}},
               {"changed outs": {"figures/claims.md": "modified"}}],
}
RECORD = {"profile": "default", "sittings": [
    {"commit": "0123456789abcdef", "dirty": False, "started": "2026-12-22T07:00:00+00:00",
     "ended": "2026-12-22T08:00:00+00:00", "wall_s": 3600.0, "jobs": 2, "cpu": "AMD EPYC",
     "cores": 2, "stages": {"train@happo-default-0": 3000.0, "train@happo-default-1": 1200.0}},
    {"commit": "0123456789abcdef", "dirty": False, "started": "2026-12-23T07:00:00+00:00",
     "ended": "2026-12-23T07:30:00+00:00", "wall_s": 1500.0, "jobs": 2, "cpu": "AMD EPYC",
     "cores": 2, "stages": {"evaluate@fig5-2": 60.0}}]}
LOCKED = ["evaluate@fig5-2", "train@happo-default-0", "train@happo-default-1"]


def test_an_absent_output_stales_nothing_and_a_change_does():
    assert runstatus.stale_stages(ABSENT_ONLY) == []
    assert runstatus.changed_paths(ABSENT_ONLY) == []
    assert runstatus.stale_stages(CHANGED) == ["evaluate@fig5-2", "params", "report", "table2"]
    assert runstatus.changed_paths(CHANGED) == [
        "dvc.yaml", "lain", "lain/config.py", "lain/marl", "params.yaml (scenario, training)"]


def test_the_paragraph_of_this_codes_run_names_the_run():
    text = runstatus.paragraph(ABSENT_ONLY, RECORD, LOCKED)
    assert text.startswith("The results below are this code's run: the `default` run of "
                           "commit `0123456789`, ")
    assert "2026-12-22 07:00 to 2026-12-23 07:30 UTC" in text
    assert "AMD EPYC, 2 cores, JOBS=2" in text
    assert ("3 stages in 2 sittings, 1 h 25 min of dispatcher wall time "    # 3600 s + 1500 s
            "and 1 h 11 min of stage time (summed by kind, the longest: train 1 h 10 min, "
            "evaluate 1 min)") in text                                      # 4200 s; 60 s
    assert "finds no stage changed" in text and "not this code's" not in text
    assert "without a record" not in text


def test_the_paragraph_counts_every_sitting_and_commit_that_made_dvc_lock():
    # a partial rerun from a later commit adds to the run: its sitting and commit join it
    later = {"commit": "fedcba9876543210", "dirty": False, "started": "2026-12-24T07:00:00+00:00",
             "ended": "2026-12-24T07:10:00+00:00", "wall_s": 600.0, "jobs": 1, "cpu": "AMD EPYC",
             "cores": 2, "stages": {"report": 30.0}}
    rec = {**RECORD, "sittings": RECORD["sittings"] + [later]}
    text = runstatus.paragraph(ABSENT_ONLY, rec, LOCKED + ["report", "table2"])
    assert "the `default` run of commits `0123456789` and `fedcba9876`, " in text
    assert "2026-12-22 07:00 to 2026-12-24 07:10 UTC" in text
    assert "AMD EPYC, 2 cores, JOBS=1; AMD EPYC, 2 cores, JOBS=2" in text
    assert "4 stages in 3 sittings, 1 h 35 min of dispatcher wall time" in text
    assert "; 1 more of dvc.lock's stages were run without a record" in text   # table2
    # a pull while a sitting ran splits it by commit: one sitting, its wall time counted once
    pulled = {**RECORD["sittings"][1], "commit": "fedcba9876543210", "wall_s": 1700.0,
              "ended": "2026-12-23T07:40:00+00:00", "stages": {"table2": 50.0}}
    split = {**RECORD, "sittings": RECORD["sittings"] + [pulled]}
    text = runstatus.paragraph(ABSENT_ONLY, split, LOCKED + ["table2"])
    assert "the `default` run of commits `0123456789` and `fedcba9876`, " in text
    assert "4 stages in 2 sittings, 1 h 28 min of dispatcher wall time" in text  # 3600 + 1700 s
    # a sitting whose stages dvc.lock no longer holds does not count
    text = runstatus.paragraph(ABSENT_ONLY, rec, ["report"])
    assert "of commit `fedcba9876`, 2026-12-24 07:00" in text and "1 stage in 1 sitting," in text


def test_the_paragraph_of_a_stale_run_says_what_changed_and_how_much_it_stales():
    text = runstatus.paragraph(CHANGED, None, ["params", "report", "table2"], "smoke")
    assert text.startswith("The results below are not this code's: dvc.lock, the figures and "
                           "figures/claims.md are an earlier commit's run (it left no run record)")
    # a folder is named only where none of its files is
    assert ("Changed since: `dvc.yaml`, `lain/config.py`, `lain/marl`, "
            "`params.yaml (scenario, training)`, which stales 4 stages directly, 1 of them not "
            "in dvc.lock") in text
    assert "the `smoke` profile's report" in text


def test_many_changed_files_are_counted_past_a_few():
    paths = [f"lain/m{i}.py" for i in range(9)] + ["notebooks/a.ipynb"]
    assert runstatus._shown(paths, most=6) == ", ".join(
        [f"`lain/m{i}.py`" for i in range(6)] + ["3 more under `lain/`", "`notebooks/a.ipynb`"])


def _git(cwd: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=cwd,
                   check=True, capture_output=True)


def test_the_record_adds_stages_to_a_sitting_and_keeps_the_run_over_commits(tmp_path):
    (tmp_path / "profile.yaml").write_text("profile: default\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", "profile.yaml")
    _git(tmp_path, "commit", "-qm", "one")
    began = datetime(2026, 12, 22, 7, 0, tzinfo=timezone.utc)
    runstatus.record_stage(tmp_path, began, 100.0, "a", 90.0, 2)
    rec = runstatus.record_stage(tmp_path, began, 250.0, "b", 140.0, 2)
    assert runstatus.run_stages(rec) == {"a": 90.0, "b": 140.0} and rec["profile"] == "default"
    assert [(s["started"], s["stages"], s["wall_s"]) for s in rec["sittings"]] == [
        ("2026-12-22T07:00:00+00:00", {"a": 90.0, "b": 140.0}, 250.0)]
    later = datetime(2026, 12, 23, 7, 0, tzinfo=timezone.utc)       # resumed: a second sitting
    rec = runstatus.record_stage(tmp_path, later, 10.0, "c", 9.0, 2)
    assert len(rec["sittings"]) == 2 and sorted(runstatus.run_stages(rec)) == ["a", "b", "c"]
    assert runstatus.read_record(tmp_path) == rec
    (tmp_path / "profile.yaml").write_text("profile: default\n# changed\n")
    _git(tmp_path, "commit", "-qam", "two")             # another commit: the run goes on
    third = datetime(2026, 12, 24, 7, 0, tzinfo=timezone.utc)
    rec = runstatus.record_stage(tmp_path, third, 20.0, "a", 19.0, 2)
    assert runstatus.run_stages(rec) == {"a": 19.0, "b": 140.0, "c": 9.0}   # a reran, moved
    assert [sorted(s["stages"]) for s in rec["sittings"]] == [["b"], ["c"], ["a"]]
    assert len({s["commit"] for s in rec["sittings"]}) == 2
    # a sitting whose stages all ran again later drops out
    for stage in ("b", "c"):
        rec = runstatus.record_stage(tmp_path, third, 30.0, stage, 1.0, 2)
    assert [s["started"][:10] for s in rec["sittings"]] == ["2026-12-24"]
    (tmp_path / "profile.yaml").write_text("profile: smoke\n")      # another profile: anew
    rec = runstatus.record_stage(tmp_path, third, 40.0, "d", 2.0, 2)
    assert rec["profile"] == "smoke" and runstatus.run_stages(rec) == {"d": 2.0}


def test_a_record_of_the_earlier_form_reads_as_one_commits_sittings(tmp_path):
    old = {"commit": "0123456789abcdef", "dirty": False, "profile": "default",
           "stages": {"a": 1.0, "b": 2.0},
           "sittings": [{"started": "2026-12-22T07:00:00+00:00", "stages": 2, "wall_s": 3.0,
                         "ended": "2026-12-22T07:01:00+00:00", "jobs": 2, "cpu": "X",
                         "cores": 2}]}
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "run.json").write_text(json.dumps(old))
    rec = runstatus.read_record(tmp_path)
    assert runstatus.run_stages(rec) == {"a": 1.0, "b": 2.0}
    assert rec["sittings"][0]["commit"] == "0123456789abcdef" and "stages" not in {
        k for k in rec if k != "sittings"}


def test_the_command_writes_the_status_and_check_fails_on_a_stale_one(tmp_path, monkeypatch,
                                                                      capsys):
    monkeypatch.setattr(runstatus, "dvc_status", lambda root: CHANGED)
    monkeypatch.setattr(runstatus, "read_record", lambda root: None)
    monkeypatch.setattr(runstatus, "locked_stages", lambda root: ["params"])
    md, block = tmp_path / "README.md", tmp_path / "results.md"
    block.write_text("Profile `default`: numbers\n")
    md.write_text("# T\n\n<!-- status -->typed by hand<!-- /status -->\n\n<!-- results:begin -->\n"
                  "Profile `default`: numbers\n<!-- results:end -->\n")
    args = ["--readme", str(md), "--block", str(block), "--root", str(tmp_path)]
    assert readme.main(args + ["--check"]) == 1
    assert "status paragraph is not what" in capsys.readouterr().err
    assert "typed by hand" in md.read_text()                        # --check changes nothing
    assert readme.main(args) == 0
    assert "which stales 4 stages directly" in md.read_text().replace("\n", " ")
    assert readme.main(args + ["--check"]) == 0


def test_the_readme_status_is_what_dvc_status_says_here():
    """The committed README against this checkout's `dvc status`: a change to code, a notebook,
    params or the pipeline without `python -m lain.readme` fails here."""
    run = subprocess.run([sys.executable, "-m", "lain.readme", "--check"], cwd=ROOT,
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
