"""lain.resolve: the pipeline's first stage writes what each stage reads, and only that."""
import json

import pytest

from lain.config import ConfigError, load_params, with_overrides
from lain.resolve import main, resolved_files, write_resolved


@pytest.fixture(scope="module")
def params():
    return load_params("params.yaml")


def test_every_setting_variant_and_point_has_its_file(params):
    files = resolved_files(params)
    assert json.loads(files["settings/fig5_2.json"])["scenario"]["n_uavs"] == 2
    assert json.loads(files["settings/default.json"])["scenario"] == \
        json.loads(files["sections/scenario.json"])
    variant = json.loads(files["variants/hid_64.json"])
    assert variant["training"]["hidden"] == 64 and variant["seeds"] == [0, 1]
    point = json.loads(files["points/fig6-0.3.json"])
    assert point == {"sweep": "fig6", "setting": "fig6_0.3", "x": 0.3,
                     "key": "scenario.task.size_mean_mbit"}
    assert json.loads(files["points/fig5-default.json"])["setting"] == "default"
    assert "profiles" not in json.loads(files["params.json"])


def test_changing_one_sweep_value_changes_only_its_files(params):
    before = resolved_files(params)
    values = list(params.sweeps["fig6"].values)
    after = resolved_files(with_overrides(params, {"sweeps.fig6.values": values[:-1] + [1.3]}))
    changed = {k for k in before.keys() | after.keys() if before.get(k) != after.get(k)}
    assert changed == {"params.json", "sweeps/fig6.json", "settings/fig6_1.1.json",
                       "settings/fig6_1.3.json", "points/fig6-1.1.json", "points/fig6-1.3.json"}


def test_a_training_change_reaches_every_run_but_no_point(params):
    before = resolved_files(params)
    after = resolved_files(with_overrides(params, {"training.ppo_epochs": 3}))
    changed = {k for k in before if before[k] != after[k]}
    assert {k for k in changed if k.startswith("points/")} == set()
    assert all(k in changed for k in before if k.startswith(("settings/", "variants/")))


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
    assert main([]) == 2
