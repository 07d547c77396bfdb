"""The build record of a compiled kernel library: written when it is built, checked
before it is loaded.

``setup.py`` compiles the generated kernels (and the call shim) into one shared
object and writes, beside it, ``<file>.build.json``::

    {"format": 1, "file": "_kernels.cpython-311-x86_64-linux-gnu.so",
     "sha256": "<hex of the shared object>", "bytes": 1234567,
     "manifest_sha256": "<hex of the manifest.json it was compiled from>", ...}

The runtime hashes the shared object and compares before it is ever loaded, so a
truncated, bit-flipped or swapped file is refused instead of crashing the process or
computing wrong numbers.

Standard library only: ``setup.py`` loads this file by path, before the package (and
NumPy) can be imported.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

FORMAT = 1
SUFFIX = ".build.json"


def file_sha256(path: str | os.PathLike[str]) -> str:
    """Hex SHA-256 of a file's bytes.

    Parameters
    ----------
    path : path-like
        The file.

    Returns
    -------
    str
        64 hex digits.
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_json(
    path: str | os.PathLike[str],
    error: type[Exception],
    missing: str,
    unreadable: Callable[[Exception], str],
) -> Any:
    """The JSON document in the UTF-8 file `path`.

    Parameters
    ----------
    path : path-like
        The file.
    error : type of Exception
        What to raise (without the cause) when the document cannot be had.
    missing : str
        The message when there is no such file.
    unreadable : callable
        ``unreadable(exc) -> str``: the message when the file cannot be read, is not
        UTF-8 or is not JSON, ``exc`` saying why.

    Returns
    -------
    Any
        The parsed document.

    Raises
    ------
    Exception
        ``error``, with the message ``missing`` or ``unreadable(exc)``.
    """
    try:
        return json.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise error(missing) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(unreadable(exc)) from None


def record_path(shared: str | os.PathLike[str]) -> Path:
    """Where the build record of `shared` lives: ``<shared>.build.json`` beside it.

    Parameters
    ----------
    shared : path-like
        The shared object (it need not exist: only its name is read).

    Returns
    -------
    Path
    """
    shared = Path(shared)
    return shared.with_name(shared.name + SUFFIX)


def write_record(shared: str | os.PathLike[str], manifest_sha256: str, **extra: Any) -> Path:
    """Write the build record of a freshly built shared object.

    Parameters
    ----------
    shared : path-like
        The shared object just built.
    manifest_sha256 : str
        Hex SHA-256 of the ``manifest.json`` its kernels were compiled from.
    **extra
        More JSON-serialisable facts about the build (compiler, flags).

    Returns
    -------
    Path
        The record written.
    """
    shared = Path(shared)
    record = {
        "format": FORMAT,
        "file": shared.name,
        "sha256": file_sha256(shared),
        "bytes": shared.stat().st_size,
        "manifest_sha256": manifest_sha256,
        **extra,
    }
    out = record_path(shared)
    # A plain write: a torn record fails verify() and is refused, never trusted.
    out.write_text(json.dumps(record, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    return out


def verify(shared: str | os.PathLike[str]) -> dict[str, Any]:
    """Check a shared object against its build record, without loading it.

    Parameters
    ----------
    shared : path-like
        The shared object.

    Returns
    -------
    dict
        The record.

    Raises
    ------
    ValueError
        If the record is missing or malformed, or the file's size or SHA-256 differs
        from it (the message names the file and both hashes).
    """
    shared = Path(shared)
    rec_path = record_path(shared)
    record = read_json(
        rec_path,
        ValueError,
        f"{shared}: no build record ({rec_path.name} missing)",
        lambda exc: f"{rec_path}: unreadable build record: {exc}",
    )
    keys = ("file", "sha256", "bytes", "manifest_sha256")
    if not isinstance(record, dict) or record.get("format") != FORMAT or any(
        k not in record for k in keys
    ):
        raise ValueError(f"{rec_path}: not a build record of format {FORMAT}")
    if record["file"] != shared.name:
        raise ValueError(f"{rec_path}: records {record['file']!r}, not {shared.name!r}")
    try:
        size = shared.stat().st_size
    except OSError as exc:
        raise ValueError(f"{shared}: cannot be read: {exc.strerror}") from None
    if size != record["bytes"]:
        raise ValueError(
            f"{shared}: {size} bytes, the build record says {record['bytes']} (damaged)"
        )
    digest = file_sha256(shared)
    if digest != record["sha256"]:
        raise ValueError(
            f"{shared}: SHA-256 {digest[:16]}..., the build record says "
            f"{record['sha256'][:16]}... (damaged or replaced)"
        )
    return record
