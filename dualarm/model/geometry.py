r"""Closed-form planar kinematics of the grasp, in NumPy, for checking inputs.

Validating a scenario must not load (or need) the compiled kernels, so the capture
pose is checked here with the few lines of MODEL.md's geometry: in the base frame
(the closure does not depend on ``x0, y0, th0``), shoulders at ``(-a, b)`` and
``(+a, b)``, relative joint angles, the left hand on the target's left grasp point.
The kernel ``closure_residual`` computes the same residual (a test holds them equal).

.. math:: c_L = p_L + (d_L + d_R)\,e(\varphi_L),\quad \varphi_{c_L} = \varphi_L + \pi,
          \qquad r = [p_R - c_L,\ \mathrm{wrap}(\varphi_R - \varphi_L - \pi)]
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .params import Params


def _arm_tip(shoulder: tuple[float, float], lengths: tuple[float, ...], angles) -> tuple:
    """Tip position and angle of a planar serial arm (base frame, relative joint angles)."""
    x, y = shoulder
    phi = 0.0
    for length, th in zip(lengths, angles, strict=True):
        phi += th
        x += length * math.cos(phi)
        y += length * math.sin(phi)
    return x, y, phi


def wrap(angle: Any) -> Any:
    """``angle`` wrapped into ``[-pi, pi)`` [rad]: the one angle wrap of the package.

    Parameters
    ----------
    angle : float or array_like
        Angles [rad].

    Returns
    -------
    float or numpy.ndarray
        A float for a scalar, else an array of the shape of ``angle``.
    """
    wrapped = (np.asarray(angle, dtype=float) + np.pi) % (2 * np.pi) - np.pi
    return float(wrapped) if wrapped.ndim == 0 else wrapped


def closure_residual(params: Params, q: np.ndarray) -> np.ndarray:
    """How far the right hand is from the target's right grasp point, the target held
    by the left hand: ``[dx, dy, dphi]`` in the base frame [m, m, rad], angle wrapped.

    Parameters
    ----------
    params : Params
        Geometry of the robot and the target.
    q : array_like, shape (9,)
        Robot configuration ``[x0, y0, th0, th1..th6]`` [m, rad].

    Returns
    -------
    ndarray, shape (3,)
        Zero where the chain closes.
    """
    q = np.asarray(q, dtype=float)
    p = params
    xl, yl, phil = _arm_tip((-p.a, p.b), (p.l1, p.l2, p.l3), q[3:6])
    xr, yr, phir = _arm_tip((p.a, p.b), (p.l4, p.l5, p.l6), q[6:9])
    span = p.dL + p.dR
    return np.array([
        xr - (xl + span * math.cos(phil)),
        yr - (yl + span * math.sin(phil)),
        wrap(phir - phil - math.pi),
    ])  # fmt: skip
