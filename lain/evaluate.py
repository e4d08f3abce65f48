"""Any method on any scenario -> a tidy DataFrame of episode metrics.

Every method is evaluated on the same episodes for a given (scenario, episodes, seed): the
env's randomness is drawn per (seed, env index, episode) and does not depend on actions.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from lain.baselines import make_method
from lain.config import Params
from lain.env import BatchedEnv


def run(env: BatchedEnv, offloader, progress: bool = False) -> pd.DataFrame:
    """One episode of every env in the batch with `offloader`; returns the metrics rows."""
    step = env.reset()
    for _ in tqdm(range(env.scenario.slots), disable=not progress, desc="evaluate", leave=False):
        step = env.step(offloader(env, step))
    return env.metrics()


def evaluate(method: str, scenario: Params, episodes: int = 8, seed: int = 0,
             checkpoint: str | Path | None = None, ledger: bool = False,
             progress: bool = False) -> pd.DataFrame:
    """Metrics of `method` over `episodes` episodes (one batch) of the scenario in `scenario`.

    `scenario` is the full Params (the baselines' thresholds live beside the scenario).
    Learned methods (happo, dhappo) need `checkpoint`. With ledger=True the env keeps the
    per-task ledger (returned in `df.attrs["env"]`, for bounds and checks).
    """
    if not isinstance(scenario, Params):
        raise TypeError("evaluate: pass the full Params (lain.config.load_params()), not a "
                        f"{type(scenario).__name__}: the baselines' parameters live there")
    params = scenario
    assigner, offloader = make_method(method, params, seed)
    if offloader is None:
        if checkpoint is None:
            raise ValueError(f"evaluate: method {method!r} needs a checkpoint")
        from lain.marl import load_policy
        offloader = load_policy(checkpoint)
    env = BatchedEnv(params.scenario, n_envs=episodes, seed=seed, assigner=assigner,
                     ledger=ledger)
    df = run(env, offloader, progress).assign(method=method)
    df.attrs["env"] = env if ledger else None
    return df


def evaluate_sweep(params: Params, sweep: str, methods: list[str],
                   checkpoints: dict | None = None, progress: bool = True) -> pd.DataFrame:
    """Every method at every value of one sweep, on the same evaluation episodes.

    `checkpoints` maps (method, value) -> checkpoint path for the learned methods.
    """
    sw = params.sweeps[sweep]
    ev = params.evaluation
    frames = []
    jobs = [(v, m) for v in sw.values for m in methods]
    for value, method in tqdm(jobs, desc=f"evaluate {sweep}", disable=not progress):
        p = params.sweep_setting(sweep, value)
        ckpt = (checkpoints or {}).get((method, value))
        if method in ("happo", "dhappo") and ckpt is None:
            continue
        df = evaluate(method, p, episodes=ev.episodes, seed=ev.seed, checkpoint=ckpt)
        frames.append(df.assign(sweep=sweep, x=value))
    return pd.concat(frames, ignore_index=True)


def trace_episode(params: Params, method: str, seed: int = 0) -> dict:
    """One episode of one env, recording positions, queues and node backlogs every slot."""
    assigner, offloader = make_method(method, params, seed)
    env = BatchedEnv(params.scenario, n_envs=1, seed=seed, assigner=assigner, ledger=True)
    step = env.reset()
    pos, queue, work, target = [env.pos[0].copy()], [], [], []
    for _ in range(env.scenario.slots):
        queue.append(env._queue_len[0].copy())
        work.append(env.work[0].copy())
        target.append(env.target[0].copy())
        step = env.step(offloader(env, step))
        pos.append(env.pos[0].copy() if not step.done[0] else pos[-1])
    return {"pos": np.array(pos[:-1]), "queue": np.array(queue), "work": np.array(work),
            "target": np.array(target), "metrics": env.metrics(), "ledger": env.ledger(),
            "nodes": env.node_names(), "world": env.world}
