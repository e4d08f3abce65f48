import os
from pathlib import Path

import pytest
from hypothesis import settings

ROOT = Path(__file__).resolve().parents[1]
settings.register_profile("ci", max_examples=25, deadline=None)
settings.load_profile("ci")


@pytest.fixture(scope="session")
def params():
    from lain.config import load_params
    return load_params(ROOT / "params.yaml")


@pytest.fixture(autouse=True, scope="session")
def _repo_cwd():
    os.chdir(ROOT)
