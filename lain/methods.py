"""Every method by name, registered once: what `evaluate`, Figs. 5-7, the claims and the
calibration table read.

A method is a pair (assigner, offloader): an assigner name of lain.assigners (the large
timescale) and an offloader factory `(params, seed) -> offloader`, an offloader being
`(env, step) -> actions (n_envs, n_uavs, k_pull)` (the small timescale). Learned methods have
no factory: their offloader comes from a checkpoint (lain.marl.load_policy). Adding a method to
Figs. 5-7 is one `register(Method(..., in_figures=True))`; its label and style come with it.
`at_points=True` has a method evaluated at every point of Figs. 5-7 (results/, the claims'
tables) without a line in the figures.

Kinds: "baseline" (the paper's comparisons), "learned" (HAPPO, D-HAPPO, and both on the
derived features: `<name>-derived`, their checkpoints under models/<name>-derived), "reference" (not a
competitor: the centralised coordinated greedy, and the LP upper bound, which is a line drawn
from the coordinated greedy's episodes, not a method to run), "sanity" (state-blind or fixed
policies for calibration and as yardsticks).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Optional

from lain.config import Params

if TYPE_CHECKING:
    from lain.baselines import Offloader

__all__ = ["Method", "METHODS", "register", "get", "make_method", "names", "figure_methods",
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


def register(method: Method) -> Method:
    """Add (or replace) a method; returns it."""
    if method.kind not in KINDS:
        raise ValueError(f"kind: must be one of {KINDS}, got {method.kind!r}")
    if method.kind not in ("learned", "reference") and method.offloader is None:
        raise ValueError(f"method {method.name!r}: a {method.kind} needs an offloader factory")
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


def make_method(name: str, params: Params, seed: int = 0) -> tuple[str, Offloader | None]:
    """(assigner name, offloader) of a registered method; learned methods give offloader None
    (load theirs with lain.marl.load_policy)."""
    m = get(name)
    if m.name == "bound":
        raise ValueError("method 'bound' is the LP upper bound (lain.bounds), a reference line "
                         "computed from another method's episodes, not a method to run")
    return m.assigner, (None if m.offloader is None else m.offloader(params, seed))


# The factories import the offloaders (and with them the env, numba and scipy) when a method is
# made: what only reads the registry (the figures, the report) does not load them.
def _bl():
    from lain import baselines
    return baselines


def _fixed(name: str) -> Callable[[Params, int], Offloader]:
    """lain.baselines' offloader `name`, the same for every seed."""
    return lambda params, seed: getattr(_bl(), name)


def _mu_so(params: Params, seed: int) -> Offloader:
    # The static rule's size threshold is the scenario's mean task size (model.md §9).
    return _bl().MuSoOffloader(params.scenario.task.size_mean_mbit * 1e6,
                               params.baselines.mu_so.tbs_distance_m)


def _random_mix(params: Params, seed: int) -> Offloader:
    bl = _bl()
    return bl.RandomMix(bl.best_mix_p(params)[0], seed)


def _obs_rule(params: Params, seed: int) -> Offloader:
    from lain.obs_rule import ObsRule, best_obs_rule
    return ObsRule(best_obs_rule(params)[0])


def _cap_blind_rule(params: Params, seed: int) -> Offloader:
    from lain.obs_rule import ObsRule, best_obs_rule
    return ObsRule(best_obs_rule(params, cap_blind=True)[0], cap_blind=True)


# --- the built-in methods ---------------------------------------------------------------------
for _m in (
    Method("dhappo", "learned", "D-HAPPO (proposed)", "tab:red", "o", "-", in_figures=True),
    Method("happo", "learned", "HAPPO", "tab:blue", "s", "-", in_figures=True),
    # The learners on the derived per-task features (training.observation: derived), trained as
    # the default six-UAV policy is and evaluated at the default setting only (model.md §10).
    Method("dhappo-derived", "learned", "D-HAPPO (derived features)", "lightcoral", "o", "--"),
    Method("happo-derived", "learned", "HAPPO (derived features)", "lightsteelblue", "s", "--"),
    Method("lb-rbo", "baseline", "LB-RBO", "tab:green", "^", "-", "lb-rbo",
           _fixed("lb_rbo_offloader"), in_figures=True),
    Method("mu-so", "baseline", "MU-SO", "tab:purple", "v", "-", "mu-so", _mu_so,
           in_figures=True),
    Method("gm-sp", "baseline", "GM-SP", "tab:brown", "x", "-", "gm-sp", _fixed("all_local"),
           in_figures=True),
    Method("coord-greedy", "reference", "coordinated greedy (reference)", "black", None, "--",
           "vcg", _fixed("coord_greedy"), in_figures=True),
    Method("bound", "reference", "upper bound (reference)", "gray", None, "--", "vcg",
           in_figures=True),
    # p_local chosen on the validation episodes of the setting (model.md §11).
    Method("random-mix", "sanity", "random mixture (state-blind yardstick)", "tab:gray", None,
           ":", "vcg", _random_mix, in_figures=True),
    # weights chosen on the validation episodes of the setting (lain.obs_rule, model.md §11).
    Method("obs-rule", "sanity", "best fixed rule on the derived features (yardstick)",
           "darkslategray", None, ":", "vcg", _obs_rule, in_figures=True),
    # obs-rule seeing its features without the upload cap, what the paper's observation cannot
    # compute (lain.obs_rule, model.md §11): a column of the learners table, not a figure line.
    Method("cap-blind-rule", "sanity",
           "cap-blind fixed rule (yardstick: the derived features without the upload cap)",
           "cadetblue", None, ":", "vcg", _cap_blind_rule, at_points=True),
    Method("vcg+lb-rbo", "baseline", "VCG + LB-RBO offloading", "tab:olive", "P", "-", "vcg",
           _fixed("lb_rbo_offloader")),
    Method("all-local", "sanity", "all local", "tab:cyan", "1", "-", "vcg",
           _fixed("all_local")),
    Method("all-tbs", "sanity", "all nearest TBS", "tab:pink", "2", "-", "vcg",
           _fixed("all_nearest_tbs")),
    Method("all-abs", "sanity", "all ABS", "tab:orange", "3", "-", "vcg", _fixed("all_abs")),
    Method("random", "sanity", "random (masked)", "silver", "4", "-", "vcg",
           lambda params, seed: _bl().RandomMasked(seed)),
):
    register(_m)
