"""Every method by name, kind and look: what Figs. 5-7, the report's tables and the claims read
(which methods a figure draws, each one's label, colour, marker and line style).

The registry only, without the offloaders: reading it loads none of the simulator, so drawing
the figures and writing the report run no offloader code. lain.methods attaches each built-in
method's offloader factory to its entry here and makes the methods; `lain.methods.register`
writes here, so a method registered there is drawn in its own style.

A method is a pair (assigner, offloader): an assigner name of lain.assigners (the large
timescale) and an offloader factory `(params, seed) -> offloader`, an offloader being
`(env, step) -> actions (n_envs, n_uavs, k_pull)` (the small timescale). Learned methods have
no factory: their offloader comes from a checkpoint (lain.marl.load_policy). `in_figures=True`
draws a method in Figs. 5-7, its label and style with it; `at_points=True` has a method evaluated
at every point of Figs. 5-7 (results/, the claims' tables) without a line in the figures.

Kinds: "baseline" (the paper's comparisons), "learned" (HAPPO, D-HAPPO, and both on the
derived features: `<name>-derived`, their checkpoints under models/<name>-derived), "reference"
(not a competitor: the centralised coordinated greedy, and the LP upper bound, which is a line
drawn from the coordinated greedy's episodes, not a method to run), "sanity" (state-blind or
fixed policies for calibration and as yardsticks).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Optional

if TYPE_CHECKING:
    from lain.baselines import Offloader
    from lain.config import Params

__all__ = ["Method", "METHODS", "KINDS", "MADE", "add", "get", "names", "figure_methods",
           "point_methods"]


@dataclass(frozen=True)
class Method:
    name: str
    kind: str                      # baseline | learned | reference | sanity
    label: str                     # legend text
    color: str
    marker: Optional[str]          # None: a reference line without markers
    linestyle: str
    assigner: str = "vcg"          # a name of lain.assigners.ASSIGNERS
    offloader: Optional[Callable[[Params, int], Offloader]] = None   # None: from a checkpoint
    in_figures: bool = False       # drawn in Figs. 5-7 (in registration order)
    at_points: bool = False        # evaluated at every point of Figs. 5-7 though not drawn

    @property
    def needs_checkpoint(self) -> bool:
        return self.kind == "learned"

    @property
    def style(self) -> tuple:
        return self.color, self.marker, self.label, self.linestyle


METHODS: dict[str, Method] = {}
KINDS = ("baseline", "learned", "reference", "sanity")
# The kinds whose offloader a factory makes (lain.methods.register asks for one): a learned
# method's comes from its checkpoint, and a reference may be a line drawn from another's episodes.
MADE = ("baseline", "sanity")


def add(method: Method) -> Method:
    """Add (or replace) a method's entry; returns it. The registry's order is the drawing order."""
    if method.kind not in KINDS:
        raise ValueError(f"kind: must be one of {KINDS}, got {method.kind!r}")
    METHODS[method.name] = method
    return method


def get(name: str) -> Method:
    if name not in METHODS:
        raise ValueError(f"method: unknown {name!r}; allowed: {', '.join(METHODS)}")
    return METHODS[name]


def names(*kinds: str) -> tuple[str, ...]:
    """Registered names, of the given kinds (all if none)."""
    return tuple(n for n, m in METHODS.items() if not kinds or m.kind in kinds)


def figure_methods() -> list[str]:
    """What Figs. 5-7 draw, in drawing order."""
    return [n for n, m in METHODS.items() if m.in_figures]


def point_methods() -> list[str]:
    """What the evaluate stages run at every point of Figs. 5-7: the figures' methods and those
    evaluated beside them (at_points), in registration order."""
    return [n for n, m in METHODS.items() if m.in_figures or m.at_points]


# --- the built-in methods (their offloader factories: lain.methods) ---------------------------
for _m in (
    Method("dhappo", "learned", "D-HAPPO (proposed)", "tab:red", "o", "-", in_figures=True),
    Method("happo", "learned", "HAPPO", "tab:blue", "s", "-", in_figures=True),
    # The learners on the derived per-task features (training.observation: derived), trained as
    # the default six-UAV policy is and evaluated at the default setting only (model.md §10).
    Method("dhappo-derived", "learned", "D-HAPPO (derived features)", "lightcoral", "o", "--"),
    Method("happo-derived", "learned", "HAPPO (derived features)", "lightsteelblue", "s", "--"),
    Method("lb-rbo", "baseline", "LB-RBO", "tab:green", "^", "-", "lb-rbo", in_figures=True),
    Method("mu-so", "baseline", "MU-SO", "tab:purple", "v", "-", "mu-so", in_figures=True),
    Method("gm-sp", "baseline", "GM-SP", "tab:brown", "x", "-", "gm-sp", in_figures=True),
    Method("coord-greedy", "reference", "coordinated greedy (reference)", "black", None, "--",
           "vcg", in_figures=True),
    Method("bound", "reference", "upper bound (reference)", "gray", None, "--", "vcg",
           in_figures=True),
    # p_local chosen on the validation episodes of the setting (model.md §11).
    Method("random-mix", "sanity", "random mixture (state-blind yardstick)", "tab:gray", None,
           ":", "vcg", in_figures=True),
    # weights chosen on the validation episodes of the setting (lain.obs_rule, model.md §11).
    Method("obs-rule", "sanity", "best fixed rule on the derived features (yardstick)",
           "darkslategray", None, ":", "vcg", in_figures=True),
    # obs-rule seeing its features without the upload cap, what the paper's observation cannot
    # compute (lain.obs_rule, model.md §11): a column of the learners table, not a figure line.
    Method("cap-blind-rule", "sanity",
           "cap-blind fixed rule (yardstick: the derived features without the upload cap)",
           "cadetblue", None, ":", "vcg", at_points=True),
    Method("vcg+lb-rbo", "baseline", "VCG + LB-RBO offloading", "tab:olive", "P", "-", "vcg"),
    Method("all-local", "sanity", "all local", "tab:cyan", "1", "-", "vcg"),
    Method("all-tbs", "sanity", "all nearest TBS", "tab:pink", "2", "-", "vcg"),
    Method("all-abs", "sanity", "all ABS", "tab:orange", "3", "-", "vcg"),
    Method("random", "sanity", "random (masked)", "silver", "4", "-", "vcg"),
):
    add(_m)
