"""The papermill engine of the stages (`papermill --engine lain`, lain/papermill_engine.py):
papermill's own, with the kernel stopped at once after the last cell instead of shut down."""
import os
import subprocess
import sys
from pathlib import Path

import nbformat
import papermill
import pytest
import yaml
from papermill.engines import NBClientEngine, papermill_engines

from conftest import printed

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]


def test_every_stage_runs_its_notebook_on_lains_engine():
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    cmds = {name: s.get("do", s)["cmd"] for name, s in stages.items()}
    notebooks = {name: cmd for name, cmd in cmds.items() if cmd.startswith("papermill ")}
    assert len(notebooks) == 17, sorted(notebooks)
    for name, cmd in notebooks.items():
        assert " --engine lain " in cmd, name


def test_the_entry_point_gives_nbclients_engine_with_an_immediate_stop():
    from lain.papermill_engine import LainEngine
    assert papermill_engines.get_engine("lain") is LainEngine
    assert issubclass(LainEngine, NBClientEngine)
    # what `papermill --engine lain` resolves in a fresh interpreter (the entry point's load)
    code = ("from papermill.engines import papermill_engines as e\n"
            "print(e.get_engine('lain').__module__)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["lain.papermill_engine"]


def test_the_kernel_is_stopped_after_the_last_cell_with_every_output_kept(tmp_path):
    """The last cell writes a file, prints and registers an exit hook. The file and the printed
    line are there, the kernel process is gone when papermill returns, and its exit hook never
    ran: it was stopped, not shut down (papermill's own engine would run the hook)."""
    hook, data = tmp_path / "hook-ran", tmp_path / "data.txt"
    nb = nbformat.v4.new_notebook(cells=[
        nbformat.v4.new_code_cell("n = 3", metadata={"tags": ["parameters"]}),
        nbformat.v4.new_code_cell(
            "import atexit, os\n"
            f"atexit.register(lambda: open({str(hook)!r}, 'w').write('ran'))\n"
            f"with open({str(data)!r}, 'w') as f:\n"
            "    f.write('x' * n)\n"
            "print('pid', os.getpid())")])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3",
                                 "language": "python"}
    nbformat.write(nb, tmp_path / "in.ipynb")
    papermill.execute_notebook(str(tmp_path / "in.ipynb"), str(tmp_path / "out.ipynb"),
                               parameters={"n": 5}, engine_name="lain", kernel_name="python3",
                               progress_bar=False)
    pid = int(printed(tmp_path / "out.ipynb").split()[1])
    assert data.read_text() == "xxxxx"
    with pytest.raises(ProcessLookupError):                 # no such process any more
        os.kill(pid, 0)
    assert not hook.exists()
