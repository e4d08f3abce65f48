"""Actors: one interface, two bodies (model.md §10).

An actor maps a batch of observations (B, obs_dim) and a batch of stored noise (B, noise_dim) to
logits laid out (B, n_dest, k_pull): one categorical over destinations per pulled-task slot. The
destination axis is the middle one on purpose: torch's CPU reductions over a short innermost axis
(9 destinations) are an order of magnitude slower than over a middle one.

- ``MLPActor``: HARL's stochastic MLP policy (input LayerNorm, [Linear, act, LayerNorm] x 2,
  orthogonal init, output gain 0.01). noise_dim = 0.
- ``DiffusionActor``: encoder phi(o); latent z_K ~ N(0, I) (the stored noise); K deterministic
  DDIM steps (VP schedule) of a denoiser D_theta(z_t, phi(o), t) that predicts the clean latent
  (Eq. 41) with a sinusoidal time embedding; decoder psi(z_0) -> logits. Given its noise the chain
  is deterministic, so the old and the new policy are compared on the same latent sample, and
  gradients flow through all K steps.

The masked distribution helpers below are shared by both actors, the update and the evaluator.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from lain.marl.tanh import Tanh   # the actors' tanh: training and acting compute the same

__all__ = ["ActorOut", "MLPActor", "DiffusionActor", "SlotHead", "DestHead", "LogScale",
           "make_actor",
           "masked_probs",
           "slot_log_prob_and_entropy", "log_prob_and_entropy", "sample_actions", "act_all",
           "draw_latents", "LATENT_SHARES",
           "StackedActors",
           "vp_alpha_bar", "Tanh", "ACTIVATIONS"]


ACTIVATIONS = {"tanh": Tanh, "relu": nn.ReLU, "sigmoid": nn.Sigmoid, "selu": nn.SELU,
               "leaky_relu": nn.LeakyReLU}


@dataclass
class ActorOut:
    logits: Tensor                  # (B, n_dest, k_pull), unmasked
    features: Tensor | None = None  # diffusion: the phi(o) term of D_theta's first layer
    time_h: Tensor | None = None    # diffusion: its time terms, (K, hidden)
    latent: Tensor | None = None    # diffusion: the denoised z_0 (B, latent_dim)


def _linear(n_in: int, n_out: int, gain: float) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


class LogScale(nn.Module):
    """A fixed input transform (training.input_scale 'log'): columns `cols` of the input read as
    ln(1 + x / unit) / ln(1 + 1 / unit), the others as they are. The divisor keeps the inputs
    at the linear scale's size (0 -> 0, the quantity's reference 1 -> 1, ten times it ~1.5):
    read raw, logs up to ~7 saturated the DestHead's tanh units, which take the rows without a
    LayerNorm. No weights: rebuilt from the checkpoint's sizes (lain.decisions.log_columns), so
    a state dict does not change with it."""

    def __init__(self, cols, units):
        super().__init__()
        units = torch.as_tensor(units, dtype=torch.float32)
        self.register_buffer("cols", torch.as_tensor(cols, dtype=torch.long), persistent=False)
        self.register_buffer("units", units, persistent=False)
        self.register_buffer("gains", 1.0 / torch.log1p(1.0 / units), persistent=False)

    def forward(self, x: Tensor) -> Tensor:
        y = x.clone()
        y[..., self.cols] = torch.log1p(x[..., self.cols] / self.units) * self.gains
        return y


def _inputs(scale: LogScale | None) -> nn.Module:
    return nn.Identity() if scale is None else scale


def _mlp(n_in: int, hidden: int, activation: str, layer_norm: bool = True) -> nn.Sequential:
    """HARL's MLPBase: LayerNorm(input), then [Linear, act, LayerNorm] twice."""
    gain = nn.init.calculate_gain(activation)
    act = ACTIVATIONS[activation]
    layers: list[nn.Module] = [nn.LayerNorm(n_in)] if layer_norm else []
    for i in range(2):
        layers += [_linear(n_in if i == 0 else hidden, hidden, gain), act(), nn.LayerNorm(hidden)]
    return nn.Sequential(*layers)


class SlotHead(nn.Module):
    """The logits of every task slot from ONE set of weights (training.actor_head: shared):
        logits[:, :, k] = W_2 act(W_h h + W_f f_k + b_1) + b_2,
    h the actor's features (B, hidden), f_k = (present, size, slack, k / k_pull) slot k's task
    read from the observation. Every slot's experience then trains the same weights, where
    the per-slot head (a Linear to n_dest * k_pull) learns each slot's mapping on its own."""

    def __init__(self, hidden: int, n_dest: int, k_pull: int, slots: tuple[slice, ...],
                 activation: str):
        super().__init__()
        gain = nn.init.calculate_gain(activation)
        self.n_dest, self.k_pull, self.slots = n_dest, k_pull, slots
        self.h_in = _linear(hidden, hidden, gain)
        self.f_in = nn.Linear(len(slots) + 1, hidden, bias=False)
        nn.init.orthogonal_(self.f_in.weight, gain=gain)
        self.act = ACTIVATIONS[activation]()
        self.out = _linear(hidden, n_dest, gain=0.01)             # HARL: near-uniform at start
        self.register_buffer("position", torch.arange(k_pull, dtype=torch.float32) / k_pull,
                             persistent=False)

    def slot_features(self, obs: Tensor) -> Tensor:
        """(..., k_pull, n_slot_features + 1) from observations (..., obs_dim)."""
        pos = self.position.expand(*obs.shape[:-1], self.k_pull)
        return torch.stack([obs[..., s] for s in self.slots] + [pos], dim=-1)

    def forward(self, h: Tensor, obs: Tensor) -> Tensor:
        z = self.act(self.h_in(h).unsqueeze(1) + self.f_in(self.slot_features(obs)))
        return self.out(z).transpose(1, 2).contiguous()            # (B, n_dest, k_pull)


class DestHead(nn.Module):
    """The logit of every destination from ONE set of weights (training.decision: task; one
    decision, k_pull = 1):
        logits[:, d, 0] = w_2 . act(W_h h + W_g g_d + b_1) + b_2,
    h the actor's features (B, hidden), g_d destination d's features read from the observation
    (lain.decisions.DEST_FEATURES: its upload, wait, compute, slack, admissibility, energy and
    kind), followed by the observation's columns `task` (training.dest_inputs 'row_task': the
    task's size and time to deadline), so that one unit can weigh a destination's rate against
    the task's size directly, not only through h. Every destination's row trains the same
    weights: what makes a destination good is learned once, not once per destination index."""

    WIDTH = 32   # the per-destination layer: applied n_dest times per decision, kept narrow

    def __init__(self, hidden: int, n_dest: int, dest: slice, activation: str,
                 task: tuple[int, ...] = ()):
        super().__init__()
        gain = nn.init.calculate_gain(activation)
        self.n_dest, self.dest, self.task = n_dest, dest, tuple(task)
        self.n_features = (dest.stop - dest.start) // n_dest
        self.h_in = _linear(hidden, self.WIDTH, gain)
        self.f_in = nn.Linear(self.n_features + len(self.task), self.WIDTH, bias=False)
        nn.init.orthogonal_(self.f_in.weight, gain=gain)
        self.act = ACTIVATIONS[activation]()
        self.out = _linear(self.WIDTH, 1, gain=0.01)              # HARL: near-uniform at start

    def dest_features(self, obs: Tensor) -> Tensor:
        """(..., n_dest, n_features + len(task)) from observations (..., obs_dim)."""
        rows = obs[..., self.dest].unflatten(-1, (self.n_dest, self.n_features))
        if not self.task:
            return rows
        task = obs[..., list(self.task)].unsqueeze(-2).expand(*rows.shape[:-1], len(self.task))
        return torch.cat([rows, task], -1)

    def forward(self, h: Tensor, obs: Tensor) -> Tensor:
        z = self.act(self.h_in(h).unsqueeze(1) + self.f_in(self.dest_features(obs)))
        return self.out(z)                                         # (B, n_dest, 1)


def _obs_head(hidden: int, n_dest: int, k_pull: int, activation: str, slots, dest, task=()
              ) -> nn.Module | None:
    """The head that reads the observation besides the body's features: SlotHead (`slots`),
    DestHead (`dest`, one decision; `task`: the task's columns it also reads), or None (a
    plain Linear head)."""
    if dest is not None:
        if k_pull != 1:
            raise ValueError(f"DestHead: one decision per sample (k_pull 1), got {k_pull}")
        return DestHead(hidden, n_dest, dest, activation, task)
    if slots is not None:
        return SlotHead(hidden, n_dest, k_pull, slots, activation)
    return None


class MLPActor(nn.Module):
    noise_dim = 0

    def __init__(self, obs_dim: int, k_pull: int, n_dest: int, hidden: int, activation: str,
                 slots: tuple[slice, ...] | None = None, dest: slice | None = None,
                 task: tuple[int, ...] = (), scale: LogScale | None = None):
        super().__init__()
        self.k_pull, self.n_dest = k_pull, n_dest
        self.inputs = _inputs(scale)        # body and head read the observation through it
        self.body = _mlp(obs_dim, hidden, activation)
        head = _obs_head(hidden, n_dest, k_pull, activation, slots, dest, task)
        if head is None:
            self.head = _linear(hidden, n_dest * k_pull, gain=0.01)   # HARL: near-uniform at start
        else:
            self.obs_head = head

    def forward(self, obs: Tensor, noise: Tensor | None = None) -> ActorOut:
        obs = self.inputs(obs)
        h = self.body(obs)
        if hasattr(self, "obs_head"):
            return ActorOut(self.obs_head(h, obs))
        return ActorOut(self.head(h).view(-1, self.n_dest, self.k_pull))

    def aux_loss(self, out: ActorOut, target: Tensor, weight: Tensor,
                 generator: torch.Generator | None) -> Tensor:
        return out.logits.new_zeros(())


def vp_alpha_bar(steps: int, beta_min: float = 0.1, beta_max: float = 10.0) -> Tensor:
    """abar_1..abar_K (float64) of the discrete variance-preserving schedule of diffusion
    policies (Diffusion-QL, Wang et al. 2023): for K = 5, abar_K = 0.006, so z_K ~ N(0, I)."""
    t = torch.arange(1, steps + 1, dtype=torch.float64)
    alpha = torch.exp(-beta_min / steps - 0.5 * (beta_max - beta_min) * (2 * t - 1) / steps ** 2)
    return torch.cumprod(alpha, 0)


def sinusoidal(t: Tensor, dim: int) -> Tensor:
    """Transformer-style sinusoidal embedding of the diffusion step t (DDPM's time input)."""
    half = dim // 2
    i = torch.arange(half, dtype=torch.float32)
    freq = torch.exp(-math.log(10000.0) * i / max(half - 1, 1))
    arg = t.float()[:, None] * freq[None, :]
    return torch.cat([arg.sin(), arg.cos()], dim=-1)


class DiffusionActor(nn.Module):
    TIME_DIM = 16

    def __init__(self, obs_dim: int, k_pull: int, n_dest: int, hidden: int, activation: str,
                 latent_dim: int, steps: int, slots: tuple[slice, ...] | None = None,
                 dest: slice | None = None, task: tuple[int, ...] = (),
                 scale: LogScale | None = None):
        super().__init__()
        self.k_pull, self.n_dest, self.noise_dim, self.steps = k_pull, n_dest, latent_dim, steps
        self.inputs = _inputs(scale)
        gain = nn.init.calculate_gain(activation)
        act = ACTIVATIONS[activation]
        self.act = act()
        self.encoder = _mlp(obs_dim, hidden, activation)                       # phi
        self.time_mlp = nn.Sequential(_linear(self.TIME_DIM, hidden, gain), act(),
                                      _linear(hidden, hidden, gain))
        # D_theta(z_t, phi, t): first layer split into its three inputs so that the phi and t
        # terms are computed once per chain rather than once per step.
        self.d_z = _linear(latent_dim, hidden, gain)
        self.d_cond = nn.Linear(hidden, hidden, bias=False)
        nn.init.orthogonal_(self.d_cond.weight, gain=gain)
        self.d_hidden = _linear(hidden, hidden, gain)
        self.d_out = _linear(hidden, latent_dim, gain=1.0)
        head = _obs_head(hidden, n_dest, k_pull, activation, slots, dest, task)
        if head is None:                                                               # psi
            self.decoder = nn.Sequential(_linear(latent_dim, hidden, gain), act(),
                                         _linear(hidden, n_dest * k_pull, gain=0.01))
        else:   # psi(z_0) -> features, then the head with each slot's task or destination's row
            self.decoder = nn.Sequential(_linear(latent_dim, hidden, gain), act())
            self.obs_head = head
        abar = vp_alpha_bar(steps)
        self.register_buffer("abar", abar.float(), persistent=False)
        self.register_buffer("t_emb", sinusoidal(torch.arange(1, steps + 1), self.TIME_DIM),
                             persistent=False)
        # DDIM step i -> i - 1 as z' = a_i z + b_i z0_hat (eps_hat eliminated), plain floats so
        # the chain costs two tensor ops per step.
        prev = torch.cat([torch.ones(1, dtype=torch.float64), abar[:-1]])
        a_i = ((1 - prev) / (1 - abar)).sqrt()
        self.ddim = [(float(x), float(y)) for x, y in zip(a_i, prev.sqrt() - a_i * abar.sqrt())]

    def denoise(self, z: Tensor, cond_t: Tensor) -> Tensor:
        """D_theta(z_t, phi(o), t): the predicted clean latent z_0 (Eq. 41). cond_t holds the
        phi(o) and time-embedding terms of the first layer (B, hidden)."""
        h = self.act(torch.addmm(cond_t, z, self.d_z.weight.t()))
        return self.d_out(self.act(self.d_hidden(h)))

    def forward(self, obs: Tensor, noise: Tensor) -> ActorOut:
        obs = self.inputs(obs)
        feat = self.encoder(obs)
        cond = self.d_cond(feat)
        time_h = self.time_mlp(self.t_emb) + self.d_z.bias      # (K, hidden), shared by the batch
        z = noise                                            # z_K ~ N(0, I), stored in the rollout
        for i in reversed(range(self.steps)):
            z0 = self.denoise(z, cond + time_h[i])
            if i > 0:   # DDIM (eta = 0): back to t - 1 along the line through z_t and z_0
                a, b = self.ddim[i]
                z = (z * a).add_(z0, alpha=b)
        if hasattr(self, "obs_head"):
            logits = self.obs_head(self.decoder(z0), obs)
        else:
            logits = self.decoder(z0).view(-1, self.n_dest, self.k_pull)
        return ActorOut(logits, features=cond, time_h=time_h, latent=z0)

    def aux_loss(self, out: ActorOut, target: Tensor, weight: Tensor,
                 generator: torch.Generator | None) -> Tensor:
        """L_diff (Eq. 40) on a target that means something: the clean latent that the old
        policy decoded into the logits the taken action was drawn from, weighted per sample by
        its positive (normalised) advantage, so the prior is pulled towards latents of better
        than average joint actions. eps-prediction error via the implied eps of the z_0 head."""
        n = target.shape[0]
        i = torch.randint(0, self.steps, (n,), generator=generator).to(target.device)
        eps = torch.randn(target.shape, generator=generator).to(target.device)
        ab = self.abar[i][:, None]
        z_t = ab.sqrt() * target + (1 - ab).sqrt() * eps
        z0_hat = self.denoise(z_t, out.features + out.time_h[i])    # phi and t terms reused
        eps_hat = (z_t - ab.sqrt() * z0_hat) / (1 - ab).sqrt()
        return (weight * (eps - eps_hat).pow(2).mean(-1)).mean()


def make_actor(method: str, obs_dim: int, k_pull: int, n_dest: int, hidden: int,
               activation: str, latent_dim: int, steps: int,
               slots: tuple[slice, ...] | None = None, dest: slice | None = None,
               task: tuple[int, ...] = (), scale: LogScale | None = None) -> nn.Module:
    """`slots`: where each task slot's features sit in the observation (present, size, slack),
    for the shared head (training.actor_head: shared); `dest`: where the destinations' rows
    sit, for the per-task decision's DestHead (training.decision: task), `task` the task's
    columns it also reads; neither: the per-slot head. `scale`: the input transform
    (training.input_scale 'log'), None for the observation as it is."""
    if method == "happo":
        return MLPActor(obs_dim, k_pull, n_dest, hidden, activation, slots, dest, task, scale)
    if method == "dhappo":
        return DiffusionActor(obs_dim, k_pull, n_dest, hidden, activation, latent_dim, steps,
                              slots, dest, task, scale)
    raise ValueError(f"method: must be one of ('happo', 'dhappo'), got {method!r}")


# --- the masked categorical, one per task slot ----------------------------------------------
LOGIT_BOUND = 30.0   # |logit| <= 30: probability ratios up to e^60 within a slot, and exp()
                     # can neither overflow nor underflow, so no max-subtraction is needed


class _MaskedCategorical(torch.autograd.Function):
    """Per task slot: log-prob of the taken destination and entropy, masked destinations at
    probability exactly 0 (exp() multiplied by the 0/1 mask). Logits are clamped to
    +-LOGIT_BOUND in the forward pass only (straight-through: the bound is a numerical guard, not
    part of the model). Analytic backward: autograd through these ~12 elementwise ops cost 3x
    more on CPU at these sizes."""

    @staticmethod
    def forward(ctx, logits: Tensor, allowed: Tensor, actions: Tensor) -> tuple[Tensor, Tensor]:
        z = logits.clamp(-LOGIT_BOUND, LOGIT_BOUND)
        e = z.exp().mul_(allowed)                             # (B, D, K)
        s = e.sum(1)                                          # (B, K)
        log_s = s.log()
        p = e.div_(s.unsqueeze(1))
        taken = z.gather(1, actions.unsqueeze(1)).squeeze(1) - log_s
        ent = log_s - (p * z).sum(1)                          # -sum p log p, log p = z - log s
        ctx.save_for_backward(z, p, log_s, ent, actions)
        return taken, ent

    @staticmethod
    def backward(ctx, g_taken: Tensor | None, g_ent: Tensor | None):
        z, p, log_s, ent, actions = ctx.saved_tensors
        g_taken = torch.zeros_like(ent) if g_taken is None else g_taken
        g_ent = torch.zeros_like(ent) if g_ent is None else g_ent
        # d taken / d z_j = 1[j = a] - p_j;  d ent / d z_j = -p_j (z_j - log s + ent)
        c = g_taken + (ent - log_s) * g_ent
        grad = torch.addcmul(c.unsqueeze(1), z, g_ent.unsqueeze(1)).mul_(p).neg_()
        grad.scatter_add_(1, actions.unsqueeze(1), g_taken.unsqueeze(1))
        return grad, None, None


def masked_probs(logits: Tensor, allowed: Tensor) -> Tensor:
    """(B, D, K) probabilities of every destination, exactly 0 where masked."""
    e = logits.clamp(-LOGIT_BOUND, LOGIT_BOUND).exp() * allowed.to(logits.dtype)
    return e / e.sum(1, keepdim=True)


def slot_log_prob_and_entropy(logits: Tensor, allowed: Tensor, actions: Tensor
                              ) -> tuple[Tensor, Tensor]:
    """(B, K) log-prob of the taken destination and (B, K) entropy, per task slot.
    allowed: 0/1 (B, D, K), at least one destination allowed per slot; the taken destinations
    must be allowed ones (the log-prob of a masked destination is not -inf but meaningless)."""
    return _MaskedCategorical.apply(logits, allowed.to(logits.dtype), actions)


def log_prob_and_entropy(logits: Tensor, allowed: Tensor, actions: Tensor,
                         active: Tensor) -> tuple[Tensor, Tensor]:
    """Per sample: log-prob of its joint action and entropy of its joint distribution, both
    summed over the ACTIVE task slots only (empty slots are not decisions)."""
    taken, ent = slot_log_prob_and_entropy(logits, allowed, actions)
    return (taken * active).sum(-1), (ent * active).sum(-1)


def sample_actions(logits: Tensor, allowed: Tensor, generator: torch.Generator | None,
                   deterministic: bool = False, uniform: Tensor | None = None) -> Tensor:
    """(B, K) destinations drawn from the masked categoricals (or their modes).

    Inverse-CDF sampling: one uniform per slot (Gumbel-max would need one per destination); the
    first destination whose cumulative weight exceeds u * total. A masked destination adds 0
    to the cumulative sum, so it can never be the first to exceed it. `uniform` (B, K): the
    draws to use (default: drawn here from `generator`)."""
    allowed = allowed.bool()
    if deterministic:
        # max().indices: an order of magnitude faster than argmax() over a middle axis on CPU
        return torch.where(allowed, logits, float("-inf")).max(1).indices
    cum = (logits.clamp(-LOGIT_BOUND, LOGIT_BOUND).exp() * allowed).cumsum(1)   # (B, D, K)
    total = cum[:, -1]
    u = (torch.rand(total.shape, generator=generator) if uniform is None
         else uniform.reshape(total.shape)).to(logits.device)
    # strictly below the total even where u * total rounds up to it
    thr = torch.minimum(u * total, torch.nextafter(total, torch.zeros_like(total)))
    return (cum <= thr.unsqueeze(1)).sum(1)


# --- every agent's actor in one batched pass (acting only) --------------------------------------
class _Stacked:
    """Layer-by-layer copies of U modules of the same shape, applied to (U, B, n) at once with
    batched matmuls. One op per layer instead of one per layer and agent: torch's per-op
    overhead, not arithmetic, is what acting costs at these batch sizes."""

    def __init__(self, modules: list[nn.Module]):
        first = modules[0]
        if isinstance(first, nn.Linear):
            self.kind = "linear"
            self.w = torch.stack([m.weight.t() for m in modules])                   # (U, in, out)
            self.b = None if first.bias is None else torch.stack([m.bias for m in modules])[:, None]
        elif isinstance(first, nn.LayerNorm):
            self.kind, self.shape, self.eps = "norm", first.normalized_shape, first.eps
            self.w = torch.stack([m.weight for m in modules])[:, None]              # (U, 1, n)
            self.b = torch.stack([m.bias for m in modules])[:, None]
        elif isinstance(first, (SlotHead, DestHead)):
            self.kind = "slot_head" if isinstance(first, SlotHead) else "dest_head"
            self.head = first
            self.h_in, self.out = _Stacked([m.h_in for m in modules]), _Stacked([m.out for m in modules])
            self.f_in = torch.stack([m.f_in.weight.t() for m in modules])           # (U, F, W)
        elif isinstance(first, nn.Sequential):
            self.kind = "seq"
            self.parts = [_Stacked([m[i] for m in modules]) for i in range(len(first))]
        else:                                       # an activation: the same for every agent
            self.kind, self.fn = "elementwise", first

    def __call__(self, x: Tensor, obs: Tensor | None = None) -> Tensor:
        if self.kind == "dest_head":     # x (U, E, hidden), obs (U, E, obs_dim) -> (U, E, 1, D)
            U, E = x.shape[:2]
            D = self.head.n_dest
            g = self.head.dest_features(obs).reshape(U, E * D, -1)               # (U, E D, F)
            z = torch.bmm(g, self.f_in).view(U, E, D, -1)
            z = self.head.act(z + self.h_in(x).unsqueeze(2)).view(U, E * D, -1)
            return self.out(z).view(U, E, 1, D)
        if self.kind == "slot_head":     # x (U, E, hidden), obs (U, E, obs_dim) -> (U, E, K, D)
            U, E = x.shape[:2]
            f = self.head.slot_features(obs).reshape(U, -1, self.f_in.shape[1])   # (U, E K, F)
            z = torch.bmm(f, self.f_in).view(U, E, self.head.k_pull, -1)
            z = self.head.act(z + self.h_in(x).unsqueeze(2)).view(U, E * self.head.k_pull, -1)
            return self.out(z).view(U, E, self.head.k_pull, -1)
        if self.kind == "linear":
            return torch.bmm(x, self.w) if self.b is None else torch.baddbmm(self.b, x, self.w)
        if self.kind == "norm":
            return torch.addcmul(self.b, nn.functional.layer_norm(x, self.shape, eps=self.eps),
                                 self.w)
        if self.kind == "seq":
            for part in self.parts:
                x = part(x)
            return x
        return self.fn(x)


class StackedActors:
    """The U actors' forward pass for acting, batched over agents: logits (E, U, D, K) from obs
    (E, U, obs_dim) and noise (E, U, noise_dim). A snapshot of the weights: build a new one
    after the actors change (HAPPO does so after every update). Same outputs as calling each
    actor on its own, up to float rounding (tested)."""

    @torch.no_grad()
    def __init__(self, actors):
        actors = list(actors)
        first = actors[0]
        self.n_agents, self.noise_dim = len(actors), first.noise_dim
        self.n_dest, self.k_pull = first.n_dest, first.k_pull
        self.inputs = first.inputs          # the same fixed transform for every agent
        self.device = next(first.parameters()).device
        part = lambda name: _Stacked([getattr(a, name) for a in actors])   # noqa: E731
        if isinstance(first, DiffusionActor):
            self.diffusion, self.steps, self.ddim, self.act = True, first.steps, first.ddim, first.act
            self.encoder, self.d_cond, self.d_z, self.d_hidden, self.d_out, self.decoder = (
                part(n) for n in ("encoder", "d_cond", "d_z", "d_hidden", "d_out", "decoder"))
            # the time terms do not depend on the observation: once per snapshot (U, K, hidden)
            t_emb = first.t_emb.expand(len(actors), *first.t_emb.shape)
            self.time_h = part("time_mlp")(t_emb) + self.d_z.b
            self.d_z.b = None
        else:
            self.diffusion = False
            self.body = part("body")
        self.obs_head = part("obs_head") if hasattr(first, "obs_head") else None
        if self.obs_head is None and not self.diffusion:
            self.head = part("head")

    @torch.no_grad()
    def logits(self, obs: Tensor, noise: Tensor) -> Tensor:
        x = self.inputs(obs.transpose(0, 1))                     # (U, E, obs_dim)
        E = obs.shape[0]
        if not self.diffusion:
            h = self.body(x)
            if self.obs_head is not None:
                return self.obs_head(h, x).permute(1, 0, 3, 2)    # (E, U, D, K)
            out = self.head(h)
        else:
            cond = self.d_cond(self.encoder(x))                  # (U, E, hidden)
            z = noise.transpose(0, 1)
            for i in reversed(range(self.steps)):
                h = self.act(self.d_z(z) + (cond + self.time_h[:, i:i + 1]))
                z0 = self.d_out(self.act(self.d_hidden(h)))
                if i > 0:
                    a, b = self.ddim[i]
                    z = (z * a).add_(z0, alpha=b)
            out = self.decoder(z0)
            if self.obs_head is not None:
                return self.obs_head(out, x).permute(1, 0, 3, 2)
        return out.view(self.n_agents, E, self.n_dest, self.k_pull).transpose(0, 1)


LATENT_SHARES = ("decision", "agent", "team")


def draw_latents(generator: torch.Generator | None, n_substeps: int, n_envs: int,
                 n_agents: int, noise_dim: int, share: str = "decision") -> Tensor:
    """The diffusion latents z_K ~ N(0, I) of one slot's decisions, (J, E, U, noise_dim)
    (training.latent_share): `decision` draws every one afresh; `agent` one per (env, agent),
    shared by its J decisions of the slot; `team` one per env, shared by every agent's. A
    shared latent is drawn once and repeated, so fewer numbers are taken from `generator`;
    `decision` takes exactly what a (J, E, U, noise_dim) draw takes."""
    if share not in LATENT_SHARES:
        raise ValueError(f"latent_share: must be one of {LATENT_SHARES}, got {share!r}")
    if share == "decision":
        return torch.randn(n_substeps, n_envs, n_agents, noise_dim, generator=generator)
    who = n_agents if share == "agent" else 1
    z = torch.randn(1, n_envs, who, noise_dim, generator=generator)
    return z.expand(n_substeps, n_envs, n_agents, noise_dim).contiguous()


@torch.no_grad()
def act_all(actors, obs: Tensor, allowed: Tensor, generator: torch.Generator | None,
            deterministic: bool = False, noise: Tensor | None = None,
            uniform: Tensor | None = None, latent_share: str = "decision"
            ) -> tuple[Tensor, Tensor]:
    """Every agent's own actor on its own observation (`actors`: the actors, or a
    StackedActors snapshot of them, which saves rebuilding it on every call).

    obs (E, U, obs_dim), allowed (E, U, n_dest, k_pull) -> actions (E, U, k_pull) and the noise
    they were drawn with (E, U, noise_dim). Deterministic: argmax under the mask and, for the
    diffusion actor, the prior's mode z_K = 0 as the latent. Random draws come from `generator`
    on the CPU, so a run is reproducible whatever the device; or pass them: `noise` (E, U,
    noise_dim) and `uniform` (E, U, k_pull) (the per-task decisions draw a slot's at once,
    lain.marl.fast.slot_draws). `latent_share`: one call is one slot of per-slot decisions,
    so `decision` and `agent` both draw a latent per agent; `team` one per env for all agents.
    """
    stacked = actors if isinstance(actors, StackedActors) else StackedActors(actors)
    E, U = obs.shape[:2]
    if noise is None:
        noise = torch.zeros(E, U, stacked.noise_dim)
        if stacked.noise_dim and not deterministic:
            noise = draw_latents(generator, 1, E, U, stacked.noise_dim, latent_share)[0]
    device = stacked.device
    noise, obs, allowed = noise.to(device), obs.to(device), allowed.to(device)
    logits = stacked.logits(obs, noise)                          # (E, U, D, K)
    flat = lambda x: x.reshape(E * U, *x.shape[2:])              # noqa: E731
    actions = sample_actions(flat(logits), flat(allowed), generator, deterministic,
                             None if uniform is None else flat(uniform))
    return actions.view(E, U, -1), noise
