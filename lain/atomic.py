"""Writes that leave the old file or the new one, never half of one: every file the project writes.

A file is written to a temporary file beside it, flushed to disk, then renamed over the old one,
so a run stopped mid-write (killed, or out of disk space) leaves the previous version and no
temporary behind. A full disk raises DiskFullError, one line that says so, names the file and
how much was being written, and, under `dvc repro`, names the stage.
"""
from __future__ import annotations

import errno
import io
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["DiskFullError", "write_bytes", "write_text", "write_csv", "save_figure",
           "replace_dir"]

FULL = (errno.ENOSPC, errno.EDQUOT)       # out of space, out of quota
# The mode a plain open() gives a new file. mkstemp makes 0600, and DVC copies outputs into its
# cache with their mode. Read once: reading the umask means setting it, for every thread.
_UMASK = os.umask(0)
os.umask(_UMASK)


class DiskFullError(OSError):
    """OSError(errno, message, filename) of a write that failed because the file system (or the
    user's quota) is full; str() is the message alone."""

    def __str__(self) -> str:
        return self.strerror


def _raise_if_full(exc: BaseException, path: Path, size: int, kept: Path | None = None) -> None:
    """Raise DiskFullError from `exc` where it is a full disk's. kept: what the failed write of
    `size` bytes to `path` left as it was (default: path)."""
    if not isinstance(exc, OSError) or isinstance(exc, DiskFullError) or exc.errno not in FULL:
        return
    kept = kept or path
    try:
        free = f"{shutil.disk_usage(path.parent).free:,} bytes free on that file system"
    except OSError:
        free = "free space unknown"
    stage = os.environ.get("DVC_STAGE")                 # set by dvc for every stage command
    message = (f"{f'stage {stage}: ' if stage else ''}disk full: could not write {path} "
               f"({size:,} bytes; {free}); nothing was half-written"
               + (f", the previous {kept.name} is unchanged" if kept.exists() else "")
               + ". Free some space and run again.")
    raise DiskFullError(exc.errno, message, str(path)) from exc


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:                                         # os.write may write part of it
        view = view[os.write(fd, view):]
    os.fsync(fd)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Replace the file at `path` with `data`, whole or not at all. Its folder must exist."""
    path, tmp = Path(path), None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        try:
            os.fchmod(fd, 0o666 & ~_UMASK)
            _write_all(fd, data)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as exc:                        # KeyboardInterrupt too: no leftovers
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)
        _raise_if_full(exc, path, len(data))
        raise
    return path


def write_text(path: str | Path, text: str) -> Path:
    return write_bytes(path, text.encode("utf-8"))


def write_csv(df, path: str | Path, **to_csv_kwargs) -> Path:
    """`df.to_csv(path, **to_csv_kwargs)` (index=False unless given), atomically."""
    return write_text(path, df.to_csv(**{"index": False, **to_csv_kwargs}))


def save_figure(fig, path: str | Path, **savefig_kwargs) -> Path:
    """`fig.savefig(path, **savefig_kwargs)`, atomically: the same bytes, rendered in memory."""
    buf = io.BytesIO()
    fig.savefig(buf, format=Path(path).suffix.lstrip("."), **savefig_kwargs)
    return write_bytes(path, buf.getvalue())


def replace_dir(out_dir: str | Path, files: dict[str, str]) -> Path:
    """Replace the folder out_dir by one holding `files` ({path relative to it: text}): built
    beside it, then swapped in, so that a failed build leaves the old folder as it was."""
    out = Path(out_dir)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    try:
        os.chmod(tmp, 0o777 & ~_UMASK)                  # mkdtemp makes 0700
        for rel, text in files.items():
            data = text.encode("utf-8")
            try:
                (tmp / rel).parent.mkdir(parents=True, exist_ok=True)
                fd = os.open(tmp / rel, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
                try:
                    _write_all(fd, data)
                finally:
                    os.close(fd)
            except OSError as exc:
                _raise_if_full(exc, out / rel, len(data), kept=out)
                raise
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


# --- papermill --------------------------------------------------------------------------------
# The stages run notebooks with the `papermill` command, which rewrites the executed notebook
# after every cell. The "local" papermill.io entry point (pyproject.toml) loads
# `notebook_handler`, so those writes are atomic too. It is made on first use (PEP 562 module
# __getattr__): papermill loads it while importing itself, and training imports this module
# without needing papermill.

def _notebook_handler(iorw) -> Any:
    class NotebookHandler(iorw.LocalHandler):
        """papermill's handler for local paths, with write() made atomic."""

        def write(self, buf: str, path: str) -> None:
            with iorw.chdir(self._cwd):
                folder = os.path.dirname(path)
                if folder and not os.path.exists(folder):      # LocalHandler's check
                    raise FileNotFoundError(f"output folder {folder} doesn't exist.")
                write_text(path, buf)

    handler = NotebookHandler()
    # papermill puts entry points in front of its own handlers, but sends a path without a
    # scheme to the first "local" handler registered, its own: put this one in its place.
    pm = iorw.papermill_io
    pm._handlers = [(s, handler if s == "local" else h) for s, h in pm._handlers]
    return handler


def __getattr__(name: str) -> Any:
    if name != "notebook_handler":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from papermill import iorw          # a first import loads the entry point: this, once more
    if name not in globals():
        globals()[name] = _notebook_handler(iorw)
    return globals()[name]
