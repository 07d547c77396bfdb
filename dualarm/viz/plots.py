"""Figures a person looks at after a run (PNG, matplotlib with the Agg backend).

Only the CLI imports this module, so ``import dualarm`` never pulls in matplotlib.

>>> from dualarm.plots import write_figures
>>> paths = write_figures(result, model, Path("out"))   # doctest: +SKIP

Angles are drawn in degrees, everything else in SI units. Every time plot of a run with
a controller carries a dashed vertical line at ``t_control`` ("controller on").
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from ..io.fsio import atomic_path  # noqa: E402

if TYPE_CHECKING:
    from ..model.model import Model
    from ..sim.simulate import Result

DPI = 120
#: Floor for quantities drawn on a log scale (exact zeros would vanish).
LOG_FLOOR = 1e-17
#: Number of instants drawn in ``capture_geometry.png``.
N_SNAPSHOTS = 6

_DEG = 180.0 / np.pi


# ----------------------------------------------------------------------------- helpers
def _has_controller(result: Result) -> bool:
    return result.scenario.controller is not None


def _mark_control(ax: Axes, result: Result) -> None:
    """Dashed vertical line at ``t_control`` when a controller acts within the run."""
    if not _has_controller(result) or result.t.size == 0:
        return
    tc = float(result.scenario.t_control)
    if result.t[0] <= tc <= result.t[-1]:
        ax.axvline(tc, color="0.3", linestyle="--", linewidth=1.0, label="controller on")


def _finish_time_axes(ax: Axes, result: Result, ylabel: str, title: str) -> None:
    """Controller line, labels, grid, legend and x-range of one time plot."""
    _mark_control(ax, result)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    if result.t.size > 1:
        ax.set_xlim(result.t[0], result.t[-1])
    ax.legend(loc="best", fontsize="small", framealpha=0.8)


def _log_floor(x: np.ndarray) -> np.ndarray:
    return np.maximum(np.abs(np.asarray(x, dtype=float)), LOG_FLOOR)


def _rate(x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Numerical time derivative (zeros if there are fewer than two samples)."""
    if t.size < 2:
        return np.zeros_like(x)
    return np.gradient(x, t)


def _save(fig: Figure, out_dir: Path, name: str) -> Path:
    """Save ``fig`` atomically as ``out_dir / name`` and close it."""
    path = out_dir / name
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=DPI, format="png")
    finally:
        plt.close(fig)
    return path


def _suptitle(fig: Figure, result: Result, what: str) -> None:
    fig.suptitle(f"{what} - scenario '{result.scenario.name}'", fontsize="large")


# ----------------------------------------------------------------------------- figures
def _base_attitude(result: Result, model: Model) -> Figure:
    t = result.t
    th0 = np.unwrap(result.qf[:, 2]) * _DEG
    dth0 = result.dqf[:, 2] * _DEG
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax1.plot(t, th0, color="C0", label=r"$\theta_0$")
    _finish_time_axes(ax1, result, r"$\theta_0$ [deg]", "Base attitude")
    ax2.plot(t, dth0, color="C1", label=r"$\dot\theta_0$")
    _finish_time_axes(ax2, result, r"$\dot\theta_0$ [deg/s]", "Base angular rate")
    ax3.plot(t, result.qf[:, 0], color="C2", label=r"$x_0$")
    ax3.plot(t, result.qf[:, 1], color="C3", label=r"$y_0$")
    _finish_time_axes(ax3, result, "position [m]", "Base mass-centre position")
    for ax in (ax1, ax2):
        ax.set_xlabel("")
    _suptitle(fig, result, "Base motion")
    fig.tight_layout()
    return fig


def _joint_angles(result: Result, model: Model) -> Figure:
    t = result.t
    q = np.unwrap(result.q[:, 3:9], axis=0) * _DEG
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    for j in range(3):
        ax1.plot(t, q[:, j], color=f"C{j}", label=rf"$\theta_{j + 1}$")
        ax2.plot(t, q[:, 3 + j], color=f"C{j}", label=rf"$\theta_{j + 4}$")
    _finish_time_axes(ax1, result, "joint angle [deg]", r"Left arm $\theta_1..\theta_3$")
    _finish_time_axes(ax2, result, "joint angle [deg]", r"Right arm $\theta_4..\theta_6$")
    ax1.set_xlabel("")
    _suptitle(fig, result, "Joint angles")
    fig.tight_layout()
    return fig


def _target_attitude(result: Result, model: Model) -> Figure:
    t = result.t
    thm = np.unwrap(result.qm[:, 2])
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    ax1.plot(t, thm * _DEG, color="C0", label=r"$\theta_m$")
    _finish_time_axes(ax1, result, r"$\theta_m$ [deg]", "Target attitude")
    ax2.plot(t, _rate(thm, t) * _DEG, color="C1", label=r"$\dot\theta_m$ (numerical)")
    _finish_time_axes(ax2, result, r"$\dot\theta_m$ [deg/s]", "Target angular rate")
    ax1.set_xlabel("")
    _suptitle(fig, result, "Target (load) attitude")
    fig.tight_layout()
    return fig


def _checks(result: Result, model: Model) -> Figure:
    t = result.t
    mom = result.momentum
    ctrl = _has_controller(result)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    ax_p, ax_l, ax_e, ax_c, ax_g, ax_txt = axes.ravel()

    drift = mom - mom[:1]
    ax_p.semilogy(t, _log_floor(drift[:, 0]), color="C0", label=r"$|p_x - p_x(0)|$")
    ax_p.semilogy(t, _log_floor(drift[:, 1]), color="C1", label=r"$|p_y - p_y(0)|$")
    _finish_time_axes(ax_p, result, "momentum drift [N s]", "Linear momentum drift")

    if ctrl:
        ax_l.plot(t, mom[:, 2], color="C2", label=r"$L_z$ (changed by $\tau_0$)")
        _finish_time_axes(ax_l, result, r"$L_z$ [N m s]", "Angular momentum about O")
    else:
        ax_l.semilogy(t, _log_floor(drift[:, 2]), color="C2", label=r"$|L_z - L_z(0)|$")
        _finish_time_axes(
            ax_l,
            result,
            "drift [N m s]",
            f"Angular momentum drift ($L_z(0)$ = {mom[0, 2]:.4g} N m s)",
        )

    energy = np.asarray(result.energy, dtype=float)
    ax_e.plot(t, energy, color="C3", label="kinetic energy")
    _finish_time_axes(ax_e, result, "energy [J]", "Kinetic energy (robot + target)")
    ax_e.ticklabel_format(axis="y", useOffset=False)
    free = t < result.scenario.t_control if ctrl else np.ones(t.shape, dtype=bool)
    e_drift = float(np.max(np.abs(energy[free] - energy[0]))) if np.any(free) else 0.0
    if energy.size:
        scale = max(abs(float(energy[0])), 1e-12)
        if float(np.ptp(energy)) <= 1e-6 * scale:  # constant to plot accuracy: a flat line
            ax_e.set_ylim(energy[0] - 0.05 * scale, energy[0] + 0.05 * scale)

    ax_c.semilogy(t, _log_floor(result.closure), color="C4", label="max |closure residual|")
    _finish_time_axes(ax_c, result, "residual [m or rad]", "Closure residual")

    mc = result.mass_centre - result.mass_centre[:1]
    ax_g.semilogy(
        t, _log_floor(np.hypot(mc[:, 0], mc[:, 1])), color="C5", label=r"$|r_c(t) - r_c(0)|$"
    )
    _finish_time_axes(ax_g, result, "drift [m]", "System mass-centre drift")

    cap = result.capture
    imp = np.asarray(cap.impulse, dtype=float)
    lines = [
        "Capture (impact at t = 0)",
        "",
        f"left hand:   Px = {imp[0]: .4g} N s",
        f"             Py = {imp[1]: .4g} N s",
        f"             Mz = {imp[2]: .4g} N m s",
        f"right hand:  Px = {imp[3]: .4g} N s",
        f"             Py = {imp[4]: .4g} N s",
        f"             Mz = {imp[5]: .4g} N m s",
        f"energy lost: {cap.energy_loss:.4g} J of {cap.energy_before:.4g} J",
        "",
        "Integration",
        "",
        f"max |p - p(0)|:   {np.abs(drift[:, :2]).max():.2e} N s",
        f"max |E - E(0)|:   {e_drift:.2e} J" + (" (t < t_control)" if ctrl else ""),
        f"max closure:      {np.abs(result.closure).max():.2e}",
        f"max c.o.m. drift: {np.abs(mc).max():.2e} m",
    ]
    ax_txt.axis("off")
    ax_txt.text(
        0.02,
        0.98,
        "\n".join(lines),
        transform=ax_txt.transAxes,
        va="top",
        ha="left",
        family="monospace",
        fontsize="medium",
    )

    _suptitle(fig, result, "Conservation and consistency checks")
    fig.tight_layout()
    return fig


def _snapshot_indices(result: Result) -> np.ndarray:
    n = result.t.size
    if n == 0:
        return np.zeros(0, dtype=int)
    times = np.linspace(result.t[0], result.t[-1], N_SNAPSHOTS)
    idx = np.unique([result.sample(float(s)) for s in times])
    return idx


def _geometry_at(result: Result, model: Model, k: int) -> dict[str, np.ndarray]:
    """Points (2, m) of the base polygon, both arms and the target bar at sample ``k``."""
    p = result.scenario.params
    q = np.asarray(result.q[k], dtype=float)
    pts = np.asarray(model.joint_positions(q), dtype=float).reshape(2, 9)
    x0, y0, th0 = q[0], q[1], q[2]
    c, s = np.cos(th0), np.sin(th0)
    corners = np.array([[-p.a, p.b], [p.a, p.b], [p.a, -p.b], [-p.a, -p.b]]).T
    base = np.array([[c, -s], [s, c]]) @ corners + np.array([[x0], [y0]])
    g = np.asarray(model.target_grasp_poses(np.asarray(result.qm[k], dtype=float)))
    return {
        "base": base,
        "O0": pts[:, 0],
        "left": pts[:, 1:5],
        "right": pts[:, 5:9],
        "bar": np.array([[g[0], g[3]], [g[1], g[4]]]),
        "Om": np.asarray(result.qm[k, :2], dtype=float),
        "rc": np.asarray(result.mass_centre[k], dtype=float),
    }


def _draw_robot(
    ax: Axes,
    geo: dict[str, np.ndarray],
    *,
    alpha: float = 1.0,
    ghost: bool = False,
    labels: bool = False,
) -> None:
    def lab(text: str) -> str | None:
        return text if labels else None

    if ghost:
        style = {"color": "0.75", "linewidth": 1.5, "zorder": 1}
        poly = np.c_[geo["base"], geo["base"][:, :1]]
        ax.plot(poly[0], poly[1], label=lab("t = 0 (reference)"), **style)
        for key in ("left", "right", "bar"):
            ax.plot(geo[key][0], geo[key][1], **style)
        return
    ax.fill(
        geo["base"][0],
        geo["base"][1],
        facecolor="lightsteelblue",
        edgecolor="navy",
        linewidth=1.5,
        alpha=alpha,
        zorder=2,
        label=lab("base"),
    )
    ax.plot(*geo["O0"], marker="s", color="navy", markersize=4, zorder=5)
    for side, colour in (("left", "C0"), ("right", "C1")):
        ax.plot(
            geo[side][0],
            geo[side][1],
            "-o",
            color=colour,
            linewidth=3.5,
            markersize=4,
            alpha=alpha,
            zorder=3,
            label=lab(f"{side} arm"),
        )
    ax.plot(
        geo["bar"][0],
        geo["bar"][1],
        "-",
        color="C3",
        linewidth=6,
        alpha=alpha,
        solid_capstyle="butt",
        zorder=4,
        label=lab("target"),
    )
    ax.plot(
        *geo["Om"],
        marker="o",
        markersize=7,
        markerfacecolor="white",
        markeredgecolor="k",
        zorder=6,
        label=lab("target mass centre"),
    )
    ax.plot(
        *geo["rc"], marker="+", markersize=10, color="k", zorder=6, label=lab("system mass centre")
    )


def _draw_impulses(ax: Axes, result: Result, model: Model, scale: float) -> None:
    """Arrows of the linear impulse the target exerts on each hand at the capture, the
    longer one ``scale`` metres long, and the target's pre-impact spin."""
    pts = model.joint_positions(result.q[0])
    imp = result.capture.impulse
    vecs = [imp[0:2], imp[3:5]]
    longest = max(float(np.hypot(*v)) for v in vecs)
    if longest > 0:
        for j, (col, v) in enumerate(((4, vecs[0]), (8, vecs[1]))):
            d = v / longest * scale
            ax.annotate(
                "", xy=(pts[0, col] + d[0], pts[1, col] + d[1]), xytext=(pts[0, col], pts[1, col]),
                arrowprops={"arrowstyle": "-|>", "color": "k", "lw": 1.6}, zorder=6,
            )  # fmt: skip
            ax.text(
                pts[0, col] + d[0], pts[1, col] + d[1],
                f" {np.hypot(*v):.3g} N s ", fontsize="small", va="center",
                ha="left" if j else "right", zorder=6, clip_on=True,
            )  # fmt: skip
    spin = result.capture.dqm_before[2]
    ax.text(
        result.qm[0, 0], result.qm[0, 1] - 1.5 * scale,
        f"target spin {spin:+.3g} rad/s before capture", fontsize="small", ha="center",
        va="top", zorder=6,
    )  # fmt: skip


def _capture_geometry(result: Result, model: Model) -> Figure:
    idx = _snapshot_indices(result)
    geos = [_geometry_at(result, model, int(k)) for k in idx]
    allpts = (
        np.concatenate(
            [
                np.concatenate([g[key] for key in ("base", "left", "right", "bar")], axis=1)
                for g in geos
            ],
            axis=1,
        )
        if geos
        else np.zeros((2, 1))
    )
    lo, hi = allpts.min(axis=1), allpts.max(axis=1)
    pad = 0.12 * max(float(np.max(hi - lo)), 1.0)  # room for the impulse arrows
    lo, hi = lo - pad, hi + pad

    ncol = 3
    nrow = max(1, int(np.ceil(len(geos) / ncol)))
    fig, axes = plt.subplots(
        nrow,
        ncol,
        figsize=(4.4 * ncol, 4.9 * nrow + 0.8),
        dpi=DPI,
        squeeze=False,
        layout="constrained",
    )
    ref = geos[0] if geos else None
    for i, ax in enumerate(axes.ravel()):
        if i >= len(geos):
            ax.axis("off")
            continue
        k = int(idx[i])
        if i > 0 and ref is not None:
            _draw_robot(ax, ref, ghost=True, labels=True)
        _draw_robot(ax, geos[i], labels=(i == 0))
        if i == 0:
            _draw_impulses(ax, result, model, scale=0.07 * float(np.max(hi - lo)))
        th0 = result.q[k, 2] * _DEG
        thm = result.qm[k, 2] * _DEG
        ax.set_title(
            f"t = {result.t[k]:.2f} s\n"
            rf"$\theta_0$ = {th0:.2f} deg, $\theta_m$ = {thm:.2f} deg",
            fontsize="medium",
        )
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(True, alpha=0.3)
    handles, labels = [], []
    for ax in axes.ravel()[: min(2, len(geos))]:
        for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(
            handles,
            labels,
            loc="outside lower center",
            ncol=min(len(labels), 4),
            fontsize="medium",
            frameon=False,
        )
    _suptitle(fig, result, "Capture geometry")
    fig.get_layout_engine().set(h_pad=0.12, hspace=0.04)
    return fig


def _robust_limits(x: np.ndarray, keep: np.ndarray) -> tuple[float, float] | None:
    """Y-limits covering ``x[keep]`` (with a margin), or ``None`` if nothing is kept."""
    if not np.any(keep):
        return None
    lo, hi = float(np.min(x[keep])), float(np.max(x[keep]))
    span = max(hi - lo, 1e-3 * max(abs(lo), abs(hi)), 1e-9)
    return lo - 0.08 * span, hi + 0.08 * span


def _torques(result: Result, model: Model) -> Figure:
    """Torques over the whole run (left) and around the controller onset (right).

    The onset transient is usually far larger than the rest of the run; the left column is
    then scaled to the run after the transient (the peak is printed in the panel) and the
    right column shows the transient at full scale.
    """
    t = result.t
    tau = result.tau
    tc = float(result.scenario.t_control)
    groups = (
        ((0,), r"Base attitude torque $\tau_0$"),
        ((1, 2, 3), r"Left-arm joint torques $\tau_1..\tau_3$"),
        ((4, 5, 6), r"Right-arm joint torques $\tau_4..\tau_6$"),
    )
    t_last = float(t[-1]) if t.size else 0.0
    zoom = (max(float(t[0]) if t.size else 0.0, tc - 0.02), min(t_last, tc + 0.2))
    has_zoom = t.size > 1 and zoom[1] > zoom[0] and tc <= t_last
    fig, axes = plt.subplots(
        3,
        2,
        figsize=(14, 10),
        sharex="col",
        gridspec_kw={"width_ratios": (2.2, 1.0)},
        squeeze=False,
    )
    after = t > tc + 0.3
    for row, (cols, title) in enumerate(groups):
        ax, axz = axes[row]
        for i, j in enumerate(cols):
            color = "k" if j == 0 else f"C{i}"
            for a in (ax, axz):
                a.plot(t, tau[:, j], color=color, drawstyle="steps-post", label=rf"$\tau_{j}$")
        _finish_time_axes(ax, result, "torque [N m]", title)
        sel = tau[:, list(cols)]
        peak = float(np.max(np.abs(sel))) if sel.size else 0.0
        lim = _robust_limits(sel, np.broadcast_to(after[:, None], sel.shape))
        if lim is not None and peak > 3.0 * max(abs(lim[0]), abs(lim[1])):
            ax.set_ylim(*lim)
            ax.text(
                0.99,
                0.04,
                f"clipped: peak $|\\tau|$ = {peak:.3g} N m (see zoom)",
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize="small",
                bbox={"facecolor": "white", "edgecolor": "0.7", "alpha": 0.9},
            )
        if has_zoom:
            _mark_control(axz, result)
            axz.set_xlim(*zoom)
            axz.xaxis.set_major_locator(MaxNLocator(nbins=4))
            axz.set_title("controller onset (zoom)")
            axz.set_ylabel("torque [N m]")
            axz.grid(True, alpha=0.3)
        else:
            axz.axis("off")
        if row < 2:
            ax.set_xlabel("")
        elif has_zoom:
            axz.set_xlabel("t [s]")
    _suptitle(fig, result, "Applied torques")
    fig.tight_layout()
    return fig


def _errors(result: Result) -> dict[str, np.ndarray]:
    return {
        "th0": (result.qf_desired[:, 2] - result.qf[:, 2]) * _DEG,
        "thm": (result.qm[0, 2] - np.unwrap(result.qm[:, 2])) * _DEG,
        "left": (result.qf_desired[:, 3:6] - result.qf[:, 3:6]) * _DEG,
        "right": (result.q[0, 6:9] - result.q[:, 6:9]) * _DEG,
    }


def _figure3(result: Result, model: Model) -> Figure:
    """Paper's Fig. 3: attitude tracking errors of base and load."""
    e = _errors(result)
    fig, ax = plt.subplots(figsize=(9, 4.2))
    ax.plot(result.t, e["th0"], color="C0", label=r"$e_{\theta_0}$ (base)")
    ax.plot(result.t, e["thm"], color="C3", label=r"$e_{\theta_m}$ (load, w.r.t. $\theta_m(0)$)")
    ax.axhline(0.0, color="0.5", linewidth=0.8)
    _finish_time_axes(ax, result, "error [deg]", "Attitude tracking errors of base and load")
    _suptitle(fig, result, "Fig. 3")
    fig.tight_layout()
    return fig


def _arm_errors(result: Result, right: bool) -> Figure:
    e = _errors(result)["right" if right else "left"]
    first = 4 if right else 1
    fig, ax = plt.subplots(figsize=(9, 4.2))
    for j in range(3):
        ax.plot(result.t, e[:, j], color=f"C{j}", label=rf"$e_{{\theta_{j + first}}}$")
    ax.axhline(0.0, color="0.5", linewidth=0.8)
    title = (
        "Joint tracking errors of the right arm (w.r.t. angles at t = 0)"
        if right
        else "Joint tracking errors of the left arm"
    )
    _finish_time_axes(ax, result, "error [deg]", title)
    _suptitle(fig, result, "Fig. 5" if right else "Fig. 4")
    fig.tight_layout()
    return fig


def _figure4(result: Result, model: Model) -> Figure:
    """Paper's Fig. 4: joint tracking errors of the left arm."""
    return _arm_errors(result, right=False)


def _figure5(result: Result, model: Model) -> Figure:
    """Paper's Fig. 5: joint tracking errors of the right arm."""
    return _arm_errors(result, right=True)


_Builder = Callable[["Result", "Model"], Figure]

#: (file name, builder, needs a controller)
_FIGURES: tuple[tuple[str, _Builder, bool], ...] = (
    ("base_attitude.png", _base_attitude, False),
    ("joint_angles.png", _joint_angles, False),
    ("target_attitude.png", _target_attitude, False),
    ("checks.png", _checks, False),
    ("capture_geometry.png", _capture_geometry, False),
    ("torques.png", _torques, True),
    ("figure3_attitude_errors.png", _figure3, True),
    ("figure4_left_arm_errors.png", _figure4, True),
    ("figure5_right_arm_errors.png", _figure5, True),
)


def figure_names(with_controller: bool) -> list[str]:
    """File names :func:`write_figures` writes for a run with or without a controller.

    Parameters
    ----------
    with_controller : bool
        Whether the run's scenario has a controller.

    Returns
    -------
    list of str
        PNG file names, in the order they are written.
    """
    return [name for name, _, needs in _FIGURES if with_controller or not needs]


def write_figures(result: Result, model: Model, out_dir: Path) -> list[Path]:
    """Write the post-run figures of ``result`` as PNG files into ``out_dir``.

    Always: ``base_attitude.png``, ``joint_angles.png``, ``target_attitude.png``,
    ``checks.png``, ``capture_geometry.png``; with a controller also ``torques.png`` and
    the paper's Figs. 3-5 (``figure3_attitude_errors.png``, ``figure4_left_arm_errors.png``,
    ``figure5_right_arm_errors.png``). Each file is written atomically (a hidden temporary file in
    ``out_dir`` that is then renamed), so a reader never sees a half-written image.

    Parameters
    ----------
    result : dualarm.simulate.Result
        A simulated run.
    model : dualarm.Model
        The plant model, ``dualarm.load_model(result.scenario.params)``; used to draw the
        robot and the target.
    out_dir : pathlib.Path
        Output directory; created if missing.

    Returns
    -------
    list of pathlib.Path
        The written files, in the order above.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    ctrl = _has_controller(result)
    written: list[Path] = []
    for name, build, needs in _FIGURES:
        if needs and not ctrl:
            continue
        before = set(plt.get_fignums())
        try:
            fig = build(result, model)
        except BaseException:
            for num in set(plt.get_fignums()) - before:
                plt.close(num)
            raise
        written.append(_save(fig, out_dir, name))
    return written


__all__ = ["DPI", "LOG_FLOOR", "figure_names", "write_figures"]
