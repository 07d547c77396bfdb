"""Result files: CF-1.10 NetCDF4 (``result.nc``), written atomically, checked when read.

:func:`save_result` writes the dataset of :func:`dualarm.io.dataset.to_dataset` with
xarray and h5netcdf: every variable compressed (zlib level 4 with the shuffle filter)
and with a Fletcher-32 checksum per chunk, so a flipped bit in the data is an error on
reading, not a wrong number. Global attributes: ``Conventions``, ``run_id``, the
scenario as TOML, the package version, the git revision, the SHA-256 of the kernel
manifest and the creation time. The file is built in memory and written to a temporary
name renamed into place (:func:`dualarm.io.fsio.atomic_buffer`): HDF5 never meets a full
disk itself (it cannot close a file after a failed write, and crashes trying).

:func:`load_result` reads a file, or a run directory after checking its
``manifest.json`` (:mod:`dualarm.io.rundir`); any damage is a :class:`ResultError`
naming the file.
"""

from __future__ import annotations

import hashlib
import subprocess
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .._docs import shared_docs
from .dataset import from_dataset, to_dataset
from .fsio import atomic_buffer
from .rundir import MANIFEST, ResultError, read_manifest

if TYPE_CHECKING:
    import xarray as xr

    from ..sim.simulate import Result

__all__ = ["RESULT_NAME", "ResultError", "load_result", "provenance", "save_result"]

#: Name of the result file in an output directory of ``dualarm run``.
RESULT_NAME = "result.nc"
#: zlib + shuffle + Fletcher-32 on every variable of more than this many values.
_COMPRESS_FROM = 16
_CHUNK_ROWS = 4096


def git_revision() -> str:
    """``git describe`` of the checkout the package runs from, or ``"unknown"``."""
    repo = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "-C", str(repo), "describe", "--always", "--dirty", "--abbrev=12"],
            capture_output=True, text=True, timeout=5, check=True,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def kernel_manifest_sha256() -> str:
    """SHA-256 of the kernel manifest the package ships (which kernels made the run)."""
    from ..model.kernels import generated_dir

    return hashlib.sha256((generated_dir() / "manifest.json").read_bytes()).hexdigest()


def provenance_attrs(run_id: str | None = None) -> dict[str, str]:
    """The global attributes that say where a result came from.

    Parameters
    ----------
    run_id : str, optional
        The run's id (default: a new one).

    Returns
    -------
    dict of str to str
        ``run_id``, ``dualarm_version``, ``git_revision``, ``kernel_manifest_sha256``,
        ``created_utc``.
    """
    from .._version import __version__
    from .rundir import new_run_id

    return {
        "run_id": run_id or new_run_id(),
        "dualarm_version": __version__,
        "git_revision": git_revision(),
        "kernel_manifest_sha256": kernel_manifest_sha256(),
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
    }


def _encoding(ds: xr.Dataset) -> dict[str, dict[str, Any]]:
    enc = {}
    for name, var in ds.data_vars.items():
        if var.size < _COMPRESS_FROM:
            continue
        chunks = tuple(min(n, _CHUNK_ROWS) if d == "time" else n for d, n in var.sizes.items())
        enc[name] = {"zlib": True, "complevel": 4, "shuffle": True, "fletcher32": True,
                     "chunksizes": chunks}  # fmt: skip
    return enc


@shared_docs
def save_result(result: Result, path: str | Path, run_id: str | None = None) -> Path:
    """Write ``result`` to a NetCDF4 file at ``path`` (atomically).

    Parameters
    ----------
    result : Result
        The simulated run, with its scenario and capture.
    path : str or Path
        The file to write (replaced if it exists); its directory must exist.
    run_id : str, optional
        The run's id, stored as a global attribute (default: a new one).

    {returns_written}

    Raises
    ------
    OSError
        When the file cannot be written (e.g. the disk is full); ``path`` is then
        unchanged and no temporary file is left.
    """
    path = Path(path)
    ds = to_dataset(result, provenance_attrs(run_id))
    with atomic_buffer(path) as file:
        ds.to_netcdf(file, engine="h5netcdf", encoding=_encoding(ds))
    return path


def _result_file(path: Path) -> Path:
    """The result file ``path`` names: itself, or ``result.nc`` of a run directory (whose
    manifest is checked first); a file inside a run directory is checked too."""
    if path.is_dir():
        read_manifest(path)
        if not (path / RESULT_NAME).is_file():
            raise ResultError(f"result {path}: a run directory without {RESULT_NAME}")
        return path / RESULT_NAME
    if not path.exists():
        raise ResultError(f"result {path}: no such file or directory")
    if (path.parent / MANIFEST).is_file():
        read_manifest(path.parent)
    return path


def open_result(path: str | Path) -> xr.Dataset:
    """The result as an :class:`xarray.Dataset`, loaded into memory and checked.

    Parameters
    ----------
    path : str or Path
        A result file, or a run directory of ``dualarm run``.

    Returns
    -------
    xarray.Dataset

    Raises
    ------
    ResultError
        As :func:`load_result`.
    """
    import xarray as xr

    file = _result_file(Path(path))
    try:
        with xr.open_dataset(file, engine="h5netcdf") as ds:
            return ds.load()
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ResultError(f"result file {file}: not a NetCDF4 result, or damaged "
                          f"({type(exc).__name__}: {exc})") from None  # fmt: skip


def load_result(path: str | Path) -> Result:
    """Read a run back into a :class:`~dualarm.sim.simulate.Result`.

    Parameters
    ----------
    path : str or Path
        The result file, or the output directory of ``dualarm run`` holding it as
        ``result.nc`` (its ``manifest.json`` is checked first).

    Returns
    -------
    Result
        The run, every array as written, with its scenario rebuilt from the stored TOML.

    Raises
    ------
    ResultError
        (a ``ValueError``) Naming the file: the path is neither a result file nor a run
        directory; a file is missing, damaged (size, hash or a chunk's checksum), from
        another run, not a dualarm result or of another format version.
    """
    ds = open_result(path)
    try:
        return from_dataset(ds)
    except (ValueError, KeyError, TypeError) as exc:
        raise ResultError(f"result {path}: {exc}") from None


def provenance(path: str | Path) -> dict[str, str]:
    """The provenance attributes of a result (version, revision, creation time, run id).

    Parameters
    ----------
    path : str or Path
        The result file or run directory.

    Returns
    -------
    dict of str to str
        ``run_id``, ``dualarm_version``, ``git_revision``, ``kernel_manifest_sha256``
        and ``created_utc`` (ISO 8601).
    """
    ds = open_result(path)
    keys = ("run_id", "dualarm_version", "git_revision", "kernel_manifest_sha256", "created_utc")
    return {k: str(ds.attrs[k]) for k in keys if k in ds.attrs}
