"""Actors: one interface, two bodies (model.md §10).

An actor decides one task: it maps a batch of decision observations (B, obs_dim) and a batch
of stored noise (B, noise_dim) to logits (B, n_dest, 1), one categorical over the
destinations (the trailing axis is the decision's: the masked categorical below works on
(B, D, K) and torch's CPU reductions over a middle axis are the fast ones). Both bodies end in
the same per-destination head (DestHead).

- ``MLPActor``: HARL's stochastic MLP policy (input LayerNorm, [Linear, act, LayerNorm] x 2,
  orthogonal init, output gain 0.01). noise_dim = 0.
- ``DiffusionActor``: encoder phi(o); latent z_K ~ N(0, I) (the stored noise, one per
  decision); K deterministic DDIM steps (VP schedule) of a denoiser D_theta(z_t, phi(o), t)
  that predicts the clean latent (Eq. 41) with a sinusoidal time embedding; decoder psi(z_0)
  -> features for the head. Given its noise the chain is deterministic, so the old and the new
  policy are compared on the same latent sample, and gradients flow through all K steps.

Each actor also hands out its weights as float32 arrays (`arrays()`), the form the compiled
acting (lain.marl.speed.compiled_acting) reads: the module that lays out the layers is the one
that unpacks them. The masked distribution helpers below are shared by the actors, the update
and acting.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from lain.decisions import layout_of
from lain.marl.speed.tanh import Tanh   # the actors' tanh: training and acting compute the same

__all__ = ["ActorOut", "Sizes", "MLPActor", "DiffusionActor", "DestHead", "MLPBase", "make_actor",
           "masked_probs", "slot_log_prob_and_entropy", "log_prob_and_entropy",
           "sample_actions", "draw_latents", "vp_alpha_bar", "Tanh", "ACTIVATIONS",
           "LOGIT_BOUND"]


ACTIVATIONS = {"tanh": Tanh, "relu": nn.ReLU, "sigmoid": nn.Sigmoid, "selu": nn.SELU,
               "leaky_relu": nn.LeakyReLU}


@dataclass
class ActorOut:
    logits: Tensor                  # (B, n_dest, 1), unmasked
    features: Tensor | None = None  # diffusion: the phi(o) term of D_theta's first layer
    time_h: Tensor | None = None    # diffusion: its time terms, (K, hidden)
    latent: Tensor | None = None    # diffusion: the denoised z_0 (B, latent_dim)


def _linear(n_in: int, n_out: int, gain: float) -> nn.Linear:
    layer = nn.Linear(n_in, n_out)
    nn.init.orthogonal_(layer.weight, gain=gain)
    nn.init.zeros_(layer.bias)
    return layer


def _np(x: Tensor) -> np.ndarray:
    """A tensor as a C-ordered float32 array (a 0-d tensor stays 0-d)."""
    return np.array(x.detach().cpu().numpy(), dtype=np.float32, order="C")


class MLPBase(nn.Sequential):
    """HARL's MLPBase: LayerNorm(input), then [Linear, act, LayerNorm] twice."""

    def __init__(self, n_in: int, hidden: int, activation: str):
        gain = nn.init.calculate_gain(activation)
        act = ACTIVATIONS[activation]
        layers: list[nn.Module] = [nn.LayerNorm(n_in)]
        for i in range(2):
            layers += [_linear(n_in if i == 0 else hidden, hidden, gain), act(),
                       nn.LayerNorm(hidden)]
        super().__init__(*layers)

    @torch.no_grad()
    def arrays(self) -> dict[str, np.ndarray]:
        """Its weights for the compiled forward pass: a Linear's weight transposed (in, out),
        the second one also as torch keeps it (out, in: `w2_t`)."""
        ln0, lin1, _, ln1, lin2, _, ln2 = self
        return dict(ln0_w=_np(ln0.weight), ln0_b=_np(ln0.bias), w1=_np(lin1.weight.t()),
                    b1=_np(lin1.bias), ln1_w=_np(ln1.weight), ln1_b=_np(ln1.bias),
                    w2=_np(lin2.weight.t()), b2=_np(lin2.bias), ln2_w=_np(ln2.weight),
                    ln2_b=_np(ln2.bias), w2_t=_np(lin2.weight))


class DestHead(nn.Module):
    """The logit of every destination from ONE set of weights:
        logits[:, d, 0] = w_2 . act(W_h h + W_g g_d + b_1) + b_2,
    h the actor's features (B, hidden), g_d destination d's row of the observation
    (lain.decisions: its link, queue, CPU and kind, or the derived features), followed by the
    observation's columns `task` (the task's size and time to deadline), so that one unit can
    weigh a destination's rate against the task's size directly, not only through h. Every
    destination's row trains the same weights: what makes a destination good is learned once,
    not once per destination index."""

    WIDTH = 32   # the per-destination layer: applied n_dest times per decision, kept narrow

    def __init__(self, hidden: int, n_dest: int, dest: slice, activation: str,
                 task: tuple[int, ...]):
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
        task = obs[..., list(self.task)].unsqueeze(-2).expand(*rows.shape[:-1], len(self.task))
        return torch.cat([rows, task], -1)

    def forward(self, h: Tensor, obs: Tensor) -> Tensor:
        z = self.act(self.h_in(h).unsqueeze(1) + self.f_in(self.dest_features(obs)))
        return self.out(z)                                         # (B, n_dest, 1)

    @torch.no_grad()
    def arrays(self) -> dict[str, np.ndarray]:
        return dict(h_w=_np(self.h_in.weight.t()), h_b=_np(self.h_in.bias),
                    f_w=_np(self.f_in.weight.t()), o_w=_np(self.out.weight[0]),
                    o_b=_np(self.out.bias[0]), h_w_t=_np(self.h_in.weight))


class MLPActor(nn.Module):
    noise_dim = 0

    def __init__(self, obs_dim: int, n_dest: int, hidden: int, activation: str, dest: slice,
                 task: tuple[int, ...]):
        super().__init__()
        self.n_dest, self.activation = n_dest, activation
        self.body = MLPBase(obs_dim, hidden, activation)
        self.obs_head = DestHead(hidden, n_dest, dest, activation, task)

    def forward(self, obs: Tensor, noise: Tensor | None = None) -> ActorOut:
        return ActorOut(self.obs_head(self.body(obs), obs))

    def aux_loss(self, out: ActorOut, target: Tensor, weight: Tensor,
                 generator: torch.Generator | None) -> Tensor:
        return out.logits.new_zeros(())

    def arrays(self) -> dict[str, np.ndarray]:
        """Its weights for the compiled forward pass (lain.marl.speed.compiled_acting)."""
        return {**self.body.arrays(), **self.obs_head.arrays()}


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

    def __init__(self, obs_dim: int, n_dest: int, hidden: int, activation: str,
                 latent_dim: int, steps: int, dest: slice, task: tuple[int, ...]):
        super().__init__()
        self.n_dest, self.noise_dim, self.steps = n_dest, latent_dim, steps
        self.activation = activation
        gain = nn.init.calculate_gain(activation)
        act = ACTIVATIONS[activation]
        self.act = act()
        self.encoder = MLPBase(obs_dim, hidden, activation)                     # phi
        self.time_mlp = nn.Sequential(_linear(self.TIME_DIM, hidden, gain), act(),
                                      _linear(hidden, hidden, gain))
        # D_theta(z_t, phi, t): first layer split into its three inputs so that the phi and t
        # terms are computed once per chain rather than once per step.
        self.d_z = _linear(latent_dim, hidden, gain)
        self.d_cond = nn.Linear(hidden, hidden, bias=False)
        nn.init.orthogonal_(self.d_cond.weight, gain=gain)
        self.d_hidden = _linear(hidden, hidden, gain)
        self.d_out = _linear(hidden, latent_dim, gain=1.0)
        head = DestHead(hidden, n_dest, dest, activation, task)   # drawn before psi's weights
        self.decoder = nn.Sequential(_linear(latent_dim, hidden, gain), act())       # psi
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
        feat = self.encoder(obs)
        cond = self.d_cond(feat)
        time_h = self.time_mlp(self.t_emb) + self.d_z.bias      # (K, hidden), shared by the batch
        z = noise                                            # z_K ~ N(0, I), stored in the rollout
        for i in reversed(range(self.steps)):
            z0 = self.denoise(z, cond + time_h[i])
            if i > 0:   # DDIM (eta = 0): back to t - 1 along the line through z_t and z_0
                a, b = self.ddim[i]
                z = (z * a).add_(z0, alpha=b)
        logits = self.obs_head(self.decoder(z0), obs)
        return ActorOut(logits, features=cond, time_h=time_h, latent=z0)

    def aux_loss(self, out: ActorOut, target: Tensor, weight: Tensor,
                 generator: torch.Generator | None) -> Tensor:
        """L_diff (Eq. 40) on a target that means something: the clean latent that the old
        policy decoded into the logits the taken action was drawn from, weighted per sample by
        its positive (normalised) advantage, so the prior is pulled towards latents of better
        than average actions. eps-prediction error via the implied eps of the z_0 head."""
        n = target.shape[0]
        i = torch.randint(0, self.steps, (n,), generator=generator).to(target.device)
        eps = torch.randn(target.shape, generator=generator).to(target.device)
        ab = self.abar[i][:, None]
        z_t = ab.sqrt() * target + (1 - ab).sqrt() * eps
        z0_hat = self.denoise(z_t, out.features + out.time_h[i])    # phi and t terms reused
        eps_hat = (z_t - ab.sqrt() * z0_hat) / (1 - ab).sqrt()
        return (weight * (eps - eps_hat).pow(2).mean(-1)).mean()

    @torch.no_grad()
    def arrays(self) -> dict[str, np.ndarray]:
        """Its weights for the compiled forward pass (lain.marl.speed.compiled_acting): the
        encoder as `MLPBase.arrays`; the time terms of D_theta's first layer with d_z's bias
        (K, hidden), once per snapshot; DDIM's step coefficients; psi; the head."""
        lin, own = (lambda m: _np(m.weight.t())), (lambda m: _np(m.weight))   # noqa: E731
        return {**self.encoder.arrays(), **self.obs_head.arrays(),
                "d_cond": lin(self.d_cond), "d_cond_t": own(self.d_cond),
                "time_h": _np(self.time_mlp(self.t_emb)) + _np(self.d_z.bias),
                "d_z": lin(self.d_z), "d_h": lin(self.d_hidden), "d_h_t": own(self.d_hidden),
                "d_hb": _np(self.d_hidden.bias), "d_out": lin(self.d_out),
                "d_out_t": own(self.d_out), "d_outb": _np(self.d_out.bias),
                "dec_w": lin(self.decoder[0]), "dec_b": _np(self.decoder[0].bias),
                "ddim_a": np.array([a for a, _ in self.ddim], np.float32),
                "ddim_b": np.array([b for _, b in self.ddim], np.float32)}


def make_actor(method: str, obs_dim: int, n_dest: int, hidden: int, activation: str,
               latent_dim: int, steps: int, dest: slice, task: tuple[int, ...]) -> nn.Module:
    """`dest`: where the destinations' rows sit in a decision's observation; `task`: the
    task's columns the head reads beside each row."""
    if method == "happo":
        return MLPActor(obs_dim, n_dest, hidden, activation, dest, task)
    if method == "dhappo":
        return DiffusionActor(obs_dim, n_dest, hidden, activation, latent_dim, steps, dest, task)
    raise ValueError(f"method: must be one of ('happo', 'dhappo'), got {method!r}")


@dataclass(frozen=True)
class Sizes:
    """Everything needed to rebuild the networks (stored in every checkpoint). An actor decides
    one task (lain.decisions); `k_pull` is the scenario's, what a policy checks it plays."""
    method: str
    n_agents: int
    obs_dim: int
    state_dim: int
    k_pull: int
    n_dest: int
    hidden: int
    activation: str
    latent_dim: int
    diffusion_steps: int
    observation: str = "paper"       # training.observation: paper | derived

    def layout(self) -> dict[str, slice]:
        return layout_of(self.observation, self.n_dest, self.n_agents)

    def task_columns(self) -> tuple[int, int]:
        """The task's size and time to deadline in a decision's observation, which the
        DestHead reads beside each destination's row."""
        task = self.layout()["task"]
        return (task.start + 1, task.start + 2)

    def make_actor(self) -> nn.Module:
        return make_actor(self.method, self.obs_dim, self.n_dest, self.hidden, self.activation,
                          self.latent_dim, self.diffusion_steps, self.layout()["dest"],
                          self.task_columns())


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


def draw_latents(generator: torch.Generator | None, n_substeps: int, n_envs: int,
                 n_agents: int, noise_dim: int) -> Tensor:
    """The diffusion latents z_K ~ N(0, I) of one slot's decisions, (J, E, U, noise_dim): a
    fresh draw for every decision (the paper's)."""
    return torch.randn(n_substeps, n_envs, n_agents, noise_dim, generator=generator)
