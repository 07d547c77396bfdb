"""Progress bars (tqdm) for long work: on when the user can see them, off otherwise.

A bar is shown only when stderr is a terminal and the caller did not ask for quiet
(``--quiet``): logs and pipes never fill with carriage returns.
"""

from __future__ import annotations

import sys
from typing import Any


def enabled(quiet: bool = False) -> bool:
    """Whether a progress bar should be drawn: stderr is a terminal and not `quiet`.

    Parameters
    ----------
    quiet : bool
        The user asked for no progress output.

    Returns
    -------
    bool
        True when a bar should be drawn.
    """
    return not quiet and sys.stderr.isatty()


def bar(total: float | None, desc: str, show: bool, unit: str = "it", **kwargs: Any):
    """A tqdm bar on stderr (a disabled one when not `show`).

    Parameters
    ----------
    total : float or None
        Expected total (None: unknown).
    desc : str
        What is being done.
    show : bool
        Draw it (see :func:`enabled`).
    unit : str
        Unit of progress.
    **kwargs
        More tqdm options.

    Returns
    -------
    tqdm.tqdm
        The bar (a context manager; ``update(n)`` advances it).
    """
    if show:
        from tqdm.auto import tqdm  # a widget in a notebook, text on a terminal
    else:
        from tqdm import tqdm  # disabled: the plain class (tqdm.auto probes for IPython)

    return tqdm(total=total, desc=desc, unit=unit, disable=not show, file=sys.stderr,
                leave=False, dynamic_ncols=True, **kwargs)  # fmt: skip
