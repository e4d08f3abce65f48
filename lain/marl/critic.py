"""The centralised V critic on the global state, HARL's value normaliser and value loss."""
from __future__ import annotations

import torch
from torch import Tensor, nn

from lain.marl.actors import MLPBase, _linear

__all__ = ["VCritic", "ValueNorm", "value_loss"]


class VCritic(nn.Module):
    """HARL's VNet: LayerNorm(state), [Linear, act, LayerNorm] x 2, Linear -> V (normalised).

    `heads=None`: the team's V, shape (...,); `heads=n_agents`: each agent's own V from the same
    body, shape (..., n_agents), for credit by each UAV's own reward (training.credit 'agent')."""

    def __init__(self, state_dim: int, hidden: int, activation: str, heads: int | None = None):
        super().__init__()
        self.heads = heads
        self.body = MLPBase(state_dim, hidden, activation)
        self.out = _linear(hidden, heads or 1, gain=1.0)

    def forward(self, state: Tensor) -> Tensor:
        v = self.out(self.body(state))
        return v.squeeze(-1) if self.heads is None else v


class ValueNorm(nn.Module):
    """Running mean / variance of the returns (HARL's ValueNorm: beta 0.99999, debiased).
    The critic predicts normalised values; GAE works on denormalised ones."""

    def __init__(self, beta: float = 0.99999, epsilon: float = 1e-5):
        super().__init__()
        self.beta, self.epsilon = beta, epsilon
        self.register_buffer("mean", torch.zeros(()))
        self.register_buffer("mean_sq", torch.zeros(()))
        self.register_buffer("debias", torch.zeros(()))

    def _stats(self) -> tuple[Tensor, Tensor]:
        d = self.debias.clamp(min=self.epsilon)
        mean, mean_sq = self.mean / d, self.mean_sq / d
        return mean, (mean_sq - mean ** 2).clamp(min=1e-2)

    @torch.no_grad()
    def update(self, x: Tensor) -> None:
        b = self.beta
        self.mean.mul_(b).add_(x.mean() * (1 - b))
        self.mean_sq.mul_(b).add_((x ** 2).mean() * (1 - b))
        self.debias.mul_(b).add_(1 - b)

    def normalize(self, x: Tensor) -> Tensor:
        mean, var = self._stats()
        return (x - mean) / var.sqrt()

    def denormalize(self, x: Tensor) -> Tensor:
        mean, var = self._stats()
        return x * var.sqrt() + mean


def huber(err: Tensor, delta: float) -> Tensor:
    a = err.abs()
    return torch.where(a <= delta, 0.5 * err ** 2, delta * (a - 0.5 * delta))


def value_loss(values: Tensor, old_values: Tensor, target: Tensor, clip: float,
               huber_delta: float) -> Tensor:
    """HARL's critic loss: Huber error, and the larger of the clipped and unclipped losses, the
    clipped prediction staying within `clip` of the value predicted at collection time."""
    clipped = old_values + (values - old_values).clamp(-clip, clip)
    loss = torch.max(huber(target - values, huber_delta), huber(target - clipped, huber_delta))
    return loss.mean()
