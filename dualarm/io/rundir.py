"""A run's output directory as one unit: every file listed, hashed and tagged with the
run's id in ``manifest.json``, checked when read.

``manifest.json``::

    {"run_id": "20261214T021500Z-3f9a1c0d",
     "files": {"result.nc": {"sha256": "...", "bytes": 4123456}, "summary.json": {...}, ...}}

Each file also carries the run id (``result.nc``: a global attribute; ``summary.json``:
a key; PNG figures: a text chunk), so a file moved in from another run is caught even
with a matching hash list.
"""

from __future__ import annotations

import json
import secrets
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..model._buildrecord import file_sha256, read_json
from .fsio import atomic_write_text

MANIFEST = "manifest.json"


class ResultError(ValueError):
    """A result file or run directory that cannot be read: missing, damaged, or not a
    dualarm result (the message names the file)."""


def new_run_id() -> str:
    """A fresh run id: UTC time and 8 random hex digits (``20261214T021500Z-3f9a1c0d``).

    Returns
    -------
    str
    """
    return f"{datetime.now(UTC):%Y%m%dT%H%M%SZ}-{secrets.token_hex(4)}"


def write_manifest(directory: Path, run_id: str) -> Path:
    """List every file of ``directory`` (but the manifest) with its SHA-256 and size.

    Parameters
    ----------
    directory : Path
        The staged run directory, complete but for the manifest.
    run_id : str
        The run's id.

    Returns
    -------
    Path
        The manifest written.
    """
    files = {
        p.name: {"sha256": file_sha256(p), "bytes": p.stat().st_size}
        for p in sorted(directory.iterdir())
        if p.is_file() and p.name != MANIFEST
    }
    text = json.dumps({"run_id": run_id, "files": files}, indent=2) + "\n"
    return atomic_write_text(directory / MANIFEST, text)


def read_manifest(directory: str | Path) -> dict[str, Any]:
    """The manifest of a run directory, after checking every file against it.

    Parameters
    ----------
    directory : str or Path
        A run directory written by ``dualarm run``.

    Returns
    -------
    dict
        ``{"run_id": ..., "files": {name: {"sha256": ..., "bytes": ...}}}``.

    Raises
    ------
    ResultError
        Naming the file: the manifest missing or malformed, a listed file missing, a
        file of another size or hash, or a file that the manifest does not list.
    """
    directory = Path(directory)
    path = directory / MANIFEST
    manifest = read_json(
        path,
        ResultError,
        f"run directory {directory}: no {MANIFEST}",
        lambda exc: f"{path}: unreadable ({exc})",
    )
    files = manifest.get("files") if isinstance(manifest, dict) else None
    if not isinstance(files, dict) or not isinstance(manifest.get("run_id"), str):
        raise ResultError(f"{path}: not a dualarm run manifest")
    for name, entry in files.items():
        _check_file(directory / name, entry)
    extra = sorted(
        p.name for p in directory.iterdir() if p.is_file() and p.name not in files
        and p.name != MANIFEST
    )  # fmt: skip
    if extra:
        raise ResultError(f"{directory / extra[0]}: not listed in {MANIFEST} (another run?)")
    return manifest


def _check_file(path: Path, entry: Any) -> None:
    if not isinstance(entry, dict) or not {"sha256", "bytes"} <= set(entry):
        raise ResultError(f"{path.parent / MANIFEST}: bad entry for {path.name}")
    if not path.is_file():
        raise ResultError(f"{path}: listed in {MANIFEST} but missing")
    size = path.stat().st_size
    if size != entry["bytes"]:
        raise ResultError(f"{path}: {size} bytes, {MANIFEST} says {entry['bytes']} (damaged)")
    if file_sha256(path) != entry["sha256"]:
        raise ResultError(f"{path}: SHA-256 differs from {MANIFEST} (damaged or replaced)")


def replaceable(directory: Path) -> str | None:
    """``None`` if ``directory`` is a dualarm run directory (a later run may replace it
    whole), else why not.

    Parameters
    ----------
    directory : Path
        An existing, non-empty directory.

    Returns
    -------
    str or None
    """
    try:
        manifest = json.loads((directory / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        n = sum(1 for _ in directory.iterdir())
        return f"it holds {n} entries and no dualarm {MANIFEST}: choose a new or empty directory"
    if not isinstance(manifest, dict) or "run_id" not in manifest:
        return f"its {MANIFEST} is not a dualarm run manifest"
    return None
