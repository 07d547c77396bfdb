r"""The control law, written once for two backends.

:class:`dualarm.control.FuzzyHinfController` evaluates these functions with NumPy (the
readable reference path); ``derive/`` traces the very same functions with CasADi
symbols into the compiled closed-loop RK4 kernel. So the two paths cannot drift apart:
this module is hashed into ``manifest.json`` with the derive sources, and the runtime
refuses a compiled kernel traced from another version of it.

Only scalar arithmetic, ``exp``, ``fmax``/``fmin`` and one small linear solve are used,
through an ``ops`` object (:class:`NumpyOps` here, a CasADi twin in ``derive/``). The
equations are those of :mod:`dualarm.control` (Eqs. 24-39 with MODEL.md's signs).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..model.layout import Field, Layout

#: The compiled law: the paper's three rules, for the subsystems th0, th1, th2, th3,
#: each with the fuzzy inputs ``y = [q, dq, q_d, dq_d, ddq_d]``.
N_RULES_COMPILED = 3
N_SUBSYSTEMS = 4
N_FUZZY_INPUTS = 5
#: The controller constants vector ``c``: :func:`pack` writes it, :func:`unpack` reads
#: it, and the compiled closed-loop kernel takes it as the ``controller`` part of its
#: ``p``. Declared here only; ``derive/`` writes it into ``manifest.json["layouts"]``
#: (the runtime checks that the compiled kernels read this very layout).
CONSTANTS = Layout(
    "controller_constants",
    (
        Field("gains", (N_SUBSYSTEMS, 6),
              "per subsystem th0, th1, th2, th3: k1 [1/s^2], k2 [1/s], p11, p12, p22 of "
              "P_i, input scale m_hat = Mbar_ii of the nominal model [kg m^2]"),
        Field("goal", (N_SUBSYSTEMS,), "desired th0..th3, q* [rad]"),
        Field("q0", (N_SUBSYSTEMS,),
              "th0..th3 at the controller start, where a blended reference begins [rad]"),
        Field("dq0", (N_SUBSYSTEMS,), "their rates at the controller start [rad/s]"),
        Field("lam", (), "lambda of the robust term s / lambda [1]"),
        Field("eta", (), "adaptation rate eta [1]"),
        Field("fuzzy_on", (), "fuzzy term switch: 1 on, 0 off"),
        Field("robust_on", (), "robust term switch: 1 on, 0 off"),
        Field("t0", (), "controller start time [s]"),
        Field("T", (), "blend time of the reference, 0 for the constant goal [s]"),
        Field("centres", (N_RULES_COMPILED, N_FUZZY_INPUTS),
              "membership centres a_jk, rule by rule, relative to the goal "
              "[rad, rad/s, rad, rad/s, rad/s^2]"),
        Field("inv_widths", (N_RULES_COMPILED, N_FUZZY_INPUTS),
              "inverse membership widths 1 / b_jk, in the inverse units of the centres"),
        Field("Z", (6, 6), "weight of the torque distribution (Eq. 39), row-major [1]"),
        Field("limit", (7,), "torque limits of tau0, tau1..tau6, 1e300 for none [N m]"),
    ),
    doc="Controller constants c of the compiled law (dualarm.sim.law.pack)",
)  # fmt: skip
N_CONSTANTS = CONSTANTS.size


class NumpyOps:
    """Scalar operations on floats for the reference path."""

    exp = staticmethod(np.exp)

    @staticmethod
    def fmax(a: Any, b: Any) -> Any:
        """The larger of ``a`` and ``b``.

        Parameters
        ----------
        a, b : float
            The operands.
        """
        return max(a, b)

    @staticmethod
    def fmin(a: Any, b: Any) -> Any:
        """The smaller of ``a`` and ``b``.

        Parameters
        ----------
        a, b : float
            The operands.
        """
        return min(a, b)

    @staticmethod
    def solve(A: Sequence[Sequence[Any]], b: Sequence[Any]) -> list[Any]:
        """Solution ``x`` of the linear system ``A x = b``.

        Parameters
        ----------
        A : sequence of sequences of float, shape (n, n)
            Nonsingular matrix, row by row.
        b : sequence of float, length n
            Right-hand side.

        Returns
        -------
        list of float, length n
            ``x``.
        """
        return list(np.linalg.solve(np.array(A, dtype=float), np.array(b, dtype=float)))

    @staticmethod
    def where(cond: Any, a: Any, b: Any) -> Any:
        """``a`` if ``cond`` else ``b`` (both are evaluated).

        Parameters
        ----------
        cond : bool
            The condition.
        a, b : float
            Values for a true and a false ``cond``.
        """
        return a if cond else b

    @staticmethod
    def column(table: Any, j: int) -> np.ndarray:
        """Column ``j`` of a (rows, columns) table, as a vector over the rows.

        Parameters
        ----------
        table : array_like, shape (n, m)
            Row by row.
        j : int
            Column index.
        """
        return np.asarray(table, dtype=float)[:, j]

    vmax = staticmethod(np.max)
    vsum = staticmethod(np.sum)

    @staticmethod
    def dot(a: Any, b: Any) -> Any:
        """Inner product of two vectors of one length.

        Parameters
        ----------
        a, b : array_like, shape (n,)
            The vectors.
        """
        return float(np.dot(a, b))

    @staticmethod
    def concat(parts: Sequence[Any]) -> list[Any]:
        """The entries of several vectors, one after the other, as a list.

        Parameters
        ----------
        parts : sequence of array_like
            The vectors.
        """
        return list(np.concatenate([np.atleast_1d(v) for v in parts]))


class VectorOps(NumpyOps):
    """Elementwise operations on arrays (for evaluating a reference over a time grid)."""

    fmax = staticmethod(np.maximum)
    fmin = staticmethod(np.minimum)
    where = staticmethod(np.where)


def reference(ops, t: Any, q0: Any, dq0: Any, goal: Any, t0: Any, T: Any) -> tuple:
    r"""Desired trajectory :math:`(q_d, \dot q_d, \ddot q_d)` of one coordinate.

    With a blend time :math:`T > 0`: the quintic from the state at the controller start
    :math:`(q_0, \dot q_0, 0)` at :math:`t_0` to :math:`(q^*, 0, 0)` at :math:`t_0 + T`,
    then :math:`q^*`. It starts on the actual state, so the law starts without a step.
    With :math:`T = 0`: the constant :math:`q^*` (the paper's setting).

    .. math:: p(s) = q_0 + V s + (10\Delta - 6V) s^3 + (8V - 15\Delta) s^4
              + (6\Delta - 3V) s^5,\quad s = \mathrm{clip}((t - t_0)/T, 0, 1),
              \ \Delta = q^* - q_0,\ V = \dot q_0 T

    Parameters
    ----------
    ops
        The scalar operations backend (:class:`NumpyOps`, or the CasADi twin in
        ``derive/``).
    t : scalar
        Time since the impact [s]; an array of times with :class:`VectorOps`.
    q0, dq0 : scalar
        The coordinate and its rate at the controller start [rad, rad/s].
    goal : scalar
        The desired value :math:`q^*` [rad].
    t0 : scalar
        Controller start time [s].
    T : scalar
        Blend time [s]; ``0`` for the constant :math:`q^*`.

    Returns
    -------
    qd, dqd, ddqd
        Desired value, rate and acceleration of the coordinate [rad, rad/s, rad/s^2].
    """
    on = T > 0
    Ts = ops.where(on, T, 1.0)  # never divide by zero, in either branch
    s = ops.fmin(ops.fmax((t - t0) / Ts, 0.0), 1.0)
    delta = goal - q0
    V = dq0 * Ts
    a3, a4, a5 = 10 * delta - 6 * V, 8 * V - 15 * delta, 6 * delta - 3 * V
    p = q0 + V * s + a3 * s**3 + a4 * s**4 + a5 * s**5
    dp = (V + 3 * a3 * s**2 + 4 * a4 * s**3 + 5 * a5 * s**4) / Ts
    ddp = (6 * a3 * s + 12 * a4 * s**2 + 20 * a5 * s**3) / (Ts * Ts)
    return ops.where(on, p, goal), ops.where(on, dp, 0.0), ops.where(on, ddp, 0.0)


def fuzzy_basis(ops, y: Sequence[Any], centres, inv_widths) -> Any:
    r"""Normalized fuzzy basis :math:`\xi_k(y)` (Eq. 27) of Gaussian memberships (Eq. 28).

    .. math:: \xi_k(y) = \frac{\prod_j \mu_{jk}(y_j)}{\sum_l \prod_j \mu_{jl}(y_j)},\quad
              \mu_{jk}(y_j) = \exp(-((y_j - a_{jk}) / b_{jk})^2)

    Product inference, singleton fuzzifier, centre-average defuzzifier. Computed for all
    rules at once (a vector over the rules, whatever their number); the largest
    log-weight is subtracted before ``exp``: it cancels in the quotient and keeps the
    quotient defined far from every centre.

    Parameters
    ----------
    ops
        The operations backend (:class:`NumpyOps`, or the CasADi twin in ``derive/``).
    y : sequence of scalar, length n
        Fuzzy inputs (for :func:`subsystem`, ``[q, dq, q_d, dq_d, ddq_d]``, positions
        relative to the goal) [rad, rad/s, rad, rad/s, rad/s^2].
    centres : table, shape (n_rules, n)
        Membership centres ``a_jk`` per rule and input, in the units of ``y``.
    inv_widths : table, shape (n_rules, n)
        Inverse membership widths ``1 / b_jk``, in the inverse units of ``y``.

    Returns
    -------
    vector, length n_rules
        :math:`\xi_k(y)`, each in [0, 1], summing to 1.
    """
    log_w = 0.0
    for j in range(len(y)):
        z = (y[j] - ops.column(centres, j)) * ops.column(inv_widths, j)
        log_w = log_w - z * z
    w = ops.exp(log_w - ops.vmax(log_w))
    return w / ops.vsum(w)


def subsystem(
    ops,
    q: Any,
    dq: Any,
    ref: tuple[Any, Any, Any, Any],
    gains: Sequence[Any],
    W: Sequence[Any],
    basis,
    lam: Any,
    eta: Any,
    fuzzy_on: Any,
    robust_on: Any,
) -> tuple[Any, list[Any], Any, Any, list[Any]]:
    r"""One decentralized subsystem: its own signals in, its command out.

    .. math:: e = [q_d - q,\ \dot q_d - \dot q],\quad s = B^T P e,\quad
              v = \ddot q_d + K e + W^T\xi(y) + s/\lambda,\quad
              \bar\tau = \hat m\, v,\quad \dot W = \eta\, s\, \xi(y)

    Parameters
    ----------
    ops
        The scalar operations backend (:class:`NumpyOps`, or the CasADi twin in
        ``derive/``).
    q : scalar
        The subsystem's coordinate (one of th0, th1, th2, th3, ``qf[2..5]``) [rad].
    dq : scalar
        Its rate [rad/s].
    ref
        ``(q_d, dq_d, ddq_d, q*)``: the reference now and its goal (membership centre).
    gains
        ``[k1, k2, p11, p12, p22, m_hat]``.
    W : vector, length n_rules
        The subsystem's adaptive fuzzy weights :math:`W_i` [rad/s^2].
    basis
        ``y -> xi``: :func:`fuzzy_basis` with the memberships bound.
    lam : scalar
        :math:`\lambda` of the robust term :math:`s/\lambda` (> 0).
    eta : scalar
        Adaptation rate :math:`\eta` (``0``: no adaptation).
    fuzzy_on, robust_on : scalar
        ``1.0`` or ``0.0``: switch the fuzzy term / the robust term on or off.

    Returns
    -------
    taubar, dW, v, s, xi
        The generalized force command :math:`\hat m v` [N m], the weight rates
        :math:`\dot W` (vector, n_rules), the acceleration command :math:`v` [rad/s^2], the
        sliding variable :math:`s = B^T P e` and the basis :math:`\xi(y)` (n_rules).
    """
    k1, k2, _p11, p12, p22, m_hat = gains
    qd, dqd, ddqd, goal = ref
    e1 = qd - q
    e2 = dqd - dq
    s = p12 * e1 + p22 * e2  # B^T P e with B = [0, 1]
    # Fuzzy inputs y = [q, dq, q_d, dq_d, ddq_d], positions relative to the goal q*.
    y = [q - goal, dq, qd - goal, dqd, ddqd]
    xi = basis(y)
    u_f = ops.dot(W, xi)
    v = ddqd + k1 * e1 + k2 * e2 + fuzzy_on * u_f + robust_on * s / lam
    dW = (fuzzy_on * eta * s) * xi
    return m_hat * v, dW, v, s, xi


def distribute(ops, S: Sequence[Sequence[Any]], taubar_b: Sequence[Any], Z) -> list[Any]:
    r"""Weighted minimum norm (Eq. 39): :math:`Z\Omega^T(\Omega Z\Omega^T)^{-1}\bar\tau_b`,
    :math:`\Omega = [I_3\ \ S^T]`, ``S = G_R^-1 G_L``; returns ``[tauL, tauR]`` (6).

    Parameters
    ----------
    ops
        The scalar operations backend (:class:`NumpyOps`, or the CasADi twin in
        ``derive/``).
    S : sequence of sequences of scalar, shape (3, 3)
        ``G_R^-1 G_L``, row by row [1].
    taubar_b : sequence of scalar, length 3
        :math:`\bar\tau_b`: generalized forces of the left-arm coordinates th1, th2, th3
        [N m].
    Z : sequence of sequences of scalar, shape (6, 6)
        Symmetric positive definite weight, row by row.

    Returns
    -------
    list of scalar, length 6
        ``[tauL (3), tauR (3)]``: joint torques of the left and right arm [N m].
    """
    omega = [[1.0 if r == c else 0.0 for c in range(3)] + [S[c][r] for c in range(3)]
             for r in range(3)]  # fmt: skip
    zot = [[sum(Z[i][k] * omega[j][k] for k in range(6)) for j in range(3)] for i in range(6)]
    ozo = [[sum(omega[i][k] * zot[k][j] for k in range(6)) for j in range(3)] for i in range(3)]
    lam = ops.solve(ozo, list(taubar_b))
    return [sum(zot[i][j] * lam[j] for j in range(3)) for i in range(6)]


def saturate(ops, tau: Sequence[Any], limit: Sequence[Any]) -> list[Any]:
    """``clip(tau, -limit, limit)`` elementwise.

    Parameters
    ----------
    ops
        The scalar operations backend (:class:`NumpyOps`, or the CasADi twin in
        ``derive/``).
    tau : sequence of scalar, length 7
        Torques ``[tau0, tau1..tau6]`` [N m].
    limit : sequence of scalar, length 7
        Symmetric limits (> 0) [N m].

    Returns
    -------
    list of scalar, length 7
        The saturated torques [N m].
    """
    return [ops.fmin(ops.fmax(t, -lim), lim) for t, lim in zip(tau, limit, strict=True)]


def unpack(c: Sequence[Any]) -> dict[str, Any]:
    """Split the constants vector ``c`` into its named fields (:data:`CONSTANTS`).

    Parameters
    ----------
    c : sequence of scalar, length :data:`N_CONSTANTS`
        Controller constants, as written by :func:`pack` (floats, or CasADi scalars
        when ``derive/`` traces the law).

    Returns
    -------
    dict
        One entry per field of :data:`CONSTANTS`, in its order: ``gains`` (4 x 6),
        ``goal``, ``q0``, ``dq0`` (4 each), ``lam``, ``eta``, ``fuzzy_on``,
        ``robust_on``, ``t0``, ``T``, ``centres`` and ``inv_widths`` (3 x 5), ``Z``
        (6 x 6) and ``limit`` (7), as entries, lists and lists of rows of entries of ``c``.

    Raises
    ------
    ValueError
        When ``c`` has another length than :data:`N_CONSTANTS`.
    """
    return CONSTANTS.split(list(c))


def _subsystems(ops, t: Any, qf: Sequence[Any], dqf: Sequence[Any], z: Sequence[Any], k):
    """The four subsystems' :func:`subsystem` outputs and references at time ``t``."""

    def basis(y):
        return fuzzy_basis(ops, y, k["centres"], k["inv_widths"])

    n_rules = len(k["centres"])
    rows, refs = [], []
    for i in range(4):
        ref = reference(ops, t, k["q0"][i], k["dq0"][i], k["goal"][i], k["t0"], k["T"])
        W = z[n_rules * i : n_rules * (i + 1)]
        rows.append(
            subsystem(
                ops, qf[2 + i], dqf[2 + i], (*ref, k["goal"][i]), k["gains"][i], W, basis,
                k["lam"], k["eta"], k["fuzzy_on"], k["robust_on"],
            )
        )  # fmt: skip
        refs.append(ref)
    return rows, refs


def control_terms(ops, t: Any, qf: Sequence[Any], dqf: Sequence[Any], z: Sequence[Any], S, k):
    r"""The whole law at time ``t``, with every signal behind the torques.

    Per subsystem (th0, th1, th2, th3) :func:`subsystem`; the arm torques from the
    left-arm generalized forces by :func:`distribute`; ``tau0 = taubar_0``; then
    :func:`saturate`.

    Parameters
    ----------
    ops
        The operations backend (:class:`NumpyOps`, or the CasADi twin in ``derive/``).
    t : scalar
        Time since the impact [s].
    qf : sequence of scalar, length 6
        Closed-chain coordinates ``[x0, y0, th0, th1, th2, th3]`` [m, rad].
    dqf : sequence of scalar, length 6
        Closed-chain rates [m/s, rad/s].
    z : sequence of scalar, length 4 n_rules
        Adaptive weights ``W`` of the subsystems th0, th1, th2, th3 [rad/s^2].
    S : sequence of sequences of scalar, shape (3, 3)
        ``G_R^-1 G_L`` of the controller's nominal model at ``qf``, row by row [1].
    k : dict
        The constants, as :func:`unpack` returns them (any number of rules).

    Returns
    -------
    dict
        ``tau`` (7, saturated) [N m], ``dz`` (4 n_rules) [rad/s^3], ``taubar`` (4) [N m],
        ``v`` (4) [rad/s^2], ``s`` (4), ``xi`` (4 vectors of n_rules) and ``ref`` (4
        triples ``(q_d, dq_d, ddq_d)``).
    """
    rows, refs = _subsystems(ops, t, qf, dqf, z, k)
    taubar = [r[0] for r in rows]
    arms = distribute(ops, S, taubar[1:4], k["Z"])
    return {
        "tau": saturate(ops, [taubar[0], *arms], k["limit"]),
        "dz": ops.concat([r[1] for r in rows]),
        "taubar": taubar,
        "v": [r[2] for r in rows],
        "s": [r[3] for r in rows],
        "xi": [r[4] for r in rows],
        "ref": refs,
    }


def control(ops, t: Any, qf: Sequence[Any], dqf: Sequence[Any], z: Sequence[Any], S, c):
    """The whole law as the compiled kernel sees it (paper's three rules, constants
    packed in ``c``): torques ``tau`` (7) and weight rates ``dz`` (12) at time ``t``.

    Parameters
    ----------
    ops
        The operations backend (:class:`NumpyOps`, or the CasADi twin in ``derive/``).
    t : scalar
        Time since the impact [s].
    qf : sequence of scalar, length 6
        Closed-chain coordinates ``[x0, y0, th0, th1, th2, th3]`` [m, rad].
    dqf : sequence of scalar, length 6
        Closed-chain rates [m/s, rad/s].
    z : sequence of scalar, length 12
        Adaptive weights ``W`` of the subsystems th0, th1, th2, th3, three each [rad/s^2].
    S : sequence of sequences of scalar, shape (3, 3)
        ``G_R^-1 G_L`` of the controller's nominal model at ``qf``, row by row [1].
    c : sequence of scalar, length :data:`N_CONSTANTS`
        Controller constants, as written by :func:`pack`.

    Returns
    -------
    tau : list of scalar, length 7
        Torques ``[tau0, tau1..tau6]``, saturated [N m].
    dz : list of scalar, length 12
        Rates of ``z`` [rad/s^3].
    """
    terms = control_terms(ops, t, qf, dqf, z, S, unpack(c))
    return terms["tau"], terms["dz"]


def weight_rates(ops, t: Any, qf: Sequence[Any], dqf: Sequence[Any], z: Sequence[Any], k):
    """Adaptive-law rates ``dz`` alone (what the RK4 stages need between torque
    updates).

    Parameters
    ----------
    ops
        The operations backend (:class:`NumpyOps`, or the CasADi twin in ``derive/``).
    t : scalar
        Time since the impact [s].
    qf : sequence of scalar, length 6
        Closed-chain coordinates ``[x0, y0, th0, th1, th2, th3]`` [m, rad].
    dqf : sequence of scalar, length 6
        Closed-chain rates [m/s, rad/s].
    z : sequence of scalar, length 4 n_rules
        Adaptive weights ``W`` of the subsystems th0, th1, th2, th3 [rad/s^2].
    k : dict or sequence of scalar
        The constants as :func:`unpack` returns them, or packed (length
        :data:`N_CONSTANTS`, as written by :func:`pack`).

    Returns
    -------
    list of scalar, length 4 n_rules
        Rates of ``z`` [rad/s^3].
    """
    rows, _ = _subsystems(ops, t, qf, dqf, z, k if isinstance(k, dict) else unpack(k))
    return ops.concat([r[1] for r in rows])


def pack(
    config, input_scale: np.ndarray, P: np.ndarray, goal: np.ndarray,
    q0: np.ndarray, dq0: np.ndarray, t0: float,
) -> np.ndarray:  # fmt: skip
    """The constants vector ``c`` for a :class:`~dualarm.control.ControllerConfig`
    (paper's three rules); no torque limit is encoded as 1e300. ``q0``, ``dq0``, ``t0``:
    the state at the controller start, where a blended reference begins.

    Parameters
    ----------
    config : ControllerConfig
        The controller settings (``rules = "paper"``).
    input_scale : ndarray, shape (4,)
        Input scales ``m_i = Mbar_ii`` of the nominal model at the goal [kg m^2].
    P : ndarray, shape (4, 2, 2)
        Riccati solutions :math:`P_i` of Eq. (31), one per subsystem.
    goal : ndarray, shape (4,)
        Desired th0, th1, th2, th3 [rad].
    q0, dq0 : ndarray, shape (4,)
        th0..th3 and their rates at the controller start [rad, rad/s].
    t0 : float
        Controller start time [s].

    Returns
    -------
    ndarray, shape (N_CONSTANTS,)
        ``c``, in the layout :data:`CONSTANTS` that :func:`unpack` reads.

    Raises
    ------
    ValueError
        When ``config.rules`` is not ``"paper"``.
    """
    if config.rules != "paper":
        raise ValueError("rules: the compiled path has the paper's three rules only")
    K = np.asarray(config.K, float)
    P = np.asarray(P, float)
    gains = np.column_stack([K[:, 0], K[:, 1], P[:, 0, 0], P[:, 0, 1], P[:, 1, 1],
                             np.asarray(input_scale, float)])  # fmt: skip
    limit = config.torque_limit if config.torque_limit is not None else np.full(7, 1e300)
    return CONSTANTS.pack(
        gains=gains, goal=goal, q0=q0, dq0=dq0, lam=config.lam, eta=config.eta,
        fuzzy_on=float(config.use_fuzzy), robust_on=float(config.use_robust), t0=t0,
        T=config.blend_time, centres=np.asarray(config.centres, float),
        inv_widths=1.0 / np.asarray(config.widths, float), Z=np.asarray(config.Z, float),
        limit=limit,
    )  # fmt: skip
