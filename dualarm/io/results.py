"""Result files: self-describing HDF5, written atomically, read back exactly.

Layout of a file written by :func:`save_result`::

    /                      attrs: format, format_version, dualarm_version, git_revision,
                                  scenario_toml, parameters_json, created_utc
    /timeseries/<name>     one dataset per Result array; attrs: units, description
    /capture/<name>        CaptureResult arrays; attrs on the group: energies [J]

The file is written to a temporary name in the target directory and renamed into place
(:func:`dualarm.fsio.atomic_path`), so a crash never leaves a half-written result.
"""

from __future__ import annotations

import json
import os
import subprocess
import tomllib
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from ..sim.impact import CaptureResult
from ..sim.scenario import Scenario
from ..sim.simulate import Result
from .fsio import atomic_path

FORMAT = "dualarm-result"
FORMAT_VERSION = 1
#: Name of the result file in an output directory of ``dualarm run``.
RESULT_NAME = "result.h5"




class ResultError(ValueError):
    """A result file that cannot be read: missing, damaged, or not a dualarm result."""


SERIES = {
    "t": ("s", "time since the impact"),
    "qf": ("m, m, rad, rad, rad, rad", "closed-chain coordinates [x0, y0, th0, th1, th2, th3]"),
    "dqf": ("m/s, m/s, rad/s x 4", "closed-chain rates"),
    "q": ("m, m, rad x 7", "robot configuration [x0, y0, th0, th1..th6]"),
    "qm": ("m, m, rad", "target pose [xm, ym, thm]"),
    "tau": ("N m", "applied torques [tau0, tau1..tau6], held from t[k] to t[k+1]"),
    "qf_desired": ("m, m, rad x 4", "desired closed-chain configuration"),
    "momentum": ("N s, N s, N m s", "[px, py, Lz about O] of robot + target"),
    "energy": ("J", "kinetic energy of robot + target"),
    "closure": ("m or rad", "largest closure residual |c_R - c_L|"),
    "mass_centre": ("m", "mass centre of robot + target"),
    "weights": ("1", "adaptive fuzzy weights W_i, subsystems th0..th3, flattened"),
}
CAPTURE_ARRAYS = {
    "dqf": "m/s, rad/s",
    "dq": "m/s, rad/s",
    "dqm": "m/s, m/s, rad/s",
    "impulse": "N s, N s, N m s (target on hand, inertial frame) [PxL, PyL, MzL, PxR, PyR, MzR]",
    "momentum_before": "N s, N s, N m s",
    "momentum_after": "N s, N s, N m s",
    "dq_before": "m/s, rad/s",
    "dqm_before": "m/s, m/s, rad/s",
}
CAPTURE_SCALARS = ("energy_loss", "energy_before", "energy_after")


def git_revision() -> str:
    """``git describe`` of the checkout the package runs from, or ``"unknown"``."""
    repo = Path(__file__).resolve().parents[1]
    try:
        out = subprocess.run(
            ["git", "-C", str(repo), "describe", "--always", "--dirty", "--abbrev=12"],
            capture_output=True, text=True, timeout=5, check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def check_writable(directory: Path) -> Path:
    """Create ``directory`` and prove a file can be written there, before any work.

    Parameters
    ----------
    directory : str or Path
        The directory; created with its parents if missing.

    Returns
    -------
    Path
        ``directory``.

    Raises
    ------
    ValueError
        Naming the directory and the reason.
    """
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f".write-probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise ValueError(f"--out {directory}: cannot write there ({exc.strerror})") from None
    return directory


def _write_hdf5(result: Result, path: Path) -> None:
    """Write ``result`` into a new HDF5 file at ``path`` (not atomic; see :func:`save_result`)."""
    import h5py

    from .._version import __version__

    with h5py.File(path, "w") as f:
        f.attrs["format"] = FORMAT
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["dualarm_version"] = __version__
        f.attrs["git_revision"] = git_revision()
        f.attrs["created_utc"] = datetime.now(UTC).isoformat(timespec="seconds")
        f.attrs["scenario_toml"] = result.scenario.to_toml()
        f.attrs["parameters_json"] = json.dumps(result.scenario.params.as_dict())
        ts = f.create_group("timeseries")
        for name, (units, doc) in SERIES.items():
            ds = ts.create_dataset(name, data=getattr(result, name))
            ds.attrs["units"] = units
            ds.attrs["description"] = doc
        cg = f.create_group("capture")
        for name, units in CAPTURE_ARRAYS.items():
            ds = cg.create_dataset(name, data=getattr(result.capture, name))
            ds.attrs["units"] = units
        for name in CAPTURE_SCALARS:
            cg.attrs[name] = getattr(result.capture, name)
        cg.attrs["energy_units"] = "J"


def save_result(result: Result, path: str | Path) -> Path:
    """Write ``result`` to an HDF5 file at ``path`` (atomically).

    Parameters
    ----------
    result : Result
        The simulated run, with its scenario and capture.
    path : str or Path
        The file to write (replaced if it exists); its directory is created.

    Returns
    -------
    Path
        The written file.

    Raises
    ------
    OSError
        When the file cannot be written (e.g. the disk is full); ``path`` is then
        unchanged and no temporary file is left.
    """
    path = Path(path)
    check_writable(path.parent)
    with atomic_path(path) as tmp:
        _write_hdf5(result, tmp)
    return path


def _result_file(path: Path) -> Path:
    """The result file ``path`` names: itself, or ``result.h5`` in a directory."""
    if path.is_dir():
        if not (path / RESULT_NAME).is_file():
            raise ResultError(f"result {path}: a directory without {RESULT_NAME}")
        return path / RESULT_NAME
    if not path.exists():
        raise ResultError(f"result {path}: no such file or directory")
    return path


def load_result(path: str | Path) -> Result:
    """Read a file written by :func:`save_result` back into a :class:`Result`.

    Parameters
    ----------
    path : str or Path
        The result file, or the output directory of ``dualarm run`` holding it as
        ``result.h5``.

    Returns
    -------
    Result
        The run, with its scenario rebuilt from the stored TOML.

    Raises
    ------
    ResultError
        (a ``ValueError``) When the path is neither a file nor such a directory, the
        file cannot be read, is damaged, is not a dualarm result file or has another
        ``format_version``.
    """
    import h5py

    path = _result_file(Path(path))
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ResultError(f"result file {path}: not an HDF5 file, or damaged ({exc})") from None
    with f:
        try:
            _check_format(f, path)
            return _read(f)
        except ResultError:
            raise
        except (OSError, KeyError, TypeError, ValueError, tomllib.TOMLDecodeError) as exc:
            raise ResultError(
                f"result file {path}: damaged ({type(exc).__name__}: {exc})"
            ) from None


def _check_format(f, path: Path) -> None:
    """Refuse a file that is not a dualarm result of this format version."""
    if f.attrs.get("format") != FORMAT:
        raise ResultError(f"result file {path}: not a dualarm result file")
    version = f.attrs.get("format_version")
    if version != FORMAT_VERSION:
        raise ResultError(f"result file {path}: format_version {version}, expected "
                          f"{FORMAT_VERSION}")


def _read(f) -> Result:
    """The :class:`Result` in an open, format-checked result file."""
    scenario = Scenario.from_mapping(tomllib.loads(str(f.attrs["scenario_toml"])))
    arrays = {name: np.array(f["timeseries"][name]) for name in SERIES}
    cg = f["capture"]
    cap = CaptureResult(
        **{name: np.array(cg[name]) for name in CAPTURE_ARRAYS},
        **{name: float(cg.attrs[name]) for name in CAPTURE_SCALARS},
    )
    return Result(capture=cap, scenario=scenario, **arrays)


def provenance(path: str | Path) -> dict[str, str]:
    """The provenance attributes of a result file (version, revision, creation time).

    Parameters
    ----------
    path : str or Path
        The result file.

    Returns
    -------
    dict of str to str
        ``dualarm_version``, ``git_revision`` and ``created_utc`` (ISO 8601).
    """
    import h5py

    with h5py.File(path, "r") as f:
        return {k: str(f.attrs[k]) for k in ("dualarm_version", "git_revision", "created_utc")}
