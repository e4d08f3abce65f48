"""`python -m lain.bench {env,auction,train,bound,learn} [--json]`: printed as a table.

env, auction, train, bound: throughput. learn: env-steps and wall time until the learners'
validation completion reaches LB-RBO's and the coordinated greedy's (lain/tools/learn_bench.py).

Benchmarks measure; tests assert behaviour. Numbers are medians of repeats measured in one run,
so that ratios are meaningful on a noisy machine.
"""
from __future__ import annotations

import argparse
import json
import platform
import statistics
import sys
import time

import numpy as np

from lain.config import ConfigError, load_params, parse_overrides
from lain.machine import describe


def _machine() -> str:
    return describe(f"python {platform.python_version()}")


def _median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def bench_env(repeats: int = 3, slots: int = 100) -> dict:
    """Agent-steps/s of BatchedEnv (random masked actions) at n_envs 1, 64, 512, and of the
    same scenario stepped one episode at a time through the PettingZoo wrapper."""
    from lain.env import BatchedEnv
    from lain.pz import parallel_env

    params = load_params()
    sc = params.scenario
    rows = []
    for n_envs in (1, 64, 512):
        env = BatchedEnv(sc, n_envs=n_envs, seed=0)
        rng = np.random.default_rng(0)
        step = env.reset()
        # Actions are drawn before timing each step: only env.step is measured.
        def episode():
            nonlocal step
            spent = 0.0
            for _ in range(slots):
                a = (rng.random(step.action_mask.shape) * step.action_mask).argmax(-1)
                t = time.perf_counter()
                step = env.step(a)
                spent += time.perf_counter() - t
            return spent
        episode()                                                   # warm-up
        spent = statistics.median(episode() for _ in range(repeats))
        rows.append({"path": "BatchedEnv", "n_envs": n_envs,
                     "agent_steps_per_s": n_envs * sc.n_uavs * slots / spent})
    pz = parallel_env(params, seed=0)
    rng = np.random.default_rng(0)

    def pz_episode():
        obs, _ = pz.reset(seed=0)
        spent = 0.0
        while pz.agents:
            acts = {a: (rng.random((sc.k_pull, sc.n_dest))
                        * obs[a]["action_mask"].reshape(sc.k_pull, sc.n_dest))
                    .argmax(-1) for a in pz.agents}
            t = time.perf_counter()
            obs, *_ = pz.step(acts)
            spent += time.perf_counter() - t
        return spent
    spent = statistics.median(pz_episode() for _ in range(repeats))
    one = sc.n_uavs * sc.slots / spent
    rows.append({"path": "parallel_env (one episode at a time)", "n_envs": 1,
                 "agent_steps_per_s": one})
    best = max(r["agent_steps_per_s"] for r in rows if r["n_envs"] == 512)
    return {"bench": "env", "machine": _machine(), "n_uavs": sc.n_uavs, "k_pull": sc.k_pull,
            "rows": rows, "ratio_512_vs_one_at_a_time": best / one}


def bench_auction(repeats: int = 15) -> dict:
    """Time of one estimation + vcg round (with prices) at (U, M) = (6,4), (50,10), (200,20)."""
    from lain.assigners import estimate, place_values
    from lain.auction import vcg

    rng = np.random.default_rng(0)
    rows = []
    for U, M in ((6, 4), (50, 10), (200, 20)):
        n, A = 60, 3
        fly = rng.uniform(0, 800, (1, U, M))
        bits = rng.uniform(5e5, 1e6, (1, M, n))
        arr = np.zeros((1, M, n))
        dl = rng.integers(1, 5, (1, M, n)).astype(float)
        wt = np.ones((1, M, n))
        rate = rng.uniform(5e7, 2e8, (1, M, A))

        def round_():
            s, e = estimate(fly, 15.0, 60.0, 0.0, bits, arr, dl, wt, rate,
                               np.array([3e9, 3e9, 4e9]), np.full(A, 1e-28), np.zeros((1, A)),
                               2e9, 1e-28, np.zeros((1, U)), 0.5, 300.0)
            v = place_values(s, e, 10.0, 60.0 * fly / 15.0, np.full((1, U, M), 25.0), 3,
                             1e-3, 1.0, 1.0)
            return vcg(v[0], 3)
        round_()
        rows.append({"U": U, "M": M, "ms": 1e3 * _median_time(round_, repeats)})
    return {"bench": "auction", "machine": _machine(), "rows": rows}


def _print(result: dict) -> None:
    print(f"# lain.bench {result['bench']}  ({result['machine']})")
    tables = {k: v for k, v in result.items()
              if isinstance(v, list) and v and isinstance(v[0], dict)}
    for name, rows in tables.items():
        if name != "rows":
            print(f"{name}:")
        keys = list(rows[0])
        print("  ".join(f"{k:>24s}" for k in keys))
        for r in rows:
            print("  ".join(f"{v:>24.5g}" if isinstance(v, float) else f"{str(v):>24s}"
                            for v in r.values()))
    for k, v in result.items():
        if k not in ("bench", "machine", "curves") and k not in tables:
            print(f"{k}: {v:.2f}" if isinstance(v, float) else f"{k}: {v}")


def bench_bound(repeats: int = 3) -> dict:
    """Time to build and solve the bound (both LPs) for one default-scenario episode (seed
    1000, vcg + LB-RBO's offloader), median of `repeats`: pull="fifo" (the default), pull="any",
    and fifo with the bandwidth terms (one run)."""
    from lain.bounds import _episode_lp
    from lain.evaluate import evaluate
    params = load_params()
    env = evaluate("vcg+lb-rbo", params, episodes=1, seed=params.evaluation.seed,
                   ledger=True).attrs["env"]
    led, ins = env.ledger(), env.inside_counts()
    rows = []
    for pull, bw, rep in (("fifo", False, repeats), ("any", False, repeats), ("fifo", True, 1)):
        times, b = [], None
        for _ in range(rep):
            t = time.perf_counter()
            b = _episode_lp(led, ins, env, pull, bw)
            times.append(time.perf_counter() - t)
        rows.append({"pull": pull, "bandwidth": bw, "tasks": len(led), "lp_vars": b.n_vars,
                     "lp_rows": b.n_rows, "lp_nnz": b.nnz, "bound_tasks": b.tasks,
                     "seconds": statistics.median(times)})
    return {"bench": "bound", "machine": _machine(), "rows": rows,
            "achieved_lb_rbo": int((led.status == "succeeded").sum())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lain.bench", description=__doc__)
    ap.add_argument("what", choices=["env", "auction", "train", "bound", "learn"])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--steps", type=int, default=None, help="learn: env-steps per run")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2], help="learn: seeds")
    ap.add_argument("--workers", type=int, default=2, help="learn: runs side by side")
    ap.add_argument("--alone", action="store_true",
                    help="learn: train on the default setting alone (as Fig. 4's runs)")
    ap.add_argument("--policy", default="default",
                    help="learn: the trained policy to run as the pipeline trains it, on its "
                         "setting's validation episodes (default, fig5_8, ...)")
    ap.add_argument("--method", action="append", choices=["happo", "dhappo"],
                    help="train, learn: one learner (repeatable; default both)")
    ap.add_argument("--reference", action="store_true",
                    help="train: also time the reference path (torch actors, numpy decisions) "
                         "alternating with the fast one, and print the speed-up")
    ap.add_argument("--repeats", type=int, default=1,
                    help="train: rows are the median of this many measurements")
    ap.add_argument("--updates", type=int, default=2, help="train: timed updates per row")
    ap.add_argument("overrides", nargs="*", metavar="key=value",
                    help="train, learn: params.yaml overrides, e.g. training.minibatch_size=2048")
    args = ap.parse_intermixed_args(argv)       # key=value may come after the options
    try:
        overrides = parse_overrides(args.overrides)
        if overrides:
            load_params(overrides=overrides)          # a wrong key or value stops here
    except ConfigError as exc:
        ap.error(str(exc))
    if overrides and args.what not in ("train", "learn"):
        ap.error(f"{args.what}: takes no key=value overrides")
    if args.what == "env":
        result = bench_env()
    elif args.what == "auction":
        result = bench_auction()
    elif args.what == "train":
        from lain.tools.train_bench import bench_train as run
        result = run(args.json, methods=tuple(args.method or ("happo", "dhappo")),
                     overrides=overrides, reference=args.reference, repeats=args.repeats,
                     updates=args.updates)
    elif args.what == "learn":
        from lain.tools.learn_bench import bench_learn
        try:
            result = bench_learn(methods=tuple(args.method or ("happo", "dhappo")),
                                 seeds=tuple(args.seeds), steps=args.steps, workers=args.workers,
                                 overrides=overrides, alone=args.alone, policy=args.policy)
        except ConfigError as exc:
            ap.error(str(exc))
    else:
        result = bench_bound()
    if args.json:
        print(json.dumps(result))
    else:
        _print(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
