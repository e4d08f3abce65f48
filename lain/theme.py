"""The look every figure shares: seaborn's theme, a fixed SVG hash salt, the dpi (`setup`).

Kept apart from lain.plots, which styles each method from the registry (lain.method_info): a
notebook that draws only its own lines (the train notebook's learning curve) sets the same
look and runs none of the methods. `lain.plots.setup` is this function.
"""
from __future__ import annotations

import matplotlib.pyplot as plt


def setup() -> None:
    # Imported here: a process that imports lain.plots without drawing does not pay seaborn's
    # import.
    import seaborn as sns
    sns.set_theme(style="whitegrid", context="paper")
    plt.rcParams.update({"svg.hashsalt": "lain", "figure.dpi": 100, "savefig.dpi": 150})
