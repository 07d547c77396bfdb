"""Atomic file output: a reader, or a crash, never sees a half-written file or directory.

- :func:`atomic_path`: a temporary name beside the file, renamed over it on success and
  removed on any failure (for writers that want a path, such as HDF5 or PNG);
- :func:`atomic_write_bytes`, :func:`atomic_write_text`: the same for data in memory;
- :func:`staged_directory`: a whole output directory, written into a hidden staging
  directory and moved into place at the end, so a failed run leaves the target exactly
  as it was (and does not create it).
"""

from __future__ import annotations

import os
import secrets
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def _temp_name(path: Path, suffix: str = ".tmp") -> Path:
    return path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}{suffix}")


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` that becomes ``path`` when the block succeeds.

    Parameters
    ----------
    path : str or Path
        The file to write (replaced if it exists); its directory must exist.

    Yields
    ------
    Path
        Where to write, a hidden name in the same directory (same file system, so the
        final ``os.replace`` is atomic).

    Raises
    ------
    OSError
        When the file cannot be written or renamed; the temporary file is removed.
    """
    path = Path(path)
    tmp = _temp_name(path)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file, fsync, rename).

    Parameters
    ----------
    path : str or Path
        The file (replaced if it exists); its directory must exist.
    data : bytes
        The content.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OSError
        When it cannot be written (e.g. ``ENOSPC``); ``path`` is then unchanged and no
        temporary file is left.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        try:
            _write_all(fd, bytes(data))
            os.fsync(fd)
        finally:
            os.close(fd)
    return path


def atomic_write_text(path: str | Path, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically, encoded as ``encoding`` (UTF-8).

    Parameters
    ----------
    path : str or Path
        The file (replaced if it exists); its directory must exist.
    text : str
        The content.
    encoding : str
        Text encoding.

    Returns
    -------
    Path
        ``path``.
    """
    return atomic_write_bytes(path, text.encode(encoding))


def _existing_ancestor(target: Path) -> tuple[Path, Path | None]:
    """``(first existing ancestor, topmost missing directory)`` of ``target`` (the
    second is ``None`` when ``target`` exists)."""
    top, p = None, target
    while not os.path.lexists(p):
        top, p = p, p.parent
    return p, top


def _stage(target: Path, what: str) -> tuple[Path, Path, Path | None]:
    """Create the staging directory: ``(stage, where files go, topmost missing dir)``."""
    base, top = _existing_ancestor(target)
    if not base.is_dir():
        blocker = "it" if top is None else str(base)
        kind = "a broken link" if base.is_symlink() and not base.exists() else "not a directory"
        raise ValueError(f"{what} {target}: cannot write there ({blocker} is {kind})")
    # A new directory is staged beside the topmost missing one and renamed into place;
    # an existing one gets a hidden staging directory inside it.
    stage = _temp_name(top) if top is not None else base / f".dualarm-stage-{secrets.token_hex(4)}"
    try:
        os.mkdir(stage)
        files = stage / target.relative_to(top) if top is not None else stage
        files.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        shutil.rmtree(stage, ignore_errors=True)
        raise ValueError(f"{what} {target}: cannot write there ({exc.strerror})") from None
    return stage, files, top


def _commit(target: Path, stage: Path, files: Path, top: Path | None) -> None:
    """Move the staged files into ``target`` (a rename of the whole tree when new)."""
    if top is not None:
        os.rename(stage, top)
        return
    for entry in sorted(files.iterdir()):
        os.replace(entry, target / entry.name)
    stage.rmdir()


@contextmanager
def staged_directory(target: str | Path, what: str = "output directory") -> Iterator[Path]:
    """Stage the files of an output directory; move them into ``target`` on success.

    Checks first that ``target`` can be written (it or its first existing ancestor is a
    writable directory), by creating the staging directory. On any exception in the
    block the staging directory is removed: ``target`` is left as it was, and is not
    created if it did not exist.

    Parameters
    ----------
    target : str or Path
        The output directory; may exist (its other files are kept, files of the same
        name replaced) or not (it is created with its parents, in one rename).
    what : str
        Name of the target in error messages (e.g. ``"--out"``).

    Yields
    ------
    Path
        The directory to write the files into.

    Raises
    ------
    ValueError
        ``target`` cannot be written: naming it and the reason (before the block runs),
        or the staged files cannot be moved into place.
    """
    target = Path(target)
    stage, files, top = _stage(target, what)
    try:
        yield files
        try:
            _commit(target, stage, files, top)
        except OSError as exc:
            raise ValueError(
                f"{what} {target}: cannot move the results into place ({exc.strerror})"
            ) from None
    finally:
        shutil.rmtree(stage, ignore_errors=True)
