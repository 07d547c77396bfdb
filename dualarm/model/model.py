"""The model: the compiled kernels bound to one set of parameters.

Vocabulary (the paper's, written down once):

- ``q`` (9) robot coordinates ``[x0, y0, th0, th1..th6]``, ``dq`` their rates;
- ``qm`` (3) target pose ``[xm, ym, thm]``, ``dqm`` its rates;
- ``qf`` (6) closed-chain coordinates ``[x0, y0, th0, th1, th2, th3]``, ``dqf``;
- ``tau`` (7) ``[tau0, tau1..tau6]``: base attitude torque and joint torques [N m];
- ``D`` robot inertia, ``h = H(q, dq) dq``, ``J`` hand Jacobian, ``G_L``, ``G_R``,
  ``Mbar``, ``hbar``, ``taubar`` as in the paper (see ``generated/equations.md``).

All arrays are float64 NumPy arrays in SI units (m, rad, kg, s). Every input is checked
in C for its shape and for NaN/inf, and refused with a ``ValueError`` naming it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .._docs import shared_docs
from ..validate import instance
from .kernels import KernelLibrary
from .params import KERNEL_PARAM_NAMES, PARAM_NAMES, Params


class ClosureError(ValueError):
    """A left-arm pose whose closed chain the right arm cannot reach.

    Attributes
    ----------
    distance : float
        ``r = |O4 O6|``, right shoulder to the wrist point the closure asks for [m].
    reach : tuple[float, float]
        ``(|l4 - l5|, l4 + l5)``, the distances the right arm can span [m].
    """

    def __init__(self, message: str, distance: float, reach: tuple[float, float]) -> None:
        super().__init__(message)
        self.distance = distance
        self.reach = reach


_LIBRARY: KernelLibrary | None = None


def _library() -> KernelLibrary:
    global _LIBRARY
    if _LIBRARY is None:
        _LIBRARY = KernelLibrary()
        names = tuple(_LIBRARY.manifest["parameters"])
        if names != KERNEL_PARAM_NAMES:
            from .kernels import KernelError

            raise KernelError(
                f"manifest parameter order {names} differs from the runtime's "
                f"{KERNEL_PARAM_NAMES} (Params.kernel_parameters); run `make derive`"
            )
    return _LIBRARY


def load_model(params: Params | None = None) -> Model:
    """Load the compiled kernels bound to ``params`` (``None``: :meth:`Params.paper`).

    The first call in a fresh cache compiles the C kernels (a few seconds, once per
    content hash); later calls and processes reuse them. Models are memoized per
    parameter set within a process.

    Parameters
    ----------
    params : Params, optional
        Physical parameters of robot and target; ``None``: :meth:`Params.paper`.

    Returns
    -------
    Model
        The model bound to ``params`` (the same object for an equal parameter set).

    Raises
    ------
    TypeError
        When ``params`` is not a :class:`Params` (also a ``ValueError``).
    """
    params = Params.paper() if params is None else params
    instance("params", params, Params, "dualarm.Params")
    model = _MODELS.get(params)
    if model is None:
        if len(_MODELS) >= _MAX_MODELS:  # Monte Carlo over targets: keep memory bounded
            _MODELS.pop(next(iter(_MODELS)))
        model = _MODELS[params] = Model(params)
    return model


_MODELS: dict[Params, Model] = {}
_MAX_MODELS = 64


@shared_docs
class Model:
    """The dual-arm robot + target model for one parameter set.

    Parameters
    ----------
    params
        Physical parameters; bound into every kernel call.
    """

    def __init__(self, params: Params) -> None:
        self.params = instance("params", params, Params, "dualarm.Params")
        self._p = params.as_vector()
        lib = _library()
        self.kernels = lib
        # Kernels whose last input is the plain parameter vector; the closed-loop step
        # takes plant + controller constants and is bound per scenario (simulate.py).
        k = {
            name: lib.bind(name, self._p)
            for name in lib.names()
            if lib.info(name)["inputs"][-1]["shape"] == [len(self._p)]
        }
        self._k = k
        self._reach = (abs(params.l4 - params.l5), params.l4 + params.l5)
        self._Dm = np.diag([params.mm, params.mm, params.Im])
        # Bound kernels used on hot paths, looked up once.
        self._mass, self._bias = k["mass_matrix"], k["bias"]
        self._fd, self._solve = k["forward_dynamics"], k["solve_closure"]

    def __repr__(self) -> str:
        return f"Model({len(self._k)} kernels, params={self.params!r})"

    # ------------------------------------------------------------------ robot (9 DOF)
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        r"""Robot inertia matrix :math:`D(q)` (9, 9) of :math:`D\ddot q + H\dot q = \tau + J^T F`.

        Parameters
        ----------
        q : array_like, shape (9,)
            ``[x0, y0, th0, th1..th6]`` [m, rad].

        Returns
        -------
        ndarray, shape (9, 9)
            Symmetric positive definite [kg, kg m, kg m^2].
        """
        return self._mass(q)

    def bias(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        r"""Coriolis and centrifugal terms :math:`H(q, \dot q)\dot q` (9,) [N, N m].

        :math:`h_i = \sum_{jk}\Gamma_{ijk}\dot q_j\dot q_k` with the Christoffel symbols of
        :math:`D`; no gravity in orbit.

        {params_q_dq_returns}
        ndarray, shape (9,)
            ``h`` [N, N, N m x 7].
        """
        return self._bias(q, dq)

    def coriolis_matrix(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        r"""Christoffel Coriolis matrix :math:`C(q,\dot q)` (9, 9): :math:`C\dot q = H\dot q`
        and :math:`\dot D - 2C` is skew-symmetric.

        {params_q_dq_returns}
        ndarray, shape (9, 9)
            ``C``; ``C dq`` is in [N, N, N m x 7].
        """
        return self._k["coriolis_matrix"](q, dq)

    def hand_poses(self, q: np.ndarray) -> np.ndarray:
        """Hand poses ``[xL, yL, phiL, xR, yR, phiR]`` (6,) [m, rad]: tips of links 3, 6.

        {params_q_returns}
        ndarray, shape (6,)
            ``[xL, yL, phiL, xR, yR, phiR]`` [m, m, rad, m, m, rad].
        """
        return self._k["hand_poses"](q)

    def hand_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Hand Jacobian ``J = d hand_poses / dq`` (6, 9), Eq. (1); ``J_L = J[:3]``,
        ``J_R = J[3:]``.

        {params_q_returns}
        ndarray, shape (6, 9)
            ``J``; ``J dq`` are the hand velocities [m/s, rad/s].
        """
        return self._k["hand_jacobian"](q)

    def hand_jacobian_dot(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        r"""Hand drift :math:`\dot J \dot q` (6,) [m/s^2, rad/s^2].

        {params_q_dq_returns}
        ndarray, shape (6,)
            ``dJ/dt dq`` [m/s^2, m/s^2, rad/s^2, m/s^2, m/s^2, rad/s^2].
        """
        return self._k["hand_jacobian_dot"](q, dq)

    # ------------------------------------------------------------------ target
    def target_mass_matrix(self) -> np.ndarray:
        """``D_m = diag(mm, mm, Im)`` (3, 3) of the target's Newton-Euler model, Eq. (4).

        Returns
        -------
        ndarray, shape (3, 3)
            A new copy [kg, kg, kg m^2].
        """
        return self._Dm.copy()

    def target_grasp_poses(self, qm: np.ndarray) -> np.ndarray:
        """Grasp-point poses ``[gL, thm, gR, thm + pi]`` (6,) as the hands see them.

        {params_qm_returns}
        ndarray, shape (6,)
            Grasp-point positions and the hand orientations they ask for [m, m, rad] x 2.
        """
        return self._k["target_grasp_poses"](qm)

    def target_jacobian(self, qm: np.ndarray) -> np.ndarray:
        """``J_m = [J_mL; J_mR]`` (6, 3), Eq. (2).

        {params_qm_returns}
        ndarray, shape (6, 3)
            ``J_m``; ``J_m dqm`` are the grasp-point velocities [m/s, rad/s].
        """
        return self._k["target_jacobian"](qm)

    # ------------------------------------------------------------------ closure
    def closure_jacobians(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""``(G_L, G_R)`` (3, 3 each) of Eq. (10), :math:`G_L\dot\theta_L = G_R\dot\theta_R`,
        in the base frame.

        {params_q_returns}
        G_L, G_R : ndarray, shape (3, 3)
            Closure Jacobians of the left and right arm (rows in [m, m, 1]).
        """
        return self._k["closure_jacobians"](q)

    def closure_residual(self, q: np.ndarray) -> np.ndarray:
        """Closure residual ``c_R(thR) - c_L(thL)`` (3,) [m, m, rad]; zero when grasped.

        {params_q_returns}
        ndarray, shape (3,)
            ``c_R(thR) - c_L(thL)`` [m, m, rad].
        """
        return self._k["closure_residual"](q)

    @property
    def reach(self) -> tuple[float, float]:
        """``(|l4 - l5|, l4 + l5)``: the wrist distances the right arm can span [m]."""
        return self._reach

    def _check_reach(self, r: float, qf) -> None:
        lo, hi = self._reach
        tol = 1e-12 * hi
        if not lo - tol <= r <= hi + tol:
            th = np.degrees(np.asarray(qf, dtype=float)[3:6])
            raise ClosureError(
                f"qf: left-arm pose thL = ({th[0]:.6g}, {th[1]:.6g}, {th[2]:.6g}) deg puts the "
                f"right wrist {r:.6g} m from the right shoulder; the right arm reaches "
                f"[{lo:.6g}, {hi:.6g}] m",
                distance=float(r),
                reach=self._reach,
            )

    def solve_closure(self, qf: np.ndarray) -> np.ndarray:
        r"""Full robot configuration ``q`` (9,) of the closed chain, ``thR`` from the
        closed-form angle solver (law of cosines, branch :math:`\theta_5 \ge 0`).

        {params_qf_returns}
        ndarray, shape (9,)
            ``q = [qf, th4, th5, th6]`` [m, rad].

        {reach_raises}
        """
        return self._reached(qf, *self._solve(qf))

    def _reached(self, qf: Any, *outputs: Any) -> Any:
        """A closed-chain kernel's outputs without its last, the wrist distance ``r``
        [m] its angle solver found, once ``r`` is checked to be in reach: one output
        as it is, several as a tuple (each kernel solves the closure once, itself)."""
        *values, r = outputs
        if not math.isfinite(r) or r < self._reach[0] or r > self._reach[1]:
            self._check_reach(r, qf)
        return values[0] if len(values) == 1 else tuple(values)

    def solver_jacobian(self, qf: np.ndarray) -> np.ndarray:
        """``d thR / d thL`` (3, 3) of the closed-form solver (equals ``G_R^-1 G_L``).

        {params_qf_returns}
        ndarray, shape (3, 3)
            ``d thR / d thL`` [1].

        {reach_raises}
        """
        return self._reached(qf, *self._k["solver_jacobian"](qf))

    def target_pose(self, qf: np.ndarray) -> np.ndarray:
        """Pose ``[xm, ym, thm]`` (3,) of the grasped target, from the left hand (Eq. 9).

        {params_qf_returns}
        ndarray, shape (3,)
            ``qm = [xm, ym, thm]`` [m, m, rad].
        """
        return self._k["target_pose"](qf)

    # ------------------------------------------------------------------ closed chain
    def closed_chain(self, qf: np.ndarray, dqf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""``(Mbar (6, 6), hbar (6,))`` of :math:`\bar M\ddot q_f + \bar h = \bar\tau`.

        By the paper's projection, Eq. (16): :math:`\bar M = U D U^T + T_m^T D_m T_m`,
        :math:`\bar h = U(D\dot U^T\dot q_f + H\dot q) + T_m^T D_m\dot T_m\dot q_f`.

        {params_qf_dqf_returns}
        Mbar : ndarray, shape (6, 6)
            Closed-chain inertia, symmetric positive definite [kg, kg m, kg m^2].
        hbar : ndarray, shape (6,)
            Closed-chain bias [N, N, N m x 4].

        {closure_raises}
        """
        return self._reached(qf, *self._k["closed_chain"](qf, dqf))

    def closed_chain_lagrange(
        self, qf: np.ndarray, dqf: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(Mbar, hbar)`` by Lagrange on the reduced kinetic energy (second derivation).

        {params_qf_dqf_returns}
        Mbar : ndarray, shape (6, 6)
            Closed-chain inertia [kg, kg m, kg m^2].
        hbar : ndarray, shape (6,)
            Closed-chain bias [N, N, N m x 4].

        {closure_raises}
        """
        return self._reached(qf, *self._k["closed_chain_lagrange"](qf, dqf))

    def generalized_force(self, qf: np.ndarray, tau: np.ndarray) -> np.ndarray:
        r""":math:`\bar\tau = [0, 0, \tau_0, \tau_L + (G_R^{-1}G_L)^T\tau_R]` (6,), Eq. (17).

        Parameters
        ----------
        {qf}
        {tau}

        Returns
        -------
        ndarray, shape (6,)
            ``taubar`` [N, N, N m x 4] (no force on the base translation).

        {closure_raises}
        """
        return self._reached(qf, *self._k["generalized_force"](qf, tau))

    def velocity_maps(self, qf: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""``(U^T (9, 6), T_m (3, 6))``: :math:`\dot q = U^T\dot q_f`,
        :math:`\dot q_m = T_m\dot q_f`.

        {params_qf_returns}
        Ut : ndarray, shape (9, 6)
            ``U^T``: robot rates ``dq = U^T dqf``.
        Tm : ndarray, shape (3, 6)
            ``T_m``: target rates ``dqm = T_m dqf``.

        {closure_raises}
        """
        return self._reached(qf, *self._k["velocity_maps"](qf))

    def forward_dynamics(self, qf: np.ndarray, dqf: np.ndarray, tau: np.ndarray) -> np.ndarray:
        r""":math:`\ddot q_f = \bar M^{-1}(\bar\tau - \bar h)` (6,) of the closed chain.

        One compiled kernel: angle solver, closure Jacobians, projection, target inertia
        and a 6x6 solve.

        Parameters
        ----------
        {qf}
        {dqf}
        {tau}

        Returns
        -------
        ndarray, shape (6,)
            ``ddqf`` [m/s^2, rad/s^2].

        {closure_raises}
        """
        return self._reached(qf, *self._fd(qf, dqf, tau))

    def closed_state(
        self, qf: np.ndarray, dqf: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q (9), dq (9), qm (3), dqm (3))`` of the closed chain at ``(qf, dqf)``.

        {params_qf_dqf_returns}
        q : ndarray, shape (9,)
            Robot coordinates [m, rad].
        dq : ndarray, shape (9,)
            Robot rates [m/s, rad/s].
        qm : ndarray, shape (3,)
            Target pose [m, m, rad].
        dqm : ndarray, shape (3,)
            Target rates [m/s, m/s, rad/s].

        {closure_raises}
        """
        return self._reached(qf, *self._k["closed_state"](qf, dqf))

    # ------------------------------------------------------------------ momentum, energy
    def momentum(
        self, q: np.ndarray, dq: np.ndarray, qm: np.ndarray, dqm: np.ndarray
    ) -> np.ndarray:
        r"""``[px, py, Lz]`` (3,) of robot + target: linear momentum [N s] and angular
        momentum about O [N m s], :math:`L_O = \sum m_k r_k\times\dot r_k + I_k\dot\phi_k`.

        {params_state_returns}
        ndarray, shape (3,)
            ``[px, py, Lz]`` [N s, N s, N m s].
        """
        return self._k["momentum"](q, dq, qm, dqm)

    def kinetic_energy(
        self, q: np.ndarray, dq: np.ndarray, qm: np.ndarray, dqm: np.ndarray
    ) -> float:
        r""":math:`T = \frac12\dot q^T D\dot q + \frac12\dot q_m^T D_m\dot q_m` [J].

        {params_state_returns}
        float
            ``T`` [J].
        """
        return self._k["kinetic_energy"](q, dq, qm, dqm)

    def mass_centre(self, q: np.ndarray, qm: np.ndarray) -> np.ndarray:
        r"""Mass centre (2,) of robot + target [m]: :math:`(\sum_k m_k r_k + m_m r_m)/M`.

        Parameters
        ----------
        {q}
        {qm}

        Returns
        -------
        ndarray, shape (2,)
            ``[x, y]`` in the inertial frame [m].
        """
        return self._k["mass_centre"](q, qm)

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """Points for drawing the robot (2, 9) [m]: O0, O1, O2, O3, pL, O4, O5, O6, pR.

        {params_q_returns}
        ndarray, shape (2, 9)
            Row 0: x, row 1: y of each point [m].
        """
        return self._k["joint_positions"](q)

    # ------------------------------------------------------------------ impact map
    def capture_map(
        self, q: np.ndarray, dq: np.ndarray, dqm: np.ndarray
    ) -> tuple[np.ndarray, float, float]:
        r"""The impact map at ``q`` in one kernel: ``(impulse (6,), energy_loss, base_rate)``.

        The same numbers as :func:`dualarm.capture` (which also checks the contact and
        returns the velocities): :math:`\dot q_f^+ = \bar M^{-1}(U D\dot q^- +
        T_m^T D_m\dot q_m^-)` with the target held by the left hand, ``qm(q)``, and
        ``U`` from ``G_R^-1 G_L`` at ``q`` (the right arm as given). On a closed pose it
        is the impact map; elsewhere a smooth extension of it (no check).

        {params_impact_returns}
        impulse : ndarray, shape (6,)
            ``[PxL, PyL, MzL, PxR, PyR, MzR]`` of the target on the hands [N s, N m s].
        energy_loss : float
            Kinetic energy lost [J].
        base_rate : float
            Base rate after the impact ``dth0+`` [rad/s].
        """
        return self._k["capture_map"](q, dq, dqm)

    def capture_map_jacobian(self, q: np.ndarray, dq: np.ndarray, dqm: np.ndarray) -> tuple:
        """:meth:`capture_map` and its exact derivatives with respect to ``q`` (CasADi's
        algorithmic differentiation at derive time, compiled).

        {params_impact_returns}
        impulse : ndarray, shape (6,)
            As :meth:`capture_map` [N s, N m s].
        energy_loss : float
            [J].
        base_rate : float
            [rad/s].
        d_impulse : ndarray, shape (6, 9)
            ``d impulse / dq``.
        d_energy_loss : ndarray, shape (9,)
            ``d energy_loss / dq``.
        d_base_rate : ndarray, shape (9,)
            ``d base_rate / dq``.
        """
        return self._k["capture_map_jacobian"](q, dq, dqm)

    def summary(self) -> str:
        """Kernels, their shapes and op counts, as text."""
        lines = [f"{'kernel':24s} {'inputs':34s} {'outputs':34s} {'ops':>6s}"]
        for name in self.kernels.names():
            info = self.kernels.info(name)
            ins = ", ".join(f"{x['name']}{tuple(x['shape'])}" for x in info["inputs"])
            outs = ", ".join(f"{x['name']}{tuple(x['shape'])}" for x in info["outputs"])
            lines.append(f"{name:24s} {ins:34s} {outs:34s} {info['operations']:6d}")
        return "\n".join(lines)


__all__ = ["ClosureError", "Model", "load_model", "PARAM_NAMES"]
