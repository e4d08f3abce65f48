"""The scenario's calibration table: heuristics and sanity policies only (never the learners).

`python -m lain.calibrate [--episodes N] [--json] [--coverage] [key=value ...]` evaluates the
fixed-destination policies, random, the random mixture (its p chosen on the validation
episodes), the baselines, the coordinated-greedy reference and the LP upper bound (of the
greedy's episodes) on the validation episodes (`evaluation.validation_seed`; the test episodes
of Figs. 5-7 play no part), and checks the calibration targets:
  - the best and the worst fixed destination are >= 15 completion points apart;
  - the best fixed destination completes <= 90% with an average latency of 0.5-3 s;
  - no fixed destination comes within 5% of the best heuristic's completion;
  - the best rule-based baseline completes 60-90%, and every baseline's latency is 0.5-3 s;
  - head-room for decisions that read the state: the coordinated greedy >= 7 and the upper
    bound >= 10 completion points above the best random mixture.
`--coverage` prints instead the large timescale's table: per number of UAVs (Fig. 5's values)
and assigner, the share of (slot, area) pairs with no UAV inside from slot `COVERAGE_FROM` on,
and completion with LB-RBO's and with MU-SO's offloader, beside MU-SO itself.
Overrides are dotted params keys (`scenario.k_pull=40`), so candidate scenarios can be tried
without editing params.yaml.
`compare_greedy` (in Python): the coordinated greedy and other methods, each beside the LP
bound of its own episodes (the table of docs/calibration.md).
"""
from __future__ import annotations

import argparse
import json
import sys

import pandas as pd

from lain.baselines import RandomMix, best_mix_p, naive_earliest_finish
from lain.bounds import episode_bounds
from lain.config import ConfigError, Params, load_params, parse_overrides, with_overrides
from lain.env import BatchedEnv, run
from lain.methods import make_method

FIXED = ("all-local", "all-tbs", "all-abs")
HEURISTICS = ("gm-sp", "mu-so", "lb-rbo", "vcg+lb-rbo")
ROWS = FIXED + ("random", "random-mix") + HEURISTICS + ("coord-greedy",)
BOUND = "upper bound (LP, coord-greedy's episodes)"
METRICS = ("completion_ratio", "avg_latency_s", "energy_efficiency_bit_per_j")
COVERAGE_FROM = 50        # slot from which every UAV has had time to reach any area
COVERAGE_ASSIGNERS = ("vcg", "paper-greedy", "lb-rbo", "mu-so")


def table(params: Params, episodes: int | None = None) -> pd.DataFrame:
    """One row per policy: mean completion, latency and energy efficiency on the validation
    episodes; random-mix's row names its p; the last row is the LP upper bound of the
    coordinated greedy's episodes (completion only)."""
    ev = params.evaluation
    n = episodes or ev.episodes
    p_mix, _ = best_mix_p(params, n)
    rows = []
    for name in ROWS:
        if name == "random-mix":
            assigner, off = "vcg", RandomMix(p_mix, ev.validation_seed)
        else:
            assigner, off = make_method(name, params, ev.validation_seed)
        env = BatchedEnv(params.scenario, n_envs=n, seed=ev.validation_seed, assigner=assigner,
                         ledger=name == "coord-greedy")
        m = run(env, off)
        label = f"random-mix (p = {p_mix:g})" if name == "random-mix" else name
        rows.append({"policy": label, **{k: float(m[k].mean()) for k in METRICS}})
        if name == "coord-greedy":
            bound = float(episode_bounds(env).bound_completion_ratio.mean())
    rows.append({"policy": BOUND, "completion_ratio": bound})
    return pd.DataFrame(rows).set_index("policy")


def empty_share(env: BatchedEnv, from_slot: int = COVERAGE_FROM) -> float:
    """Share of (episode, slot, area) triples from `from_slot` on with no UAV inside the area,
    over the finished episodes of `env` (made with ledger=True)."""
    ins = env.inside_counts()
    late = ins[ins.slot >= from_slot]
    return float((late.n_inside == 0).mean())


def coverage(params: Params, episodes: int | None = None, values=None) -> pd.DataFrame:
    """The large timescale on the validation episodes: per number of UAVs (Fig. 5's values, or
    `values`) and assigner, the empty (slot, area) share from COVERAGE_FROM on and the
    completion with LB-RBO's and with MU-SO's offloader; MU-SO's own pair is the `mu-so` row's
    `mu-so offloader` column."""
    ev = params.evaluation
    n = episodes or ev.episodes
    rows = []
    for n_uavs in values or params.sweeps["fig5"].values:
        p = with_overrides(params, {"scenario.n_uavs": int(n_uavs)})
        offloaders = {"lb-rbo offloader": make_method("vcg+lb-rbo", p)[1],
                      "mu-so offloader": make_method("mu-so", p)[1]}
        for assigner in COVERAGE_ASSIGNERS:
            row = {"uavs": int(n_uavs), "assigner": assigner}
            for col, off in offloaders.items():
                env = BatchedEnv(p.scenario, n_envs=n, seed=ev.validation_seed,
                                 assigner=assigner, ledger=True)
                row[col] = float(run(env, off).completion_ratio.mean())
            row["empty from slot 50"] = empty_share(env)
            rows.append(row)
    return pd.DataFrame(rows)


def targets(t: pd.DataFrame) -> pd.DataFrame:
    """The calibration targets (module docstring) judged on a table(): one row each."""
    c = t.completion_ratio
    fixed = c[list(FIXED)]
    best_fixed = fixed.idxmax()
    heur = c[list(HEURISTICS)].max()
    mix = c[[i for i in c.index if i.startswith("random-mix")]].iloc[0]
    greedy, bound = c["coord-greedy"], c[BOUND]
    lat = t.avg_latency_s[best_fixed]
    heur_lat = t.avg_latency_s[list(HEURISTICS)]
    rows = [
        ("best vs worst fixed destination >= 15 points", fixed.max() - fixed.min(), 0.15),
        ("best fixed destination completes <= 90%", 0.90 - fixed.max(), 0.0),
        ("best fixed destination's latency in 0.5-3 s", min(lat - 0.5, 3.0 - lat), 0.0),
        ("no fixed destination within 5% of the best heuristic", 0.95 * heur - fixed.max(), 0.0),
        ("best rule-based baseline completes >= 60%", heur, 0.60),
        ("best rule-based baseline completes <= 90%", 0.90 - heur, 0.0),
        ("every baseline's latency in 0.5-3 s", min(heur_lat.min() - 0.5, 3.0 - heur_lat.max()),
         0.0),
        ("coord-greedy >= 7 points above the best random mixture", greedy - mix, 0.07),
        ("upper bound >= 10 points above the best random mixture", bound - mix, 0.10),
    ]
    return pd.DataFrame([{"target": n, "value": round(v, 4), "needs": need, "holds": v >= need}
                         for n, v, need in rows])


# --- the coordinated greedy against its bound (docs/calibration.md) ---------------------------
def compare_greedy(params=None, episodes: int = 8, seed: int = 1000, pull: str = "fifo",
                   methods=("coord-greedy", "naive-earliest-finish", "vcg+lb-rbo", "lb-rbo",
                            "all-local", "random")):
    """Mean completion of coord-greedy, naive earliest-finish (vcg assigner) and other methods
    of lain.baselines on the same episodes, each beside the mean bound of its own episodes."""
    params = params or load_params()
    rows = []
    for name in methods:
        assigner, off = (("vcg", naive_earliest_finish) if name == "naive-earliest-finish"
                         else make_method(name, params, seed))
        env = BatchedEnv(params.scenario, n_envs=episodes, seed=seed, assigner=assigner,
                         ledger=True)
        run(env, off)
        b = episode_bounds(env, pull)
        rows.append({"method": name, "completion_ratio": b.completion_ratio.mean(),
                     "completion_sd": b.completion_ratio.std(),
                     "bound_completion_ratio": b.bound_completion_ratio.mean(),
                     "gap": b.gap.mean(), "episodes": episodes, "seed": seed})
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m lain.calibrate", description=__doc__.split("\n")[0])
    ap.add_argument("overrides", nargs="*", help="dotted params keys, key=value (YAML values)")
    ap.add_argument("--episodes", type=int, default=None)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--coverage", action="store_true",
                    help="the large timescale's coverage table instead (module docstring)")
    a = ap.parse_args(argv)
    try:
        over = parse_overrides(a.overrides)
        params = load_params(overrides=over)
    except ConfigError as exc:
        ap.error(str(exc))
    if a.coverage:
        cov = coverage(params, a.episodes)
        print(json.dumps(cov.to_dict("records")) if a.json
              else cov.to_markdown(index=False, floatfmt=".3f"))
        return 0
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
