"""checkpoint.pt: atomic writes, checked reads.

A checkpoint is a plain dict (tensors, numbers, strings, lists) loadable with
``torch.load(weights_only=True)``: no pickled code. It is written with lain.atomic, so an
interrupted save (or a full disk) leaves the previous checkpoint intact. It carries a sha256
digest of its content, checked on reading: torch.load does not check the zip archive's CRCs, so
a damaged byte in tensor data would otherwise load silently.
"""
from __future__ import annotations

import hashlib
import io
from pathlib import Path
from typing import Any

import torch

from lain.atomic import write_bytes

__all__ = ["FORMAT", "CheckpointError", "save_checkpoint", "read_checkpoint", "digest"]

FORMAT = "lain.marl.checkpoint/2"
STAMPS = ("format", "digest")            # what save_checkpoint adds to a payload


class CheckpointError(RuntimeError):
    """A checkpoint that cannot be read, or that belongs to another run or scenario."""


def _feed(h, value: Any) -> None:
    """Hash `value` in a fixed order: dict keys sorted, tensors by dtype, shape and bytes."""
    if isinstance(value, dict):                     # torch.load may give dict or OrderedDict
        h.update(b"{")
        for k in sorted(value, key=repr):
            _feed(h, k)
            _feed(h, value[k])
        h.update(b"}")
    elif isinstance(value, (list, tuple)):
        h.update(b"[")
        for v in value:
            _feed(h, v)
        h.update(b"]")
    elif isinstance(value, torch.Tensor):
        t = value.detach().cpu().contiguous().reshape(-1)
        h.update(f"tensor {t.dtype} {tuple(value.shape)}\n".encode())
        h.update(t.view(torch.uint8).numpy().tobytes())   # raw bytes of any dtype (bfloat16...)
    else:
        h.update(f"{type(value).__name__} {value!r}\n".encode())


def digest(payload: dict[str, Any]) -> str:
    """sha256 of a checkpoint's content (its FORMAT and digest entries left out)."""
    h = hashlib.sha256()
    _feed(h, {k: v for k, v in payload.items() if k not in STAMPS})
    return h.hexdigest()


def save_checkpoint(path: str | Path, payload: dict[str, Any]) -> Path:
    """Save `payload` (a checkpoint read back may be passed: its stamps are made anew)."""
    body = {k: v for k, v in payload.items() if k not in STAMPS}
    buf = io.BytesIO()
    torch.save({"format": FORMAT, **body, "digest": digest(body)}, buf)
    return write_bytes(path, buf.getvalue())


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
    if ck.get("digest") != digest(ck):
        raise CheckpointError(f"{path}: damaged: its content does not match the digest it was "
                              "saved with; delete it to start the run over")
    return ck
