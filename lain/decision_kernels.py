"""The per-task decisions' bookkeeping, compiled (numba): the admission rule (`admit_task`, which
the env's FIFO pass also calls), a sub-step's observation (derived or paper), the critic's
paper state, the admission of a sub-step's choices, and a linear rule on the derived
observation played over a whole slot (lain.obs_rule's offloader).

Each function is the numpy reference in lain.decisions (`SlotDecisions.observe`,
`observe_paper`, `state_paper`, `admit`) written as loops over (env, UAV, destination), with
the same float64 expressions in the same order and no fastmath, so that their results are
equal bit for bit (tests/test_fast.py): a sub-step has a handful of tiny decisions, and in numpy
its ~40 calls of a few microseconds each cost more than their arithmetic. The learners' whole
slot (these plus the actors) is lain.marl.speed.compiled_acting.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from lain.decisions import (CLIP, CPU_REF, DEST_FEATURES, PAPER_DEST_FEATURES, SIZE_REF,
                            SlotDecisions, layout_of)

__all__ = ["EXACT", "N_FEATURES", "admit_task", "scalars", "decide_slot_rule"]

# error_model="numpy": a division by zero gives inf as in numpy, with no Python exception check;
# no fastmath, so that these compute the numpy reference's float64 expressions.
EXACT = dict(cache=True, error_model="numpy")

# Features per destination row: (derived, paper). A module-level tuple: a constant to numba.
N_FEATURES = (len(DEST_FEATURES), len(PAPER_DEST_FEATURES))


@njit(inline="always", **EXACT)
def admit_task(q, serve, up, deadline, t0, work, n_up, cap, apply):
    """The rule, compiled, for one task at queue q of the flat arrays work, n_up, cap: (t_cp,
    W + s + t0, n', admitted). `apply`: admit it into the queue if it is admitted (else only
    look)."""
    w_after = work[q] + serve
    base = w_after + t0
    n_new = n_up[q] + (1.0 if up > 0 else 0.0)
    t_cp = base + n_new * up
    ok = t_cp <= deadline and n_new <= cap[q]
    if ok and apply:
        if up > 0:
            cap[q] = min(cap[q], (deadline - base) / up)
        work[q] = w_after
        n_up[q] = n_new
    return t_cp, base, n_new, ok


def scalars(d: SlotDecisions) -> tuple:
    """(t0, tau, cycles/bit, P_tx, slack norm, t / T, k_pull, region) of the slot."""
    return (float(d.t0), float(d.tau), float(d.cycles_per_bit), float(d.p_tx),
            float(d.slack_norm), float(d.time), float(d.K), float(d.region))


@njit(**EXACT)
def observe(j, paper, active, bits, dl, node, remote, rate, hz, kappa, avail, work, n_up, cap,
             kind, rate_obs, dist, pos, waiting, uav_tasks, sc, obs, allowed):
    """Sub-step j's observation of every (env, UAV), as SlotDecisions.observe (derived) or
    observe_paper, and its allowed destinations. sc = (t0, tau, cycles/bit, P_tx, slack
    norm, t / T, k_pull, region)."""
    t0, tau, cpb, p_tx, slack_norm, time, K, region = sc
    E, U, D = rate.shape
    N = work.shape[1]
    work_f, n_up_f, cap_f = work.reshape(-1), n_up.reshape(-1), cap.reshape(-1)
    F = N_FEATURES[1] if paper else N_FEATURES[0]
    for e in range(E):
        for u in range(U):
            a = active[e, u, j]
            o = obs[e, u]
            o[:] = 0.0
            b, dline = bits[e, u, j], dl[e, u, j]
            for d in range(D):
                allowed[e, u, d] = (avail[e, u, d] and a) or d == 0
                if not a:
                    continue
                n = node[u, d]
                r = o[d * F:(d + 1) * F]
                r[0] = avail[e, u, d]
                if paper:
                    r[1] = rate_obs[e, u, d]
                    r[2] = dist[e, u, d] / region
                    r[3] = min(work[e, n] / tau, CLIP)
                    r[4] = n_up[e, n] / K
                    r[5] = hz[e, u, d] / CPU_REF
                    r[6:] = kind[u, d]
                else:
                    serve = b * cpb / hz[e, u, d]
                    up = b / rate[e, u, d] if remote[u, d] else 0.0
                    tcp, _, n_new, ok = admit_task(e * N + n, serve, up, dline, t0, work_f,
                                                   n_up_f, cap_f, False)
                    r[1] = min(n_new * up / tau, CLIP)
                    r[2] = min(work[e, n] / tau, CLIP)
                    r[3] = min(serve / tau, CLIP)
                    r[4] = min(max((dline - tcp) / tau, -CLIP), CLIP)
                    r[5] = ok and avail[e, u, d]
                    r[6] = kappa[e, u, d] * hz[e, u, d] ** 2 * b * cpb + p_tx * n_new * up
                    r[7:] = kind[u, d]
            c = D * F
            o[c] = a
            o[c + 1] = b / SIZE_REF
            o[c + 2] = ((dline - t0) if a else 0.0) / slack_norm
            c += 3
            if paper:
                o[c] = pos[e, u, 0] / region
                o[c + 1] = pos[e, u, 1] / region
                o[c + 2] = waiting[e, u] / K
                c += 3
            o[c] = j / K
            o[c + 1] = uav_tasks[e, u]
            o[c + 2] = time
            o[c + 3 + u] = 1.0


@njit(**EXACT)
def state_paper(j, active, bits, dl, work, n_up, node_hz, avail, rate_obs, dist, pos, waiting,
                 uav_tasks, sc, out):
    """SlotDecisions.state_paper: sub-step j's critic state of every env (E, state_dim)."""
    t0, tau, _, _, slack_norm, time, K, region = sc
    E, U, D = rate_obs.shape
    N = work.shape[1]
    for e in range(E):
        s = out[e]
        for n in range(N):
            s[n] = min(work[e, n] / tau, CLIP)
            s[N + n] = n_up[e, n] / K
            s[2 * N + n] = node_hz[n] / CPU_REF
        c = 3 * N
        for u in range(U):
            for d in range(D):
                s[c] = avail[e, u, d]
                s[c + 1] = rate_obs[e, u, d]
                s[c + 2] = dist[e, u, d] / region
                c += 3
        for u in range(U):
            a = active[e, u, j]
            s[c] = a
            s[c + 1] = bits[e, u, j] / SIZE_REF
            s[c + 2] = ((dl[e, u, j] - t0) if a else 0.0) / slack_norm
            s[c + 3] = pos[e, u, 0] / region
            s[c + 4] = pos[e, u, 1] / region
            s[c + 5] = waiting[e, u] / K
            s[c + 6] = uav_tasks[e, u]
            c += 7
        s[c] = j / K
        s[c + 1] = time


@njit(**EXACT)
def admit(j, choices, active, bits, dl, node, remote, rate, hz, work, n_up, cap, t0, cpb):
    """SlotDecisions.admit: sub-step j's choices (E, U) in UAV order, the env's rule
    (admit_task)."""
    E, U = choices.shape
    N = work.shape[1]
    work_f, n_up_f, cap_f = work.reshape(-1), n_up.reshape(-1), cap.reshape(-1)
    for e in range(E):
        for u in range(U):
            if not active[e, u, j]:
                continue
            c = choices[e, u]
            b = bits[e, u, j]
            up = b / rate[e, u, c] if remote[u, c] else 0.0
            admit_task(e * N + node[u, c], b * cpb / hz[e, u, c], up, dl[e, u, j], t0, work_f,
                       n_up_f, cap_f, True)


@njit(**EXACT)
def _slot_rule(J, active, bits, dl, node, remote, rate, hz, kappa, avail, work, n_up, cap,
               cap_blind, kind, sc, weights, obs, allowed, slot_actions):
    """Every sub-step of one slot decided by a linear rule on the derived observation: per
    task the allowed destination with the highest sum_f row[f] w[e, f] (summed in feature
    order, in float64; ties to the lowest index), then the admission. cap_blind: the rule
    sees `admissible` without the upload cap (an infinite cap: `n_new <= inf` always holds),
    the admission still applies it."""
    E, U, D = rate.shape
    F = N_FEATURES[0]
    choices = np.zeros((E, U), np.int64)
    empty = np.zeros((E, U, D))
    seen_cap = np.full(cap.shape, np.inf) if cap_blind else cap
    for j in range(J):
        observe(j, False, active, bits, dl, node, remote, rate, hz, kappa, avail, work, n_up,
                 seen_cap, kind, empty, empty, np.zeros((E, U, 2)), np.zeros((E, U)),
                 np.zeros((E, U)), sc, obs, allowed)
        for e in range(E):
            for u in range(U):
                best, arg = -np.inf, 0
                if active[e, u, j]:
                    for d in range(D):
                        if not allowed[e, u, d]:
                            continue
                        score = 0.0
                        for f in range(F):
                            score += np.float64(obs[e, u, d * F + f]) * weights[e, f]
                        if score > best:
                            best, arg = score, d
                choices[e, u] = arg
                slot_actions[e, u, j] = arg
        admit(j, choices, active, bits, dl, node, remote, rate, hz, work, n_up, cap,
               sc[0], sc[2])


def decide_slot_rule(d: SlotDecisions, weights: np.ndarray) -> np.ndarray:
    """The slot's actions (E, U, k_pull) under a linear rule on the derived observation,
    weights (E, len(DEST_FEATURES)) per env: what lain.obs_rule.ObsRule.choose decides in
    lain.decisions.decide_slot on the observation of `d` (cap-blind where d.cap_blind),
    compiled."""
    v, E, U, D, K = d.view, d.E, d.U, d.D, d.K
    obs = np.empty((E, U, layout_of("derived", D, U)["agent"].stop), np.float32)
    allowed = np.empty((E, U, D), bool)
    slot = np.zeros((E, U, K), np.int64)
    _slot_rule(d.n_substeps, v.active, v.bits, v.deadline_s, np.ascontiguousarray(d.node[0]),
               np.ascontiguousarray(d.remote[0]), d.rate, d.hz, d.kappa, v.avail, d.work,
               d.n_up, d.cap, d.cap_blind, d.kind, scalars(d),
               np.ascontiguousarray(weights, np.float64), obs, allowed, slot)
    return slot
