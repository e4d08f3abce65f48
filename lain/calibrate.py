"""The scenario's calibration table: heuristics and sanity policies only (never the learners).

`python -m lain.calibrate [--episodes N] [--json] [key=value ...]` evaluates the fixed-destination
policies, random, the random mixture (its p chosen on the validation episodes), the baselines
and the coordinated-greedy reference on the validation episodes (`evaluation.validation_seed`;
the test episodes of Figs. 5-7 play no part), and checks the calibration targets:
  - the best and the worst fixed destination are >= 15 completion points apart;
  - the best fixed destination completes 40-90% with an average latency of 0.5-3 s;
  - no fixed destination comes within 5% of the best heuristic's completion;
  - the best random mixture stays >= 8 completion points below the coordinated greedy
    (head-room for decisions that read the state).
Overrides are dotted params keys (`scenario.k_pull=40`), so candidate scenarios can be tried
without editing params.yaml.
"""
from __future__ import annotations

import argparse
import json
import sys

import pandas as pd

from lain.baselines import RandomMix, best_mix_p
from lain.config import ConfigError, Params, load_params, parse_overrides
from lain.env import BatchedEnv, run
from lain.methods import make_method

FIXED = ("all-local", "all-tbs", "all-abs")
HEURISTICS = ("gm-sp", "mu-so", "lb-rbo", "vcg+lb-rbo")
ROWS = FIXED + ("random", "random-mix") + HEURISTICS + ("coord-greedy",)
METRICS = ("completion_ratio", "avg_latency_s", "energy_efficiency_bit_per_j")


def table(params: Params, episodes: int | None = None) -> pd.DataFrame:
    """One row per policy: mean completion, latency and energy efficiency on the validation
    episodes; random-mix's row names its p."""
    ev = params.evaluation
    n = episodes or ev.episodes
    p_mix, _ = best_mix_p(params, n)
    rows = []
    for name in ROWS:
        if name == "random-mix":
            assigner, off = "vcg", RandomMix(p_mix, ev.validation_seed)
        else:
            assigner, off = make_method(name, params, ev.validation_seed)
        env = BatchedEnv(params.scenario, n_envs=n, seed=ev.validation_seed, assigner=assigner)
        m = run(env, off)
        label = f"random-mix (p = {p_mix:g})" if name == "random-mix" else name
        rows.append({"policy": label, **{k: float(m[k].mean()) for k in METRICS}})
    return pd.DataFrame(rows).set_index("policy")


def targets(t: pd.DataFrame) -> pd.DataFrame:
    """The calibration targets (module docstring) judged on a table(): one row each."""
    c = t.completion_ratio
    fixed = c[list(FIXED)]
    best_fixed = fixed.idxmax()
    heur = c[list(HEURISTICS)].max()
    mix = c[[i for i in c.index if i.startswith("random-mix")]].iloc[0]
    greedy = c["coord-greedy"]
    lat = t.avg_latency_s[best_fixed]
    rows = [
        ("best vs worst fixed destination >= 15 points", fixed.max() - fixed.min(), 0.15),
        ("best fixed destination completes >= 40%", fixed.max(), 0.40),
        ("best fixed destination completes <= 90%", 0.90 - fixed.max(), 0.0),
        ("best fixed destination's latency in 0.5-3 s", min(lat - 0.5, 3.0 - lat), 0.0),
        ("no fixed destination within 5% of the best heuristic", 0.95 * heur - fixed.max(), 0.0),
        ("best random mixture >= 8 points below coord-greedy", greedy - mix, 0.08),
    ]
    return pd.DataFrame([{"target": n, "value": round(v, 4), "needs": need, "holds": v >= need}
                         for n, v, need in rows])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lain.calibrate", description=__doc__.split("\n")[0])
    ap.add_argument("overrides", nargs="*", help="dotted params keys, key=value (YAML values)")
    ap.add_argument("--episodes", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    try:
        over = parse_overrides(a.overrides)
        params = load_params(overrides=over)
    except ConfigError as exc:
        ap.error(str(exc))
    t = table(params, a.episodes)
    g = targets(t)
    if a.json:
        print(json.dumps({"overrides": over, "table": t.reset_index().to_dict("records"),
                          "targets": g.to_dict("records")}, default=float))
    else:
        print(t.to_markdown(floatfmt=".3f"))
        print()
        print(g.to_markdown(index=False))
    return 0 if g.holds.all() else 1


if __name__ == "__main__":
    sys.exit(main())
