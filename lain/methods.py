"""Making the methods: each built-in method's offloader factory, `register`, and `make_method`,
what `evaluate` and the calibration run.

The names, kinds and looks are lain.method_info's registry (what the figures and the report
read, with no offloader loaded); `METHODS`, `get`, `names`, `figure_methods` and `point_methods`
are its own, here too. Adding a method to Figs. 5-7 is one
`register(Method(..., in_figures=True))`: its label and style come with it.
"""
from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Callable

from lain.config import Params
# The registry's own names, lain.methods' too (METHODS, get, names, figure_methods, ...).
from lain.method_info import (KINDS, MADE, METHODS, Method, add, figure_methods, get, names,
                              point_methods)

if TYPE_CHECKING:
    from lain.baselines import Offloader

__all__ = ["Method", "METHODS", "KINDS", "register", "get", "make_method", "names",
           "figure_methods", "point_methods"]


def register(method: Method) -> Method:
    """Add (or replace) a method, into lain.method_info's registry; returns it."""
    if method.kind in MADE and method.offloader is None:
        raise ValueError(f"method {method.name!r}: a {method.kind} needs an offloader factory")
    return add(method)


def make_method(name: str, params: Params, seed: int = 0) -> tuple[str, Offloader | None]:
    """(assigner name, offloader) of a registered method; learned methods give offloader None
    (load theirs with lain.marl.load_policy)."""
    m = get(name)
    if m.name == "bound":
        raise ValueError("method 'bound' is the LP upper bound (lain.bounds), a reference line "
                         "computed from another method's episodes, not a method to run")
    return m.assigner, (None if m.offloader is None else m.offloader(params, seed))


# The factories import the offloaders (and with them the env, numba and scipy) when a method is
# made: what only imports this module (a test's registry check) does not load them.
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


# --- the built-in methods' factories (their names, kinds and looks: lain.method_info) ---------
FACTORIES: dict[str, Callable[[Params, int], Offloader]] = {
    "lb-rbo": _fixed("lb_rbo_offloader"),
    "mu-so": _mu_so,
    "gm-sp": _fixed("all_local"),
    "coord-greedy": _fixed("coord_greedy"),
    "random-mix": _random_mix,
    "obs-rule": _obs_rule,
    "cap-blind-rule": _cap_blind_rule,
    "vcg+lb-rbo": _fixed("lb_rbo_offloader"),
    "all-local": _fixed("all_local"),
    "all-tbs": _fixed("all_nearest_tbs"),
    "all-abs": _fixed("all_abs"),
    "random": lambda params, seed: _bl().RandomMasked(seed),
}
for _name, _factory in FACTORIES.items():
    register(replace(get(_name), offloader=_factory))   # same entry, same place in the order
