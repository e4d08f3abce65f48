"""tanh, one definition for the actors' training and their acting.

torch's CPU tanh is slow on AVX2 machines: 0.61 ms for 1024 x 128 floats on one core of this
project's machine B, against 0.31 ms for 2 sigmoid(2x) - 1 and 0.09 ms for the rational
approximation below compiled by numba (it was a quarter of D-HAPPO's update). So the actors
and the critic use `Tanh`: that approximation on float32 CPU tensors, torch's tanh on other
devices and dtypes, and tanh's own derivative 1 - y^2 backward. The acting fast path
(lain.marl.speed.compiled_acting) applies `tanh_in_place` (and `tanh_scalar` inside sigmoid and SELU):
training and acting compute the same tanh.
"""
from __future__ import annotations

import numpy as np
import torch
from numba import njit
from torch import Tensor, nn

__all__ = ["Tanh", "tanh_scalar", "tanh_into", "tanh_in_place"]

# vectorised and reassociated freely (fastmath): an approximation to begin with
KERNEL = dict(cache=True, fastmath=True, error_model="numpy")

# tanh(x) = x P(x^2) / Q(x^2) on [-c, c], saturated outside (the rational approximation of
# Eigen's float tanh): |error| < 4e-7 against the exact tanh (3.1e-7 the largest measured),
# like torch's within float32 rounding, and vectorisable, where libm's tanhf per element is not.
_TANH_C = np.float32(7.99881172180175781)
_P13, _P11, _P9, _P7, _P5, _P3, _P1 = (np.float32(c) for c in (
    -2.76076847742355e-16, 2.00018790482477e-13, -8.60467152213735e-11, 5.12229709037114e-08,
    1.48572235717979e-05, 6.37261928875436e-04, 4.89352455891786e-03))
_Q6, _Q4, _Q2, _Q0 = (np.float32(c) for c in (
    1.19825839466702e-06, 1.18534705686654e-04, 2.26843463243900e-03, 4.89352518554385e-03))


@njit(**KERNEL)
def tanh_scalar(v):
    v = min(max(v, -_TANH_C), _TANH_C)
    v2 = v * v
    p = ((((((_P13 * v2 + _P11) * v2 + _P9) * v2 + _P7) * v2 + _P5) * v2 + _P3) * v2 + _P1) * v
    return p / (((_Q6 * v2 + _Q4) * v2 + _Q2) * v2 + _Q0)


@njit(**KERNEL)
def tanh_into(x, out):
    """out[i] = tanh(x[i]) over contiguous 1-d float32 arrays."""
    for i in range(x.size):
        out[i] = tanh_scalar(x[i])


@njit(**KERNEL)
def tanh_in_place(x):
    """x[i] = tanh(x[i]) over a contiguous 1-d float32 array. Not tanh_into(x, x): given two
    arrays LLVM vectorises only after a runtime overlap check, which the same array fails, and
    the scalar loop it falls back to took 4.6x as long (2048 floats: 6.5 against 1.4 us, B)."""
    for i in range(x.size):
        x[i] = tanh_scalar(x[i])


class _CompiledTanh(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor) -> Tensor:
        if x.device.type == "cpu" and x.dtype == torch.float32:
            src = x.detach().contiguous()
            y = torch.empty_like(src)
            tanh_into(src.view(-1).numpy(), y.view(-1).numpy())
        else:
            y = torch.tanh(x.detach())
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx, grad: Tensor) -> Tensor:
        (y,) = ctx.saved_tensors
        return torch.ops.aten.tanh_backward(grad, y)


class Tanh(nn.Module):
    """The tanh activation (module docstring). No parameters, like nn.Tanh: checkpoints made
    with nn.Tanh load unchanged."""

    def forward(self, x: Tensor) -> Tensor:
        return _CompiledTanh.apply(x)
