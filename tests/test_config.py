"""params.yaml validation: every problem is a ConfigError naming the dotted key."""

import pytest
import yaml

from lain.config import ConfigError, load_params, parse_params, with_overrides

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)


@pytest.fixture
def raw():
    return yaml.safe_load(open("params.yaml"))


def test_defaults_are_table2(params):
    sc = params.scenario
    assert (sc.n_uavs, sc.slots, sc.n_areas, sc.n_tbs) == (6, 100, 4, 2)
    assert (sc.cpu.uav_hz, sc.cpu.tbs_hz, sc.cpu.abs_hz) == (2e9, 3e9, 4e9)
    assert sc.channel.bandwidth_hz == 1e7 and sc.channel.noise_dbm == -114
    assert sc.task.cycles_per_bit == 300 and sc.uav_altitude_m == 30
    assert (sc.flight.v_max, sc.flight.p_max_w, sc.flight.p_stop_w) == (15, 60, 10)


def test_unknown_key_names_it_and_lists_allowed(raw):
    raw["scenario"]["n_uav"] = 3
    with pytest.raises(ConfigError, match=r"scenario\.n_uav: unknown key.*n_uavs"):
        parse_params(raw)


def test_negative_count(params):
    with pytest.raises(ConfigError, match=r"scenario\.n_uavs: must be >= 1, got -2"):
        with_overrides(params, {"scenario.n_uavs": -2})


def test_string_for_number(raw):
    raw["scenario"]["channel"]["bandwidth_hz"] = "ten"
    with pytest.raises(ConfigError, match=r"scenario\.channel\.bandwidth_hz: must be a number"):
        parse_params(raw)


def test_empty_areas(params):
    with pytest.raises(ConfigError, match=r"scenario\.areas: must have at least 1"):
        with_overrides(params, {"scenario.areas": []})


def test_nested_list_item_key(raw):
    raw["scenario"]["areas"][2]["radius"] = -1
    with pytest.raises(ConfigError, match=r"scenario\.areas\[2\]\.radius: must be > 0"):
        parse_params(raw)


def test_bad_choice_lists_allowed(params):
    with pytest.raises(ConfigError, match=r"scenario\.assigner: must be one of .*vcg"):
        with_overrides(params, {"scenario.assigner": "best"})


def test_unknown_override_key(params):
    with pytest.raises(ConfigError, match=r"scenario\.nope"):
        with_overrides(params, {"scenario.nope": 1})


def test_deadline_order(params):
    with pytest.raises(ConfigError, match="deadline_slots_max"):
        with_overrides(params, {"scenario.task.deadline_slots_min": 5,
                                "scenario.task.deadline_slots_max": 2})


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_params(tmp_path / "nope.yaml")
    bad = tmp_path / "p.yaml"
    bad.write_text("scenario: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_params(bad)


def test_params_are_frozen(params):
    with pytest.raises(Exception):
        params.scenario.n_uavs = 3


def test_nested_profile_entries_read_as_dotted_keys(tmp_path):
    # what `dvc exp run -S profiles.smoke.training.total_env_steps=1600` writes into params.yaml
    raw = yaml.safe_load(open("params.yaml").read())
    raw["profiles"]["smoke"]["training"] = {"total_env_steps": 1600, "hidden": 32}
    raw["profiles"]["smoke"]["sweeps"] = {"fig5": {"values": [4, 6]}}
    raw["profiles"]["smoke"]["experiments"] = {"fig4": {"act_relu": {
        "panel": "activation", "overrides": {"training.activation": "selu"}}}}
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump(raw))
    p = load_params(path, profile="smoke")
    assert p.training.total_env_steps == 1600 and p.training.hidden == 32
    assert p.training.n_envs == 4                                  # the dotted entries still apply
    assert p.sweeps["fig5"].values == (4, 6) and p.sweeps["fig5"].key == "scenario.n_uavs"
    # a variant's overrides (dotted keys inside) stay one value
    assert p.experiments.fig4["act_relu"].overrides == {"training.activation": "selu"}
    assert p.experiments.fig4["lat_16"].overrides == {"training.latent_dim": 16}
    raw["profiles"]["smoke"]["training"] = {"no_such_key": 1}
    path.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="training.no_such_key"):
        load_params(path, profile="smoke")


def test_each_learner_trains_with_its_own_settings(params):
    """training.by_method: a learner's own settings over the shared ones; the other learner
    and a Fig. 4 variant's own key are untouched by it."""
    from lain.config import learner_params
    from lain.experiments import variant_params
    p = with_overrides(params, {"training.by_method": {"dhappo": {"credit": "team",
                                                                  "actor_lr": 5e-4}}})
    d, h = learner_params(p, "dhappo").training, learner_params(p, "happo").training
    assert (d.credit, d.actor_lr) == ("team", 5e-4)
    assert (h.credit, h.actor_lr) == (params.training.credit, params.training.actor_lr)
    assert d.by_method == {} and h.by_method == {}          # a run records what it used
    v = learner_params(variant_params(p, "lr_1e-4"), "dhappo").training
    assert (v.actor_lr, v.credit) == (1e-4, "team")          # the variant's own key wins
    # so does any explicit override (a command line's training.actor_lr=...)
    e = learner_params(with_overrides(p, {"training.actor_lr": 2e-3}), "dhappo").training
    assert (e.actor_lr, e.credit) == (2e-3, "team")
    bare = with_overrides(params, {"training.by_method": {}})
    assert learner_params(bare, "happo") is bare             # nothing to apply: the same object


@pytest.mark.parametrize("bad, match", [
    ({"dhappo": {"actor_lrr": 1e-3}}, r"by_method\.dhappo: unknown \['actor_lrr'\]; allowed: .*actor_lr"),
    ({"dhappo": {"actor_lr": -1}}, r"by_method\.dhappo\.actor_lr: .*greater than 0"),
    ({"dhappo": {"by_method": {}}}, r"by_method\.dhappo: unknown \['by_method'\]"),
    ({"ppo": {}}, r"training\.by_method.*'happo' or 'dhappo'"),
])
def test_a_bad_learner_setting_names_its_key(params, bad, match):
    with pytest.raises(ConfigError, match=match):
        with_overrides(params, {"training.by_method": bad})
