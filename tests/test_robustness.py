"""lain.robustness: each shift of `robustness.shifts` changes exactly what it names, none is a
scenario a run trains on, and bad input is an error naming its key (params.yaml and the params
stage, lain.resolve)."""
import json
import math

import pytest
import yaml

from lain.config import ConfigError, load_params, parse_params, with_overrides
from lain.resolve import resolved_files, write_resolved
from lain.robustness import (apply_shift, same_scenario, shift_names, shifted_params,
                             trained_scenarios)

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)


@pytest.fixture(scope="module", params=["default", "smoke"])
def profile_params(request):
    return load_params("params.yaml", profile=request.param)


def _differences(a, b, where=""):
    """The dotted keys where two dumps differ."""
    if isinstance(a, dict):
        return [d for k in a for d in _differences(a[k], b[k], f"{where}.{k}" if where else k)]
    if isinstance(a, (list, tuple)):
        return [d for i, (x, y) in enumerate(zip(a, b))
                for d in _differences(x, y, f"{where}[{i}]")]
    return [] if a == b else [where]


def _shifted_and_default(params, name):
    return (shifted_params(params, name).scenario.model_dump(mode="python"),
            params.scenario.model_dump(mode="python"))


def test_params_yaml_names_the_three_shifts(profile_params):
    assert shift_names(profile_params) == ["load_x1.3", "bandwidth_x0.7", "layout_rot90"]


def test_the_load_shift_scales_every_arrival_rate_and_nothing_else(profile_params):
    new, old = _shifted_and_default(profile_params, "load_x1.3")
    n = len(old["areas"])
    assert _differences(new, old) == [f"areas[{i}].arrival_rate" for i in range(n)]
    for a, b in zip(new["areas"], old["areas"]):
        assert a["arrival_rate"] == pytest.approx(1.3 * b["arrival_rate"])   # 24 -> 31.2


def test_the_bandwidth_shift_scales_the_bandwidth_and_nothing_else(profile_params):
    new, old = _shifted_and_default(profile_params, "bandwidth_x0.7")
    assert _differences(new, old) == ["channel.bandwidth_hz"]
    assert new["channel"]["bandwidth_hz"] == pytest.approx(7e6)


def test_the_layout_shift_rotates_areas_and_stations_keeping_every_distance(profile_params):
    new, old = _shifted_and_default(profile_params, "layout_rot90")
    moved = _differences(new, old)
    assert moved and all(k.startswith(("areas[", "tbs[")) and k.endswith((".x", ".y"))
                         for k in moved)                   # the ABS at the centre stays put
    # by hand: 90 degrees counter-clockwise about (500, 500)
    assert (new["areas"][0]["x"], new["areas"][0]["y"]) == (740.0, 220.0)   # from (220, 260)
    assert (new["tbs"][0]["x"], new["tbs"][0]["y"]) == (700.0, 300.0)       # from (300, 300)
    points = lambda sc: [(p["x"], p["y"]) for p in (*sc["areas"], *sc["tbs"])]   # noqa: E731
    for (a, b), (c, d) in zip(((p, q) for p in points(new) for q in points(new)),
                              ((p, q) for p in points(old) for q in points(old))):
        assert math.dist(a, b) == pytest.approx(math.dist(c, d))
    assert {(p["x"], p["y"]) for p in new["areas"]}.isdisjoint(
        {(p["x"], p["y"]) for p in old["areas"]})


def test_no_shift_is_a_scenario_any_run_trains_on(profile_params):
    trained = trained_scenarios(profile_params)
    assert any("fig7" in k for k in trained) and any("Fig. 4" in k for k in trained)
    for name in shift_names(profile_params):
        shifted = shifted_params(profile_params, name).scenario
        assert not [k for k, sc in trained.items() if same_scenario(shifted, sc)], name


def test_a_shift_that_lands_on_a_trained_setting_is_refused():
    # 0.6 x 10 MHz is Fig. 7's 6 MHz (up to float rounding), on which the six-UAV policy trains
    params = with_overrides(load_params("params.yaml"),
                            {"robustness.shifts": {"b6": {"bandwidth_factor": 0.6}}})
    assert apply_shift(params, "b6").scenario.channel.bandwidth_hz == pytest.approx(6e6)
    with pytest.raises(ConfigError, match=r"robustness\.shifts\.b6: gives the scenario of "
                                          r"setting 'fig7_6000000'.*no run trained on"):
        shifted_params(params, "b6")


@pytest.fixture
def raw():
    return yaml.safe_load(open("params.yaml"))


@pytest.mark.parametrize("shift, says", [
    ({"arrival_rate_factor": -1}, r"robustness\.shifts\.x\.arrival_rate_factor: must be > 0"),
    ({"bandwidth_factor": "wide"}, r"robustness\.shifts\.x\.bandwidth_factor: must be a number"),
    ({"load": 1.3}, r"robustness\.shifts\.x\.load: unknown key; allowed keys here: "
                    r"arrival_rate_factor, bandwidth_factor, rotate_deg"),
    ({}, r"robustness\.shifts\.x: changes nothing"),
    ({"rotate_deg": 360}, r"robustness\.shifts\.x: changes nothing"),
])
def test_bad_shifts_name_their_key(raw, shift, says):
    raw["robustness"]["shifts"] = {"x": shift}
    with pytest.raises(ConfigError, match=says):
        parse_params(raw)


def test_an_unknown_shift_or_a_layout_leaving_the_region_names_the_shift():
    params = with_overrides(load_params("params.yaml"),
                            {"robustness.shifts": {"r30": {"rotate_deg": 30}}})
    with pytest.raises(ConfigError, match=r"robustness\.shifts: unknown shift 'nope'; "
                                          r"allowed: r30"):
        shifted_params(params, "nope")
    # every area at (990, 990), rotated 45 degrees about the centre: y ~ 1193, off the region
    tight = with_overrides(params, {"robustness.shifts": {"r45": {"rotate_deg": 45}}})
    tight = with_overrides(tight, {"scenario.areas": [
        {**a.model_dump(), "x": 990.0, "y": 990.0} for a in tight.scenario.areas]})
    with pytest.raises(ConfigError, match=r"robustness\.shifts\.r45: the shifted scenario is "
                                          r"invalid: .*must be in \[0, region_m"):
        shifted_params(tight, "r45")


def test_the_params_stage_writes_the_shifted_scenarios_and_stops_on_a_trained_one(tmp_path):
    files = resolved_files(load_params("params.yaml", profile="smoke"))
    shifts = json.loads(files["shifts.json"])
    assert sorted(shifts) == sorted(["load_x1.3", "bandwidth_x0.7", "layout_rot90"])
    assert shifts["bandwidth_x0.7"]["scenario"]["channel"]["bandwidth_hz"] == pytest.approx(7e6)
    assert json.loads(files["sections/diversity.json"]) == {"latent_draws": 32, "seed": 0}
    bad = tmp_path / "params.yaml"
    bad.write_text(open("params.yaml").read().replace(
        "load_x1.3: {arrival_rate_factor: 1.3}", "load_x1.3: {bandwidth_factor: 1.8}"))  # 18 MHz
    out = tmp_path / "resolved"
    with pytest.raises(ConfigError, match=r"robustness\.shifts\.load_x1\.3: gives the scenario "
                                          r"of setting 'fig7_18000000'"):
        write_resolved("smoke", out, params_path=bad)
    assert not out.exists()                       # the pipeline stops before any later stage


def test_a_shift_or_diversity_change_touches_only_its_stages_files():
    params = load_params("params.yaml", profile="smoke")
    before = resolved_files(params)
    for change, own in (({"robustness.shifts": {"load_x1.5": {"arrival_rate_factor": 1.5}}},
                         "shifts.json"),
                        ({"diversity.latent_draws": 8}, "sections/diversity.json")):
        after = resolved_files(with_overrides(params, change))
        assert {k for k in before.keys() | after.keys()
                if before.get(k) != after.get(k)} == {"params.json", own}
