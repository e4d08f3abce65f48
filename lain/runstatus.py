"""Which run the committed results are, and whether this code would give them.

Two pieces, both read by `python -m lain.readme`, which writes the README's status paragraph:

- the **run record**, `figures/run.json`: the dispatcher (`python -m lain.dispatch`, what
  `make repro` runs) adds to it every time it finishes a stage: the profile, and per sitting
  (one dispatcher invocation) its commit, machine, start, end, wall time and the seconds of each
  stage it ran. A stage run again in a later sitting, from this commit or another, moves there;
  a sitting none of whose stages is left drops out. So the record is the run that made
  dvc.lock's stages as they stand, over every sitting and commit that made them; another profile
  starts a new record. It is committed with the run's dvc.lock and outputs.
- the **status**: one `dvc status --json` against the committed dvc.lock, read as which stages
  a change of code, notebook, params, profile or tracked output has staled. An output that is
  only absent (a fresh clone's empty cache) stales nothing: `dvc pull` brings it back.
"""
from __future__ import annotations

import json
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

from lain import machine
from lain.atomic import write_text

__all__ = ["RECORD", "record_stage", "read_record", "run_stages", "dvc_status", "stale_stages",
           "changed_paths", "locked_stages", "paragraph"]

RECORD = Path("figures/run.json")
# What dvc status says of a path that is only missing here, not changed.
ABSENT = ("deleted", "not in cache")
# The paths whose change means other code, not only other outputs.
SOURCES = ("lain", "notebooks", "params.yaml", "dvc.yaml", "profile.yaml")


def _git(root: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _profile(root: Path) -> str | None:
    try:
        import yaml
        return yaml.safe_load((root / "profile.yaml").read_text()).get("profile")
    except (OSError, AttributeError, ValueError):
        return None


def _upgraded(rec: dict) -> dict:
    """A record of the earlier form (one commit for the run, the stages' seconds apart from the
    sittings) in this one: its stages given to its last sitting, which ran the last of them."""
    if "stages" not in rec:
        return rec
    sittings = [{k: v for k, v in s.items() if k != "stages"} | {
        "commit": rec.get("commit"), "dirty": rec.get("dirty", False), "stages": {}}
        for s in rec.get("sittings") or []]
    if sittings:
        sittings[-1]["stages"] = dict(rec["stages"])
    return {"profile": rec.get("profile"), "sittings": sittings}


def read_record(root: str | Path = ".") -> dict | None:
    """figures/run.json, or None where there is none (or it does not parse)."""
    try:
        rec = json.loads((Path(root) / RECORD).read_text())
    except (OSError, ValueError):
        return None
    return _upgraded(rec) if isinstance(rec, dict) else None


def record_stage(root: str | Path, started: datetime, wall_s: float, stage: str,
                 seconds: float, jobs: int) -> dict:
    """Add a stage the dispatcher just finished to figures/run.json, in the sitting that began at
    `started` (written after every stage, so a sitting cut off keeps what it finished); the
    stage leaves any earlier sitting, and a sitting left without stages drops out."""
    root = Path(root)
    commit = _git(root, "rev-parse", "HEAD")
    dirty = bool(_git(root, "status", "--porcelain", "--", *SOURCES))
    profile = _profile(root)
    rec = read_record(root)
    if not rec or rec.get("profile") != profile:
        rec = {"profile": profile, "sittings": []}
    began = started.astimezone(timezone.utc).isoformat(timespec="seconds")
    sitting = next((s for s in rec["sittings"]
                    if (s["started"], s.get("commit"), s.get("dirty")) == (began, commit, dirty)),
                   None)
    if sitting is None:
        sitting = {"started": began, "commit": commit, "dirty": dirty, "jobs": jobs,
                   "cpu": machine.cpu_model(), "cores": machine.cores(), "stages": {}}
        rec["sittings"].append(sitting)
    for other in rec["sittings"]:
        other["stages"].pop(stage, None)
    sitting["stages"][stage] = round(seconds, 1)
    sitting.update(ended=datetime.now(timezone.utc).isoformat(timespec="seconds"),
                   wall_s=round(wall_s, 1))
    rec["sittings"] = [s for s in rec["sittings"] if s["stages"]]
    (root / RECORD).parent.mkdir(parents=True, exist_ok=True)
    write_text(root / RECORD, json.dumps(rec, indent=1, sort_keys=True) + "\n")
    return rec


def run_stages(rec: dict) -> dict[str, float]:
    """{stage: seconds} over the record's sittings: each stage's last run."""
    return {stage: sec for s in rec.get("sittings") or [] for stage, sec in s["stages"].items()}


def dvc_status(root: str | Path = ".") -> dict:
    """`dvc status --json` here (one call), parsed; an error names what dvc said."""
    proc = subprocess.run([sys.executable, "-m", "dvc", "status", "--json"], cwd=root,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"dvc status failed: {proc.stderr.strip()[-2000:]}")
    return json.loads(proc.stdout or "{}")


def _produced(status: dict) -> set[str]:
    """The output paths dvc status names: what the pipeline itself writes."""
    return {path for entry in status.values() for item in entry if isinstance(item, dict)
            for path in item.get("changed outs", {})}


def _inside(path: str, produced: set[str]) -> bool:
    """Whether a dep is, holds or lies in a stage's output: its change is that stage's, which
    dvc status reports (a fresh clone's `results/`, holding only its .gitignore, is not a
    change of its own)."""
    return any(o == path or o.startswith(path + "/") or path.startswith(o + "/")
               for o in produced)


def _changes(entry, produced: set[str] = frozenset()) -> tuple[bool, set[str]]:
    """(stale?, the source paths it names) for one stage's list of dvc status entries."""
    stale, paths = False, set()
    for item in entry:
        if isinstance(item, str):                      # "changed command", "always changed", ...
            stale = True
            if "command" in item:
                paths.add("dvc.yaml")
            continue
        for kind, changed in item.items():
            for path, how in changed.items():
                if isinstance(how, dict):              # params: {section: "modified"}
                    stale = True
                    paths.add(f"{path} ({', '.join(sorted(how))})")
                elif how not in ABSENT and not (kind == "changed deps"
                                                and _inside(path, produced)):
                    stale = True
                    if kind == "changed deps" and path.split("/")[0] in SOURCES:
                        paths.add(path)
    return stale, paths


def stale_stages(status: dict) -> list[str]:
    """The stages a change (not an absence) stales, sorted."""
    produced = _produced(status)
    return sorted(s for s, entry in status.items() if _changes(entry, produced)[0])


def changed_paths(status: dict) -> list[str]:
    """The code, notebook, params and pipeline paths whose change stales a stage, sorted."""
    produced = _produced(status)
    return sorted(set().union(*(_changes(e, produced)[1] for e in status.values()))
                  if status else set())


def _duration(seconds: float) -> str:
    m = int(round(seconds / 60))
    return f"{m // 60} h {m % 60} min" if m >= 60 else f"{m} min"


def _commits(sittings: list[dict]) -> str:
    names = list(dict.fromkeys(f"`{(s.get('commit') or 'an unknown commit')[:10]}`"
                               + (" with uncommitted changes" if s.get("dirty") else "")
                               for s in sittings))
    word = "commit" if len(names) == 1 else "commits"
    return f"{word} {names[0] if len(names) == 1 else ', '.join(names[:-1]) + ' and ' + names[-1]}"


def _run_words(rec: dict, locked: list[str] | None = None) -> str:
    """The run in words: its commits, when, where, how many of dvc.lock's stages, dispatcher
    wall time and stage time summed over every sitting that ran a stage dvc.lock still holds
    (every sitting where there is no dvc.lock to read)."""
    keep = set(locked) if locked else None
    sit = [{**s, "stages": {k: v for k, v in s["stages"].items() if keep is None or k in keep}}
           for s in rec.get("sittings") or []]
    sit = [s for s in sit if s["stages"]]
    if not sit:
        return f"the `{rec.get('profile')}` run (its record names none of dvc.lock's stages)"
    stages = run_stages({"sittings": sit})
    # A sitting is one dispatcher invocation; one whose commit changed while it ran (a pull
    # mid-run) is recorded once per commit, each with the invocation's wall time so far.
    walls: dict[str, float] = {}
    for s in sit:
        walls[s["started"]] = max(walls.get(s["started"], 0.0), s["wall_s"])
    wall = sum(walls.values())
    machines = sorted({f"{s['cpu']}, {s['cores']} cores, JOBS={s['jobs']}" for s in sit})
    when = (f"{min(s['started'] for s in sit)[:16].replace('T', ' ')} to "
            f"{max(s['ended'] for s in sit)[:16].replace('T', ' ')} UTC")
    kinds: dict[str, float] = {}
    for stage, sec in stages.items():
        kinds[stage.split("@")[0]] = kinds.get(stage.split("@")[0], 0.0) + sec
    longest = ", ".join(f"{k} {_duration(v)}" for k, v in
                        sorted(kinds.items(), key=lambda kv: -kv[1])[:4])
    unrecorded = len(keep - set(stages)) if keep else 0
    also = (f"; {unrecorded} more of dvc.lock's stages were run without a record"
            if unrecorded else "")
    n = len(stages)
    return (f"the `{rec.get('profile')}` run of {_commits(sit)}, {when}, on "
            f"{'; '.join(machines)}: {n} stage{'s' if n > 1 else ''} in {len(walls)} "
            f"sitting{'s' if len(walls) > 1 else ''}, {_duration(wall)} of dispatcher wall time "
            f"and {_duration(sum(stages.values()))} of stage time (summed by kind, the longest: "
            f"{longest}){also}")


def locked_stages(root: str | Path = ".") -> list[str]:
    """The stages dvc.lock records (none where there is no dvc.lock)."""
    try:
        import yaml
        return sorted(yaml.safe_load((Path(root) / "dvc.lock").read_text()).get("stages") or {})
    except (OSError, AttributeError, ValueError):
        return []


def _shown(paths: list[str], most: int = 3) -> str:
    """The changed paths in words: a directory only where none of its files is named; past
    `most` files of one top folder, a count."""
    if not paths:
        return "tracked outputs"
    files = [p for p in paths if not any(q.startswith(p + "/") for q in paths)]
    by_top: dict[str, list[str]] = {}
    for p in files:
        by_top.setdefault(p.split("/")[0] if "/" in p else p, []).append(p)
    words = []
    for top, ps in by_top.items():
        words += [f"`{p}`" for p in ps[:most]]
        if len(ps) > most:
            words.append(f"{len(ps) - most} more under `{top}/`")
    return ", ".join(words)


def paragraph(status: dict, record: dict | None, locked: list[str],
              block_profile: str | None = None) -> str:
    """The README's status paragraph for this `dvc status`, run record and dvc.lock size."""
    stale, paths = stale_stages(status), changed_paths(status)
    which = (_run_words(record, locked) if record
             else "an earlier commit's run (it left no run record)")
    profile = record.get("profile") if record else None
    block = ""
    if block_profile and block_profile != profile:
        block = (f" The results block below is the `{block_profile}` profile's report, not "
                 "that run's.")
    if not stale:
        return (f"The results below are this code's run: {which}. `dvc status` finds no stage "
                f"changed against dvc.lock.{block}")
    new = len(set(stale) - set(locked))
    news = f", {new} of them not in dvc.lock" if new else ""
    return (f"The results below are not this code's: dvc.lock, the figures and "
            f"figures/claims.md are {which}. Changed since: {_shown(paths)}, which "
            f"stales {len(stale)} stages directly{news} (`dvc status`; `make repro` reruns them "
            f"and what reads their outputs).{block}")
