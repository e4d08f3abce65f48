"""Any method, or your own offloader, on any scenario -> a tidy DataFrame of episode metrics.

Every method is evaluated on the same episodes for a given (scenario, episodes, seed): the
env's randomness is drawn per (seed, env index, episode) and does not depend on actions.
`run` (from lain.env) plays one episode of a batch with an offloader.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from tqdm.auto import tqdm

from lain.config import Params
from lain.env import BatchedEnv, run
from lain.methods import make_method, names


def evaluate(method, scenario: Params, episodes: int = 8, seed: int = 0,
             checkpoint: str | Path | None = None, ledger: bool = False,
             progress: bool = False, assigner=None) -> pd.DataFrame:
    """Metrics of `method` over `episodes` episodes (one batch) of the scenario in `scenario`.

    `method` is a registered name (lain.methods) or your own offloader, a callable
    `(env, step) -> actions` of shape (n_envs, n_uavs, k_pull); `assigner` (a name of
    lain.assigners.ASSIGNERS or a callable env -> areas) overrides the method's assigner, and
    defaults to the scenario's (`vcg`) for a callable. Every method is played on the same
    episodes for the same (scenario, episodes, seed). `scenario` is the full Params (the
    baselines' thresholds live beside the scenario). Learned methods (happo, dhappo) need
    `checkpoint`. With ledger=True the env keeps the per-task ledger (returned in
    `df.attrs["env"]`, for bounds and checks). The `method` column holds the name, or the
    callable's `__name__` (its class name for an object).
    """
    if not isinstance(scenario, Params):
        raise TypeError("evaluate: pass the full Params (lain.config.load_params()), not a "
                        f"{type(scenario).__name__}: the baselines' parameters live there")
    params = scenario
    if callable(method):
        offloader, name = method, getattr(method, "__name__", type(method).__name__)
        own_assigner = None
    else:
        name = method
        own_assigner, offloader = make_method(method, params, seed)
        if offloader is None:
            if checkpoint is None:
                raise ValueError(f"evaluate: method {method!r} needs a checkpoint")
            from lain.marl import load_policy
            offloader = load_policy(checkpoint)
    env = BatchedEnv(params.scenario, n_envs=episodes, seed=seed,
                     assigner=assigner if assigner is not None else own_assigner, ledger=ledger)
    df = run(env, offloader, progress).assign(method=name)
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
        if method in names("learned") and ckpt is None:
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
