"""The robustness claim's shifted conditions (model.md §11): the default scenario under each
shift of params.yaml `robustness.shifts`, checked to be no scenario any run trains on.

Evaluation only: the default policy's checkpoints play these on the test episodes
(lain.claim_runs.evaluate_shifted, the evaluate_shifted stage); nothing trains on them. A shift
changes exactly what it names: every area's arrival rate, the bandwidth, or the positions of
the task areas and the stations (rotated about the region's centre, so that every distance
between them stays as it was and every position is new).
"""
from __future__ import annotations

import math
from typing import Any

from lain.config import ConfigError, Params, Scenario, Shift, with_overrides
from lain.experiments import (derived_params, fig4_runs, policies, policy_settings,
                              training_scenarios, variant_params)

__all__ = ["shift_names", "apply_shift", "shifted_params", "trained_scenarios",
           "same_scenario"]

DIGITS = 6          # rotated positions to the micrometre: cos 90 degrees is 6e-17, not 0


def shift_names(params: Params) -> list[str]:
    return list(params.robustness.shifts)


def _rotated(x: float, y: float, degrees: float, region: float) -> dict[str, float]:
    """(x, y) rotated counter-clockwise by `degrees` about the region's centre."""
    c, a = region / 2, math.radians(degrees)
    dx, dy = x - c, y - c
    return {"x": round(c + dx * math.cos(a) - dy * math.sin(a), DIGITS),
            "y": round(c + dx * math.sin(a) + dy * math.cos(a), DIGITS)}


def _overrides(scenario: Scenario, shift: Shift) -> dict[str, Any]:
    """The dotted scenario keys a shift sets, and only those (a factor of 1 or an angle of 0
    sets nothing)."""
    out: dict[str, Any] = {}
    sc = scenario.model_dump(mode="python")
    if shift.arrival_rate_factor != 1:
        for a in sc["areas"]:
            a["arrival_rate"] *= shift.arrival_rate_factor
        out["scenario.areas"] = sc["areas"]
    if shift.bandwidth_factor != 1:
        out["scenario.channel.bandwidth_hz"] = (scenario.channel.bandwidth_hz
                                                * shift.bandwidth_factor)
    if shift.rotate_deg % 360:
        region = scenario.region_m
        for key in ("areas", "tbs"):
            for item in sc[key]:
                item.update(_rotated(item["x"], item["y"], shift.rotate_deg, region))
            out[f"scenario.{key}"] = sc[key]
        out["scenario.abs"] = {**sc["abs"], **_rotated(sc["abs"]["x"], sc["abs"]["y"],
                                                       shift.rotate_deg, region)}
    return out


def apply_shift(params: Params, name: str) -> Params:
    """The default setting's params with shift `name` applied to its scenario, validated (a
    rotated layout must stay inside the region), without the check against training."""
    shifts = params.robustness.shifts
    if name not in shifts:
        raise ConfigError(f"robustness.shifts: unknown shift {name!r}; allowed: "
                          f"{', '.join(shifts) or 'none (the section is empty)'}")
    try:
        return with_overrides(params, _overrides(params.scenario, shifts[name]))
    except ConfigError as exc:
        raise ConfigError(f"robustness.shifts.{name}: the shifted scenario is invalid: "
                          f"{exc}") from None


def trained_scenarios(params: Params) -> dict[str, Scenario]:
    """Every scenario a run of the profile trains on, by who trains on it: each policy's
    settings, the Fig. 4 runs' and the derived-feature runs' (a policy validates on its own
    first setting, so its validation scenario is among them)."""
    out = {}
    for policy in policies(params):
        for setting, sc in zip(policy_settings(params, policy), training_scenarios(params, policy)):
            out[f"setting {setting!r} (policy {policy!r})"] = sc
    for run in fig4_runs(params):
        out[f"Fig. 4 run {run!r}"] = variant_params(params, run).scenario
    # a learner's own settings are training keys: its scenario is either learner's
    out["the derived-feature runs' validation"] = derived_params(params, "happo").scenario
    return out


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) or isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    return a == b


def same_scenario(a: Scenario, b: Scenario) -> bool:
    """Equal up to float rounding (0.6 x 10 MHz is Fig. 7's 6 MHz)."""
    return _same(a.model_dump(mode="python"), b.model_dump(mode="python"))


def shifted_params(params: Params, name: str) -> Params:
    """apply_shift, refused where the shifted scenario is one a run trains on: the claim is
    about conditions no run trained on."""
    shifted = apply_shift(params, name)
    for where, sc in trained_scenarios(params).items():
        if same_scenario(shifted.scenario, sc):
            raise ConfigError(f"robustness.shifts.{name}: gives the scenario of {where}, which "
                              "a run trains on; a shift must be a condition no run trained on")
    return shifted
