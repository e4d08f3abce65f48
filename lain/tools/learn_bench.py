"""Time to quality: `python -m lain.bench learn [--json] [--steps N] [--seeds 0 1 2]`.

For HAPPO and D-HAPPO, the six-UAV policy `default` as the pipeline trains it (over
lain.experiments.training_scenarios: the default setting alone with experiments.policy_per
setting, every six-UAV setting with uav_count), one run per seed, each on one core
(training.torch_threads = 1; `--workers` runs side by side in spawned processes), validating the
deterministic policy after every update on the validation episodes (`evaluation.validation_seed`,
never the test episodes). References on the same validation episodes: the completion of LB-RBO,
the state-blind mixture, the best fixed rule on the derived features (obs-rule) and the
coordinated greedy, and the target asked of the learners: 2 points above the better of LB-RBO
and the mixture, and at most 1 point below obs-rule. Per run: the env-steps until the validation completion first
reaches each reference (NaN if it never does), the wall seconds to get there (the run's wall
time per env-step times those steps: validation included, start-up excluded), and the plateau,
the mean validation completion over the last fifth of the updates, and the env-steps and wall
seconds until the run first comes within PLATEAU_TOLERANCE of its own plateau. Wall and CPU
seconds are the whole run's (validation after every update included). Medians over seeds per
method.
"""
from __future__ import annotations

import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from lain.config import ConfigError, Params, load_params, with_overrides

__all__ = ["bench_learn", "steps_to", "PLATEAU_TOLERANCE"]

# "Reached its plateau": the validation completion first comes within this of the run's own
# plateau (half a completion point: about the noise of one validation on 16 episodes).
PLATEAU_TOLERANCE = 0.005
# The yardsticks on the same validation episodes (lain.methods).
REFERENCES = ("lb-rbo", "random-mix", "obs-rule", "coord-greedy")


def steps_to(curve, level: float, column: str = "val_completion_ratio") -> float:
    """The first env_steps at which `column` reaches `level` (NaN if never)."""
    hit = np.flatnonzero(curve[column].to_numpy() >= level)
    return float(curve.env_steps.iloc[hit[0]]) if hit.size else float("nan")


def _train_timed(method: str, params: Params, seed: int, out_dir: Path, alone: bool,
                 policy: str = "default", steps: int | None = None
                 ) -> tuple[float, float, object]:
    """One run as the pipeline trains `policy` (policy_params: its settings, over its settings),
    or with `alone` on the default setting alone, as a Fig. 4 run; `steps`, if given, is the
    run's length whatever the policy's budget."""
    from lain.experiments import policy_params, training_scenarios, variant_params
    from lain.marl import train
    run = variant_params(params, "default") if alone else policy_params(params, policy, method)
    if steps is not None:
        run = with_overrides(run, {"training.total_env_steps": steps})
    t0, c0 = time.perf_counter(), time.process_time()
    res = train(method, run, seed, out_dir, progress=False,
                scenarios=[run.scenario] if alone else training_scenarios(params, policy))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return wall, cpu, res.curve(), _final_sampled(method, run, seed, res.checkpoint)


def _final_sampled(method: str, run: Params, seed: int, checkpoint) -> float:
    """The final D-HAPPO policy's validation completion with its latents drawn from the prior
    (each decoded to its most probable destination: the paper's inference), where the curve
    has the latent's mode z_K = 0. NaN for HAPPO, which has no latent."""
    if method != "dhappo":
        return float("nan")
    from lain.evaluate import evaluate
    from lain.marl import load_policy
    ev = run.evaluation
    policy = load_policy(checkpoint, latent="sampled", seed=seed)
    return float(evaluate(policy, run, ev.episodes, ev.validation_seed).completion_ratio.mean())


def _median(v):
    v = [x for x in v if np.isfinite(x)]
    return statistics.median(v) if v else float("nan")


def bench_learn(methods=("happo", "dhappo"), seeds=(0, 1, 2), steps: int | None = None,
                workers: int = 2, params: Params | None = None,
                overrides: dict | None = None, alone: bool = False,
                policy: str = "default") -> dict:
    """Train every (method, seed) with validation after every update; see the module docstring.
    `steps`: the env-steps of every run (default: what the pipeline gives it); `policy`: the
    trained policy to run as the pipeline trains it (its setting's validation episodes and
    references); `alone`: on the default setting alone, as Fig. 4's runs train, instead.
    Returns {"bench", "machine", "settings", "references", "rows", "medians", "curves"}
    (curves: per "method/seed", the validation completion against env-steps)."""
    from lain.evaluate import evaluate
    from lain.experiments import policy_settings, setting_params
    from lain.machine import describe
    p = params or load_params()
    over = {"training.eval_every_updates": 1, "training.torch_threads": 1,
            "training.checkpoint_every_updates": 10 ** 6, **(overrides or {})}
    p = with_overrides(p, over)
    if alone and policy != "default":
        raise ConfigError(f"policy: {policy!r} with alone; alone trains the default setting "
                          "(set scenario keys to move it)")
    if not alone:
        policy_settings(p, policy)             # an unknown policy stops here, by name
    setting = p if alone else setting_params(p, policy)
    ev = p.evaluation
    refs = {m: float(evaluate(m, setting, ev.episodes, ev.validation_seed).completion_ratio.mean())
            for m in REFERENCES}
    # the learners' target: >= 2 points above the better of LB-RBO and the state-blind
    # mixture, and no more than 1 point below the best fixed rule on the derived features
    refs["target"] = max(max(refs["lb-rbo"], refs["random-mix"]) + 0.02, refs["obs-rule"] - 0.01)
    jobs = [(m, s) for m in methods for s in seeds]
    with tempfile.TemporaryDirectory() as tmp:
        if workers > 1:
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
                futures = [pool.submit(_train_timed, m, p, s, Path(tmp) / m / str(s), alone,
                                       policy, steps) for m, s in jobs]
                done = [f.result() for f in futures]
        else:
            done = [_train_timed(m, p, s, Path(tmp) / m / str(s), alone, policy, steps)
                    for m, s in jobs]
    rows, curves = [], {}
    for (m, s), (wall, cpu, curve, sampled) in zip(jobs, done):
        curves[f"{m}/{s}"] = {"env_steps": curve.env_steps.tolist(),
                              "val_completion_ratio": curve.val_completion_ratio.tolist()}
        per_step = wall / max(float(curve.env_steps.iloc[-1]), 1.0)
        n = max(1, len(curve) // 5)
        plateau = float(curve.val_completion_ratio.iloc[-n:].mean())
        row = {"method": m, "seed": s, "env_steps": int(curve.env_steps.iloc[-1]),
               "wall_s": wall, "cpu_s": cpu, "plateau_completion": plateau,
               "final_completion": float(curve.val_completion_ratio.iloc[-1]),
               "final_sampled_completion": sampled,     # D-HAPPO: latents drawn, not z_K = 0
               # how much of the returns the critic foresaw over the last fifth of the updates
               "value_ev": float(curve.value_ev.iloc[-n:].mean())}
        k = steps_to(curve, plateau - PLATEAU_TOLERANCE)
        row["steps_to_plateau"], row["wall_s_to_plateau"] = k, k * per_step
        for ref, level in refs.items():
            k = steps_to(curve, level)
            row[f"steps_to_{ref}"] = k
            row[f"wall_s_to_{ref}"] = k * per_step
        rows.append(row)
    medians = []
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        medians.append({"method": m, "seeds": len(mine),
                        **{k: _median([r[k] for r in mine]) for k in mine[0]
                           if k not in ("method", "seed")}})
    cfg = p.training
    who = ("the default setting alone (as Fig. 4's runs)" if alone else
           f"policy {policy} (experiments.policy_per {p.experiments.policy_per})")
    n_steps = int(curves[next(iter(curves))]["env_steps"][-1]) if curves else 0
    settings = (f"{who}, {n_steps} env-steps per run, n_envs {cfg.n_envs}, "
                f"minibatch {cfg.minibatch_size}, {cfg.ppo_epochs} epochs, validation on "
                f"{ev.episodes} episodes of seed {ev.validation_seed} every "
                f"{cfg.eval_every_updates} update(s), "
                f"{workers} run(s) at once")
    return {"bench": "learn", "machine": describe(), "settings": settings, "references": refs,
            "rows": rows, "medians": medians, "curves": curves}
