"""Training throughput: `python -m lain.tools.train_bench [--json]` (and `python -m lain.bench train`).

One env-step = one slot of one episode, all agents; a decision = one task's destination (an
active task slot). For each method, one warm-up update, then timed updates at the pipeline's
settings (params.yaml: observation, n_envs, minibatch_size, ppo_epochs, ...) with 6
UAVs, hidden 128, latent 32, K = 5. Reported: env-steps/s and decisions/s of the whole loop
(wall clock), the time per update split into rollout (the simulator's step; the sub-step loop:
observations, actors, draws and admissions) and update, and env-steps per second of this
process's CPU time, which other work on a shared machine disturbs less. `rows` are the fast
path (lain.marl.speed.compiled_acting, what training runs); with `reference=True` the same updates are also
timed on the reference path (the torch actors and lain.decisions' numpy SlotDecisions, what
the fast path is tested against), alternating with the fast ones, in `reference_rows`, and
`speedup` gives fast / reference per method. The speed that counts is time to quality
(`python -m lain.bench learn`); this says where an update's time goes.
"""
from __future__ import annotations

import argparse
import json as jsonlib
import statistics
import time
from pathlib import Path

import torch

from lain.config import load_params, with_overrides
from lain.machine import describe
from lain.marl.train import METHODS, Runner

__all__ = ["bench_train"]

BENCH_SIZES = {"scenario.n_uavs": 6, "training.hidden": 128, "training.latent_dim": 32,
               "training.diffusion_steps": 5}


def _default_params_path() -> Path:
    here = Path.cwd() / "params.yaml"
    return here if here.exists() else Path(__file__).resolve().parents[2] / "params.yaml"


def bench_one(method: str, params, updates: int = 2, seed: int = 0, fast: bool = True) -> dict:
    runner = Runner(method, params, seed)
    runner.algo.fast_acting = fast
    runner.run_update()                                   # warm-up (allocations, first calls)
    runner.timing.clear()
    t0 = time.perf_counter()
    for _ in range(updates):
        runner.run_update()
    wall = time.perf_counter() - t0
    steps = updates * runner.steps_per_update
    t = runner.timing
    return {"method": method, "path": "fast" if fast else "reference",
            "env_steps_per_s": steps / wall, "decisions_per_s": t["decisions"] / wall,
            "rollout_s_per_update": t["rollout_s"] / updates,
            "env_s_per_update": t["env_s"] / updates,
            "decide_s_per_update": t["decide_s"] / updates,
            "update_s_per_update": t["update_s"] / updates,
            "env_steps_per_cpu_s": steps / (t["rollout_cpu_s"] + t["update_cpu_s"]),
            "env_steps_per_update": runner.steps_per_update}


def bench_train(json: bool = False, methods: tuple[str, ...] = METHODS, updates: int = 2,
                params_path: str | Path | None = None, overrides: dict | None = None,
                reference: bool = False, repeats: int = 1) -> dict:
    """Measure; print nothing (`json` is accepted for lain.bench's call, which prints the
    result as a table or as JSON). Returns {"bench", "machine", "settings", "rows"} (and with
    `reference`, "reference_rows" and "speedup"). `repeats` > 1: each row is the median of
    that many measurements (fast and reference alternating)."""
    params = load_params(params_path or _default_params_path())
    params = with_overrides(params, {**BENCH_SIZES, **(overrides or {})})
    cfg = params.training
    torch.set_num_threads(cfg.torch_threads)
    settings = (f"per-task decisions, observation {cfg.observation}, "
                f"{params.scenario.n_uavs} UAVs, k_pull {params.scenario.k_pull}, n_envs "
                f"{cfg.n_envs} x {params.scenario.slots} slots per update, minibatch "
                f"{cfg.minibatch_size}, {cfg.ppo_epochs} epochs, hidden {cfg.hidden}, latent "
                f"{cfg.latent_dim}, K {cfg.diffusion_steps}, {cfg.torch_threads} torch thread(s), "
                f"device {cfg.device}, {updates} timed update(s), median of {repeats}")
    machine = describe(f"torch {torch.__version__}")
    paths = (True, False) if reference else (True,)
    runs = {(m, f): [] for m in methods for f in paths}
    for _ in range(repeats):
        for m in methods:
            for f in paths:
                runs[m, f].append(bench_one(m, params, updates, fast=f))
    med = {k: _median_row(v) for k, v in runs.items()}
    out = {"bench": "train", "machine": machine, "settings": settings,
           "rows": [med[m, True] for m in methods]}
    if reference:
        out["reference_rows"] = [med[m, False] for m in methods]
        out["speedup"] = [{"method": m, **{k: med[m, True][k] / med[m, False][k]
                                           for k in ("env_steps_per_s", "decisions_per_s")},
                           "rollout_per_env_step": med[m, False]["rollout_s_per_update"]
                           / med[m, True]["rollout_s_per_update"]} for m in methods]
    return out


def _median_row(rows: list[dict]) -> dict:
    return {k: (statistics.median(r[k] for r in rows) if isinstance(v, float) else v)
            for k, v in rows[0].items()}


def table(result: dict) -> str:
    lines = [f"# train throughput ({result['machine']})", result["settings"],
             f"{'method':8s} {'path':10s} {'env-steps/s':>12s} {'decisions/s':>12s} "
             f"{'rollout s':>10s} {'(env)':>7s} {'(decide)':>9s} {'update s':>9s} "
             f"{'per cpu-s':>10s}   (seconds per update)"]
    for r in result["rows"] + result.get("reference_rows", []):
        lines.append(f"{r['method']:8s} {r['path']:10s} {r['env_steps_per_s']:12.0f} "
                     f"{r['decisions_per_s']:12.0f} {r['rollout_s_per_update']:10.3f} "
                     f"{r['env_s_per_update']:7.3f} {r['decide_s_per_update']:9.3f} "
                     f"{r['update_s_per_update']:9.3f} {r['env_steps_per_cpu_s']:10.0f}")
    for r in result.get("speedup", []):
        lines.append(f"{r['method']}: fast / reference: rollout per env-step "
                     f"{r['rollout_per_env_step']:.1f}x, whole loop {r['decisions_per_s']:.1f}x "
                     "decisions/s")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(prog="python -m lain.tools.train_bench", description=__doc__)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--updates", type=int, default=2, help="timed updates per method")
    ap.add_argument("--method", choices=METHODS, action="append", help="default: both")
    ap.add_argument("--reference", action="store_true",
                    help="also time the reference path, alternating with the fast one")
    ap.add_argument("--repeats", type=int, default=1, help="median of this many runs")
    args = ap.parse_args(argv)
    result = bench_train(json=args.json, methods=tuple(args.method or METHODS),
                         updates=args.updates, reference=args.reference, repeats=args.repeats)
    print(jsonlib.dumps(result) if args.json else table(result))


if __name__ == "__main__":
    main()
