"""Figures of a run: one ``plot_<what>(result, ax=None)`` per figure, and the PNG files.

Using these imports matplotlib's ``Figure`` and ``Axes`` but never
:mod:`matplotlib.pyplot`, and never selects a backend (see :mod:`dualarm.viz.plots`).
The package itself imports no Matplotlib: its names are looked up in
:mod:`dualarm.viz.plots` when first used (PEP 562), so a module of it that needs none
(:mod:`dualarm.viz.figure_process`) loads none.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = [
    "figure_names",
    "plot_attitude_errors",
    "plot_base_attitude",
    "plot_capture_geometry",
    "plot_checks",
    "plot_joint_angles",
    "plot_left_arm_errors",
    "plot_right_arm_errors",
    "plot_target_attitude",
    "plot_torques",
    "write_figures",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module(".plots", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *__all__])
