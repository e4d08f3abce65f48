"""The machine a measurement ran on, described one way everywhere: the benchmarks' `machine`
string (lain.bench, lain.tools.train_bench, lain.tools.learn_bench) and the run record's `cpu` and
`cores` (lain.runstatus, figures/run.json).

The CPU model comes first because it is what tells the project's machines apart
(docs/benchmarks.md: A an Intel, B an AMD EPYC, both 2 cores of x86_64).
"""
from __future__ import annotations

import os
import platform
from pathlib import Path

__all__ = ["cpu_model", "cores", "describe"]


def cpu_model() -> str:
    """The CPU's model name (Linux's /proc/cpuinfo), else what platform knows of it."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def cores() -> int | None:
    return os.cpu_count()


def describe(*extra: str, load: bool = True) -> str:
    """'AMD EPYC, x86_64, 2 cpu, load 0.52' and then `extra` (e.g. 'torch 2.5.1'); the load
    (1-minute average) says how quiet the machine was while a benchmark ran."""
    model = cpu_model()
    parts = [model, *([platform.machine()] if platform.machine() != model else []),
             f"{cores()} cpu"]
    if load and hasattr(os, "getloadavg"):
        parts.append(f"load {os.getloadavg()[0]:.2f}")
    return ", ".join([*parts, *extra])
