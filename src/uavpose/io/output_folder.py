"""Output folders that never destroy input or earlier results.

Every command that writes a folder goes through :func:`output_folder`:

- ``--out`` may not be, lie inside or lie above any input path;
- an existing folder is replaced only with ``overwrite``, and only when this program wrote it
  (it holds the marker file :data:`MARKER`); a folder of unknown files is never replaced;
- the whole folder is built under a temporary name beside ``--out`` and swapped into place at the
  end, so ``--out`` is at any instant the complete old folder or the complete new one;
- a lock beside ``--out``, held from the checks to the swap, refuses a second run into the same
  folder at once;
- temporary folders left by a killed run are removed (and an interrupted swap is undone) by the
  next run into the same folder, under the lock.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import fcntl
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Iterator

from ..errors import InputError

MARKER = ".uavpose-output"
"""The file every folder written by uavpose holds; ``--overwrite`` replaces only such folders."""

_TMP_TAG = ".uavpose-"
_RENAME_EXCHANGE = 2  # linux/fs.h


def _resolved(p: str | Path) -> Path:
    return Path(os.path.realpath(str(p)))  # literally, as every write takes it (a shell expands ~ before)


def _within(inner: Path, outer: Path) -> bool:
    return inner == outer or outer in inner.parents


def check_output_path(out: str | Path, inputs: Iterable[str | Path | None] = (), overwrite: bool = False,
                      flag: str = "--out") -> Path:
    """Refuse an ``out`` that would destroy an input or a folder this program did not write.

    Returns ``out`` as a Path. Raises :class:`InputError` naming the path and the problem.
    """
    out = Path(out)
    real_out = _resolved(out)
    for p in inputs:
        if p is None or isinstance(p, tuple):
            continue
        real_in = _resolved(p)
        if _within(real_out, real_in):
            where = "is" if real_out == real_in else "lies inside"
            raise InputError(f"{flag} {out}: {where} the input {p}; choose a folder outside the inputs")
        if _within(real_in, real_out):
            raise InputError(f"{flag} {out}: holds the input {p}; choose a folder outside the inputs")
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise InputError(f"{flag} {out}: exists and is not a folder")
        if any(out.iterdir()):
            if not overwrite:
                raise InputError(f"{flag} {out}: exists already and is not empty (add --overwrite to replace "
                                 "a folder uavpose wrote)")
            if not (out / MARKER).is_file():
                raise InputError(f"{flag} {out}: not a folder uavpose wrote (no {MARKER} in it); it is never "
                                 "replaced: remove it yourself or choose another folder")
    parent = real_out.parent
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{flag} {out}: {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {out}: {probe} is not writable")
    return out


@contextmanager
def _lock(out: Path, flag: str) -> Iterator[None]:
    """An exclusive lock on ``.<name>.uavpose-lock`` beside ``out``, removed when released."""
    path = out.parent / f".{out.name}{_TMP_TAG}lock"
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise InputError(f"{flag} {out}: another uavpose is writing this folder now") from None
            raise
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:  # not a lock file that its holder removed while we waited
            break
        os.close(fd)
    try:
        yield
    finally:
        try:
            os.unlink(path)
        finally:
            os.close(fd)


def _leftovers(out: Path) -> list[Path]:
    prefix = f".{out.name}{_TMP_TAG}"
    return [p for p in out.parent.iterdir() if p.name.startswith(prefix) and p.name.endswith((".tmp", ".old"))]


def clean_leftovers(out: Path) -> None:
    """Undo an interrupted swap and remove what a killed run left beside ``out`` (call under the lock)."""
    if not out.parent.is_dir():
        return
    for p in _leftovers(out):
        if p.name.endswith(".old") and not out.exists() and (p / "x").is_dir():
            os.replace(p / "x", out)  # the earlier result, moved aside by a swap that was cut short
        shutil.rmtree(p, ignore_errors=True)


def _exchange(a: Path, b: Path) -> bool:
    """Swap ``a`` and ``b`` in one step (Linux renameat2); False where the system cannot."""
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return False
    try:
        renameat2 = ctypes.CDLL(libc_name, use_errno=True).renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    rc = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE)
    return rc == 0


def _swap_into_place(tmp: Path, out: Path) -> None:
    if not out.exists():
        os.replace(tmp, out)
        return
    if _exchange(tmp, out):
        shutil.rmtree(tmp, ignore_errors=True)  # tmp now holds the old folder
        return
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}{_TMP_TAG}", suffix=".old", dir=out.parent))
    os.replace(out, old / "x")
    os.replace(tmp, out)
    shutil.rmtree(old, ignore_errors=True)


def final_name(folder: Path) -> str:
    """The name ``folder`` will have: its own, or, for a folder :func:`output_folder` is still
    building, the name of the ``--out`` it will replace."""
    name = folder.name
    if name.startswith(".") and name.endswith(".tmp") and _TMP_TAG in name:
        return name[1:name.rindex(_TMP_TAG)]
    return name


@contextmanager
def output_folder(out: str | Path, inputs: Iterable[str | Path | None] = (), overwrite: bool = False,
                  flag: str = "--out") -> Iterator[Path]:
    """Check ``out``, lock it, and yield an empty temporary folder beside it to write into.

    On a normal exit the temporary folder gets the marker and replaces ``out`` in one step; on
    any exception (Ctrl-C and SIGTERM included) it is removed and ``out`` is left as it was.
    """
    out = check_output_path(out, inputs, overwrite, flag)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{flag} {out}: cannot create {out.parent} ({e.strerror})") from None
    with _lock(out, flag):
        clean_leftovers(out)
        check_output_path(out, inputs, overwrite, flag)  # as it is now that the folder is ours
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}{_TMP_TAG}", suffix=".tmp", dir=out.parent))
        try:
            yield tmp
            (tmp / MARKER).write_text("written by uavpose; --overwrite may replace this folder\n")
            _swap_into_place(tmp, out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise


__all__ = ["MARKER", "check_output_path", "clean_leftovers", "final_name", "output_folder"]
