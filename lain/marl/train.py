"""The training loop: collect from BatchedEnv, update, log the curve, checkpoint, resume.

Every update collects one whole episode of each of the `n_envs` parallel episodes
(n_envs * scenario.slots env-steps), from a fresh BatchedEnv whose seed is derived from
(seed, update index). A run trained over several scenarios (`scenarios`: one policy for several
settings) takes them in turn, update k from scenarios[k % len(scenarios)]. Episodes therefore
never straddle an update, and resuming needs no simulator state: a checkpoint taken after update
k holds everything else (weights, optimisers, value normaliser, RNG states, counters, the curve
so far), so a resumed run repeats exactly what the uninterrupted run would have done.
"""
from __future__ import annotations

import hashlib
import math
import multiprocessing
import time
import warnings
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd
import torch
from tqdm.auto import tqdm

from lain import deps
from lain.atomic import write_csv
from lain.config import Params, Scenario, learner_params
from lain.decisions import decision_dims
from lain.marl.acting import decide_tasks, policy_actions
from lain.marl.rollout import Rollout, SlotRecord, credited_rewards
from lain.marl.checkpoint import CheckpointError, read_checkpoint, save_checkpoint
from lain.marl.happo import HAPPO, Sizes

__all__ = ["METHODS", "Runner", "TrainResult", "train", "train_seeds", "kept_checkpoint",
           "resolve_device", "CURVE_METRICS", "VALIDATION_PREFIX", "TRAINING_CODE",
           "code_fingerprint", "FOREIGN"]

METHODS = ("happo", "dhappo")
CURVE_METRICS = ("episode_reward", "energy_efficiency_bit_per_j", "completion_ratio",
                 "avg_latency_s")
# The deterministic policy on the fixed validation episodes, every eval_every_updates updates
# (NaN on the other rows): what Fig. 4 and the convergence claims read.
VALIDATION_PREFIX = "val_"
# Training keys that may change between an interrupted run and its resumption (none of them
# changes the weights).
RESUMABLE_KEYS = ("total_env_steps", "checkpoint_every_updates", "torch_threads", "device",
                  "eval_every_updates")

EnvFactory = Callable[[int], Any]      # update index -> a BatchedEnv-like object

# The source a run's weights depend on besides its identity (the params): the lain files the
# train notebook runs (lain.deps.training_code, the train stages' code deps in dvc.yaml, tested),
# so that "same code" means the same to dvc and to a resumed run. `TRAINING_CODE` (their paths)
# is walked on first use (module __getattr__ below), not on every import of lain.marl.
CODE_CHANGED = ("the fingerprint of the lain files the train notebook runs differs: "
                "python -m lain.deps lists them")
# What train() does with a checkpoint in out_dir it cannot simply continue (see train()).
FOREIGN = ("raise", "restart")


def code_fingerprint(root: str | Path | None = None) -> str:
    """sha256 over the training code's files (relative path and content, in sorted order), of
    the repository at `root` (default: this one)."""
    root = Path(root) if root is not None else deps.ROOT
    h = hashlib.sha256()
    for rel in deps.training_code(root):
        h.update(rel.encode() + b"\0")
        h.update((root / rel).read_bytes() + b"\0")
    return h.hexdigest()


def __getattr__(name: str):
    if name == "TRAINING_CODE":
        return deps.training_code()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def resolve_device(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("training.device: 'cuda' was asked for but CUDA is not available "
                           "(use 'auto' to fall back to the CPU)")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(name)


def env_seed(seed: int, update: int) -> int:
    """Independent env stream per (run seed, update)."""
    return int(np.random.SeedSequence([seed, update]).generate_state(1)[0])


def default_env_factory(params: Params, seed: int,
                        scenarios: Sequence[Scenario] | None = None) -> EnvFactory:
    """Update k's episodes: scenarios[k % len(scenarios)] (default: params.scenario only)."""
    from lain.env import BatchedEnv
    scs, n_envs = list(scenarios or [params.scenario]), params.training.n_envs

    def make(update: int):
        sc = scs[update % len(scs)]
        return BatchedEnv(sc, n_envs, env_seed(seed, update), assigner=sc.assigner, ledger=False)
    return make


def run_identity(method: str, params: Params, seed: int,
                 scenarios: Sequence[Scenario] | None = None) -> dict:
    """What must match for a checkpoint to be resumed: method, seed, scenario (the validation
    episodes'), the training scenarios when they are several, training."""
    training = {k: v for k, v in params.training.model_dump(mode="json").items()
                if k not in RESUMABLE_KEYS}
    out = {"method": method, "seed": seed, "scenario": params.scenario.model_dump(mode="json"),
           "training": training}
    if scenarios and list(scenarios) != [params.scenario]:
        out["training_scenarios"] = [sc.model_dump(mode="json") for sc in scenarios]
    return out


def _differences(a: Any, b: Any, where: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        return [d for k in sorted(set(a) | set(b), key=str)
                for d in _differences(a.get(k), b.get(k), f"{where}.{k}" if where else str(k))]
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b):
        return [d for i, (x, y) in enumerate(zip(a, b))
                for d in _differences(x, y, f"{where}[{i}]")]
    return [] if a == b else [f"{where}: checkpoint {_short(a)}, now {_short(b)}"]


def _short(value: Any, width: int = 80) -> str:
    """repr, cut to `width` characters: a whole scenario list would bury the message."""
    text = repr(value)
    return text if len(text) <= width else text[:width - 3] + "..."


def _check_scenarios(params: Params, scenarios: Sequence[Scenario] | None) -> list[Scenario]:
    """One policy serves every training scenario, so the sizes it is built for (and the episode
    length) must be the validation scenario's (params.scenario)."""
    scs = list(scenarios or [params.scenario])
    shape = lambda sc: {"n_uavs": sc.n_uavs, "k_pull": sc.k_pull, "slots": sc.slots,  # noqa: E731
                        "areas": len(sc.areas)}
    for i, sc in enumerate(scs):
        if shape(sc) != shape(params.scenario):
            raise ValueError(f"scenarios[{i}]: one policy needs the validation scenario's sizes "
                             f"{shape(params.scenario)}, got {shape(sc)}")
    return scs


class Runner:
    """One training run in memory: the env factory, the learner, RNGs, counters, the curve.
    train() drives it and saves it; the benchmark times its two halves."""

    def __init__(self, method: str, params: Params, seed: int,
                 make_env: EnvFactory | None = None,
                 scenarios: Sequence[Scenario] | None = None):
        if method not in METHODS:
            raise ValueError(f"method: must be one of {METHODS}, got {method!r}")
        params = learner_params(params, method)          # this learner's own settings
        self.method, self.params, self.seed = method, params, seed
        self.scenarios = _check_scenarios(params, scenarios)
        self.cfg = cfg = params.training
        self.make_env = make_env or default_env_factory(params, seed, self.scenarios)
        self._env = self.make_env(0)
        e = self._env
        obs_dim, state_dim = decision_dims(e, cfg.observation)
        self.sizes = Sizes(method, e.n_agents, obs_dim, state_dim, e.k_pull, e.n_dest,
                           cfg.hidden, cfg.activation, cfg.latent_dim, cfg.diffusion_steps,
                           cfg.observation)
        # Network initialisation from the run's seed, without touching the process's RNG: every
        # later draw uses the run's own generators below, so nothing global is read or changed.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.algo = HAPPO(self.sizes, cfg, resolve_device(cfg.device))
        self.rng = np.random.default_rng(seed)           # agent order, minibatches
        self.gen = torch.Generator().manual_seed(seed)   # action sampling, diffusion noise
        self.update_idx, self.env_steps = 0, 0
        self.code = code_fingerprint()
        self._val_env = None                             # the validation episodes, made once
        self.curve: list[dict] = []
        self.timing: dict[str, float] = defaultdict(float)

    @property
    def steps_per_update(self) -> int:
        return self.cfg.n_envs * self.params.scenario.slots

    def n_updates(self) -> int:
        return math.ceil(self.cfg.total_env_steps / self.steps_per_update)

    def _env_for(self, update: int):
        env = self._env if self._env is not None and update == 0 else self.make_env(update)
        self._env = None                                 # the probe env serves update 0 only
        return env

    def collect(self) -> tuple[Rollout, pd.DataFrame]:
        """One episode of every env under the current policies, each slot's tasks decided in
        sub-steps (lain.marl.acting, lain.decisions): one rollout step per sub-step, each
        decision credited with the reward of its task (lain.marl.rollout.credited_rewards;
        known once the env has admitted the slot)."""
        t0, c0 = time.perf_counter(), time.process_time()
        clock = time.perf_counter
        env = self._env_for(self.update_idx)
        T, E = self.params.scenario.slots, self.cfg.n_envs
        acting, observation = self.algo.acting(), self.cfg.observation
        per_agent = self.cfg.credit == "agent"
        slots: list[SlotRecord] = []
        rewards, dones = [], []
        env_s = 0.0
        env.reset()
        for t in range(T):
            record = decide_tasks(acting, observation, env, self.gen, deterministic=False)
            t1 = clock()
            step = env.step(record.slot)
            env_s += clock() - t1
            slots.append(record)
            rewards.append(credited_rewards(step.task_reward, record.actions.shape[0], per_agent))
            dones.append(step.done)
        # V of every sub-step in one pass (the critic does not act)
        state = torch.from_numpy(np.concatenate([r.state for r in slots]))
        v = self.algo.values(state.flatten(0, 1)).cpu()
        ro = Rollout.of_slots(slots, rewards, dones, v.view(-1, E, *v.shape[1:]))
        rollout_s = time.perf_counter() - t0
        self.timing["env_s"] += env_s
        self.timing["decide_s"] += rollout_s - env_s       # the sub-step loop: obs, actors, admission
        self.timing["decisions"] += float(ro.active.sum())
        self.timing["rollout_s"] += rollout_s
        self.timing["rollout_cpu_s"] += time.process_time() - c0
        return ro, env.metrics()

    def learn(self, ro: Rollout) -> dict:
        t0, c0 = time.perf_counter(), time.process_time()
        info = self.algo.update(ro, self.rng, self.gen)
        self.timing["update_s"] += time.perf_counter() - t0
        self.timing["update_cpu_s"] += time.process_time() - c0
        return info

    def validate(self) -> dict:
        """The deterministic policy (argmax; the diffusion actor's z_K = 0) on the validation
        episodes: `evaluation.episodes` episodes of `evaluation.validation_seed`, the same ones
        every time (never the test episodes of Figs. 5-7). It draws no random number of the run,
        so training is the same with or without it."""
        from lain.env import BatchedEnv, run
        t0 = time.perf_counter()
        if self._val_env is None:
            ev, sc = self.params.evaluation, self.params.scenario
            self._val_env = BatchedEnv(sc, ev.episodes, ev.validation_seed, assigner=sc.assigner)

        acting, sizes = self.algo.acting(), self.sizes
        m = run(self._val_env, lambda env, step: policy_actions(acting, sizes, env, step,
                                                                None, True))
        self.timing["validate_s"] += time.perf_counter() - t0
        return {VALIDATION_PREFIX + k: float(m[k].mean()) for k in CURVE_METRICS}

    def run_update(self) -> dict:
        every = self.cfg.eval_every_updates
        if every and self.update_idx == 0 and not self.curve:
            # the untrained policy: where the validation curve starts
            self.curve.append({"update": 0, "env_steps": 0, **self.validate()})
        ro, metrics = self.collect()
        info = self.learn(ro)
        self.update_idx += 1
        self.env_steps += self.steps_per_update
        row = {"update": self.update_idx, "env_steps": self.env_steps, "episodes": len(metrics)}
        for k in CURVE_METRICS:
            row[k] = float(metrics[k].mean()) if len(metrics) else float("nan")
        if every and (self.update_idx % every == 0 or self.update_idx == self.n_updates()):
            row.update(self.validate())
        row.update(info)
        self.curve.append(row)
        return row

    # --- checkpoints ---------------------------------------------------------------------------
    def state_dict(self) -> dict:
        return {"identity": run_identity(self.method, self.params, self.seed, self.scenarios),
                "sizes": asdict(self.sizes), "algo": self.algo.state_dict(),
                "rng": {"numpy": self.rng.bit_generator.state, "torch": self.gen.get_state()},
                "update": self.update_idx, "env_steps": self.env_steps, "curve": self.curve,
                "n_updates": self.n_updates(), "code": self.code}

    def save(self, path: str | Path) -> Path:
        return save_checkpoint(path, self.state_dict())

    def _foreign(self, ck: dict, path: str | Path) -> str | None:
        """Why checkpoint `ck` is another run's (None: it is this run's)."""
        diffs = _differences(ck["identity"],
                             run_identity(self.method, self.params, self.seed, self.scenarios))
        if diffs:
            return (f"{path}: belongs to another run: " + "; ".join(diffs[:8])
                    + ("; ..." if len(diffs) > 8 else ""))
        if ck["sizes"] != asdict(self.sizes):
            return (f"{path}: network sizes {ck['sizes']} differ from this environment's "
                    f"{asdict(self.sizes)}")
        return None

    def stale(self, path: str | Path) -> str | None:
        """Why the checkpoint at `path` is not an interrupted run of this run and this code, to
        be continued (None: it is). What train(foreign="restart") discards."""
        try:
            ck = read_checkpoint(path)
            why = self._foreign(ck, path)
            if why:
                return why
            done, planned, now = int(ck["update"]), ck.get("n_updates"), self.n_updates()
        except CheckpointError as exc:
            return str(exc)
        except (KeyError, TypeError, ValueError) as exc:
            return f"{path}: incompatible checkpoint ({type(exc).__name__}: {exc})"
        if ck.get("code") != self.code:
            return f"{path}: written by other training code ({CODE_CHANGED})"
        if done >= now:
            return f"{path}: already at update {done} of the {now} asked for"
        if planned is None or done >= planned:
            return f"{path}: a finished run (update {done} of its {planned})"
        return None

    def load(self, path: str | Path) -> None:
        ck = read_checkpoint(path)
        try:
            why = self._foreign(ck, path)
            if why:
                raise CheckpointError(f"{why}. Cannot resume: use another out_dir, or delete the "
                                      "checkpoint to start over.")
            if ck.get("code") != self.code:
                warnings.warn(f"{path}: written by other training code ({CODE_CHANGED}); "
                              "resuming it anyway", stacklevel=3)
            self.algo.load_state_dict(ck["algo"])
            rng = ck["rng"]
            self.rng.bit_generator.state = rng["numpy"]
            self.gen.set_state(rng["torch"])
            self.update_idx, self.env_steps = int(ck["update"]), int(ck["env_steps"])
            self.curve = list(ck["curve"])
        except CheckpointError:
            raise
        except (KeyError, TypeError, ValueError, RuntimeError) as exc:
            raise CheckpointError(f"{path}: incompatible checkpoint ({type(exc).__name__}: {exc})"
                                  ) from None
        self._env = None


@dataclass(frozen=True)
class TrainResult:
    out_dir: Path
    checkpoint: Path
    curve_csv: Path
    updates: int
    env_steps: int

    def curve(self) -> pd.DataFrame:
        """curve.csv: one row per update (env_steps, episode_reward, the three metrics, losses)."""
        return pd.read_csv(self.curve_csv)


def kept_checkpoint(out_dir: str | Path, update: int) -> Path:
    """Where train(keep=...) keeps the checkpoint of `update`: out_dir/checkpoint_<update>.pt."""
    return Path(out_dir) / f"checkpoint_{int(update)}.pt"


def train(method: str, params: Params, seed: int, out_dir: str | Path, *, progress: bool = True,
          make_env: EnvFactory | None = None, foreign: str = "raise",
          scenarios: Sequence[Scenario] | None = None, keep: Sequence[int] = ()) -> TrainResult:
    """Train `method` ('happo' | 'dhappo') for params.training.total_env_steps env-steps.

    Writes out_dir/curve.csv (one row per update) and out_dir/checkpoint.pt (every
    checkpoint_every_updates updates and at the end). If out_dir already holds a checkpoint of
    the same run (method, seed, scenario and training settings other than RESUMABLE_KEYS), the
    run continues from it. `foreign` says what happens otherwise:

    - "raise" (interactive use): a checkpoint of another run, or an unreadable one, raises
      CheckpointError; one written by other training code (code_fingerprint()) is resumed with
      a warning; a finished one is continued if more updates are asked for.
    - "restart" (the pipeline, whose outputs persist between runs): only an interrupted run of
      this run and this code is resumed. Any other checkpoint (another run's, unreadable, other
      code, finished, or at or past the updates asked for) and its curve.csv are discarded, with
      a one-line note, and training starts over.

    `scenarios`: train one policy over these scenarios in turn (update k on
    scenarios[k % len]); validation stays on params.scenario. Default: params.scenario only.
    `make_env(update)` replaces the BatchedEnv factory (tests).

    `keep`: update counts whose checkpoint is also kept, as out_dir/checkpoint_<update>.pt
    (kept_checkpoint), written when that update is reached, before checkpoint.pt: the budget
    study's 1x, 2x, ... of one run. Not part of the run's identity. A resumed run writes the
    ones still ahead, equal to the uninterrupted run's (the one at the update resumed from is
    written from it if absent, as when a finished run is continued); one behind it and absent
    (keep changed since) cannot be made again: the run starts over under "restart", and
    CheckpointError is raised under "raise".
    """
    if foreign not in FOREIGN:
        raise ValueError(f"foreign: must be one of {FOREIGN}, got {foreign!r}")
    params = learner_params(params, method)          # this learner's own settings (for cfg here)
    cfg = params.training
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    ckpt, curve_csv = out / "checkpoint.pt", out / "curve.csv"
    torch.set_num_threads(cfg.torch_threads)         # process-wide: set here, at the entry point
    runner = Runner(method, params, seed, make_env, scenarios)
    keep = sorted({int(u) for u in keep})
    if keep and not 1 <= keep[0] <= keep[-1] <= runner.n_updates():
        raise ValueError(f"keep: update counts within 1..{runner.n_updates()}, got {keep}")
    if ckpt.exists():
        why = runner.stale(ckpt) if foreign == "restart" else None
        if not why:
            runner.load(ckpt)
            if runner.update_idx in keep and not kept_checkpoint(out, runner.update_idx).exists():
                runner.save(kept_checkpoint(out, runner.update_idx))   # the state just loaded
            lost = [u for u in keep
                    if u <= runner.update_idx and not kept_checkpoint(out, u).exists()]
            if lost and foreign == "raise":
                raise CheckpointError(f"{ckpt}: at update {runner.update_idx}, past the kept "
                                      f"update(s) {lost} whose checkpoints are absent: use "
                                      "another out_dir, or delete the checkpoint to start over")
            if lost:
                why = f"{ckpt}: past the kept update(s) {lost}, their checkpoints absent"
                runner = Runner(method, params, seed, make_env, scenarios)
        if why:
            print(f"{why}: discarded, training starts over", flush=True)
            for f in (ckpt, curve_csv, *out.glob("checkpoint_*.pt")):
                f.unlink(missing_ok=True)
    n_updates = runner.n_updates()
    if 0 < runner.update_idx < n_updates:
        print(f"{ckpt}: resuming from update {runner.update_idx} of {n_updates}", flush=True)
    with tqdm(total=n_updates * runner.steps_per_update, initial=runner.env_steps,
              disable=not progress, desc=method, unit="step", dynamic_ncols=True) as bar:
        while runner.update_idx < n_updates:
            row = runner.run_update()
            write_csv(pd.DataFrame(runner.curve), curve_csv)
            if runner.update_idx in keep:
                runner.save(kept_checkpoint(out, runner.update_idx))
            if runner.update_idx % cfg.checkpoint_every_updates == 0 or \
                    runner.update_idx == n_updates:
                runner.save(ckpt)
            bar.update(runner.steps_per_update)
            bar.set_postfix(reward=f"{row['episode_reward']:.2f}",
                            completion=f"{row['completion_ratio']:.3f}")
    if runner.curve:
        write_csv(pd.DataFrame(runner.curve), curve_csv)
    if not ckpt.exists():
        runner.save(ckpt)
    return TrainResult(out, ckpt, curve_csv, runner.update_idx, runner.env_steps)


def train_seeds(method: str, params: Params, seeds: tuple[int, ...] | list[int],
                out_root: str | Path, *, workers: int = 1, progress: bool = True,
                foreign: str = "raise", scenarios: Sequence[Scenario] | None = None,
                keep: Sequence[int] = ()) -> dict[int, TrainResult]:
    """train() once per seed into out_root/<seed>, up to `workers` runs at once.

    Each run is single-threaded (training.torch_threads), so on a machine with n cores n runs
    side by side take about the time of one. Runs go to separate spawned processes and each
    depends only on its own seed, so the results equal sequential training. An interrupted
    call resumes, run by run, from the checkpoints. `foreign`, `scenarios`, `keep`: as in
    train().
    """
    out_root, seeds = Path(out_root), [int(s) for s in seeds]
    workers = max(1, min(workers, len(seeds)))
    if workers == 1:
        return {s: train(method, params, s, out_root / str(s), progress=progress, foreign=foreign,
                         scenarios=scenarios, keep=keep)
                for s in seeds}
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
    with pool, tqdm(total=len(seeds), disable=not progress, desc=f"{method} seeds",
                    unit="run") as bar:
        futures = {s: pool.submit(train, method, params, s, out_root / str(s), progress=False,
                                  foreign=foreign, scenarios=scenarios, keep=keep)
                   for s in seeds}
        results = {}
        for s, future in futures.items():
            results[s] = future.result()
            bar.update(1)
    return results
