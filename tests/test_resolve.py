"""lain.resolve: the pipeline's first stage writes what each stage reads, and only that."""
import json

import pytest
import yaml

from lain.config import ConfigError, load_params, with_overrides
from lain.resolve import main, resolved_files, write_resolved

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)


@pytest.fixture(scope="module")
def params():
    return load_params("params.yaml")


def test_every_setting_variant_and_point_has_its_file(params):
    files = resolved_files(params)
    assert json.loads(files["settings/fig5_2.json"])["scenario"]["n_uavs"] == 2
    assert json.loads(files["settings/default.json"])["scenario"] == \
        json.loads(files["sections/scenario.json"])
    variant = json.loads(files["variants/hid_64.json"])
    assert variant["training"]["hidden"] == 64
    assert variant["seeds"] == list(params.experiments.seeds)
    point = json.loads(files["points/fig6-0.3.json"])
    assert point == {"sweep": "fig6", "setting": "fig6_0.3", "x": 0.3,
                     "key": "scenario.task.size_mean_mbit", "policy": "default"}
    assert json.loads(files["points/fig5-default.json"])["setting"] == "default"
    assert json.loads(files["points/fig5-2.json"])["policy"] == "fig5_2"
    # one policy per UAV count: five trained settings; the six-UAV one over ten scenarios
    assert params.experiments.policy_per == "uav_count"
    # one record per learner and policy: what that learner's train stages of it read
    assert sorted(k for k in files if k.startswith("policies/")) == [
        f"policies/{m}/{p}.json" for m in ("dhappo", "happo")
        for p in ("default", "fig5_10", "fig5_2", "fig5_4", "fig5_8")]
    six = json.loads(files["policies/dhappo/default.json"])
    assert six["settings"][0] == "default" and len(six["settings"]) == 10
    assert {sc["channel"]["bandwidth_hz"] for sc in six["training_scenarios"]} == \
        {2e6, 6e6, 1e7, 1.4e7, 1.8e7}
    assert {sc["task"]["size_mean_mbit"] for sc in six["training_scenarios"]} == \
        {0.3, 0.5, 0.7, 0.75, 0.9, 1.1}
    assert six["scenario"] == json.loads(files["settings/default.json"])["scenario"]
    # a Fig. 4 run (its default or a variant): D-HAPPO on the default setting alone, for its
    # own budget; the runs on the derived features: trained as the six-UAV policy, derived
    assert variant["training_scenarios"] == [six["scenario"]]
    assert variant["training"]["total_env_steps"] == params.training.total_env_steps
    assert six["training"]["total_env_steps"] == params.experiments.shared_env_steps
    base = json.loads(files["variants/default.json"])
    assert base["training"] == {**variant["training"], "hidden": params.training.hidden}
    derived = json.loads(files["derived.json"])
    assert derived["seeds"] == list(params.experiments.seeds)
    for m in ("happo", "dhappo"):
        assert derived[m]["training_scenarios"] == six["training_scenarios"]
        assert derived[m]["training"]["observation"] == "derived"
        assert derived[m]["training"]["total_env_steps"] == params.experiments.derived_env_steps
        two = json.loads(files[f"policies/{m}/fig5_2.json"])
        assert two["settings"] == ["fig5_2"] and two["training_scenarios"] == [two["scenario"]]
        assert two["training"]["total_env_steps"] == params.training.total_env_steps  # one setting
        # the record is what the learner trains with: its own settings applied (the 4-UAV
        # policy has none of its own)
        four = json.loads(files[f"policies/{m}/fig5_4.json"])["training"]
        assert "fig5_4" not in params.experiments.by_policy and four["by_method"] == {}
        assert four["actor_lr"] == \
            params.training.by_method.get(m, {}).get("actor_lr", params.training.actor_lr)
        # a policy with settings of its own for this learner: those, and its budget's multiple
        for policy, learners in params.experiments.by_policy.items():
            own = dict(learners.get(m, {}))
            scale = own.pop("budget_scale", 1.0)
            mine = json.loads(files[f"policies/{m}/{policy}.json"])["training"]
            assert mine["total_env_steps"] == round(params.training.total_env_steps * scale)
            assert {k: mine[k] for k in own} == own
    assert "profiles" not in json.loads(files["params.json"])


def test_changing_one_sweep_value_changes_only_its_files(params):
    def changed_by(params):
        before = resolved_files(params)
        values = list(params.sweeps["fig6"].values)
        after = resolved_files(with_overrides(params, {"sweeps.fig6.values": values[:-1] + [1.3]}))
        return {k for k in before.keys() | after.keys() if before.get(k) != after.get(k)}

    own = {"params.json", "sweeps/fig6.json", "settings/fig6_1.1.json", "settings/fig6_1.3.json",
           "points/fig6-1.1.json", "points/fig6-1.3.json"}
    per_setting = with_overrides(params, {"experiments.policy_per": "setting"})
    records = {f"policies/{m}/{s}.json"
               for m in ("happo", "dhappo") for s in ("fig6_1.1", "fig6_1.3")}
    assert changed_by(per_setting) == own | records
    # per UAV count the six-UAV policy trains over the task sizes, and the runs on the derived
    # features train like it; Fig. 4 trains on the default setting alone: unchanged
    assert changed_by(params) == own | {"policies/happo/default.json",
                                        "policies/dhappo/default.json", "derived.json"}


def test_a_policys_own_setting_reaches_only_its_learners_record(params):
    before = resolved_files(params)
    after = resolved_files(with_overrides(params, {"experiments.by_policy": {
        **params.experiments.by_policy, "fig5_4": {"dhappo": {"entropy_coef": 0.02}}}}))
    changed = {k for k in before if before[k] != after[k]}
    assert changed == {"params.json", "sections/experiments.json", "policies/dhappo/fig5_4.json"}


def test_a_training_change_reaches_every_run_but_no_point(params):
    before = resolved_files(params)
    after = resolved_files(with_overrides(params, {"training.ppo_epochs": 4}))
    changed = {k for k in before if before[k] != after[k]}
    assert {k for k in changed if k.startswith("points/")} == set()
    assert all(k in changed for k in before
               if k.startswith(("settings/", "policies/", "variants/")))


def test_broken_params_leave_the_previous_output_alone(tmp_path, capsys):
    out = tmp_path / "resolved"
    write_resolved("smoke", out)
    before = {p: p.read_text() for p in out.rglob("*.json")}
    bad = tmp_path / "params.yaml"
    bad.write_text(open("params.yaml").read().replace("n_uavs: 6 ", "n_uavs: -2 "))
    with pytest.raises(ConfigError, match="scenario.n_uavs: must be >= 1, got -2"):
        write_resolved("smoke", out, params_path=bad)
    assert {p: p.read_text() for p in out.rglob("*.json")} == before
    assert main(["no-such-profile", str(out)]) == 1
    assert "ConfigError" in capsys.readouterr().err
    with pytest.raises(SystemExit, match="2"):                     # argparse: usage, status 2
        main([])


def test_a_stale_profile_yaml_is_rewritten_and_stops_before_writing(tmp_path, capsys,
                                                                   monkeypatch):
    # plain `dvc repro` after a sweep edit: the stages were expanded from the old profile.yaml
    from lain.experiments import profile_content, write_profile
    text = open("params.yaml").read()
    monkeypatch.chdir(tmp_path)
    open("params.yaml", "w").write(text)
    write_profile("smoke")
    assert main(["smoke", "out", "--profile-file", "profile.yaml"]) == 0
    before = {p: p.read_text() for p in (tmp_path / "out").rglob("*.json")}
    assert "    sweeps.fig7.values: [1.8e7]\n" in text
    open("params.yaml", "w").write(text.replace("    sweeps.fig7.values: [1.8e7]\n",
                                                "    sweeps.fig7.values: [1.4e7, 1.8e7]\n"))
    capsys.readouterr()
    assert main(["smoke", "out", "--profile-file", "profile.yaml"]) == 3
    err = capsys.readouterr().err
    assert "settings added: fig7_14000000; sweep points added: fig7-14000000" in err
    assert "profile.yaml has been updated; run `dvc repro` again (or `make repro`" in err
    assert {p: p.read_text() for p in (tmp_path / "out").rglob("*.json")} == before
    assert yaml.safe_load(open("profile.yaml")) == profile_content("smoke")
    assert main(["smoke", "out", "--profile-file", "profile.yaml"]) == 0     # the second run
    assert (tmp_path / "out" / "settings" / "fig7_14000000.json").exists()
    # a removed seed or variant is named too; without --profile-file nothing is checked
    open("params.yaml", "w").write(text.replace("experiments.fig4_variants: [act_relu, lat_16]",
                                                "experiments.fig4_variants: [act_relu]"))
    assert main(["smoke", "out"]) == 0
    assert main(["smoke", "out", "--profile-file", "profile.yaml"]) == 3
    err = capsys.readouterr().err
    assert "Fig. 4 variants removed: lat_16" in err and "settings removed: fig7_14000000" in err
    with pytest.raises(SystemExit, match="2"):
        main(["smoke", "out", "--profile-file"])


def test_a_policys_own_settings_apply_to_its_learner_and_win_over_the_learners(params):
    from lain.experiments import policy_params
    p = with_overrides(params, {"experiments.by_policy": {
        "fig5_8": {"dhappo": {"budget_scale": 1.5, "credit": "agent", "entropy_coef": 0.02}},
        "default": {"happo": {"actor_lr": 3e-3}}}})
    base = params.training.total_env_steps
    d8, h8 = policy_params(p, "fig5_8", "dhappo"), policy_params(p, "fig5_8", "happo")
    assert d8.training.total_env_steps == round(1.5 * base)
    assert d8.training.credit == "agent"                  # over D-HAPPO's own (by_method: team)
    assert d8.training.entropy_coef == 0.02 and d8.training.by_method == {}
    assert h8.training.total_env_steps == base and h8.training.entropy_coef == 0.01
    assert policy_params(p, "fig5_4", "dhappo").training.total_env_steps == base   # not listed
    assert policy_params(p, "fig5_4", "dhappo").training.credit == "team"          # its own
    # the six-UAV policy is trained over several settings: shared_env_steps, times its scale
    six = policy_params(p, "default", "happo")
    assert six.training.total_env_steps == params.experiments.shared_env_steps
    assert six.training.actor_lr == 3e-3
    # a training key given as an override wins over the policy's own setting of it
    q = with_overrides(p, {"training.credit": "team"})
    assert policy_params(q, "fig5_8", "dhappo").training.credit == "team"
    assert policy_params(q, "fig5_8", "dhappo").training.total_env_steps == round(1.5 * base)


@pytest.mark.parametrize("entry, message", [
    ({"fig5_9x": {}}, r"experiments\.by_policy\.fig5_9x: unknown policy; allowed: default, "
                      r"fig5_<value>"),
    # with one policy per UAV count a task-size setting is played, not trained
    ({"fig6_0.3": {}}, r"experiments\.by_policy\.fig6_0\.3: unknown policy"),
    ({"uavs8": {}}, r"experiments\.by_policy\.uavs8: unknown policy"),
    ({"fig5_8": {"ppo": {}}}, r"experiments\.by_policy\.fig5_8.*'happo' or 'dhappo'"),
    ({"fig5_8": {"happo": {"credt": "team"}}},
     r"experiments\.by_policy\.fig5_8\.happo: unknown \['credt'\]; allowed: .*budget_scale"),
    ({"fig5_8": {"happo": {"credit": "teams"}}}, r"experiments\.by_policy\.fig5_8\.happo\.credit"),
    ({"fig5_8": {"happo": {"budget_scale": 0}}},
     r"experiments\.by_policy\.fig5_8\.happo\.budget_scale: must be a number greater than 0"),
    ({"fig5_8": {"dhappo": {"by_method": {}}}}, r"unknown \['by_method'\]"),
])
def test_a_policys_own_settings_are_refused_by_name(params, entry, message):
    with pytest.raises(ConfigError, match=message):
        with_overrides(params, {"experiments.by_policy": entry})


def test_policy_names_follow_the_profiles_policy_per(params):
    # one policy per setting: a task-size setting trains a policy of its own
    own = {"fig6_0.3": {"happo": {"credit": "team"}}}
    p = with_overrides(params, {"experiments.policy_per": "setting", "experiments.by_policy": own})
    from lain.experiments import policy_params
    assert policy_params(p, "fig6_0.3", "happo").training.credit == "team"
    # the removed key is refused by name
    with pytest.raises(ConfigError, match="budget_scale_by_uavs: unknown key"):
        with_overrides(params, {"experiments.budget_scale_by_uavs": {8: 2.0}})


