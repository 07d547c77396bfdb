"""Sweep stores: the samples of a study and their metrics, in Zarr (through xarray).

One dimension, ``sample``. Variables: one per varied key, named by the key
(``"params.mm"``, ``"dq_target[2]"``), each metric, ``status`` (``"ok"``, the error's
class, or ``"pending"``), ``error`` (its message), ``computed_at`` (when the sample
finished) and ``done``; every variable has its ``units`` and a ``long_name``. Global
attributes: the spec text, its fingerprint, the seed, the method, the package version.

How it stays consistent whatever happens to the process writing it:

- the store is created whole: written in a hidden staging folder beside it, then
  renamed into place (:func:`dualarm.io.fsio.staged_directory`), only once the spec
  validated;
- the Zarr chunks along ``sample`` are the units of work: a finished chunk of samples is
  one region write of whole Zarr chunks, each chunk file written atomically (a
  temporary file, then a rename), and ``done`` is written last. A sweep killed at any
  moment leaves every chunk either done with all its data, or not done (and then
  computed again, the same numbers written over whatever was there);
- every chunk of every variable carries a CRC-32C checksum: a damaged file is an error
  when read, never a wrong number.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from .._docs import shared_docs

#: Version of the store layout (attribute ``dualarm_sweep``).
FORMAT = 1
#: ``status`` of a sample not computed yet, and of a computed one without error.
PENDING = "pending"
#: How the ``error`` of a lost task's samples starts (a worker died: not done, and
#: computed again by the next run).
LOST_TASK = "the task failed"
OK = "ok"
#: Variables every store has besides the inputs and the metrics.
BOOKKEEPING = ("status", "error", "computed_at", "done")
_TIME_UNITS = "microseconds since 1970-01-01"
_NAT = np.iinfo(np.int64).min


def _codecs() -> dict[str, Any]:
    from zarr.codecs import Crc32cCodec, ZstdCodec

    return {"compressors": [ZstdCodec(level=3), Crc32cCodec()]}


def _now_us() -> int:
    return int(datetime.now(UTC).timestamp() * 1e6)


@shared_docs
@dataclass(frozen=True)
class Layout:
    """What a store holds, by name: sample count, chunk length, inputs and metrics.

    Attributes
    ----------
    n : int
        Samples.
    chunk : int
        Samples per chunk (the unit of work and of writing).
    {varied_inputs}
    metrics : list of str
    """

    n: int
    chunk: int
    inputs: list[str]
    metrics: list[str]

    def chunks(self) -> list[tuple[int, int]]:
        """``[(start, stop), ...]`` of every chunk.

        Returns
        -------
        list of (int, int)
        """
        return [(a, min(a + self.chunk, self.n)) for a in range(0, self.n, self.chunk)]


def new_dataset(
    values: np.ndarray,
    inputs: dict[str, dict[str, str]],
    metrics: dict[str, tuple[str, str]],
    attrs: dict[str, Any],
):
    """The dataset of a new store: inputs filled in, metrics NaN, every sample pending.

    Parameters
    ----------
    values : ndarray (n, d)
        The inputs of every sample.
    inputs : dict
        Key -> variable attributes (``units``, ``long_name``, ``distribution``).
    metrics : dict
        Name -> ``(units, long_name)``.
    attrs : dict
        Global attributes.

    Returns
    -------
    xarray.Dataset
    """
    import xarray as xr

    n = values.shape[0]
    data: dict[str, Any] = {}
    for j, (key, var_attrs) in enumerate(inputs.items()):
        data[key] = ("sample", values[:, j].astype(float), {**var_attrs, "role": "input"})
    for name, (units, long_name) in metrics.items():
        data[name] = ("sample", np.full(n, np.nan), {"units": units, "long_name": long_name,
                                                      "role": "metric"})  # fmt: skip
    data["status"] = ("sample", np.full(n, PENDING, dtype=object),
                      {"long_name": "\"ok\", the class of the error, or \"pending\""})
    data["error"] = ("sample", np.full(n, "", dtype=object),
                     {"long_name": "message of the error (empty when ok)"})
    data["computed_at"] = ("sample", np.full(n, np.datetime64("NaT", "ns")),
                           {"long_name": "when the sample finished (UTC)"})
    data["done"] = ("sample", np.zeros(n, bool),
                    {"long_name": "the sample's metrics, status and error are written"})
    coords = {"sample": ("sample", np.arange(n, dtype=np.int64), {"long_name": "sample index"})}
    return xr.Dataset(data, coords=coords, attrs=attrs)


@shared_docs
def create(path: str | Path, ds, chunk: int) -> Path:
    """Write a new store at ``path`` whole (staged beside it, then renamed into place).

    Parameters
    ----------
    path : str or Path
        Where; must not exist.
    ds : xarray.Dataset
        From :func:`new_dataset`.
    chunk : int
        Samples per Zarr chunk.

    {returns_given_path}

    Raises
    ------
    ValueError
        ``path`` exists or cannot be written.
    """
    from .fsio import staged_directory

    path = Path(path)
    enc = {name: {"chunks": (chunk,), **_codecs()} for name in ds.data_vars}
    enc["computed_at"].update(units=_TIME_UNITS, dtype="int64")
    ds = ds.copy()
    ds.attrs["chunk"] = int(chunk)
    with staged_directory(path, what="store", replaceable=lambda p: "it is not empty") as stage:
        try:
            ds.to_zarr(stage, mode="w", encoding=enc, consolidated=False, zarr_format=3)
        except OSError as exc:
            raise ValueError(f"store {path}: cannot write there ({exc.strerror or exc})") from None
    return path


def _group(path: Path, mode: str):
    import zarr

    if not (path / "zarr.json").is_file():
        what = "does not exist" if not path.exists() else "is not a Zarr store"
        raise ValueError(f"store {path}: {what}")
    try:
        group = zarr.open_group(str(path), mode=mode, zarr_format=3)
        attrs = dict(group.attrs)
    except Exception as exc:  # zarr reports damage in many ways
        raise ValueError(f"store {path}: unreadable ({type(exc).__name__}: {exc})") from None
    if attrs.get("dualarm_sweep") != FORMAT:
        raise ValueError(
            f"store {path}: not a dualarm sweep store (no attribute dualarm_sweep = {FORMAT})"
        )
    return group, attrs


def read_layout(attrs: dict[str, Any]) -> Layout:
    """The :class:`Layout` recorded in a store's global attributes.

    Parameters
    ----------
    attrs : dict
        The attributes.

    Returns
    -------
    Layout
    """
    return Layout(int(attrs["n_samples"]), int(attrs["chunk"]), json.loads(attrs["inputs"]),
                  json.loads(attrs["metrics"]))  # fmt: skip


class SweepStore:
    """An existing store opened for the work still to do on it.

    Parameters
    ----------
    path : str or Path
        The store.

    Raises
    ------
    ValueError
        Not a sweep store, or damaged.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.group, self.attrs = _group(self.path, "r+")
        self.layout = read_layout(self.attrs)
        missing = [v for v in (*self.layout.inputs, *self.layout.metrics, *BOOKKEEPING)
                   if v not in self.group]  # fmt: skip
        if missing:
            raise ValueError(f"store {self.path}: damaged (no variable {missing[0]!r})")
        # opened once: each look-up would read the array's metadata from disk again
        self._arrays = {name: self.group[name] for name in (*self.layout.metrics, *BOOKKEEPING)}

    def inputs(self) -> np.ndarray:
        """The stored input values, (n, d).

        Returns
        -------
        ndarray
        """
        try:
            cols = [self.group[k][:] for k in self.layout.inputs]
        except Exception as exc:
            raise ValueError(f"store {self.path}: damaged ({type(exc).__name__}: {exc})") from None
        return np.stack(cols, axis=1) if cols else np.zeros((self.layout.n, 0))

    def done(self) -> np.ndarray:
        """Which samples are done, (n,) bool; a chunk whose mask cannot be read counts as
        not done (it is computed and written again).

        Returns
        -------
        ndarray
        """
        arr = self.group["done"]
        out = np.zeros(self.layout.n, bool)
        for a, b in self.layout.chunks():
            try:
                out[a:b] = arr[a:b]
            except Exception:
                out[a:b] = False
        return out

    def pending(self) -> list[tuple[int, int]]:
        """The chunks not done, ``[(start, stop), ...]``.

        Returns
        -------
        list of (int, int)
        """
        done = self.done()
        return [(a, b) for a, b in self.layout.chunks() if not done[a:b].all()]

    def write(self, start: int, values: dict[str, np.ndarray], done: bool = True) -> None:
        """Record the chunk that starts at ``start``: every metric, ``status``, ``error``,
        ``computed_at``, then (``done``) the ``done`` mask.

        Parameters
        ----------
        start : int
            First sample of a chunk.
        values : dict
            Name -> array over the chunk's samples (``computed_at``: microseconds since
            1970 UTC, int64).
        done : bool
            Mark the chunk done (``False`` for a chunk whose work was lost, e.g. a worker
            that died: it is computed again by the next run).
        """
        from zarr.core.sync import sync

        a, b = start, min(start + self.layout.chunk, self.layout.n)
        if a % self.layout.chunk:
            raise ValueError(f"store {self.path}: {a} is not the start of a chunk")
        data = {}
        for name in (*self.layout.metrics, "status", "error", "computed_at"):
            arr = np.asarray(values[name])
            if arr.shape != (b - a,):
                raise ValueError(f"{name}: expected {b - a} values, got shape {arr.shape}")
            data[name] = arr.astype(object) if name in ("status", "error") else arr
        # the chunk files of every variable at once (each written atomically) ...
        sync(self._write_all({name: (slice(a, b), arr) for name, arr in data.items()}))
        if done:  # ... then, once they all are on disk, the mask
            self._arrays["done"][a:b] = np.ones(b - a, bool)

    async def _write_all(self, items: dict[str, tuple[slice, np.ndarray]]) -> None:
        import asyncio

        await asyncio.gather(*(self._arrays[name].async_array.setitem(where, arr)
                               for name, (where, arr) in items.items()))  # fmt: skip


def matches(path: str | Path, fingerprint: str, values: np.ndarray) -> bool:
    """Whether a store exists at ``path`` for this spec; a store of another spec (or
    anything else there) is refused.

    Parameters
    ----------
    path : str or Path
        The store.
    fingerprint : str
        The spec's :meth:`~dualarm.sim.study.StudySpec.fingerprint`.
    values : ndarray (n, d)
        The spec's sample values.

    Returns
    -------
    bool
        ``False``: nothing at ``path`` (a new store is to be made); ``True``: the store of
        this spec.

    Raises
    ------
    ValueError
        Something else is at ``path``, or the store was made from another spec.
    """
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        return False
    if path.is_dir() and not path.is_symlink() and not any(path.iterdir()):
        return False  # an empty folder: the new store goes there
    st = SweepStore(path)
    theirs = st.attrs.get("spec_sha256")
    if theirs != fingerprint:
        raise ValueError(
            f"store {path}: made from another spec (spec_sha256 {str(theirs)[:12]}..., this "
            f"spec's is {fingerprint[:12]}...); use another store, or remove this one to "
            "start over"
        )
    if st.layout.n != len(values) or not np.array_equal(st.inputs(), values):
        raise ValueError(
            f"store {path}: its sample values are not the ones this spec gives now (another "
            "version of NumPy, SciPy or SALib?); use another store"
        )
    return True


def open_sweep(path: str | Path):
    """Read a sweep store, checked (layout, every variable, chunk checksums), into memory.

    Parameters
    ----------
    path : str or Path
        A store written by :func:`dualarm.sweep`.

    Returns
    -------
    xarray.Dataset
        Dimension ``sample``; the inputs (named by their keys), the metrics, ``status``,
        ``error``, ``computed_at``, ``done``; the spec and provenance as attributes.

    Raises
    ------
    ValueError
        Not a sweep store, or damaged (naming what).
    """
    import xarray as xr

    path = Path(path)
    st = SweepStore.__new__(SweepStore)
    st.path = path
    st.group, st.attrs = _group(path, "r")
    st.layout = read_layout(st.attrs)
    try:
        ds = xr.open_zarr(str(path), consolidated=False, chunks=None, zarr_format=3).load()
    except Exception as exc:
        raise ValueError(f"store {path}: damaged ({type(exc).__name__}: {exc})") from None
    missing = [v for v in (*st.layout.inputs, *st.layout.metrics, *BOOKKEEPING)
               if v not in ds]  # fmt: skip
    if missing or ds.sizes.get("sample") != st.layout.n:
        raise ValueError(f"store {path}: damaged (no variable {missing[0]!r})" if missing else
                         f"store {path}: damaged ({ds.sizes.get('sample')} samples, "
                         f"expected {st.layout.n})")  # fmt: skip
    for name in ("status", "error"):  # plain Python strings (numpy's StringDType otherwise)
        ds[name] = ds[name].copy(data=np.array([str(v) for v in ds[name].values], dtype=object))
    return _without_torn_records(ds, st.layout.metrics)


def _without_torn_records(ds, metrics: tuple[str, ...]):
    """``ds`` with the samples of a chunk whose recording was cut short shown as pending.

    A chunk's variables are written first and its ``done`` mask last, so a sweep killed
    in between leaves records that are not done (the next run computes them again):
    they read as pending (metrics NaN, no error, no time). A lost task's record (not
    done, its ``error`` starting with :data:`LOST_TASK`) stays, saying why.
    """
    lost = np.array([str(e).startswith(LOST_TASK) for e in ds["error"].values], bool)
    torn = ~ds["done"].values & ~lost
    if not torn.any():
        return ds
    for name in metrics:
        ds[name].values[torn] = np.nan
    ds["status"].values[torn] = PENDING
    ds["error"].values[torn] = ""
    ds["computed_at"].values[torn] = np.datetime64("NaT")
    return ds
