"""A module's parameters as views into one flat tensor, and their gradients into one flat grad.

With ~10-20 small tensors per network, torch's Adam, gradient clipping and zeroing then cost
one kernel each instead of one per tensor: on the CPU, at minibatch 128, that per-tensor overhead was a third of
an actor step. The module keeps working as usual (forward, state_dict, load_state_dict), but its
parameters' .grad must stay allocated: zero them with `zero_grad()` here, never set_to_none.
"""
from __future__ import annotations

import torch
from torch import Tensor, nn

__all__ = ["FlatParams"]


class FlatParams:
    def __init__(self, module: nn.Module):
        params = list(module.parameters())
        ref = params[0]
        n = sum(p.numel() for p in params)
        self.param = nn.Parameter(torch.empty(n, dtype=ref.dtype, device=ref.device))
        self.param.grad = torch.zeros_like(self.param)
        i = 0
        with torch.no_grad():
            for p in params:
                k = p.numel()
                self.param[i:i + k].copy_(p.reshape(-1))
                p.data = self.param.data[i:i + k].view_as(p)
                # backward accumulates in place into an existing .grad: into the flat grad
                p.grad = self.param.grad[i:i + k].view_as(p)
                i += k

    def zero_grad(self) -> None:
        self.param.grad.zero_()

    def clip_grad_norm(self, max_norm: float) -> Tensor:
        return nn.utils.clip_grad_norm_([self.param], max_norm)
