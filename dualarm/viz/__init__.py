"""Figures of a run: one ``plot_<what>(result, ax=None)`` per figure, and the PNG files.

Importing this package imports matplotlib's ``Figure`` and ``Axes`` but never
:mod:`matplotlib.pyplot`, and never selects a backend (see :mod:`dualarm.viz.plots`).
"""

from .plots import (
    figure_names,
    plot_attitude_errors,
    plot_base_attitude,
    plot_capture_geometry,
    plot_checks,
    plot_joint_angles,
    plot_left_arm_errors,
    plot_right_arm_errors,
    plot_target_attitude,
    plot_torques,
    write_figures,
)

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
