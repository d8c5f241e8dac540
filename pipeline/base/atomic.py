"""Outputs that appear whole or not at all: files and folders written under a temporary name, then renamed.

- `atomic_path`: one file. The temporary file sits beside the target as
  ``.NAME.PID.RANDOM.part``; on success it is renamed onto the target.
- `staged_folder`: a folder of outputs. Files are written into
  ``DIR.partial-PID-RANDOM`` beside ``DIR`` and moved into ``DIR`` only when
  the whole job has succeeded; outputs of an earlier run that this one does
  not write (``events.mcap`` after ``--no-mcap``) are removed then, so the
  folder never mixes two runs. A job that fails leaves ``DIR`` as it was,
  and creates no ``DIR`` that did not exist.
- A run killed outright (``kill -9``, a power cut) cannot clean up after
  itself: its temporary names carry its process id, and the next write to
  the same place removes those of processes that no longer run.
- Output problems (a folder that is a file, no permission, a full disk)
  become one `OutputError` naming the path, never a traceback.

Ground level: imports nothing of the package but its errors.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import CollideError

_ACTIVE: set[Path] = set()  # temporary files and staging folders of this process, removed on a signal


def remove_active() -> None:
    """Remove this process's temporary outputs now (a termination signal: there is no unwinding to do it)."""
    for path in list(_ACTIVE):
        with contextlib.suppress(OSError):
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    _ACTIVE.clear()


_STALE = re.compile(r"(?:\.(?P<file>.+)\.(?P<pid1>\d+)\.[^.]+\.part|(?P<dir>.+)\.partial-(?P<pid2>\d+)-.+)$")


class OutputError(CollideError):
    """An output that cannot be written: the path and the reason, in the user's words."""

    def __init__(self, path: str | Path, reason: str) -> None:
        super().__init__(f"{path}: {reason}")


def describe(exc: OSError) -> str:
    """An OS error as a user reads it (no errno numbers, no Python names)."""
    if exc.errno == errno.ENOSPC:
        return "the disk is full (no space left on the device)"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return "no permission to write there"
    if exc.errno == errno.EROFS:
        return "the file system is read-only"
    if exc.errno == errno.ENOTDIR:
        return "a file stands where a folder is needed"
    if exc.errno == errno.EISDIR:
        return "a folder stands where a file is needed"
    if exc.errno == errno.EDQUOT:
        return "the disk quota is exceeded"
    return exc.strerror or exc.__class__.__name__


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def clean_stale(folder: Path, name: str) -> None:
    """Remove temporary files and staging folders for ``name`` left in ``folder`` by processes no longer running."""
    try:
        entries = list(folder.iterdir())
    except OSError:
        return
    for entry in entries:
        m = _STALE.match(entry.name)
        if not m or (m["file"] or m["dir"]) != name:
            continue
        if _alive(int(m["pid1"] or m["pid2"])):
            continue
        with contextlib.suppress(OSError):
            shutil.rmtree(entry) if entry.is_dir() else entry.unlink()


def _writable_parent(target: Path) -> tuple[Path, list[Path]]:
    """The target's folder, made when missing; and the folders made for it (to remove if the output fails)."""
    parent = target.parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(target, f"{parent} is a file, not a folder")
    made = [p for p in (parent, *parent.parents) if not p.exists()]
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(target, describe(exc)) from None
    return parent, made


def _remove_made(made: list[Path]) -> None:
    for folder in made:  # deepest first
        with contextlib.suppress(OSError):
            folder.rmdir()  # only if empty


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success it is renamed onto ``target``.

    On any exception the temporary file is removed and ``target`` is left as
    it was (absent, or its previous content).

    Raises:
        OutputError: the target's folder cannot be made or written, the target is a folder,
            or writing failed (a full disk, …).
    """
    target = Path(target)
    if target.is_dir():
        raise OutputError(target, "a folder stands where the output file is to be written")
    parent, made = _writable_parent(target)
    clean_stale(parent, target.name)
    try:
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{target.name}.{os.getpid()}.", suffix=".part")
    except OSError as exc:
        _remove_made(made)
        raise OutputError(target, describe(exc)) from None
    os.close(fd)
    tmp_path = Path(tmp)
    _ACTIVE.add(tmp_path)
    # mkstemp makes the file private (0600); an output is an ordinary file: 0666 less the umask
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        try:
            yield tmp_path
            os.replace(tmp_path, target)
        except OSError as exc:
            raise OutputError(target, describe(exc)) from None
    finally:
        _ACTIVE.discard(tmp_path)
        if tmp_path.exists():
            tmp_path.unlink()
        if not target.exists():
            _remove_made(made)


def check_writable(target: str | Path) -> None:
    """Whether the file ``target`` can be written, asked before the work that makes it (a calibration's
    minutes are not spent on an output that cannot be written); nothing is left behind.

    Raises:
        OutputError: as `atomic_path` would.
    """
    target = Path(target)
    if target.is_dir():
        raise OutputError(target, "a folder stands where the output file is to be written")
    parent, made = _writable_parent(target)
    try:
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{target.name}.{os.getpid()}.", suffix=".part")
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputError(target, describe(exc)) from None
    finally:
        _remove_made(made)


def write_text_atomic(target: str | Path, text: str) -> None:
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


@contextlib.contextmanager
def staged_folder(target: str | Path, outputs: tuple[str, ...] = ()) -> Iterator[Path]:
    """Yield a staging folder beside ``target``; on success its files are moved into ``target``.

    Args:
        outputs: the names this kind of job writes; those already in ``target``
            that the job did not write this time are removed on success.

    Raises:
        OutputError: ``target`` is a file, or its parent cannot be written.
    """
    target = Path(target)
    if target.exists() and not target.is_dir():
        raise OutputError(target, "a file stands where the output folder is to be written")
    parent, made = _writable_parent(target)
    clean_stale(parent, target.name)
    try:
        staging = Path(tempfile.mkdtemp(dir=parent, prefix=f"{target.name}.partial-{os.getpid()}-"))
    except OSError as exc:
        raise OutputError(target, describe(exc)) from None
    _ACTIVE.add(staging)
    try:
        yield staging
        try:
            if not target.exists():  # a new folder: all of it appears at once
                os.rename(staging, target)
                return
            written = {f.name for f in staging.iterdir()}
            for name in outputs:
                if name not in written and (target / name).is_file():
                    (target / name).unlink()
                elif name not in written and (target / name).is_dir():
                    shutil.rmtree(target / name)
            for f in staging.iterdir():
                if f.is_dir() and (target / f.name).is_dir():  # a folder output replaces the old one whole
                    old = target / f".{f.name}.old-{os.getpid()}"
                    os.replace(target / f.name, old)
                    os.replace(f, target / f.name)
                    shutil.rmtree(old, ignore_errors=True)
                    continue
                os.replace(f, target / f.name)
        except OSError as exc:
            raise OutputError(target, describe(exc)) from None
    finally:
        _ACTIVE.discard(staging)
        shutil.rmtree(staging, ignore_errors=True)
        if not target.exists():
            _remove_made(made)


def refuse_overwriting_inputs(outputs: Iterable[str | Path], inputs: Iterable[object]) -> None:
    """An output that is one of the inputs would replace it: refused before anything is read.

    Raises:
        OutputError: naming the output that is also an input.
    """
    def resolved(p: str | Path) -> Path:
        try:
            return Path(p).resolve()
        except (RuntimeError, OSError):  # a symbolic link loop: the reader says so
            return Path(os.path.abspath(p))

    given = {resolved(p) for p in inputs if p is not None and isinstance(p, str | Path)}
    for out in outputs:
        if resolved(out) in given:
            raise OutputError(out, "this is an input of the same command: writing there would replace it "
                              "(choose another output)")
