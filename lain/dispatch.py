"""Run the stale stages of dvc.yaml in parallel with Dask: `python -m lain.dispatch`.

DVC reproduces one stage at a time. Its documented way to go wider is several `dvc repro` in one
workspace: the repository lock is held while a process starts, checks and records a stage, and
released while the stage's command runs. This module keeps DVC as the only thing that runs and
records stages and hands the ordering to Dask (an existing distributed engine, local or on a
cluster):

1. read the stage graph (DVC's Python API: `Repo.index.graph`, stage addressings as
   `dvc repro` takes them, frozen stages left out as `dvc repro` does) and the stale stages
   (`Repo.status()`, what `dvc status --json` prints). `dvc status` lists only the stages whose
   own deps, outs, params or command changed, not the stages downstream of them (their deps
   change only once the upstream stage has rerun), so everything downstream of a stale stage is
   added. With targets, only the targets and their upstream stages are considered, as
   `dvc repro TARGETS` does;
2. submit each stage as one Dask task running `dvc --wait-for-lock repro --single-item STAGE` in
   the workspace, given the futures of its upstream stages among those submitted, so that Dask
   starts it only after they succeeded. `--single-item` reproduces that stage alone, without
   checking its upstream (Dask did that), and skips it ("didn't change") when its deps turn
   out unchanged;
3. a failed stage makes Dask skip its descendants; the others finish; the command then exits
   non-zero naming the failed stages with the tail of their output;
4. at the end `dvc status` must report nothing left to do (a read-only check, rather than a
   final `dvc repro`, which would silently do the leftover work sequentially and hide a
   dispatch bug).

Clusters: a LocalCluster of `--jobs` single-threaded workers, threads of this process
(default); a running scheduler (`--scheduler ADDRESS`: workers on other nodes must see the
workspace at the same path, a shared filesystem); or SLURM (`--slurm`, dask-jobqueue, one core
per job). With `--jobs 1` and neither, it runs a plain `dvc repro` (the same result, no Dask).
"""
from __future__ import annotations

import argparse
import contextlib
import fnmatch
import json
import os
import random
import subprocess
import sys
import time
import uuid
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from lain import runstatus

# DVC's messages when another `dvc` process holds the repository lock (dvc/lock.py), or holds a
# read/write lock on a path this stage reads or writes (dvc/rwlock.py); both exit with 255.
# `--wait-for-lock` makes the first wait instead of failing after DVC's own 3 s of retries; the
# second has no waiting option and happens only if two stages that touch the same path run at
# once, which the dependency order rules out for stages of one graph (another `dvc` run by hand
# in the same workspace can still cause either): retried, bounded, with a note.
LOCK_MESSAGES = ("Unable to acquire lock", "is busy, it is being blocked by")
LOCK_RETRIES = 8
TAIL_CHARS = 3000


class StageFailed(Exception):
    """A stage's `dvc repro` failed; its descendants are not run (Dask skips them)."""

    def __init__(self, stage: str, returncode: int, tail: str):
        super().__init__(stage, returncode, tail)
        self.stage, self.returncode, self.tail = stage, returncode, tail

    def __str__(self) -> str:
        return f"stage {self.stage!r} failed (exit {self.returncode})"


@dataclass
class Plan:
    """The stages to run and, for each, its upstream stages among them (what Dask waits for)."""
    order: list[str]                                       # a topological order, upstream first
    upstream: dict[str, list[str]] = field(default_factory=dict)
    stale: set[str] = field(default_factory=set)           # what `dvc status` listed


# --- the graph ------------------------------------------------------------------------------

def read_graph(root: str | Path, targets: list[str] | None = None
               ) -> tuple[dict[str, list[str]], set[str]]:
    """{stage: its direct upstream stages} of the active graph (within targets and their
    upstream, if given) and the stale stages among them (`dvc status`)."""
    import networkx as nx
    from dvc.repo import Repo

    # Stage addressings (`dvc.yaml:name` shortened to `name` at the root) are relative to the
    # working directory: read them from the root, where the stages are then run.
    with contextlib.chdir(root), Repo(str(root)) as repo:
        # DVC's edges point from a stage to the stages it depends on. A frozen stage is not
        # reproduced and does not pass changes on (as `dvc repro`): cut from its upstream, and
        # left out of the result.
        graph = repo.index.graph.copy()
        graph.remove_edges_from([e for s in list(graph) if s.frozen for e in graph.out_edges(s)])
        if targets:
            chosen = set()
            for target in targets:
                for stage in repo.stage.collect(target):
                    chosen |= {stage, *nx.descendants(graph, stage)}
            graph = graph.subgraph(chosen)
        names = {stage: stage.addressing for stage in graph.nodes}
        deps = {names[s]: sorted(names[u] for u in graph.successors(s)) for s in graph.nodes
                if not s.frozen}
        status = repo.status(targets=sorted(deps) if targets else None)
    return deps, set(status) & set(deps)


def plan(deps: dict[str, list[str]], stale: set[str]) -> Plan:
    """The stale stages and everything downstream of them, upstream first."""
    import networkx as nx

    g = nx.DiGraph()                                       # edges upstream -> downstream
    g.add_nodes_from(deps)
    g.add_edges_from((u, s) for s, ups in deps.items() for u in ups if u in deps)
    run = set(stale)
    for s in stale:
        run |= nx.descendants(g, s)
    sub = g.subgraph(run)
    order = list(nx.lexicographical_topological_sort(sub))
    return Plan(order=order, upstream={s: sorted(sub.predecessors(s)) for s in order},
                stale=set(stale))


def prune_lock(root: str | Path) -> list[str]:
    """Remove from dvc.lock the records of stages that dvc.yaml no longer defines; return their
    names. DVC keeps such records (a matrix entry dropped from a profile, a renamed stage)
    forever, and every `dvc` call parses the whole lock file (the round trip in pure-Python
    YAML, under the repository lock) two or three times, so they slow every stage's start.
    Only the named records are removed, with DVC's own round-trip writer, under the repository
    lock; a stage that comes back later is restored from DVC's run cache or rerun."""
    from dvc.repo import Repo
    from dvc.utils.serialize import modify_yaml

    root = Path(root)
    lock = root / "dvc.lock"
    if not lock.exists():
        return []
    with contextlib.chdir(root), Repo(str(root)) as repo, repo.lock:
        defined = {s.name for s in repo.index.stages
                   if Path(s.path).resolve() == (root / "dvc.yaml").resolve()}
        with modify_yaml(str(lock)) as data:
            gone = [name for name in data.get("stages", {}) if name not in defined]
            for name in gone:
                del data["stages"][name]
    return gone


# --- one stage, on a worker -----------------------------------------------------------------

def _env() -> dict[str, str]:
    # Stages call papermill and python from the worker's own environment (as the Makefile's
    # PATH does for `dvc repro`): its interpreter's folder first.
    bin_dir = os.path.dirname(sys.executable)
    return {**os.environ, "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}


def dvc(root: str, *args: str, timeout: float | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dvc", *args], cwd=root, env=_env(),
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                          timeout=timeout)


def run_stage(root: str, stage: str, *upstream) -> dict:
    """`dvc repro --single-item STAGE` in the workspace; raises StageFailed on failure. The
    upstream results are not used: passing their futures is what orders the tasks."""
    start = time.perf_counter()
    for attempt in range(LOCK_RETRIES + 1):
        proc = dvc(root, "--wait-for-lock", "repro", "--single-item", stage)
        if proc.returncode == 0 or attempt == LOCK_RETRIES or not any(
                m in proc.stdout for m in LOCK_MESSAGES):
            break
        delay = random.uniform(0.5, 2.0) * (attempt + 1)
        print(f"note: {stage}: DVC lock busy, retry {attempt + 1}/{LOCK_RETRIES} in "
              f"{delay:.1f} s", file=sys.stderr, flush=True)
        time.sleep(delay)
    if proc.returncode != 0:
        raise StageFailed(stage, proc.returncode, proc.stdout[-TAIL_CHARS:])
    return {"stage": stage, "seconds": time.perf_counter() - start, "attempts": attempt + 1,
            "skipped": "didn't change, skipping" in proc.stdout}


# --- clusters -------------------------------------------------------------------------------

def local_cluster(jobs: int):
    from distributed import LocalCluster

    # One single-threaded worker per job, as threads of this process: a stage is a subprocess
    # that the worker only waits on, so worker processes would only add their start (~1 s of a
    # core each). No memory limit (the stage's memory is not the worker's to manage).
    return LocalCluster(n_workers=jobs, threads_per_worker=1, processes=False, memory_limit=0,
                        dashboard_address=None)


def slurm_cluster(jobs: int, args: argparse.Namespace):
    """dask-jobqueue's SLURMCluster: one worker of one core per SLURM job, up to `jobs` jobs.
    Options win over LAIN_SLURM_* environment variables; unset ones fall back to dask-jobqueue's
    own configuration (jobqueue.slurm.* in ~/.config/dask/jobqueue.yaml or
    DASK_JOBQUEUE__SLURM__* variables)."""
    import dask
    from dask_jobqueue import SLURMCluster

    kwargs = {"cores": 1, "processes": 1}
    for name in ("queue", "account", "walltime", "memory"):
        value = getattr(args, f"slurm_{name}") or os.environ.get(f"LAIN_SLURM_{name.upper()}")
        if value:
            kwargs[name] = value
    if "memory" not in kwargs and not dask.config.get("jobqueue.slurm.memory", None):
        kwargs["memory"] = "4GiB"
    cluster = SLURMCluster(**kwargs)
    cluster.adapt(minimum_jobs=0, maximum_jobs=jobs)      # the graph narrows towards the figures
    return cluster


# --- dispatch -------------------------------------------------------------------------------

def dispatch(client, root: str, p: Plan, first: list[str] = (), on_done=None
             ) -> tuple[list[dict], dict[str, StageFailed], list[str]]:
    """Submit every stage of the plan; return (finished, failed, skipped-after-a-failure).
    `on_done(result)` is called as each stage finishes (the run record).
    Among stages ready at once Dask starts the earlier submitted; stages matching a `first`
    pattern (fnmatch) get a higher priority: the long ones, so they do not make the last wave."""
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = {}
    for stage in p.order:
        priority = int(any(fnmatch.fnmatchcase(stage, pat) for pat in first))
        futures[stage] = client.submit(run_stage, root, stage,
                                       *(futures[u] for u in p.upstream[stage]),
                                       key=f"dvc-repro-{stage}-{token}", pure=False, retries=0,
                                       priority=priority)
    by_key = {f.key: s for s, f in futures.items()}
    done, failed, skipped, n = [], {}, [], len(futures)
    for future in as_completed(futures.values()):
        stage = by_key[future.key]
        if future.status == "finished":
            r = future.result()
            done.append(r)
            if on_done is not None:
                on_done(r)
            note = " (up to date)" if r["skipped"] else ""
            retry = f" ({r['attempts']} attempts)" if r["attempts"] > 1 else ""
            print(f"[{len(done) + len(failed) + len(skipped)}/{n}] {stage}  "
                  f"{r['seconds']:.1f} s{note}{retry}", flush=True)
            continue
        exc = future.exception()
        if isinstance(exc, StageFailed) and exc.stage == stage:
            failed[stage] = exc
            print(f"[{len(done) + len(failed) + len(skipped)}/{n}] {stage}  FAILED "
                  f"(exit {exc.returncode})", flush=True)
        elif isinstance(exc, StageFailed):
            skipped.append(stage)                         # an upstream stage failed
        else:                                             # the worker itself failed
            failed[stage] = StageFailed(stage, -1, repr(exc))
            print(f"[{len(done) + len(failed) + len(skipped)}/{n}] {stage}  FAILED ({exc!r})",
                  flush=True)
    return done, failed, skipped


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lain.dispatch", description=__doc__.split("\n")[0])
    ap.add_argument("targets", nargs="*", help="stages (and their upstream) to bring up to date; "
                    "default: every stage, as `dvc repro`")
    ap.add_argument("--jobs", "-j", type=int, default=os.cpu_count() or 1,
                    help="workers (default: the cores here); with --slurm, SLURM jobs at most")
    ap.add_argument("--scheduler", metavar="ADDRESS",
                    help="connect to a running Dask scheduler (tcp://host:8786); its workers "
                    "must see this workspace at the same path")
    ap.add_argument("--slurm", action="store_true", help="workers as SLURM jobs (dask-jobqueue)")
    for name, what in (("queue", "SLURM partition"), ("account", "SLURM account"),
                       ("walltime", "walltime per SLURM job, HH:MM:SS"),
                       ("memory", "memory per SLURM job, e.g. 8GiB")):
        ap.add_argument(f"--slurm-{name}", metavar=name.upper(),
                        help=f"{what} (or LAIN_SLURM_{name.upper()})")
    ap.add_argument("--first", action="append", default=[], metavar="PATTERN",
                    help="start stages matching this (fnmatch, e.g. 'train_fig4@*') before "
                    "others that are ready; repeatable")
    ap.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    ap.add_argument("--prune-lock", action="store_true",
                    help="first remove dvc.lock's records of stages that dvc.yaml no longer "
                    "defines (they slow every stage's start)")
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error("--jobs must be >= 1")

    from dvc.repo import Repo
    root = str(Path(Repo.find_root(os.getcwd())).resolve())
    started, began = time.perf_counter(), datetime.now(timezone.utc)
    if args.prune_lock and not args.dry_run:
        gone = prune_lock(root)
        print(f"dvc.lock: {len(gone)} records of stages dvc.yaml no longer defines removed",
              flush=True)

    if args.jobs == 1 and not args.scheduler and not args.slurm and not args.dry_run:
        proc = subprocess.run([sys.executable, "-m", "dvc", "repro", *args.targets], cwd=root,
                              env=_env())
        return proc.returncode

    deps, stale = read_graph(root, args.targets or None)
    p = plan(deps, stale)
    print(f"{len(p.order)} of {len(deps)} stages to run ({len(stale)} stale in `dvc status`, "
          f"{len(p.order) - len(stale)} downstream of them)", flush=True)
    if args.dry_run:
        for stage in p.order:
            after = ", ".join(p.upstream[stage])
            print(f"  {stage}{'  after ' + after if after else ''}")
        return 0
    if not p.order:
        return 0

    from distributed import Client
    if args.scheduler:
        cluster, client = None, Client(args.scheduler)
    else:
        cluster = slurm_cluster(args.jobs, args) if args.slurm else local_cluster(args.jobs)
        client = Client(cluster)
    try:
        # Each finished stage goes into figures/run.json (lain.runstatus): which commit, profile
        # and machine the committed results are, and what they cost.
        def record(r: dict) -> None:
            if not r["skipped"]:
                runstatus.record_stage(root, began, time.perf_counter() - started, r["stage"],
                                       r["seconds"], args.jobs)
        done, failed, skipped = dispatch(client, root, p, args.first, on_done=record)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()

    print(f"{len(done)} stages done, {len(failed)} failed, {len(skipped)} not run, in "
          f"{time.perf_counter() - started:.1f} s", flush=True)
    if failed:
        for stage, exc in failed.items():
            print(f"\n--- {stage} failed (exit {exc.returncode}); its output ends:\n{exc.tail}",
                  file=sys.stderr)
        if skipped:
            print(f"\nnot run (downstream of a failure): {', '.join(sorted(skipped))}",
                  file=sys.stderr)
        print(f"\nfailed stages: {', '.join(failed)}", file=sys.stderr)
        return 1

    # Confirm: `dvc status` (read-only) must list nothing for what was asked.
    status = subprocess.run(
        [sys.executable, "-m", "dvc", "status", "--json",
         *(["--with-deps", *args.targets] if args.targets else [])],
        cwd=root, env=_env(), capture_output=True, text=True)
    left = json.loads(status.stdout or "{}") if status.returncode == 0 else None
    if left:
        print(f"dvc status after dispatch still lists: {', '.join(left)}", file=sys.stderr)
        return 1
    if left is None:
        print(f"dvc status failed:\n{status.stderr[-TAIL_CHARS:]}", file=sys.stderr)
        return 1
    print("dvc status: up to date", flush=True)
    return 0


if __name__ == "__main__":
    # Run through the importable module, not __main__, so that the functions and StageFailed
    # that Dask pickles to the workers are found there by name.
    from lain.dispatch import main as _main
    sys.exit(_main())
