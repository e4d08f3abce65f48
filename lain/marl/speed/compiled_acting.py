"""A slot's per-task decisions in one compiled call (numba): the learners' acting.

A slot is decided in ~30 sub-steps (lain.decisions), each a few tiny decisions: the sub-step's
observation, every agent's actor on it, a draw, and the admission of the choices. In numpy and
torch a sub-step costs ~100 calls of a few microseconds each, per-call overhead rather than
arithmetic (one decision of HAPPO's actor is ~40k multiply-adds). `decide_slot_fast` runs the
whole slot as one compiled loop over sub-steps: the cost left is the arithmetic.

It computes what the reference path computes (lain.decisions.SlotDecisions and each agent's
torch actor, lain.marl.acting), formula for formula, from the same per-slot draws
(`slot_draws`): the observation and the critic's state bit for bit (lain.decision_kernels:
the same float64 expressions rounded to float32 once), the actors' logits up to float32
rounding (another summation order), so the actions agree except where a draw falls within
rounding of a category boundary. tests/test_fast.py checks both. The actors' weights come as
each actor lays them out (`arrays()` of lain.marl.actors), stacked over agents.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from numba import njit

from lain.decision_kernels import EXACT, N_FEATURES, admit, observe, scalars, state_paper
from lain.decisions import CLIP, OBSERVATIONS, SlotDecisions, layout_of, paper_state_layout
from lain.marl.actors import ACTIVATIONS, LOGIT_BOUND, DiffusionActor, draw_latents
from lain.marl.speed.tanh import tanh_in_place, tanh_scalar as _tanh   # the torch actors' own

__all__ = ["PackedActors", "pack_actors", "slot_draws", "decide_slot_fast"]

ACT_CODE = {name: i for i, name in enumerate(ACTIVATIONS)}   # tanh relu sigmoid selu leaky_relu


class PackedActors(NamedTuple):
    """Every agent's actor as float32 numpy arrays stacked over agents (leading axis U): the
    keys of `arrays()` (lain.marl.actors; a Linear's weight transposed (in, out), the layers
    with `hidden` inputs (`*_t`) also as torch keeps it (out, in), for four rows at a time,
    _matmul). The MLP actor leaves the diffusion arrays empty. A snapshot: pack again after
    the weights change."""
    act: int
    diffusion: bool
    ln0_w: np.ndarray; ln0_b: np.ndarray              # body / encoder phi: LayerNorm(obs)  # noqa: E702
    w1: np.ndarray; b1: np.ndarray; ln1_w: np.ndarray; ln1_b: np.ndarray                    # noqa: E702
    w2: np.ndarray; b2: np.ndarray; ln2_w: np.ndarray; ln2_b: np.ndarray                    # noqa: E702
    d_cond: np.ndarray                                # (U, H, H) phi's term of D_theta
    time_h: np.ndarray                                # (U, K, H) its time terms + d_z's bias
    d_z: np.ndarray; d_h: np.ndarray; d_hb: np.ndarray                                     # noqa: E702
    d_out: np.ndarray; d_outb: np.ndarray                                                  # noqa: E702
    ddim_a: np.ndarray; ddim_b: np.ndarray            # (K,) DDIM step i: z' = a_i z + b_i z0
    dec_w: np.ndarray; dec_b: np.ndarray              # psi: latent -> features
    h_w: np.ndarray; h_b: np.ndarray                  # DestHead: features -> (W,)
    f_w: np.ndarray                                   # (U, F, W) destination row -> (W,)
    o_w: np.ndarray; o_b: np.ndarray                  # (U, W), (U,) -> one logit
    w2_t: np.ndarray; d_cond_t: np.ndarray; d_h_t: np.ndarray                              # noqa: E702
    d_out_t: np.ndarray; h_w_t: np.ndarray                                                 # noqa: E702
    task_cols: np.ndarray                             # DestHead: the task's columns after each row


# The diffusion arrays' dimensions (agents axis included), empty for the MLP actor.
_DIFFUSION = {"d_cond": 3, "time_h": 3, "d_z": 3, "d_h": 3, "d_hb": 2, "d_out": 3, "d_outb": 2,
              "dec_w": 3, "dec_b": 2, "d_cond_t": 3, "d_h_t": 3, "d_out_t": 3}


def pack_actors(actors) -> PackedActors:
    """The actors (a ModuleList of MLPActor or DiffusionActor) as arrays stacked over agents."""
    actors = list(actors)
    first = actors[0]
    per_agent = [a.arrays() for a in actors]
    stacked = {k: np.ascontiguousarray(np.stack([p[k] for p in per_agent]))
               for k in per_agent[0] if k not in ("ddim_a", "ddim_b")}
    diffusion = isinstance(first, DiffusionActor)
    if diffusion:
        steps = {k: per_agent[0][k] for k in ("ddim_a", "ddim_b")}   # the schedule's, shared
    else:
        U = len(actors)
        stacked.update({k: np.zeros((U,) + (0,) * (n - 1), np.float32)
                        for k, n in _DIFFUSION.items()})
        steps = {k: np.zeros(0, np.float32) for k in ("ddim_a", "ddim_b")}
    return PackedActors(act=ACT_CODE[first.activation], diffusion=diffusion, **stacked, **steps,
                        task_cols=np.array(first.obs_head.task, np.int64))


def slot_draws(generator: torch.Generator | None, n_substeps: int, n_envs: int, n_agents: int,
               noise_dim: int, deterministic: bool, sample_latent: bool | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
    """A slot's random numbers, drawn once at its start for every sub-step (the reference
    path draws the same): the diffusion latents z_K ~ N(0, I) (J, E, U, noise_dim,
    lain.marl.actors.draw_latents), then one uniform per decision (J, E, U) for inverse-CDF
    sampling. Deterministic: no uniforms (argmax), and z_K = 0 unless `sample_latent`
    (default: not deterministic): the paper's inference, a drawn latent decoded to its most
    probable destination."""
    shape = (n_substeps, n_envs, n_agents)
    sample_latent = not deterministic if sample_latent is None else sample_latent
    if noise_dim and sample_latent:
        noise = draw_latents(generator, *shape, noise_dim).numpy()
    else:
        noise = np.zeros(shape + (noise_dim,), np.float32)
    if deterministic:
        return noise, np.zeros(shape, np.float32)
    return noise, torch.rand(shape, generator=generator).numpy()


# --- the compiled kernels ---------------------------------------------------------------------
# The actors' arithmetic may be reassociated and vectorised (fastmath): it is compared with the
# torch reference up to float32 rounding anyway. The observation, the state, the draw and the
# admission are not (lain.decision_kernels' EXACT: plain IEEE arithmetic, the same expressions
# as lain.decisions): they must agree bit for bit.
ACTOR = dict(cache=True, fastmath=True, error_model="numpy")

_HALF, _ONE, _TWO = np.float32(0.5), np.float32(1.0), np.float32(2.0)
_SELU_A, _SELU_S = np.float32(1.6732632423543772), np.float32(1.0507009873554805)


@njit(**ACTOR)
def _activate(x, code):
    """In place over a contiguous array, one of lain.marl.actors.ACTIVATIONS (torch's
    definitions; sigmoid and SELU's exp through tanh: e^x = (1 + t) / (1 - t), t = tanh(x/2))."""
    f = x.reshape(-1)
    if code == 0:
        tanh_in_place(f)
    elif code == 1:
        for i in range(f.size):
            f[i] = max(f[i], np.float32(0.0))
    elif code == 2:
        for i in range(f.size):
            f[i] = _HALF + _HALF * _tanh(_HALF * f[i])
    elif code == 3:
        for i in range(f.size):
            v = f[i]
            t = _tanh(_HALF * min(v, np.float32(0.0)))
            f[i] = _SELU_S * (v if v > 0 else _SELU_A * (_TWO * t / (_ONE - t)))
    else:
        for i in range(f.size):
            v = f[i]
            f[i] = v if v >= 0 else np.float32(0.01) * v


GEMM_ROWS = 16   # above this many rows one matrix product, below it one per row or four
NONE = np.zeros((0, 0), np.float32)   # _matmul's wt for a layer without a transposed copy


@njit(**ACTOR)
def _four_rows(x, wt, out, r):
    """out[r:r + 4] = x[r:r + 4] @ wt.T, wt (m, n) as torch stores a weight: one pass over
    the weights for four rows, four dot products per weight row (vectorised over n)."""
    x0, x1, x2, x3 = x[r], x[r + 1], x[r + 2], x[r + 3]
    for i in range(wt.shape[0]):
        w = wt[i]
        a0 = a1 = a2 = a3 = np.float32(0.0)
        for k in range(w.size):
            a0 += x0[k] * w[k]
            a1 += x1[k] * w[k]
            a2 += x2[k] * w[k]
            a3 += x3[k] * w[k]
        out[r, i], out[r + 1, i], out[r + 2, i], out[r + 3, i] = a0, a1, a2, a3


@njit(**ACTOR)
def _matmul(x, w, wt, out):
    """out = x @ w for rows x (M, n), w (n, m); wt is w.T contiguous, or empty. A sub-step
    has a few rows per agent (one per episode that has a task there), and at 2-3 rows
    OpenBLAS's gemm, which repacks the weights on every call, took 4-6x longer than a gemv
    per row (15 against 2.8 us for 3 x 128 by 128 on this project's machine B); from ~27 rows
    on the two cost the same. Validation's 16 episodes give more rows: there four at a time
    through wt read the weights once for four (6 rows of 128 x 128: 3.8 against 6.0 us by
    gemv). With 32 inputs (the latent's layers) it did not pay, and the observation's 105
    are not a multiple of the vector width: only the layers reading the hidden features
    carry a wt."""
    M = x.shape[0]
    if M > GEMM_ROWS:
        np.dot(x, w, out)
        return
    r = 0
    if wt.size:
        while r + 4 <= M:
            _four_rows(x, wt, out, r)
            r += 4
    for q in range(r, M):                # the rest (all of them without wt), one by one
        np.dot(x[q], w, out[q])


@njit(**ACTOR)
def _dense(x, w, wt, b, out):
    """out = x @ w + b for rows x (M, n), w (n, m) (_matmul; wt: w.T or empty)."""
    _matmul(x, w, wt, out)
    for r in range(out.shape[0]):
        for i in range(out.shape[1]):
            out[r, i] += b[i]


@njit(**ACTOR)
def _layer_norm(x, w, b, eps=1e-5):
    """In place, per row of x (M, n): torch's LayerNorm (biased variance), two passes in
    float32 like torch's CPU kernel (float64 sums, converted per element, took 5.8x as long)."""
    n, f32 = x.shape[1], np.float32
    for r in range(x.shape[0]):
        row = x[r]
        mean = f32(0.0)
        for i in range(n):
            mean += row[i]
        mean /= f32(n)
        var = f32(0.0)
        for i in range(n):
            d = row[i] - mean
            var += d * d
        rstd = f32(1.0) / np.sqrt(var / f32(n) + f32(eps))
        for i in range(n):
            row[i] = (row[i] - mean) * rstd * w[i] + b[i]


@njit(**ACTOR)
def _body(x, p, u, h1, h2):
    """HARL's MLPBase (LayerNorm, [Linear, act, LayerNorm] x 2) of agent u on rows x (M, n),
    normalised in place, -> h2 (M, H)."""
    _layer_norm(x, p.ln0_w[u], p.ln0_b[u])
    _dense(x, p.w1[u], NONE, p.b1[u], h1)
    _activate(h1, p.act)
    _layer_norm(h1, p.ln1_w[u], p.ln1_b[u])
    _dense(h1, p.w2[u], p.w2_t[u], p.b2[u], h2)
    _activate(h2, p.act)
    _layer_norm(h2, p.ln2_w[u], p.ln2_b[u])


@njit(**EXACT)
def _scratch(E, obs_dim, H, L, W, D, F):
    """Work arrays for _logits, for up to E rows at once, allocated once per slot. The zeros
    serve as the bias of bias-free layers H or W wide: as long as the wider."""
    f32 = np.float32
    return (np.empty((E, obs_dim), f32), np.empty((E, H), f32), np.empty((E, H), f32),
            np.empty((E, H), f32), np.empty((E, H), f32), np.empty((E, H), f32),
            np.empty((E, H), f32), np.empty((E, L), f32), np.empty((E, L), f32),
            np.empty((E, W), f32), np.empty((E * D, F), f32), np.empty((E * D, W), f32),
            np.zeros(max(H, W), f32))


@njit(**ACTOR)
def _logits(M, p, u, n_dest, n_feat, scratch, logits):
    """Agent u's logits (M, n_dest) of M decisions whose observations are the first M rows of
    scratch[0] (and latents z_K the first M rows of scratch[7]): body (or encoder, the K-step
    DDIM chain and the decoder), then the DestHead on each destination's row."""
    xs, h1s, feats, conds, cts, hs, gs, zs, z0s, hhs, rows_, zds, zeros = scratch
    x, h1, feat = xs[:M], h1s[:M], feats[:M]
    T = p.task_cols.size
    for r in range(M):                   # the destinations' rows, before x is normalised
        for d in range(n_dest):
            row = rows_[r * n_dest + d]
            row[:n_feat] = x[r, d * n_feat:(d + 1) * n_feat]
            for c in range(T):           # and the task's columns after each
                row[n_feat + c] = x[r, p.task_cols[c]]
    _body(x, p, u, h1, feat)
    if p.diffusion:
        cond, ct, h, g, z, z0 = conds[:M], cts[:M], hs[:M], gs[:M], zs[:M], z0s[:M]
        _dense(feat, p.d_cond[u], p.d_cond_t[u], zeros, cond)
        for i in range(p.time_h.shape[1] - 1, -1, -1):
            for r in range(M):
                for k in range(cond.shape[1]):
                    ct[r, k] = cond[r, k] + p.time_h[u, i, k]
            _matmul(z, p.d_z[u], NONE, h)
            for r in range(M):
                for k in range(h.shape[1]):
                    h[r, k] += ct[r, k]
            _activate(h, p.act)
            _dense(h, p.d_h[u], p.d_h_t[u], p.d_hb[u], g)
            _activate(g, p.act)
            _dense(g, p.d_out[u], p.d_out_t[u], p.d_outb[u], z0)
            if i > 0:
                a, b = p.ddim_a[i], p.ddim_b[i]
                for r in range(M):
                    for k in range(z.shape[1]):
                        z[r, k] = z[r, k] * a + z0[r, k] * b
        _dense(z0, p.dec_w[u], NONE, p.dec_b[u], feat)
        _activate(feat, p.act)
    hh = hhs[:M]
    _dense(feat, p.h_w[u], p.h_w_t[u], p.h_b[u], hh)
    zd = zds[:M * n_dest]
    _dense(rows_[:M * n_dest], p.f_w[u], NONE, zeros[:zd.shape[1]], zd)
    for r in range(M):
        for d in range(n_dest):
            q = zd[r * n_dest + d]
            for i in range(q.size):
                q[i] += hh[r, i]
            _activate(q, p.act)
            acc = np.float32(0.0)
            for i in range(q.size):
                acc += q[i] * p.o_w[u, i]
            logits[r, d] = acc + p.o_b[u]


@njit(**EXACT)
def _draw(logits, allowed, uniform, deterministic):
    """lain.marl.actors.sample_actions for one decision: the masked argmax, or the first
    destination whose cumulative weight (accumulated in float64, as torch's cumsum) exceeds
    uniform x total."""
    n = logits.size
    if deterministic:
        best, arg = -np.inf, 0
        for d in range(n):
            if allowed[d] and logits[d] > best:
                best, arg = logits[d], d
        return arg
    cum = np.empty(n, np.float32)
    acc = 0.0
    for d in range(n):
        z = min(max(logits[d], np.float32(-LOGIT_BOUND)), np.float32(LOGIT_BOUND))
        acc += np.exp(z) if allowed[d] else np.float32(0.0)
        cum[d] = acc
    total = cum[n - 1]
    thr = min(uniform * total, np.nextafter(total, np.float32(0.0)))
    k = 0
    for d in range(n):
        k += cum[d] <= thr
    return k


@njit(**EXACT)
def _slot(J, paper, active, bits, dl, node, remote, rate, hz, kappa, avail, work, n_up, cap,
          kind, rate_obs, dist, pos, waiting, uav_tasks, node_hz, sc, p, noise, uniform,
          deterministic, obs, state, allowed, act_j, actions, slot_actions):
    """Every sub-step of one slot: observe, every agent's actor on its active rows, draw,
    admit; writing what the rollout stores."""
    E, U, D = rate.shape
    obs_dim, N, K = obs.shape[3], work.shape[1], sc[6]
    F = N_FEATURES[1] if paper else N_FEATURES[0]
    scratch = _scratch(E, obs_dim, p.b1.shape[1], noise.shape[3], p.h_b.shape[1], D,
                       F + p.task_cols.size)
    xs, zs = scratch[0], scratch[7]
    logits = np.empty((E, D), np.float32)
    envs = np.empty(E, np.int64)
    choices = np.zeros((E, U), np.int64)
    for j in range(J):
        observe(j, paper, active, bits, dl, node, remote, rate, hz, kappa, avail, work, n_up,
                 cap, kind, rate_obs, dist, pos, waiting, uav_tasks, sc, obs[j], allowed[j])
        if paper:
            state_paper(j, active, bits, dl, work, n_up, node_hz, avail, rate_obs, dist, pos,
                         waiting, uav_tasks, sc, state[j])
        else:
            for e in range(E):
                s = state[j, e]
                for u in range(U):
                    s[u * obs_dim:(u + 1) * obs_dim] = obs[j, e, u]
                for n in range(N):
                    s[U * obs_dim + n] = min(work[e, n] / sc[1], CLIP)
                    s[U * obs_dim + N + n] = n_up[e, n] / K
        choices[:] = 0
        for u in range(U):
            M = 0
            for e in range(E):
                act_j[j, e, u] = active[e, u, j]
                if active[e, u, j]:
                    envs[M] = e
                    xs[M] = obs[j, e, u]
                    zs[M] = noise[j, e, u]
                    M += 1
            if M == 0:
                continue
            _logits(M, p, u, D, F, scratch, logits)
            for r in range(M):
                e = envs[r]
                choices[e, u] = _draw(logits[r], allowed[j, e, u], uniform[j, e, u],
                                      deterministic)
        for e in range(E):
            for u in range(U):
                actions[j, e, u] = choices[e, u]
                slot_actions[e, u, j] = choices[e, u]
        admit(j, choices, active, bits, dl, node, remote, rate, hz, work, n_up, cap,
               sc[0], sc[2])


def decide_slot_fast(d: SlotDecisions, packed: PackedActors, observation: str,
                     noise: np.ndarray, uniform: np.ndarray, deterministic: bool) -> dict:
    """Every sub-step of the slot `d` was made for (SlotDecisions(env), right after the pull),
    decided by the packed actors with the slot's draws (`slot_draws`). Returns the slot's
    actions (E, U, k_pull) and, per sub-step, what the rollout stores: obs (J, E, U, obs_dim),
    state (J, E, state_dim), allowed (J, E, U, D), active (J, E, U), actions (J, E, U)."""
    if observation not in OBSERVATIONS:
        raise ValueError(f"observation: must be one of {OBSERVATIONS}, got {observation!r}")
    v, E, U, D, K, J = d.view, d.E, d.U, d.D, d.K, d.n_substeps
    obs_dim = layout_of(observation, D, U)["agent"].stop
    if packed.w1.shape[1] != obs_dim or packed.w1.shape[0] != U:
        raise ValueError(f"decide_slot_fast: actors for {packed.w1.shape[0]} agents and "
                         f"{packed.w1.shape[1]} inputs, but the {observation} observation of "
                         f"this scenario has {U} agents and {obs_dim} inputs")
    N = d.work.shape[1]
    state_dim = (paper_state_layout(N, D, U)["time"].stop if observation == "paper"
                 else U * obs_dim + 2 * N)
    out = dict(obs=np.empty((J, E, U, obs_dim), np.float32),
               state=np.empty((J, E, state_dim), np.float32),
               allowed=np.empty((J, E, U, D), bool), active=np.empty((J, E, U), bool),
               actions=np.empty((J, E, U), np.int64), slot=np.zeros((E, U, K), np.int64))
    sc = scalars(d)
    node = np.ascontiguousarray(d.node[0])
    remote = np.ascontiguousarray(d.remote[0])
    _slot(J, observation == "paper", v.active, v.bits, v.deadline_s, node, remote, d.rate,
          d.hz, d.kappa, v.avail, d.work, d.n_up, d.cap, d.kind, d.rate_obs, d.dist,
          np.ascontiguousarray(v.pos), v.area_waiting.astype(np.float64), d.uav_tasks,
          d.env_node_hz, sc, packed, noise, uniform, deterministic, out["obs"], out["state"], out["allowed"],
          out["active"], out["actions"], out["slot"])
    return out
