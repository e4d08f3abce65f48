"""lain.atomic: a full disk stops a write with one clear error (disk full, the file, its size),
leaving the previous version of the file exactly as it was and no temporary beside it; checkpoints
check their own content; training stopped by a full disk resumes to the same run.

The full-disk tests run on two kinds of full disk: a real one (a small tmpfs, mounted when the
tests run as root) and os.write made to fail with ENOSPC (no space left on device) once ROOM
bytes have been written under the folder. Training uses the tiny FakeEnv runs of tests/test_marl.py.
"""
from __future__ import annotations

import errno
import os
import re
import subprocess
import sys
from pathlib import Path

import matplotlib.pyplot as plt
import nbformat
import numpy as np
import pandas as pd
import pytest
import torch
from papermill.iorw import local_file_io_cwd, papermill_io, write_ipynb

from lain import atomic, plots
from lain.atomic import DiskFullError
from lain.marl import CheckpointError, train
from lain.marl.checkpoint import read_checkpoint, save_checkpoint
from lain.marl.train import default_env_factory
from lain.resolve import write_resolved
from conftest import fill
from test_marl import base_params, tiny, weights  # noqa: F401 (fixture)

pytestmark = pytest.mark.no_kernels        # runs none of lain's numba kernels (training: FakeEnv)

ROOM = 8192          # bytes a full disk still takes: two tmpfs pages; every write below is larger
_write = os.write


class Injected:
    """os.write on files under `folder`, as on a disk with ROOM bytes left once fill() is
    called (other files are written as usual)."""

    def __init__(self, folder: Path, monkeypatch):
        self.folder, self.room = folder, None
        folder.mkdir()
        monkeypatch.setattr(os, "write", self._write)

    def _write(self, fd, data):
        if self.room is None or not Path(os.readlink(f"/proc/self/fd/{fd}")).is_relative_to(
                self.folder):
            return _write(fd, data)
        if self.room == 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = _write(fd, memoryview(data)[:self.room])
        self.room -= n
        return n

    def fill(self):
        self.room = ROOM

    def free(self):
        self.room = None


class Tmpfs:
    """A real full disk: a filler file takes all but ROOM bytes of a small tmpfs."""

    def __init__(self, mount: Path):
        self.mount, self.folder = mount, mount / "out"
        self.folder.mkdir()

    def fill(self):
        self.filler = fill(self.mount, leave=ROOM)

    def free(self):
        self.filler.unlink()


@pytest.fixture(params=["tmpfs", "injected"])
def disk(request, tmp_path, monkeypatch):
    if request.param == "tmpfs":
        return Tmpfs(request.getfixturevalue("tmpfs")("4m"))
    return Injected(tmp_path / "out", monkeypatch)


# --- every writer -------------------------------------------------------------------------------
# Each writes version v (0: the previous one, 1: the new one) of one output into a folder.

def _figure(folder: Path, v: int) -> None:
    fig, ax = plt.subplots()
    ax.plot(np.sin(np.arange(3000) * (v + 1)))       # a few thousand points: a PDF > ROOM
    try:
        plots.save(fig, folder / "fig")
    finally:
        plt.close(fig)


def _notebook(folder: Path, v: int) -> None:
    cell = nbformat.v4.new_markdown_cell(f"version {v}\n" * 2000, id="text")    # a fixed id
    nb = nbformat.v4.new_notebook(cells=[cell])
    write_ipynb(nb, str(folder / "run.ipynb"))       # through papermill, as its command writes


# name: (write, the file whose write fails (relative to the folder), what the message says is
# unchanged)
WRITERS = {
    "write_bytes": (lambda d, v: atomic.write_bytes(d / "blob.bin", bytes([v]) * 50_000),
                    "blob.bin", "blob.bin"),
    "write_text": (lambda d, v: atomic.write_text(d / "notes.md", f"version {v}\n" * 5000),
                   "notes.md", "notes.md"),
    "write_csv": (lambda d, v: atomic.write_csv(pd.DataFrame({"x": range(5000), "v": v}),
                                                d / "table.csv"), "table.csv", "table.csv"),
    "plots.save": (_figure, "fig.pdf", "fig.pdf"),   # the PDF first: the PNG is not reached
    "replace_dir": (lambda d, v: atomic.replace_dir(d / "resolved", {
        "a.json": f"{v}\n", "sub/big.json": f"{v}\n" * 25_000}),
        "resolved/sub/big.json", "resolved"),
    "save_checkpoint": (lambda d, v: save_checkpoint(d / "checkpoint.pt", {
        "update": v, "w": torch.full((20_000,), float(v))}), "checkpoint.pt", "checkpoint.pt"),
    "papermill": (_notebook, "run.ipynb", "run.ipynb"),
}


def _files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("writer", WRITERS)
def test_a_full_disk_raises_disk_full_and_keeps_the_previous_version(disk, writer, tmp_path):
    write, failing, kept = WRITERS[writer]
    roomy = tmp_path / "roomy"
    roomy.mkdir()
    write(roomy, 1)                                  # the new version, where it fits
    write(disk.folder, 0)
    before = _files(disk.folder)
    disk.fill()
    with pytest.raises(DiskFullError) as raised:
        write(disk.folder, 1)
    err, path = raised.value, disk.folder / failing
    assert isinstance(err, OSError) and err.errno == errno.ENOSPC and err.filename == str(path)
    size = (roomy / failing).stat().st_size
    assert str(err).startswith(f"disk full: could not write {path} ({size:,} bytes; ")
    assert str(err).endswith(f" bytes free on that file system); nothing was half-written, the "
                             f"previous {kept} is unchanged. Free some space and run again.")
    assert _files(disk.folder) == before             # no temporary; the old bytes, exactly
    disk.free()
    write(disk.folder, 1)                            # room again: the new version, whole
    assert _files(disk.folder)[failing] == (roomy / failing).read_bytes()


def test_the_message_names_the_stage_and_a_first_write_leaves_nothing(disk, monkeypatch):
    monkeypatch.setenv("DVC_STAGE", "train@happo-default-0")
    disk.fill()
    with pytest.raises(DiskFullError) as raised:
        atomic.write_bytes(disk.folder / "checkpoint.pt", b"x" * 50_000)
    assert re.fullmatch(rf"stage train@happo-default-0: disk full: could not write "
                        rf"{re.escape(str(disk.folder))}/checkpoint\.pt \(50,000 bytes; [\d,]+ "
                        rf"bytes free on that file system\); nothing was half-written\. Free "
                        rf"some space and run again\.", str(raised.value))
    assert os.listdir(disk.folder) == []


@pytest.mark.parametrize("failure", [OSError(errno.EIO, "I/O error"), KeyboardInterrupt()],
                         ids=["EIO", "KeyboardInterrupt"])
def test_any_failure_mid_write_leaves_no_temporary(tmp_path, monkeypatch, failure):
    target = tmp_path / "notes.md"
    atomic.write_text(target, "old\n")

    def half_then_fail(fd, data):
        _write(fd, memoryview(data)[:100])
        raise failure
    monkeypatch.setattr(os, "write", half_then_fail)
    with pytest.raises(type(failure)) as raised:
        atomic.write_text(target, "new\n" * 1000)
    assert not isinstance(raised.value, DiskFullError)   # not a full disk: raised as it was
    assert os.listdir(tmp_path) == ["notes.md"] and target.read_text() == "old\n"


def test_files_get_the_mode_open_gives(tmp_path):
    (tmp_path / "plain").write_text("x")
    mode = (tmp_path / "plain").stat().st_mode & 0o777
    atomic.write_text(tmp_path / "atomic", "x")
    atomic.replace_dir(tmp_path / "dir", {"a/b.json": "{}"})
    (tmp_path / "plain_dir").mkdir()
    assert (tmp_path / "atomic").stat().st_mode & 0o777 == mode
    assert (tmp_path / "dir" / "a" / "b.json").stat().st_mode & 0o777 == mode
    assert ((tmp_path / "dir").stat().st_mode & 0o777
            == (tmp_path / "plain_dir").stat().st_mode & 0o777)


def test_write_resolved_replaces_the_folder_whole(tmp_path):
    out = tmp_path / "runs" / "resolved"          # its parent is made, as before
    files = write_resolved("smoke", out)
    (out / "stale.json").write_text("{}")
    write_resolved("smoke", out)
    assert _files(out) == {rel: text.encode() for rel, text in files.items()}
    assert os.listdir(out.parent) == ["resolved"]


# --- papermill --------------------------------------------------------------------------------

def test_papermill_writes_local_notebooks_through_lain():
    # a fresh interpreter that imports papermill alone: the entry point installs the handler
    code = ("from papermill.iorw import S3Handler, papermill_io as io\n"
            "h = io.get_handler('runs/x.ipynb')\n"
            "print(type(h).__module__, io.get_handler('local') is h, "
            "io.get_handler('s3://b/x.ipynb') is S3Handler)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["lain.atomic", "True", "True"]   # --cwd goes to it too; s3:// is papermill's
    assert papermill_io.get_handler("some.ipynb") is atomic.notebook_handler


def test_the_notebook_handler_keeps_papermills_cwd_and_checks(tmp_path):
    with local_file_io_cwd(str(tmp_path)):               # papermill --cwd
        papermill_io.write("{}\n", "run.ipynb")
        with pytest.raises(FileNotFoundError, match="output folder nowhere doesn't exist"):
            papermill_io.write("{}\n", "nowhere/run.ipynb")
    assert os.listdir(tmp_path) == ["run.ipynb"] and (tmp_path / "run.ipynb").read_text() == "{}\n"


# --- checkpoints check their content ----------------------------------------------------------

PAYLOAD = {"update": 3,
           "curve": [{"update": 1, "loss": 0.25}, {"update": 2, "loss": float("nan")}],
           "algo": {"w": torch.full((1000,), 1234.5), "b": torch.arange(6, dtype=torch.bfloat16),
                    "step": torch.tensor(7), "mask": torch.tensor([True, False])}}


def test_an_intact_checkpoint_reads_back_equal(tmp_path):
    ck = read_checkpoint(save_checkpoint(tmp_path / "checkpoint.pt", PAYLOAD))
    assert ck["format"] == "lain.marl.checkpoint/2" and re.fullmatch("[0-9a-f]{64}", ck["digest"])
    assert ck["update"] == 3 and ck["curve"][0] == {"update": 1, "loss": 0.25}
    assert np.isnan(ck["curve"][1]["loss"])
    for k, t in PAYLOAD["algo"].items():
        assert ck["algo"][k].dtype == t.dtype and torch.equal(ck["algo"][k], t), k
    save_checkpoint(tmp_path / "checkpoint.pt", ck)          # read back and saved again: fine
    assert read_checkpoint(tmp_path / "checkpoint.pt")["digest"] == ck["digest"]


def test_a_flipped_byte_in_tensor_data_is_caught(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", PAYLOAD)
    data = bytearray(path.read_bytes())
    at = data.find(torch.full((4,), 1234.5).numpy().tobytes())   # w's data, stored as is
    data[at + 1] ^= 0x01
    path.write_bytes(bytes(data))
    w = torch.load(path, weights_only=True)["algo"]["w"]
    assert not torch.equal(w, PAYLOAD["algo"]["w"])               # torch.load alone: no error
    with pytest.raises(CheckpointError, match=rf"{re.escape(str(path))}: damaged: its content "
                       "does not match the digest it was saved with; delete it"):
        read_checkpoint(path)


def test_a_truncated_checkpoint_is_caught(tmp_path):
    path = save_checkpoint(tmp_path / "checkpoint.pt", PAYLOAD)
    path.write_bytes(path.read_bytes()[:path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match=rf"{re.escape(str(path))}: not a readable"):
        read_checkpoint(path)


# --- training ---------------------------------------------------------------------------------

def _same_weights(a, b):
    for x, y in zip(weights(a), weights(b)):
        for k in x:
            assert torch.equal(x[k], y[k]), k


def test_training_stopped_by_a_full_disk_resumes_to_the_same_run(base_params, disk, tmp_path):
    params = tiny(base_params, **{"training.checkpoint_every_updates": 1})    # 4 updates
    full = train("happo", params, 0, tmp_path / "full", progress=False)

    def filling(update):
        if update == 2:        # update 3 begins: update 2's checkpoint is on disk
            disk.fill()
        return default_env_factory(params, 0)(update)
    out = disk.folder
    # update 3's curve.csv (< 1 kB) still fits, its checkpoint (about 60 kB) does not
    with pytest.raises(DiskFullError, match=rf"could not write {re.escape(str(out))}/checkpoint"):
        train("happo", params, 0, out, progress=False, make_env=filling, foreign="restart")
    assert sorted(os.listdir(out)) == ["checkpoint.pt", "curve.csv"]
    assert read_checkpoint(out / "checkpoint.pt")["update"] == 2
    disk.free()
    resumed = train("happo", params, 0, out, progress=False,
                    foreign="restart")
    pd.testing.assert_frame_equal(full.curve(), resumed.curve())
    _same_weights(full.checkpoint, resumed.checkpoint)
