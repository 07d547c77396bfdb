r"""The capture planner: the robot's pose at the moment its hands close on the target.

The target's pose (the one the scenario's ``q_capture`` implies, held by the left hand)
and its velocity ``dq_target`` stay fixed in the world; the robot is at rest before the
contact. The decision is the robot's pose at the capture. Both arms reach the grasp
points in closed form from the base pose ``z = (x0, y0, th0)`` (:class:`GraspGeometry`,
MODEL.md's hand angles ``phiL = thm``, ``phiR = thm + pi``), so the six closure
equations hold exactly and the search is over ``z`` (3) and the left elbow's branch
(``th2 > 0`` or ``< 0``). The right arm stays on MODEL.md's branch ``th5 >= 0``: a
scenario on the other one is refused (:meth:`Scenario._check_capture_pose`), and the
closed chain's angle solver could not continue from it.

Constraints: ``|sin th2|, |sin th5| >= elbow_margin`` (written ``sqrt(1 - m^2) -+ c >= 0``
on the law-of-cosines ``c = cos th``, smooth everywhere, reach included), optional joint
limits, and with ``zero_base_rotation`` the equality ``dth0+ = 0``. Objectives:
``"impulse"`` ``|P_L| + |P_R|`` [N s] (linear impulse of the target on each hand),
``"energy_loss"`` [J], ``"base_rate"`` ``|dth0+|`` [rad/s].

Gradients are exact: the compiled kernel ``capture_map_jacobian`` (CasADi's algorithmic
differentiation at derive time) gives ``d(outputs)/dq``, and the pose's derivative
follows from the implicit function theorem on the fixed hand poses,
``J_z + J_L dthL/dz = 0`` (left hand rows) and likewise on the right,

.. math:: \frac{dq}{dz} = \begin{bmatrix} I_3 \\ -J_{L,\theta_L}^{-1} J_{L,z} \\
          -J_{R,\theta_R}^{-1} J_{R,z}\end{bmatrix}

with ``J`` the hand Jacobian. The search: a scrambled Sobol set of base poses, evaluated
(feasibility and all three outputs) for both left branches; SLSQP from the best, mutually
distant feasible samples of each branch; local optima deduplicated, best first; the plan
is the best one whose scenario runs through (simulated). See ``docs/planner.md``.

>>> plan = dualarm.plan_capture(dualarm.Scenario.paper(), "impulse")   # doctest: +SKIP
>>> plan.value, plan.scenario.q_capture, plan.capture.energy_loss      # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._docs import shared_docs
from ..model.geometry import wrap
from ..model.model import Model, load_model
from ..validate import choice, flag, instance, number, show, whole
from .impact import CaptureResult, capture
from .scenario import MAX_SEED, Scenario

#: The objectives, with what they measure and their unit.
OBJECTIVES: dict[str, tuple[str, str]] = {
    "impulse": ("|P_L| + |P_R|, linear impulse of the target on the hands", "N s"),
    "energy_loss": ("kinetic energy lost in the impact", "J"),
    "base_rate": ("|dth0| after the impact, base angular rate", "rad/s"),
}
#: Joint names of the joint limits (relative angles, MODEL.md).
JOINTS = ("th1", "th2", "th3", "th4", "th5", "th6")
#: Base poses sampled per left-elbow branch (scrambled Sobol; a power of two).
N_SAMPLES = 4096
#: Local searches (SLSQP) per left-elbow branch.
N_STARTS = 10
#: Most base poses :func:`plan_capture` samples per branch (24 MB of poses per branch).
MAX_SAMPLES = 2**20
#: Most local searches per branch.
MAX_STARTS = 1024
#: Local optima simulated at most (best first) to find one whose scenario runs through.
N_VERIFY = 8
#: ``elbow_margin = 0`` is taken as this: an elbow exactly straight or folded makes the
#: chain singular (``G_R``, the hand Jacobians), and the impact map with it.
MARGIN_FLOOR = 1e-6
#: Out of an arm's reach its elbow is clamped at ``|sin| = MARGIN_FLOOR``, never exactly
#: straight: the pose then misses its wrist point, but stays regular (searches pass there).
_CLAMP = math.sqrt(1.0 - MARGIN_FLOOR**2)
#: A plan with ``zero_base_rotation`` has ``|dth0+|`` below this [rad/s].
ZERO_RATE_TOL = 1e-10
#: Options of each local search (scipy.optimize.minimize, method SLSQP).
SLSQP_OPTIONS = {"maxiter": 300, "ftol": 1e-12}
#: Constraint violation a local optimum may keep [1] (margins, joint limits [rad]).
FEASIBILITY_TOL = 1e-9



def _rot(th: np.ndarray, v: tuple[float, float]) -> np.ndarray:
    """``R(th) v`` for each angle of ``th`` (N,): (N, 2)."""
    c, s = np.cos(th), np.sin(th)
    return np.stack([c * v[0] - s * v[1], s * v[0] + c * v[1]], axis=-1)


@shared_docs
class GraspGeometry:
    """Both arms' closed-form inverse kinematics onto a target fixed in the world.

    The left hand sits on ``gL`` with ``phiL = thm``, the right hand on ``gR`` with
    ``phiR = thm + pi``, so the wrists are fixed points, ``O3 = gL - l3 e(thm)`` and
    ``O6 = gR + l6 e(thm)``; from the base pose each arm is a two-link arm from its
    shoulder to its wrist (law of cosines), and the wrist angle makes up the hand angle.

    Parameters
    ----------
    params : Params
        Robot and target geometry.
    {qm}
    """

    def __init__(self, params, qm) -> None:
        p = self.params = params
        self.qm = np.asarray(qm, dtype=float)
        xm, ym, thm = self.qm
        e = np.array([math.cos(thm), math.sin(thm)])
        om = np.array([xm, ym])
        self.wrist_left = om - (p.dL + p.l3) * e
        self.wrist_right = om + (p.dR + p.l6) * e
        self._shoulders = ((-p.a, p.b), (p.a, p.b))
        self._links = ((p.l1, p.l2), (p.l4, p.l5))
        self._wrists = (self.wrist_left, self.wrist_right)

    def box(self) -> np.ndarray:
        """``[[x_lo, x_hi], [y_lo, y_hi]]`` [m]: base positions from which both wrists
        can be within reach (outside it one shoulder is too far from its wrist)."""
        p = self.params
        r = max(p.l1 + p.l2, p.l4 + p.l5) + p.d0
        w = np.stack(self._wrists)
        return np.stack([w.max(axis=0) - r, w.min(axis=0) + r], axis=1)

    def _offsets(self, z: np.ndarray, arm: int) -> tuple[np.ndarray, np.ndarray]:
        """Wrist minus shoulder (N, 2) and the shoulder's offset from O0 (N, 2)."""
        rel = _rot(z[:, 2], self._shoulders[arm])
        return self._wrists[arm] - (z[:, :2] + rel), rel

    def cosines(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Law-of-cosines ``cos th2``, ``cos th5`` (N, 2) at base poses ``z`` (N, 3), and
        their derivatives (N, 2, 3); ``|c| > 1``: the wrist out of that arm's reach.

        Parameters
        ----------
        z : array_like, shape (N, 3)
            Base poses ``[x0, y0, th0]`` [m, m, rad].

        Returns
        -------
        c : ndarray, shape (N, 2)
        dc_dz : ndarray, shape (N, 2, 3)
        """
        z = np.atleast_2d(np.asarray(z, dtype=float))
        c = np.empty((len(z), 2))
        dc = np.empty((len(z), 2, 3))
        for arm in (0, 1):
            v, rel = self._offsets(z, arm)
            la, lb = self._links[arm]
            k = 2.0 * la * lb
            c[:, arm] = (np.einsum("ij,ij->i", v, v) - la**2 - lb**2) / k
            # d(r^2)/dz = -2 v . d(shoulder)/dz; d(shoulder)/dth0 = perp(rel)
            dc[:, arm, 0] = -2.0 * v[:, 0] / k
            dc[:, arm, 1] = -2.0 * v[:, 1] / k
            dc[:, arm, 2] = -2.0 * (-v[:, 0] * rel[:, 1] + v[:, 1] * rel[:, 0]) / k
        return c, dc

    def pose(self, z: np.ndarray, left_elbow: int, right_elbow: int = 1) -> np.ndarray:
        """Robot poses ``q`` (N, 9) with both hands on the grasp points.

        Parameters
        ----------
        z : array_like, shape (N, 3)
            Base poses ``[x0, y0, th0]`` [m, m, rad] (``th0`` is wrapped into
            ``[-pi, pi)``, as are the joint angles).
        left_elbow : int
            ``+1``: ``th2 > 0``; ``-1``: ``th2 < 0``.
        right_elbow : int
            ``+1`` (MODEL.md's branch, the planner's): ``th5 >= 0``; ``-1``: ``th5 < 0``.

        Returns
        -------
        ndarray, shape (N, 9)
            Out of an arm's reach the cosine is clamped (``|sin| >= MARGIN_FLOOR``; that
            arm then points at its wrist point without reaching it).
        """
        z = np.atleast_2d(np.asarray(z, dtype=float))
        thm = self.qm[2]
        q = np.empty((len(z), 9))
        q[:, :2] = z[:, :2]
        q[:, 2] = wrap(z[:, 2])
        for arm, sign, hand in ((0, float(left_elbow), thm), (1, float(right_elbow), thm + np.pi)):
            v, _ = self._offsets(z, arm)
            la, lb = self._links[arm]
            c = (np.einsum("ij,ij->i", v, v) - la**2 - lb**2) / (2 * la * lb)
            c = np.clip(c, -_CLAMP, _CLAMP)
            elbow = sign * np.arccos(c)
            upper = np.arctan2(v[:, 1], v[:, 0]) - np.arctan2(
                lb * np.sin(elbow), la + lb * np.cos(elbow)
            )
            j = 3 + 3 * arm
            q[:, j] = wrap(upper - z[:, 2])
            q[:, j + 1] = elbow
            q[:, j + 2] = wrap(hand - upper - elbow)
        return q

    def solve_one(
        self, z: np.ndarray, left_elbow: int, right_elbow: int = 1
    ) -> tuple[np.ndarray, ...]:
        """:meth:`pose` and :meth:`cosines` at one base pose, in scalar arithmetic (the
        local searches' hot path).

        Parameters
        ----------
        z : array_like, shape (3,)
            Base pose ``[x0, y0, th0]`` [m, m, rad].
        left_elbow : int
            ``+1``: ``th2 > 0``; ``-1``: ``th2 < 0``.
        right_elbow : int
            ``+1``: ``th5 >= 0``; ``-1``: ``th5 < 0``.

        Returns
        -------
        q : ndarray, shape (9,)
        c : ndarray, shape (2,)
        dc_dz : ndarray, shape (2, 3)
        """
        x0, y0, th0 = (float(v) for v in z)
        cs, sn = math.cos(th0), math.sin(th0)
        thm = float(self.qm[2])
        q = np.empty(9)
        q[0], q[1], q[2] = x0, y0, wrap(th0)
        c = np.empty(2)
        dc = np.empty((2, 3))
        for arm, sign, hand in ((0, float(left_elbow), thm),
                                (1, float(right_elbow), thm + math.pi)):  # fmt: skip
            sx, sy = self._shoulders[arm]
            rx, ry = cs * sx - sn * sy, sn * sx + cs * sy
            wx, wy = self._wrists[arm]
            vx, vy = wx - x0 - rx, wy - y0 - ry
            la, lb = self._links[arm]
            k = 2.0 * la * lb
            ca = (vx * vx + vy * vy - la * la - lb * lb) / k
            c[arm] = ca
            dc[arm] = (-2.0 * vx / k, -2.0 * vy / k, -2.0 * (-vx * ry + vy * rx) / k)
            elbow = sign * math.acos(min(_CLAMP, max(-_CLAMP, ca)))
            upper = math.atan2(vy, vx) - math.atan2(lb * math.sin(elbow), la + lb * math.cos(elbow))
            j = 3 + 3 * arm
            q[j] = wrap(upper - th0)
            q[j + 1] = elbow
            q[j + 2] = wrap(hand - upper - elbow)
        return q, c, dc


def pose_jacobian(model: Model, q: np.ndarray) -> np.ndarray:
    r"""``dq/dz`` (9, 3) along the poses whose hands stay on fixed grasp points.

    From the hand Jacobian ``J`` (6, 9): the left hand rows give
    :math:`J_{L,z} + J_{L,\theta_L}\,d\theta_L/dz = 0`, the right ones likewise.

    Parameters
    ----------
    model : Model
    q : array_like, shape (9,)
        A pose whose elbows are not straight or folded [m, rad].

    Returns
    -------
    ndarray, shape (9, 3)
        Rows ``x0, y0, th0`` are the identity.
    """
    J = model.hand_jacobian(q)
    T = np.zeros((9, 3))
    T[:3] = np.eye(3)
    T[3:6] = -np.linalg.solve(J[0:3, 3:6], J[0:3, 0:3])
    T[6:9] = -np.linalg.solve(J[3:6, 6:9], J[3:6, 0:3])
    return T


@dataclass(frozen=True, eq=False)
class Candidate:
    """A local optimum of the planner (or any capture pose, evaluated).

    Attributes
    ----------
    q_capture : ndarray (9,)
        The pose [m, rad].
    value : float
        The objective there.
    left_elbow : int
        Sign of ``th2`` (+1 or -1); ``th5 > 0`` always.
    impulse : float
        ``|P_L| + |P_R|`` [N s].
    energy_loss : float
        [J].
    base_rate : float
        ``dth0`` after the impact (signed) [rad/s].
    runs : bool or None
        Whether its scenario runs through (``dualarm.simulate``); ``None``: not tried.
    run_error : str or None
        Why it did not.
    """

    q_capture: np.ndarray
    value: float
    left_elbow: int
    impulse: float
    energy_loss: float
    base_rate: float
    runs: bool | None = None
    run_error: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready plain data (SI units; ``q_capture_deg`` with the angles in degrees).

        Returns
        -------
        dict
        """
        deg = self.q_capture.copy()
        deg[2:] = np.degrees(deg[2:])
        return {
            "value": self.value, "left_elbow": self.left_elbow,
            "q_capture": self.q_capture.tolist(), "q_capture_deg": deg.tolist(),
            "impulse_Ns": self.impulse, "energy_loss_J": self.energy_loss,
            "base_rate_rad_s": self.base_rate, "runs": self.runs, "run_error": self.run_error,
        }  # fmt: skip


@dataclass(frozen=True, eq=False)
class PoseSamples:
    """The feasible sampled poses and their three outputs (for the Pareto figure).

    Attributes
    ----------
    z : ndarray (n, 3)
        Base poses ``[x0, y0, th0]`` [m, rad].
    left_elbow : ndarray (n,)
        +1 or -1.
    impulse, energy_loss, base_rate : ndarray (n,)
        ``|P_L| + |P_R|`` [N s], energy lost [J], ``dth0+`` [rad/s].
    drawn : int
        Base poses drawn per branch (feasible or not).
    """

    z: np.ndarray
    left_elbow: np.ndarray
    impulse: np.ndarray
    energy_loss: np.ndarray
    base_rate: np.ndarray
    drawn: int

    def objective(self, name: str) -> np.ndarray:
        """The objective ``name`` at every sample (``|base_rate|`` for ``"base_rate"``).

        Parameters
        ----------
        name : str
            One of :data:`OBJECTIVES`.

        Returns
        -------
        ndarray (n,)
        """
        return {"impulse": self.impulse, "energy_loss": self.energy_loss,
                "base_rate": np.abs(self.base_rate)}[name]  # fmt: skip


@dataclass(frozen=True, eq=False)
class CapturePlan:
    """What :func:`plan_capture` found.

    Attributes
    ----------
    scenario : Scenario
        The input scenario with the planned ``q_capture`` (and ``name`` + ``"-planned"``),
        runnable as is.
    objective : str
    value : float
        The objective at the plan [N s, J or rad/s], from :attr:`capture`.
    capture : CaptureResult
        The impact at the plan (:func:`dualarm.capture`).
    candidates : tuple of Candidate
        The distinct local optima found, best first; ``candidates[index]`` is the plan.
    original : Candidate
        The input scenario's pose, evaluated the same way.
    samples : PoseSamples
        The feasible sampled poses.
    zero_base_rotation : bool
    elbow_margin : float
    joint_limits : dict
        ``{joint: (lower, upper)}`` [rad] that were imposed.
    elapsed : float
        Wall time of the plan [s].
    searches : int
        Local searches run.
    index : int
        Which candidate is the plan: the best one whose scenario runs through (0 when
        the best does, or when none was simulated or none ran; see ``runs``).
    """

    scenario: Scenario
    objective: str
    value: float
    capture: CaptureResult
    candidates: tuple[Candidate, ...]
    original: Candidate
    samples: PoseSamples
    zero_base_rotation: bool
    elbow_margin: float
    joint_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    elapsed: float = 0.0
    searches: int = 0
    index: int = 0

    @property
    def plan(self) -> Candidate:
        """The planned pose, evaluated: ``candidates[index]``."""
        return self.candidates[self.index]

    @property
    def runs(self) -> bool | None:
        """Whether the planned scenario runs through (``None``: not simulated)."""
        return self.plan.runs

    def __repr__(self) -> str:
        unit = OBJECTIVES[self.objective][1]
        return (f"CapturePlan({self.objective} = {self.value:.6g} {unit}, "
                f"{len(self.candidates)} candidates, {self.elapsed:.2f} s)")  # fmt: skip

    def as_dict(self) -> dict[str, Any]:
        """The plan as JSON-ready plain data (what ``dualarm plan`` writes to plan.json).

        Returns
        -------
        dict
        """
        what, unit = OBJECTIVES[self.objective]
        best = self.samples.objective(self.objective)
        return {
            "kind": "dualarm capture plan",
            "objective": self.objective, "objective_meaning": what, "unit": unit,
            "value": self.value,
            "zero_base_rotation": self.zero_base_rotation,
            "elbow_margin": self.elbow_margin,
            "joint_limits_rad": {k: list(v) for k, v in self.joint_limits.items()},
            "plan": self.plan.as_dict(), "plan_index": self.index, "runs": self.runs,
            "capture": self.capture.as_dict(),
            "original": self.original.as_dict(),
            "candidates": [c.as_dict() for c in self.candidates],
            "samples": {
                "drawn_per_branch": self.samples.drawn, "feasible": int(len(best)),
                "best_value": float(best.min()) if len(best) else None,
            },
            "searches": self.searches,
            "wall_time_s": self.elapsed,
        }  # fmt: skip


# ----------------------------------------------------------------------------- inputs
def _check_margin(elbow_margin: Any) -> float:
    m = number("elbow_margin", elbow_margin)
    if not 0.0 <= m < 1.0:
        raise ValueError(f"elbow_margin: must be in [0, 1) (a bound on |sin th2|, |sin th5|), "
                         f"got {m!r}")  # fmt: skip
    return m


def _check_limits(joint_limits: Any) -> dict[str, tuple[float, float]]:
    if joint_limits is None:
        return {}
    if not isinstance(joint_limits, Mapping):
        raise ValueError(f"joint_limits: expected a mapping {{joint: (lower, upper)}} [rad], "
                         f"got {show(joint_limits)}")  # fmt: skip
    out = {}
    for name, pair in joint_limits.items():
        if name not in JOINTS:
            raise ValueError(f"joint_limits: unknown joint {show(name)}; joints are "
                             f"{', '.join(JOINTS)}")  # fmt: skip
        if isinstance(pair, (str, bytes)) or not hasattr(pair, "__len__") or len(pair) != 2:
            raise ValueError(f"joint_limits: {name}: expected (lower, upper) [rad], got "
                             f"{show(pair)}")  # fmt: skip
        lo = number(f"joint_limits: {name} lower", pair[0])
        hi = number(f"joint_limits: {name} upper", pair[1])
        if not -math.pi <= lo < hi <= math.pi:
            raise ValueError(f"joint_limits: {name}: need -pi <= lower < upper <= pi (angles "
                             f"are wrapped into [-pi, pi)), got ({lo!r}, {hi!r})")  # fmt: skip
        out[name] = (lo, hi)
    return out


# ----------------------------------------------------------------------------- problem
class _Problem:
    """One left-elbow branch: objective, constraints and their gradients in ``z``.

    Values (pose, cosines, the three outputs) and gradients are computed separately and
    cached for the last ``z``: SLSQP's line search asks for values only.
    """

    def __init__(self, model: Model, geo: GraspGeometry, dqm: np.ndarray, objective: str,
                 zero_rate: bool, margin: float, limits: dict, left_elbow: int,
                 scales: tuple[float, float]) -> None:  # fmt: skip
        self.model, self.geo, self.dqm = model, geo, dqm
        self.objective, self.zero_rate, self.left = objective, zero_rate, left_elbow
        self.right = 1  # MODEL.md's branch (a scenario on the other one is refused)
        self.cmax = math.sqrt(1.0 - max(margin, MARGIN_FLOOR) ** 2)
        self.limits = [(3 + JOINTS.index(k), lo, hi) for k, (lo, hi) in limits.items()]
        self.f_scale, self.w_scale = scales
        self._vkey: bytes | None = None
        self._gkey: bytes | None = None
        self._v: dict[str, Any] = {}
        self._g: dict[str, Any] = {}
        self._zero = np.zeros(9)

    def value(self, z: np.ndarray) -> dict[str, Any]:
        """Pose, cosines and the objective's value at ``z`` (cached)."""
        z = np.asarray(z, dtype=float)
        key = z.tobytes()
        if key != self._vkey:
            q, c, dc = self.geo.solve_one(z, self.left, self.right)
            P, E, w = self.model.capture_map(q, self._zero, self.dqm)
            self._v = {"q": q, "c": c, "dc": dc, "P": P, "E": E, "w": w}
            self._vkey = key
        return self._v

    def grad(self, z: np.ndarray) -> dict[str, Any]:
        """``d/dz`` of the objective and of ``dth0+`` at ``z`` (cached)."""
        z = np.asarray(z, dtype=float)
        key = z.tobytes()
        if key != self._gkey:
            q = self.value(z)["q"]
            P, _, w, dP, dE, dw = self.model.capture_map_jacobian(q, self._zero, self.dqm)
            T = pose_jacobian(self.model, q)
            if self.objective == "impulse":
                nL, nR = math.hypot(*P[0:2]), math.hypot(*P[3:5])
                df = P[0:2] / max(nL, 1e-300) @ dP[0:2] + P[3:5] / max(nR, 1e-300) @ dP[3:5]
            elif self.objective == "energy_loss":
                df = dE
            else:
                df = np.sign(w) * dw
            self._g = {"df": df @ T, "dw": dw @ T, "T": T}
            self._gkey = key
        return self._g

    def objective_value(self, z: np.ndarray) -> float:
        """The objective's value (unscaled) at ``z``."""
        v = self.value(z)
        if self.objective == "impulse":
            return math.hypot(*v["P"][0:2]) + math.hypot(*v["P"][3:5])
        return float(v["E"]) if self.objective == "energy_loss" else abs(v["w"])

    # Scaled for SLSQP: values of order one; |dth0+| as its square (smooth at zero).
    def fun(self, z: np.ndarray) -> float:
        if self.objective == "base_rate":
            return (self.value(z)["w"] / self.w_scale) ** 2
        return self.objective_value(z) / self.f_scale

    def jac(self, z: np.ndarray) -> np.ndarray:
        if self.objective == "base_rate":
            return 2 * self.value(z)["w"] / self.w_scale**2 * self.grad(z)["dw"]
        return self.grad(z)["df"] / self.f_scale

    def ineq(self, z: np.ndarray) -> np.ndarray:
        v = self.value(z)
        g = [self.cmax - v["c"], self.cmax + v["c"]]
        g += [np.array([v["q"][j] - lo, hi - v["q"][j]]) for j, lo, hi in self.limits]
        return np.concatenate(g)

    def ineq_jac(self, z: np.ndarray) -> np.ndarray:
        v = self.value(z)
        rows = [-v["dc"], v["dc"]]
        if self.limits:
            T = self.grad(z)["T"]
            rows += [np.stack([T[j], -T[j]]) for j, _, _ in self.limits]
        return np.concatenate(rows)

    def eq(self, z: np.ndarray) -> np.ndarray:
        return np.array([self.value(z)["w"] / self.w_scale])

    def eq_jac(self, z: np.ndarray) -> np.ndarray:
        return (self.grad(z)["dw"] / self.w_scale)[None]

    def feasible(self, z: np.ndarray) -> bool:
        ok = bool(np.all(self.ineq(z) >= -FEASIBILITY_TOL))
        if self.zero_rate:
            ok = ok and abs(self.value(z)["w"]) <= ZERO_RATE_TOL
        return ok

    def polish_rate(self, z: np.ndarray, steps: int = 8) -> np.ndarray:
        """Newton steps (least norm) on ``dth0+ = 0`` from ``z``, while feasible."""
        for _ in range(steps):
            w = self.value(z)["w"]
            if abs(w) <= 1e-3 * ZERO_RATE_TOL:
                break
            g = self.grad(z)["dw"]
            z_new = z - w * g / float(g @ g)
            if not np.all(self.ineq(z_new) >= -FEASIBILITY_TOL):
                break
            z = z_new
        return z


def _sample(geo: GraspGeometry, n: int, seed: int) -> np.ndarray:
    """``n`` (a power of two) scrambled Sobol base poses in the box, ``th0`` in [-pi, pi)."""
    from scipy.stats import qmc

    u = qmc.Sobol(d=3, scramble=True, seed=seed).random_base2(int(math.log2(n)))
    box = geo.box()
    lo = np.r_[box[:, 0], -np.pi]
    hi = np.r_[box[:, 1], np.pi]
    return lo + u * (hi - lo)


def _metrics(model: Model, q: np.ndarray, dqm: np.ndarray) -> tuple[float, float, float]:
    """``(|P_L| + |P_R|, energy lost, dth0+)`` of the capture at the closed pose ``q``."""
    P, E, w = model.capture_map(q, np.zeros(9), dqm)
    return float(np.hypot(*P[0:2]) + np.hypot(*P[3:5])), float(E), float(w)


def _limits_ok(q: np.ndarray, limits: dict) -> np.ndarray:
    ok = np.ones(len(q), dtype=bool)
    for name, (lo, hi) in limits.items():
        j = 3 + JOINTS.index(name)
        ok &= (q[:, j] >= lo) & (q[:, j] <= hi)
    return ok


def sample_poses(model: Model, geo: GraspGeometry, dqm: np.ndarray, elbow_margin: float,
                 joint_limits: dict | None = None, n: int = N_SAMPLES,
                 seed: int = 0) -> PoseSamples:  # fmt: skip
    """The feasible poses among ``n`` Sobol base poses per left-elbow branch, evaluated.

    Parameters
    ----------
    model : Model
    geo : GraspGeometry
        The target to grasp.
    dqm : array_like, shape (3,)
        Target velocity before the impact [m/s, rad/s].
    elbow_margin : float
        ``|sin th2|, |sin th5| >= elbow_margin``.
    joint_limits : dict, optional
        ``{joint: (lower, upper)}`` [rad].
    n : int
        Base poses per branch (rounded up to a power of two).
    seed : int
        Seed of the scrambled Sobol sequence.

    Returns
    -------
    PoseSamples
    """
    n = 1 << max(0, math.ceil(math.log2(n)))
    limits = joint_limits or {}
    z = _sample(geo, n, seed)
    c, _ = geo.cosines(z)
    m2 = max(elbow_margin, MARGIN_FLOOR) ** 2
    reach = np.all(1.0 - m2 - c**2 >= 0, axis=1)
    zs, sides, rows = [], [], []
    for side in (1, -1):
        q = geo.pose(z[reach], side)
        ok = _limits_ok(q, limits)
        for zi, qi in zip(z[reach][ok], q[ok], strict=True):
            zs.append(zi)
            sides.append(side)
            rows.append(_metrics(model, qi, dqm))
    vals = np.array(rows).reshape(-1, 3)
    return PoseSamples(
        z=np.array(zs).reshape(-1, 3), left_elbow=np.array(sides, dtype=int),
        impulse=vals[:, 0], energy_loss=vals[:, 1], base_rate=vals[:, 2], drawn=n,
    )  # fmt: skip


def _starts(samples: PoseSamples, geo: GraspGeometry, objective: str, zero_rate: bool,
            side: int, k: int) -> list[np.ndarray]:  # fmt: skip
    """The ``k`` best samples of branch ``side``, each at least a tenth of the box (or of
    a turn in ``th0``) from the ones chosen before it."""
    sel = samples.left_elbow == side
    z = samples.z[sel]
    score = samples.objective(objective)[sel]
    if zero_rate and len(z):
        rate = np.abs(samples.base_rate[sel])
        score = score / max(float(np.median(score)), 1e-300) + rate / max(
            float(np.median(rate)), 1e-300)
    box = geo.box()
    span = np.r_[box[:, 1] - box[:, 0], 2 * np.pi]
    chosen: list[np.ndarray] = []
    for i in np.argsort(score, kind="stable"):
        d = z[i] - np.array(chosen) if chosen else None
        if d is not None:
            d[:, 2] = wrap(d[:, 2])
            if np.min(np.max(np.abs(d) / span, axis=1)) < 0.1:
                continue
        chosen.append(z[i])
        if len(chosen) == k:
            break
    return chosen


def _local_search(prob: _Problem, z0: np.ndarray) -> np.ndarray | None:
    """SLSQP from ``z0`` (once more from where it stopped, if it stopped early); the
    local optimum if it converged and is feasible, else ``None``."""
    from scipy.optimize import minimize

    box = prob.geo.box()
    cons = [{"type": "ineq", "fun": prob.ineq, "jac": prob.ineq_jac}]
    if prob.zero_rate:
        cons.append({"type": "eq", "fun": prob.eq, "jac": prob.eq_jac})
    bounds = [tuple(box[0]), tuple(box[1]), (None, None)]
    z = np.asarray(z0, dtype=float)
    with np.errstate(all="ignore"):
        for _ in range(2):
            try:
                res = minimize(prob.fun, z, jac=prob.jac, method="SLSQP", bounds=bounds,
                               constraints=cons, options=SLSQP_OPTIONS)  # fmt: skip
            except (ValueError, np.linalg.LinAlgError):
                return None
            z = np.asarray(res.x, dtype=float)
            if not np.all(np.isfinite(z)):
                return None
            # 0: converged; 8: no descent left in the line search (converged to round-off)
            if res.status in (0, 8):
                break
        else:
            return None
        if prob.zero_rate or prob.objective == "base_rate":
            z = prob.polish_rate(z)
        z = np.r_[z[:2], wrap(z[2])]
        return z if prob.feasible(z) else None


def _candidate(model: Model, q: np.ndarray, dqm: np.ndarray, objective: str,
               side: int) -> Candidate:  # fmt: skip
    imp, e, w = _metrics(model, q, dqm)
    value = {"impulse": imp, "energy_loss": e, "base_rate": abs(w)}[objective]
    return Candidate(q_capture=q, value=value, left_elbow=side, impulse=imp, energy_loss=e,
                     base_rate=w)  # fmt: skip


def _distinct(found: list[tuple[np.ndarray, Candidate]]) -> list[Candidate]:
    """Best first; a pose within 1e-4 (m, rad) of a better one of its branch is dropped."""
    found = sorted(found, key=lambda zc: zc[1].value)
    kept: list[tuple[np.ndarray, Candidate]] = []
    for z, c in found:
        same = False
        for zk, ck in kept:
            d = z - zk
            d[2] = wrap(d[2])
            if ck.left_elbow == c.left_elbow and np.max(np.abs(d)) < 1e-4:
                same = True
                break
        if not same:
            kept.append((z, c))
    return [c for _, c in kept]


def plan_capture(
    scenario: Scenario,
    objective: str = "impulse",
    zero_base_rotation: bool = False,
    elbow_margin: float = 0.1,
    *,
    joint_limits: Mapping[str, tuple[float, float]] | None = None,
    samples: int = N_SAMPLES,
    starts: int = N_STARTS,
    seed: int = 0,
    verify: bool = True,
    model: Model | None = None,
) -> CapturePlan:
    """The best robot pose at the capture, for the scenario's target.

    The target's pose (the one ``scenario.q_capture`` implies) and velocity
    (``scenario.dq_target``) stay fixed; the robot is at rest before the contact. Over
    the poses with both hands on the grasp points, ``|sin th2|, |sin th5| >=
    elbow_margin``, the right arm on MODEL.md's branch ``th5 >= 0`` and within
    ``joint_limits``, find the one that minimizes ``objective`` (with ``dth0+ = 0`` if
    ``zero_base_rotation``). Multi-started SLSQP with exact gradients (module docstring);
    the plan is the best local optimum whose scenario runs through (``verify``).

    Parameters
    ----------
    scenario : Scenario
        Gives the target (pose, velocity, parameters); ``dq_robot`` must be zero.
    objective : str
        ``"impulse"`` (``|P_L| + |P_R|`` [N s]), ``"energy_loss"`` [J] or
        ``"base_rate"`` (``|dth0|`` after the impact [rad/s]).
    zero_base_rotation : bool
        Require ``dth0 = 0`` after the impact (to :data:`ZERO_RATE_TOL`).
    elbow_margin : float
        In [0, 1): lower bound on ``|sin th2|`` and ``|sin th5|`` (0 is taken as
        :data:`MARGIN_FLOOR`).
    joint_limits : mapping, optional
        ``{"th1": (lower, upper), ...}`` [rad], within [-pi, pi] (joint angles are
        wrapped into [-pi, pi)).
    samples : int
        Base poses sampled per left-elbow branch, 1 to :data:`MAX_SAMPLES` (rounded up
        to a power of two).
    starts : int
        Local searches per left-elbow branch, 1 to :data:`MAX_STARTS`.
    seed : int
        Seed of the Sobol sampling, 0 to 2**63 - 1 (the plan is deterministic for a
        seed).
    verify : bool
        Simulate the planned scenario (:func:`dualarm.simulate`, as ``dualarm run``
        does); if it diverges (an elbow that the post-impact drift takes through a
        singularity, say), the plan is the next best local optimum that runs through
        (:attr:`CapturePlan.index`). ``False``: the best local optimum, unchecked.
    model : Model, optional
        Default ``dualarm.load_model(scenario.params)``.

    Returns
    -------
    CapturePlan

    Raises
    ------
    TypeError
        An argument of the wrong type (also a ``ValueError``), naming it.
    ValueError
        An unknown objective, ``elbow_margin`` outside [0, 1), bad joint limits,
        ``samples``, ``starts`` or ``seed`` out of range, a moving robot, or no feasible
        pose (the target out of reach under the margin and the limits): the message
        names the field.
    """
    t0 = time.perf_counter()
    instance("scenario", scenario, Scenario, "dualarm.Scenario")
    scenario.require_paper_robot("plan")
    objective = choice("objective", objective, tuple(OBJECTIVES))
    zero_rate = flag("zero_base_rotation", zero_base_rotation)
    margin = _check_margin(elbow_margin)
    limits = _check_limits(joint_limits)
    samples = whole("samples", samples, 1, MAX_SAMPLES)
    starts = whole("starts", starts, 1, MAX_STARTS)
    seed = whole("seed", seed, 0, MAX_SEED)
    flag("verify", verify)
    instance("model", model, Model, "dualarm.Model", optional=True)
    if np.any(scenario.dq_robot != 0):
        raise ValueError(
            f"dq_robot: the planner plans for a robot at rest before the contact, got "
            f"{show(scenario.dq_robot.tolist())}"
        )
    model = load_model(scenario.params) if model is None else model
    if not isinstance(model, Model) or model.params != scenario.params:
        raise ValueError("model: expected the dualarm.Model of the scenario's parameters "
                         "(dualarm.load_model(scenario.params)), or None")  # fmt: skip
    qm = model.target_pose(scenario.q_capture[:6])
    dqm = np.array(scenario.dq_target, dtype=float)
    geo = GraspGeometry(scenario.params, qm)
    pool = sample_poses(model, geo, dqm, margin, limits, samples, seed)
    scales = _scales(pool, objective, dqm)
    found: list[tuple[np.ndarray, Candidate]] = []
    searches = 0
    for side in (1, -1):
        prob = _Problem(model, geo, dqm, objective, zero_rate, margin, limits, side, scales)
        begin = _starts(pool, geo, objective, zero_rate, side, starts)
        if not begin:  # no feasible sample: start from the poses closest to feasible
            begin = _nearest_starts(geo, margin, side, samples, seed, starts)
        for z0 in begin:
            searches += 1
            z = _local_search(prob, z0)
            if z is not None:
                q = geo.solve_one(z, side)[0]
                found.append((z, _candidate(model, q, dqm, objective, side)))
    if not found:
        raise ValueError(_infeasible_message(margin, limits, zero_rate, qm))
    candidates = _distinct(found)
    index = _verify(candidates, scenario, model) if verify else 0
    best = candidates[index]
    planned = scenario.replace(q_capture=best.q_capture, name=f"{scenario.name}-planned")
    cap = capture(model, planned.q_capture, np.zeros(9), qm, dqm)
    value = _value_of(cap, objective)
    original = _candidate(model, scenario.q_capture, dqm, objective,
                          1 if scenario.q_capture[4] >= 0 else -1)  # fmt: skip
    return CapturePlan(
        scenario=planned, objective=objective, value=value, capture=cap,
        candidates=tuple(candidates), original=original, samples=pool,
        zero_base_rotation=zero_rate, elbow_margin=margin, joint_limits=limits,
        elapsed=time.perf_counter() - t0, searches=searches, index=index,
    )  # fmt: skip


def _verify(candidates: list[Candidate], scenario: Scenario, model: Model) -> int:
    """Simulate the scenario of each candidate in turn (best first, at most
    :data:`N_VERIFY`) until one runs through; mark them (``runs``, ``run_error``) and
    return the index of the first that ran (0 if none did)."""
    from .simulate import simulate

    for i, c in enumerate(candidates[:N_VERIFY]):
        try:
            with np.errstate(all="ignore"):
                simulate(scenario.replace(q_capture=c.q_capture), model)
        except (FloatingPointError, ValueError) as exc:
            candidates[i] = dataclasses.replace(c, runs=False, run_error=str(exc))
            continue
        candidates[i] = dataclasses.replace(c, runs=True)
        return i
    return 0


def _value_of(cap: CaptureResult, objective: str) -> float:
    nl, nr = cap.hand_impulse_norms()
    return {"impulse": nl + nr, "energy_loss": cap.energy_loss,
            "base_rate": abs(cap.base_rate_jump)}[objective]  # fmt: skip


def _scales(pool: PoseSamples, objective: str, dqm: np.ndarray) -> tuple[float, float]:
    """Typical sizes of the objective and of ``dth0+`` (order-one SLSQP values)."""
    if len(pool.z):
        f = float(np.median(pool.objective(objective)))
        w = float(np.median(np.abs(pool.base_rate)))
    else:
        f = w = 0.0
    tiny = 1e-6 * max(float(np.max(np.abs(dqm))), 1e-3)
    return max(f, tiny), max(w, tiny)


def _nearest_starts(geo: GraspGeometry, margin: float, side: int, n: int, seed: int,
                    k: int) -> list[np.ndarray]:  # fmt: skip
    """The ``k`` sampled base poses that violate the elbow margins least."""
    z = _sample(geo, 1 << max(0, math.ceil(math.log2(n))), seed)
    c, _ = geo.cosines(z)
    m2 = max(margin, MARGIN_FLOOR) ** 2
    viol = np.maximum(c**2 - (1 - m2), 0).sum(axis=1)
    return [z[i] for i in np.argsort(viol, kind="stable")[:k]]


def _infeasible_message(margin: float, limits: dict, zero_rate: bool, qm: np.ndarray) -> str:
    what = [f"|sin th2|, |sin th5| >= {margin:g} (th5 >= 0)"]
    if limits:
        what.append("joint limits " + ", ".join(
            f"{k} in [{math.degrees(lo):.4g}, {math.degrees(hi):.4g}] deg"
            for k, (lo, hi) in limits.items()))  # fmt: skip
    if zero_rate:
        what.append("dth0 = 0 after the impact")
    field_name = "joint_limits" if limits else "elbow_margin"
    return (
        f"{field_name}: no feasible capture pose: the target at [xm, ym, thm] = "
        f"[{qm[0]:.4g} m, {qm[1]:.4g} m, {math.degrees(qm[2]):.4g} deg] is out of reach "
        f"with {' and '.join(what)}"
    )


__all__ = ["CapturePlan", "Candidate", "GraspGeometry", "OBJECTIVES", "PoseSamples",
           "plan_capture", "pose_jacobian", "sample_poses"]  # fmt: skip
