"""One description of the machine, in the benchmarks' output and in the run record."""
import inspect
import platform
from datetime import datetime, timezone

import pytest

from lain import machine, runstatus

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)


@pytest.fixture
def known(monkeypatch):
    monkeypatch.setattr(machine, "cpu_model", lambda: "Some CPU 9000")
    monkeypatch.setattr(machine, "cores", lambda: 3)
    monkeypatch.setattr(machine.os, "getloadavg", lambda: (1.234, 0.0, 0.0))


def test_the_description_names_the_cpu_first_then_cores_load_and_extras(known):
    arch = platform.machine()
    assert machine.describe() == f"Some CPU 9000, {arch}, 3 cpu, load 1.23"
    assert machine.describe("torch 9", load=False) == f"Some CPU 9000, {arch}, 3 cpu, torch 9"


def test_the_cpu_model_is_a_name():
    assert machine.cpu_model().strip()


def test_the_run_record_and_the_benchmarks_use_it(known, tmp_path):
    rec = runstatus.record_stage(tmp_path, datetime(2026, 1, 1, tzinfo=timezone.utc), 1.0, "a",
                                 1.0, 2)
    assert (rec["sittings"][0]["cpu"], rec["sittings"][0]["cores"]) == ("Some CPU 9000", 3)
    from lain import bench
    assert bench._machine().startswith("Some CPU 9000, ")
    assert bench._machine().endswith(f", python {platform.python_version()}")
    # the learners' benchmarks train before they describe: read what they call instead
    from lain.tools import learn_bench, train_bench
    for mod in (train_bench, learn_bench):
        assert "describe(" in inspect.getsource(mod) and "cpu_count" not in inspect.getsource(mod)
