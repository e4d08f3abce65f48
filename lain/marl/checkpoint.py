"""checkpoint.pt: atomic writes, checked reads.

A checkpoint is a plain dict (tensors, numbers, strings, lists) loadable with
``torch.load(weights_only=True)``: no pickled code. It is written to a temporary file in the same
folder, flushed to disk, then renamed over the old one, so an interrupted save leaves the previous
checkpoint intact.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import torch

__all__ = ["FORMAT", "CheckpointError", "save_checkpoint", "read_checkpoint"]

FORMAT = "lain.marl.checkpoint/1"


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read, or that belongs to another run or scenario."""


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        torch.save({"format": FORMAT, **payload}, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many kinds for truncated / foreign files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc}); "
                              "delete it to start the run over") from None
    if not isinstance(ck, dict) or ck.get("format") != FORMAT:
        found = ck.get("format") if isinstance(ck, dict) else type(ck).__name__
        raise CheckpointError(f"{path}: not a {FORMAT} checkpoint (found {found!r})")
    return ck
