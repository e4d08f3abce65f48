"""`obs-rule`: the best fixed rule over the derived per-task observation (a yardstick, not a
method; model.md §11).

The per-task observation (lain.decisions, `DEST_FEATURES`) hands the learner, per destination,
the env's own completion and admission formulas evaluated for the task at hand: the upload time
at the share it would get, the queue wait, the compute time, the slack left, whether it would
be admitted, the energy of the choice. A rule reading those features already scores what the
learners score. `ObsRule(w)` is such a rule: per task, the allowed destination with the highest
linear score `features @ w` (ties: the lowest destination index). Its weights are chosen by a
small search on the validation episodes (`best_obs_rule`), never on the test episodes, as
random-mix's p is (lain.baselines.best_mix_p). What a learner gains over it is what it learned
beyond a lookup over its own input.

`cap-blind-rule` is the same rule seeing the same features but one term: its `admissible` leaves
out the upload cap (whether one more upload to the node would make one admitted there earlier in
the slot miss its deadline; `SlotDecisions(env, cap_blind=True)`). Every other term of the
features (size, rate, CPU speed, queue W, uploads admitted, deadline) can be computed from the
paper's observation, the cap cannot; so this rule, its own weights searched the same way
(`best_obs_rule(params, cap_blind=True)`), is what a fixed rule does with what the paper's
observation holds. The env's admission still applies the cap: only what the rule sees is blind.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from lain.config import Params
from lain.decisions import DEST_FEATURES, SlotDecisions, decision_layout
from lain.env import BatchedEnv, Step, run
from lain.decision_kernels import decide_slot_rule

__all__ = ["ObsRule", "HAND_RULES", "hand_weights", "normalise", "score_candidates",
           "best_obs_rule"]

F = len(DEST_FEATURES)
_IDX = {f: i for i, f in enumerate(DEST_FEATURES)}
# The hand rules the search starts from, as {feature: weight}. The first is lexicographic by
# scale: slack lies in [-10, 10] slots, so 1e-2 x its range (0.2) never outweighs the
# admissible flag; the energy (J, ~0.1-0.5 per task) at 1e-4 only breaks near-ties of slack.
HAND_RULES: dict[str, dict[str, float]] = {
    "admissible > slack > energy": {"admissible": 1.0, "slack": 1e-2, "energy": -1e-4},
    "least upload + wait + compute": {"upload": -1.0, "wait": -1.0, "compute": -1.0},
    "admissible > least energy": {"admissible": 1.0, "energy": -1e-2},
}
# Among the allowed destinations `usable` is always 1 (local included), so its weight changes
# no choice: the refinement leaves it alone.
REFINED = tuple(i for i, f in enumerate(DEST_FEATURES) if f != "usable")


def normalise(w) -> np.ndarray:
    """Weights of unit L2 norm (the argmax is unchanged by a positive scale); per row for (C, F)."""
    w = np.asarray(w, np.float64)
    n = np.linalg.norm(w, axis=-1, keepdims=True)
    if (n == 0).any():
        raise ValueError("obs-rule weights: a zero vector scores every destination alike")
    return w / n


def hand_weights(rule: dict[str, float]) -> np.ndarray:
    """A {feature: weight} rule as a normalised weight vector over DEST_FEATURES."""
    w = np.zeros(F)
    for f, x in rule.items():
        w[_IDX[f]] = x
    return normalise(w)


class ObsRule:
    """Offloader `(env, step) -> actions`: every task, decided in the per-task sub-steps
    (`decide_slot`), goes to the allowed destination with the highest `features @ w`, ties to
    the lowest index; an empty task slot chooses 0 (local).

    `weights`: one vector over DEST_FEATURES (F,), or C candidates (C, F) scored side by side
    in one batch: with E envs, env e plays candidate e // (E // C) (a batch built with
    `episode_ids=np.tile(np.arange(n), C)` gives each candidate the same n episodes).
    cap_blind: the rule sees `admissible` without the upload cap (the cap-blind rule)."""

    def __init__(self, weights, cap_blind: bool = False):
        w = np.asarray(weights, np.float64)
        if w.shape[-1:] != (F,) or w.ndim not in (1, 2):
            raise ValueError(f"obs-rule weights: must be ({F},) or (C, {F}) over "
                             f"{DEST_FEATURES}, got shape {w.shape}")
        self.weights = w
        self.cap_blind = bool(cap_blind)

    def per_env(self, n_envs: int) -> np.ndarray:
        """(n_envs, F): each env's weight vector."""
        w = np.atleast_2d(self.weights)
        if n_envs % len(w):
            raise ValueError(f"obs-rule: {len(w)} candidate weight vectors do not divide "
                             f"{n_envs} envs")
        return np.repeat(w, n_envs // len(w), axis=0)

    def choose(self, j, obs, allowed, active, decisions=None) -> np.ndarray:
        """One sub-step's destinations (E, U) from its observation (lain.decisions): the
        reference of the compiled rule the offloader plays (lain.decision_kernels.decide_slot_rule):
        `decide_slot(SlotDecisions(env, cap_blind=self.cap_blind), self.choose)`."""
        E, U, D = allowed.shape
        rows = obs[..., decision_layout(D, U)["dest"]].reshape(E, U, D, F).astype(np.float64)
        w = self.per_env(E)[:, None, None, :]
        # summed feature by feature, in order: the same sums for one env whatever the batch
        # (candidates scored side by side choose as they would alone), and the compiled rule's
        score = rows[..., 0] * w[..., 0]
        for f in range(1, F):
            score = score + rows[..., f] * w[..., f]
        score = np.where(allowed, score, -np.inf)
        return np.where(active, score.argmax(axis=-1), 0)

    def __call__(self, env: BatchedEnv, step: Step) -> np.ndarray:
        d = SlotDecisions(env, cap_blind=self.cap_blind)
        return decide_slot_rule(d, self.per_env(d.E))


def score_candidates(params: Params, weights, episodes: int, seed: int,
                     cap_blind: bool = False) -> np.ndarray:
    """Mean completion ratio (C,) of C weight vectors (C, F), each on the same `episodes`
    episodes of `seed`, all in one batch (vcg assignment, as the method); cap_blind: the
    cap-blind rule's."""
    w = np.atleast_2d(weights)
    env = BatchedEnv(params.scenario, n_envs=len(w) * episodes, seed=seed, assigner="vcg",
                     episode_ids=np.tile(np.arange(episodes), len(w)))
    m = run(env, ObsRule(w, cap_blind)).sort_values("env")
    return m.completion_ratio.to_numpy().reshape(len(w), episodes).mean(axis=1)


_CACHE: dict[tuple[str, int, bool], tuple[np.ndarray, pd.DataFrame]] = {}


def best_obs_rule(params: Params, episodes: int | None = None, cap_blind: bool = False
                  ) -> tuple[np.ndarray, pd.DataFrame]:
    """obs-rule's weights for the setting of `params`: the candidate with the highest mean
    completion ratio (the figures' headline metric) on the validation episodes
    (`evaluation.validation_seed`, `evaluation.episodes`), never the test seed.

    Search (`baselines.obs_rule`): the hand rules (HAND_RULES) and `random_candidates` random
    unit directions (seeded by `seed`) in one batch; then `rounds` rounds of coordinate
    refinement around the best: every weight but `usable`'s moved by +-step (then renormalised),
    all of a round's candidates in one batch; the best replaces the incumbent only if it
    completes strictly more, else the step halves. The result is at least every hand rule on
    these episodes. Returns (weights (F,), unit norm; one row per candidate scored: its stage,
    completion ratio and weights). Cached per (params, episodes, cap_blind) in-process, so
    evaluating the method at a setting searches once. cap_blind: the cap-blind rule's weights,
    searched the same way with the rule seeing `admissible` without the upload cap."""
    ev, cfg = params.evaluation, params.baselines.obs_rule
    n = int(episodes or ev.episodes)
    key = (params.model_dump_json(), n, bool(cap_blind))
    if key not in _CACHE:
        _CACHE[key] = _search(params, n, ev.validation_seed, cfg, bool(cap_blind))
    w, table = _CACHE[key]
    return w.copy(), table.copy()


def _search(params: Params, n: int, seed: int, cfg, cap_blind: bool = False
            ) -> tuple[np.ndarray, pd.DataFrame]:
    rows: list[dict] = []

    def score(stage: int, names: list[str], cands: np.ndarray) -> np.ndarray:
        s = score_candidates(params, cands, n, seed, cap_blind)
        rows.extend({"stage": stage, "candidate": c, "completion_ratio": x,
                     **dict(zip(DEST_FEATURES, w))} for c, x, w in zip(names, s, cands))
        return s

    rng = np.random.default_rng(cfg.seed)
    names = list(HAND_RULES) + [f"random {i}" for i in range(cfg.random_candidates)]
    cands = np.vstack([hand_weights(r) for r in HAND_RULES.values()]
                      + [normalise(rng.standard_normal((cfg.random_candidates, F)))])
    s = score(0, names, cands)
    best = int(s.argmax())                                   # ties: the first (a hand rule)
    w, s_best, step = cands[best], s[best], cfg.step
    for r in range(1, cfg.rounds + 1):
        names, moved = [], []
        for i in REFINED:
            for sign in (1.0, -1.0):
                c = w.copy()
                c[i] += sign * step
                if np.linalg.norm(c) > 0:
                    names.append(f"{DEST_FEATURES[i]} {'+' if sign > 0 else '-'}{step:g}")
                    moved.append(normalise(c))
        s = score(r, names, np.vstack(moved))
        if s.max() > s_best:
            w, s_best = moved[int(s.argmax())], s.max()
        else:
            step /= 2
    return w, pd.DataFrame(rows)
