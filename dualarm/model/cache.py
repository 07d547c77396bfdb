"""The per-user cache: small records that are expensive to recompute and cheap to check.

Where: ``platformdirs.user_cache_dir("dualarm")`` (``~/.cache/dualarm`` on Linux), or the
directory the variable ``DUALARM_CACHE`` names. Every record is keyed by a digest of
everything it depends on, so a stale record is never found, only a missing one; the cache
may be deleted at any time. A cache that cannot be written (read-only home, a full disk)
only costs the recomputation.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

#: Records kept per cache file; the oldest go first.
MAX_RECORDS = 64


def cache_dir() -> Path:
    """The cache directory (not created).

    Returns
    -------
    Path
        ``$DUALARM_CACHE`` if set, else ``platformdirs.user_cache_dir("dualarm")``.
    """
    env = os.environ.get("DUALARM_CACHE")
    if env:
        return Path(env)
    import platformdirs

    return Path(platformdirs.user_cache_dir("dualarm", appauthor=False))


def _records(path: Path) -> dict[str, str]:
    try:
        data = json.loads(path.read_bytes()[: 1 << 20].decode("utf-8"))
    except (OSError, ValueError):
        return {}
    ok = isinstance(data, dict) and all(isinstance(v, str) for v in data.values())
    return data if ok else {}


def lookup(name: str, key: str) -> str | None:
    """The record ``key`` of cache file ``name``, or ``None``.

    Parameters
    ----------
    name : str
        The cache file (a JSON object of records) in :func:`cache_dir`.
    key : str
        A digest of everything the record depends on.

    Returns
    -------
    str or None
        The record; ``None`` when there is none (or the file does not read).
    """
    return _records(cache_dir() / name).get(key)


def store(name: str, key: str, value: str) -> None:
    """Keep ``value`` as record ``key`` of cache file ``name``.

    Atomically: a temporary file renamed over it; any ``OSError`` is ignored.

    Parameters
    ----------
    name : str
        The cache file in :func:`cache_dir`.
    key : str
        A digest of everything the record depends on.
    value : str
        The record.
    """
    directory = cache_dir()
    try:
        directory.mkdir(parents=True, exist_ok=True)
        records = _records(directory / name)
        records.pop(key, None)
        records[key] = value
        kept = dict(list(records.items())[-MAX_RECORDS:])
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(kept, f)
            os.replace(tmp, directory / name)
        except BaseException:
            os.unlink(tmp)
            raise
    except OSError:
        pass
