"""`python -m lain.curves [MODELS] [OUT]`: every training run's validation curve, published.

A train stage writes its run's checkpoint and its curve (curve.csv: the deterministic policy on
the validation episodes, and the update's losses) to models/<run>/<seed>/, which DVC caches
with the checkpoint (hundreds of MB over the runs). The curves stage copies only the curves, to
results/curves/<run>/<seed>/curve.csv (the same layout), which git tracks beside the evaluate
stages' tables: what Fig. 4, the budget figure and the report read, so that a fresh clone's
notebooks draw the published curves without the checkpoints. OUT is replaced as a whole.
"""
from __future__ import annotations

import sys
from pathlib import Path

from lain.atomic import replace_dir

__all__ = ["CURVE", "collect_curves", "publish_curves"]

CURVE = "curve.csv"


def collect_curves(models_dir: str | Path) -> dict[str, str]:
    """{path relative to models_dir: text} of every curve.csv under it, sorted by path (none
    from a hidden folder: a write in progress)."""
    models = Path(models_dir)
    return {p.relative_to(models).as_posix(): p.read_text()
            for p in sorted(models.rglob(CURVE)) if p.is_file()
            and not any(part.startswith(".") for part in p.relative_to(models).parts)}


def publish_curves(models_dir: str | Path = "models", out_dir: str | Path = "results/curves"
                   ) -> dict[str, str]:
    """Replace out_dir with a copy of every curve under models_dir; returns what it wrote."""
    files = collect_curves(models_dir)
    Path(out_dir).parent.mkdir(parents=True, exist_ok=True)
    replace_dir(out_dir, files)
    return files


if __name__ == "__main__":
    args = sys.argv[1:]
    if len(args) > 2:
        print("usage: python -m lain.curves [MODELS] [OUT]", file=sys.stderr)
        raise SystemExit(2)
    written = publish_curves(*args)
    print(f"{len(written)} curves")
