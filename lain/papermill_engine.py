"""The papermill engine the pipeline's stages run their notebooks with (`papermill --engine lain`
in dvc.yaml; the "lain" papermill.engine entry point of pyproject.toml loads `LainEngine`).

It is papermill's own engine (nbclient), with one difference: once the last cell has run, the
kernel is stopped at once instead of being asked to shut down and waited for. A kernel that has
imported torch, numba and matplotlib spends 1-3 s of a core tearing its interpreter down
(freeing every module's objects one by one), and each stage waited for that. Nothing is lost:
a cell's files are written whole and closed before the cell ends (lain.atomic), and what the
cells printed and showed has reached papermill before it stops the kernel (nbclient reads each
cell's messages to the end). Interactive use (Jupyter) and nbval start kernels of their own and
are not affected.

Made on first use (PEP 562 module __getattr__): papermill loads the entry point while it imports
its engines, and the class derives from one of them.
"""
from __future__ import annotations

from typing import Any


def _lain_engine(NBClientEngine: type) -> type:
    class LainEngine(NBClientEngine):
        """nbclient's engine, the kernel stopped at once after the last cell."""

        @classmethod
        def execute_managed_notebook(cls, nb_man, kernel_name, **kwargs):
            return super().execute_managed_notebook(nb_man, kernel_name,
                                                    **{**kwargs, "shutdown_kernel": "immediate"})

    return LainEngine


def __getattr__(name: str) -> Any:
    if name != "LainEngine":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from papermill import engines       # a first import loads the entry point: this, once more
    if name not in globals():
        globals()[name] = _lain_engine(engines.NBClientEngine)
    return globals()[name]
