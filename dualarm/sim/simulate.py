r"""The capture scenario in time: impact at ``t = 0``, then the closed chain.

After the impact the state is ``(qf, dqf)`` (6 + 6) plus the controller's adaptive
weights. Every evaluation closes the chain exactly: ``thR`` from the angle solver and the
target pose from the left hand, so there is no constraint drift to stabilize. The
integrator is fixed-step RK4 at ``dt`` with the torques held over each step (zero-order
hold, as a digital controller applies them):

.. math:: \bar M(q_f)\ddot q_f + \bar h(q_f, \dot q_f) = \bar\tau(q_f, \tau_n),
          \qquad t \in [t_n, t_n + dt)
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model.kernels import KernelError
from ..model.layout import Layout
from ..model.model import ClosureError, Model, load_model
from . import law
from .control import ControllerConfig, FuzzyHinfController
from .impact import CaptureResult, capture
from .scenario import Scenario


@dataclass(frozen=True, eq=False)
class Result:
    """A simulated run, sampled every ``dt`` from ``t = 0`` (just after the impact).

    Attributes
    ----------
    t : (n,) [s]
    qf, dqf : (n, 6) closed-chain coordinates and rates [m, rad, m/s, rad/s]
    q : (n, 9) robot configuration [m, rad]
    qm : (n, 3) target pose [m, m, rad]
    tau : (n, 7) applied torques ``[tau0, tau1..tau6]`` held from ``t[k]`` to ``t[k+1]`` [N m]
    qf_desired : (n, 6) desired configuration [m, rad]
    momentum : (n, 3) ``[px, py, Lz about O]`` of robot + target [N s, N m s]
    energy : (n,) kinetic energy of robot + target [J]
    closure : (n,) largest closure residual |c_R - c_L| [m or rad]
    mass_centre : (n, 2) mass centre of robot + target [m]
    weights : (n, 4 N) adaptive weights ``W_i`` (empty without controller)
    capture : CaptureResult
    scenario : Scenario
    """

    t: np.ndarray
    qf: np.ndarray
    dqf: np.ndarray
    q: np.ndarray
    qm: np.ndarray
    tau: np.ndarray
    qf_desired: np.ndarray
    momentum: np.ndarray
    energy: np.ndarray
    closure: np.ndarray
    mass_centre: np.ndarray
    weights: np.ndarray
    capture: CaptureResult
    scenario: Scenario

    ARRAYS = (
        "t", "qf", "dqf", "q", "qm", "tau", "qf_desired", "momentum", "energy", "closure",
        "mass_centre", "weights",
    )  # fmt: skip

    def momentum_balance(self) -> np.ndarray:
        r"""How well the run keeps the momentum balance of robot + target (3,).

        The base torque ``tau0`` is the only external torque (held over each step), so

        .. math:: [\max|p_x - p_{x0}|,\ \max|p_y - p_{y0}|,\
                  \max|L_z - L_{z0} - \textstyle\int_0^t \tau_0\,dt|]

        is round-off for a correct run [N s, N s, N m s].

        Returns
        -------
        ndarray, shape (3,)
        """
        p = self.momentum
        dt = np.diff(self.t)
        impulse = np.concatenate([[0.0], np.cumsum(self.tau[:-1, 0] * dt)])
        return np.array([
            np.abs(p[:, 0] - p[0, 0]).max(),
            np.abs(p[:, 1] - p[0, 1]).max(),
            np.abs(p[:, 2] - p[0, 2] - impulse).max(),
        ])  # fmt: skip

    def __repr__(self) -> str:
        s = self.scenario
        cap = self.capture
        control = f"on from {s.t_control:g} s" if s.controller else "none"
        return (
            f"Result(scenario={s.name!r}, samples={self.t.size}, "
            f"t=[{self.t[0]:g}, {self.t[-1]:g}] s, dt={s.dt:g} s, "
            f"controller={control}, "
            f"energy_lost={cap.energy_loss:.4g} J, base_rate_jump={cap.base_rate_jump:+.4g} "
            f"rad/s, final |qf error|={np.abs(self.qf_desired[-1] - self.qf[-1]).max():.3g}, "
            f"arrays: qf/dqf {self.qf.shape}, q {self.q.shape}, tau {self.tau.shape}, "
            f"weights {self.weights.shape})"
        )

    def to_xarray(self, attrs: dict[str, Any] | None = None):
        """The run as a CF-1.10 :class:`xarray.Dataset` (what ``result.nc`` holds).

        Parameters
        ----------
        attrs : dict, optional
            More global attributes.

        Returns
        -------
        xarray.Dataset
            See :func:`dualarm.io.dataset.to_dataset`.
        """
        from ..io.dataset import to_dataset

        return to_dataset(self, attrs)

    def sample(self, time: float) -> int:
        """Index of the sample nearest to ``time`` [s].

        Parameters
        ----------
        time : float
            Time since the impact [s].

        Returns
        -------
        int
            Index into :attr:`t` and the other arrays.
        """
        return int(np.argmin(np.abs(self.t - time)))

    def summary(self) -> dict[str, object]:
        """The numbers an engineer asks for first (JSON-ready, SI units)."""
        cap = self.capture
        k = self.sample(self.scenario.t_control)
        pl, pr = cap.hand_impulse_norms()
        out: dict[str, object] = {
            "scenario": self.scenario.name,
            "impulse_left_hand": {"Px_Ns": cap.impulse[0], "Py_Ns": cap.impulse[1],
                                  "Mz_Nms": cap.impulse[2], "norm_Ns": pl},
            "impulse_right_hand": {"Px_Ns": cap.impulse[3], "Py_Ns": cap.impulse[4],
                                   "Mz_Nms": cap.impulse[5], "norm_Ns": pr},
            "energy_before_J": cap.energy_before,
            "energy_lost_J": cap.energy_loss,
            "energy_lost_fraction": cap.energy_loss / cap.energy_before
            if cap.energy_before > 0 else 0.0,
            "base_rate_jump_rad_s": cap.base_rate_jump,
            "post_impact_dqf": cap.dqf.tolist(),
            "mean_impact_force_10ms_N": cap.mean_impact_force(0.01).tolist(),
            "state_at_t_control": {
                "t_s": float(self.t[k]),
                "qf": self.qf[k].tolist(),
                "dqf": self.dqf[k].tolist(),
                "th0_deg": float(np.degrees(self.qf[k, 2])),
                "thm_deg": float(np.degrees(self.qm[k, 2])),
            },
            "final_state": {
                "t_s": float(self.t[-1]),
                "qf_error": (self.qf_desired[-1] - self.qf[-1]).tolist(),
                "dqf": self.dqf[-1].tolist(),
            },
            "max_closure_residual": float(self.closure.max()),
            "momentum_balance": self.momentum_balance().tolist(),
            "peak_torque_Nm": np.abs(self.tau).max(axis=0).tolist(),
        }
        return out


def make_controller(scenario: Scenario) -> FuzzyHinfController | None:
    """The controller the scenario asks for (never given the plant's parameters).

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    FuzzyHinfController or None
        ``None`` when ``scenario.controller`` is ``None`` (zero torques).
    """
    if scenario.controller is None:
        return None
    return FuzzyHinfController(scenario.controller, scenario.desired)


ENGINES = ("auto", "compiled", "numpy")
#: Largest closure residual of a good sample of the compiled engine [m or rad] (a larger
#: one is a clamped, unclosed state).
CLOSURE_TOL = 1e-8


def simulate(scenario: Scenario, model: Model | None = None, engine: str = "auto") -> Result:
    """Run a scenario: the impact map at ``t = 0``, then RK4 on the closed chain.

    Parameters
    ----------
    scenario : Scenario
    model : Model, optional
        The plant; default ``load_model(scenario.params)``.
    engine : {"auto", "compiled", "numpy"}
        ``"compiled"``: each phase (free motion, control) is one C loop over the
        closed-loop RK4 kernel traced from :mod:`dualarm.law`; ``"numpy"``: the readable
        reference loop in Python; ``"auto"``: compiled unless the scenario asks for the
        full fuzzy grid (the compiled kernel has the paper's three rules).

    Returns
    -------
    Result
    """
    compilable = _compilable(scenario, engine)
    plant = load_model(scenario.params) if model is None else model
    cap = _capture_state(scenario, plant)
    controller = make_controller(scenario)
    if engine != "numpy" and compilable:
        return _simulate_compiled(scenario, plant, cap, controller)
    return _simulate_numpy(scenario, plant, cap, controller)


def _compilable(scenario: Scenario, engine: str) -> bool:
    """Check the request; whether the compiled engine can run the scenario's controller."""
    if not isinstance(scenario, Scenario):
        raise ValueError(f"scenario: expected dualarm.Scenario, got {type(scenario).__name__}")
    if engine not in ENGINES:
        raise ValueError(f"engine: expected one of {ENGINES}, got {engine!r}")
    compilable = scenario.controller is None or scenario.controller.rules == "paper"
    if engine == "compiled" and not compilable:
        raise ValueError("engine: 'compiled' has the paper's three fuzzy rules; "
                         "controller.rules = 'grid' needs engine = 'numpy'")
    return compilable


def _capture_state(scenario: Scenario, plant: Model) -> CaptureResult:
    """The impact at ``t = 0``: the target, spinning, grasped at the capture pose."""
    q0 = np.array(scenario.q_capture)
    qm0 = plant.target_pose(q0[:6])
    return capture(plant, q0, scenario.dq_robot, qm0, scenario.dq_target)


@dataclass(frozen=True)
class _StepLayouts:
    """The vectors of the compiled closed-loop step, by name (``manifest["layouts"]``)."""

    state: Layout  # x and x_next: qf, dqf, weights, t
    input: Layout  # u: active, dt
    params: Layout  # p: plant, nominal, controller
    record: Layout  # record: tau, q, qm, momentum, energy, closure, mass_centre


def _step_layouts(plant: Model) -> _StepLayouts:
    """The layouts of ``closed_loop_step``'s ports, from the manifest; the controller
    constants it reads must be the law's own (:data:`dualarm.sim.law.CONSTANTS`).

    Raises
    ------
    KernelError
        When the compiled step reads the controller constants in another layout.
    """
    ports = plant.kernels.port_layouts("closed_loop_step")
    lay = _StepLayouts(ports["x"], ports["u"], ports["p"], ports["record"])
    compiled = plant.kernels.layout(lay.params.field("controller").layout or "")
    if not compiled.matches(law.CONSTANTS):
        raise KernelError(
            "the compiled closed-loop step reads the controller constants as "
            f"{compiled.describe('c')}, dualarm.sim.law packs them as "
            f"{law.CONSTANTS.describe('c')}: generated/ is stale"
        )
    return lay


def _desired(
    scenario: Scenario, controller: FuzzyHinfController | None, t: np.ndarray, n_free: int
) -> np.ndarray:
    """``qf_desired`` on the time grid ``t`` (the constant goal without a controller)."""
    if controller is None:
        return np.broadcast_to(scenario.desired, (len(t), 6)).copy()
    return controller.desired_history(t, n_free)


def _diverged(exc: Exception, partial: Result | None) -> Exception:
    """``exc`` with the run up to its last good sample attached as ``exc.partial``
    (``None`` when not even the first sample was recorded)."""
    exc.partial = partial  # type: ignore[attr-defined]
    return exc


# --------------------------------------------------------------------------- NumPy engine


def _simulate_numpy(
    scenario: Scenario, plant: Model, cap: CaptureResult, controller: FuzzyHinfController | None
) -> Result:
    """The readable reference loop: RK4 in Python, one sample recorded per step."""
    n_w = controller.n_states if controller is not None else 0
    n = scenario.n_steps
    n_free = _free_steps(scenario)
    t = np.arange(n + 1) * scenario.dt
    out = _allocate(_step_layouts(plant), n + 1, n_w)
    done = [0]  # samples fully recorded
    try:
        _numpy_loop(scenario, plant, cap, controller, t, out, done)
    except (ClosureError, FloatingPointError) as exc:
        m = done[0]
        partial = None if m == 0 else Result(
            t=t[:m].copy(), qf_desired=_desired(scenario, controller, t[:m], n_free),
            capture=cap, scenario=scenario, **{k: v[:m].copy() for k, v in out.items()},
        )  # fmt: skip
        raise _diverged(exc, partial) from None
    return Result(t=t, qf_desired=_desired(scenario, controller, t, n_free), capture=cap,
                  scenario=scenario, **out)  # fmt: skip


def _allocate(lay: _StepLayouts, m: int, n_w: int) -> dict[str, np.ndarray]:
    """Zeroed arrays for ``m`` samples, the same quantities as the compiled engine's:
    ``qf``, ``dqf`` of the state, every record field, and ``n_w`` adaptive weights."""
    out = {name: np.zeros((m, *lay.state.field(name).shape)) for name in ("qf", "dqf")}
    out.update({f.name: np.zeros((m, *f.shape)) for f in lay.record.fields})
    out["weights"] = np.zeros((m, n_w))
    return out


def _numpy_loop(
    scenario: Scenario,
    plant: Model,
    cap: CaptureResult,
    controller: FuzzyHinfController | None,
    t: np.ndarray,
    out: dict[str, np.ndarray],
    done: list[int],
) -> None:
    """Fill ``out`` sample by sample; ``done[0]``: how many samples are complete."""
    dt, n = scenario.dt, scenario.n_steps
    n_free = _free_steps(scenario)
    qf = np.array(scenario.q_capture[:6])
    dqf = cap.dqf.copy()
    z = controller.initial_state() if controller is not None else np.zeros(0)
    for k in range(n + 1):
        _record_sample(plant, out, k, t[k], qf, dqf, z)
        active = controller is not None and k >= n_free
        if active and k == n_free:
            controller.start(t[k], qf, dqf)
        tau = controller.evaluate(qf, dqf, z, t[k]).tau if active else np.zeros(7)
        out["tau"][k] = tau
        done[0] = k + 1
        if k == n:
            break
        qf, dqf, z = _rk4_step(plant, controller, (qf, dqf, z), tau, active, k * dt, dt)
        if not (np.all(np.isfinite(qf)) and np.all(np.isfinite(dqf))):
            raise FloatingPointError(
                f"state: not finite at t = {t[k + 1]:.6g} s, in the step from t = {k * dt:.6g} "
                f"s (the run diverged; dt = {dt:g} s)"
            )


def _record_sample(
    plant: Model, out: dict[str, np.ndarray], k: int, t_k: float,
    qf: np.ndarray, dqf: np.ndarray, z: np.ndarray,
) -> None:
    """Sample ``k`` of ``out`` (all but the torques) at the state ``(qf, dqf, z)``."""
    try:
        q, dq, qm, dqm = plant.closed_state(qf, dqf)
    except ClosureError as exc:
        raise _left_reach(exc, t_k) from None
    out["qf"][k], out["dqf"][k], out["q"][k], out["qm"][k] = qf, dqf, q, qm
    out["momentum"][k] = plant.momentum(q, dq, qm, dqm)
    out["energy"][k] = plant.kinetic_energy(q, dq, qm, dqm)
    out["closure"][k] = np.abs(plant.closure_residual(q)).max()
    out["mass_centre"][k] = plant.mass_centre(q, qm)
    out["weights"][k] = z


def _rk4_step(
    plant: Model, controller: FuzzyHinfController | None,
    state: tuple[np.ndarray, np.ndarray, np.ndarray], tau: np.ndarray, active: bool,
    tk: float, dt: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One RK4 step of ``(qf, dqf, z)`` from ``tk``, the torques held; time runs as a
    state, ``t_k + c_i dt``. A kernel refusing a non-finite stage is a divergence."""
    fd = plant.forward_dynamics
    qf, dqf, z = state

    def deriv(qf_, dqf_, z_, time):
        ddqf = fd(qf_, dqf_, tau)
        dz = controller.state_derivative(qf_, dqf_, z_, time) if active else np.zeros_like(z_)
        return dqf_, ddqf, dz

    try:
        a1, b1, c1 = deriv(qf, dqf, z, tk)
        a2, b2, c2 = deriv(qf + 0.5 * dt * a1, dqf + 0.5 * dt * b1, z + 0.5 * dt * c1,
                           tk + 0.5 * dt)
        a3, b3, c3 = deriv(qf + 0.5 * dt * a2, dqf + 0.5 * dt * b2, z + 0.5 * dt * c2,
                           tk + 0.5 * dt)
        a4, b4, c4 = deriv(qf + dt * a3, dqf + dt * b3, z + dt * c3, tk + dt)
    except ClosureError as exc:
        raise _left_reach(exc, tk) from None
    except ValueError as exc:  # a kernel refusing a non-finite intermediate stage
        raise FloatingPointError(
            f"state: not finite in the step from t = {tk:.6g} s (the run diverged; {exc})"
        ) from None
    return (
        qf + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4),
        dqf + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4),
        z + dt / 6 * (c1 + 2 * c2 + 2 * c3 + c4),
    )


def _free_steps(scenario: Scenario) -> int:
    """Steps before the controller starts (the step at ``t >= t_control`` is controlled)."""
    return min(scenario.n_steps, max(0, math.ceil(scenario.t_control / scenario.dt - 1e-9)))


def _left_reach(exc: ClosureError, t: float) -> ClosureError:
    """The solver's error, dated: the run left the right arm's reach at ``t``."""
    return ClosureError(
        f"state: at t = {t:.6g} s the closed chain left the right arm's reach (the run "
        f"diverged, or the motion pulls the arms apart): {exc}",
        distance=exc.distance,
        reach=exc.reach,
    )


# --------------------------------------------------------------------------- compiled engine


def _simulate_compiled(
    scenario: Scenario, plant: Model, cap: CaptureResult, controller: FuzzyHinfController | None
) -> Result:
    """The same run as the NumPy loop, each phase one call into C (``Kernel.rollout``)."""
    lay = _step_layouts(plant)
    # Without a controller the constants are still needed to keep the (switched-off)
    # law finite; the default settings serve.
    law_ctrl = controller or FuzzyHinfController(ControllerConfig(), scenario.desired)
    pc = lay.params.pack(
        plant=plant.params.as_vector(), nominal=law_ctrl.config.nominal.as_vector(),
        controller=law_ctrl.constants(),
    )  # fmt: skip
    step = plant.kernels.bind("closed_loop_step", pc)
    n, dt = scenario.n_steps, scenario.dt
    n_free = _free_steps(scenario) if controller is not None else n
    x0 = lay.state.pack(
        qf=scenario.q_capture[:6], dqf=cap.dqf,
        weights=np.zeros(lay.state.field("weights").shape), t=0.0,
    )  # fmt: skip
    t = np.arange(n + 1) * dt
    try:
        rows = _compiled_phases(step, lay, x0, law_ctrl, pc, t, n_free, dt)
        _check_reach_along(plant, lay, *rows, t)
    except (ClosureError, FloatingPointError) as exc:
        rows = _closed_rows(lay, getattr(exc, "rows", None))
        partial = None if rows is None else _compiled_result(
            scenario, lay, cap, controller, rows, t, n_free)  # fmt: skip
        raise _diverged(exc, partial) from None
    return _compiled_result(scenario, lay, cap, controller, rows, t, n_free)


def _compiled_phases(
    step, lay: _StepLayouts, x0: np.ndarray, law_ctrl: FuzzyHinfController, pc: np.ndarray,
    t: np.ndarray, n_free: int, dt: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``(X, R)`` of both phases (free motion, control) on the grid ``t``; on divergence
    the raised error carries ``rows``: both phases up to the last good state."""
    n = len(t) - 1
    X, R = _rollout(step, lay, x0, n_free, 0.0, dt, 0)
    if n_free >= n:
        return X, R
    # Switch on: the reference starts from this state; the bound constants are read by
    # the next rollout, so they are updated in place.
    now = lay.state.split(X[-1])
    law_ctrl.start(t[n_free], now["qf"], now["dqf"])
    pc[lay.params["controller"]] = law_ctrl.constants()
    try:
        X2, R2 = _rollout(step, lay, X[-1], n - n_free, 1.0, dt, n_free)
    except FloatingPointError as exc:
        if exc.rows is not None:  # type: ignore[attr-defined]
            X2, R2 = exc.rows  # type: ignore[attr-defined]
            exc.rows = (np.vstack([X[:-1], X2]), np.vstack([R[:-1], R2]))  # type: ignore
        raise
    return np.vstack([X[:-1], X2]), np.vstack([R[:-1], R2])


def _rollout(step, lay: _StepLayouts, x0: np.ndarray, n: int, active: float, dt: float,
             first: int):
    """One phase in C; a diverging state is reported with its time.

    Raises
    ------
    FloatingPointError
        With ``rows = (X, R)``: the phase up to the last good state (recomputed: the C
        loop keeps nothing of a failed rollout), or ``None`` when the step is unknown.
    """
    inputs = lay.input.pack(active=active, dt=dt)
    try:
        return step.rollout(x0, n, inputs)
    except FloatingPointError as exc:
        k = re.search(r"step (\d+)", str(exc))
        start = (first + int(k.group(1))) * dt if k else None
        when = f" in the step from t = {start:.6g} s to {start + dt:.6g} s" if k else ""
        err = FloatingPointError(
            f"state: not finite or out of the right arm's reach{when} (the run diverged; "
            f"dt = {dt:g} s; {exc})"
        )
    err.rows = step.rollout(x0, int(k.group(1)), inputs) if k else None  # type: ignore
    raise err from None


def _check_reach_along(
    plant: Model, lay: _StepLayouts, X: np.ndarray, R: np.ndarray, t: np.ndarray
) -> None:
    """The compiled kernel clamps the law-of-cosines argument instead of failing; a
    clamped (unclosed) sample shows as a closure residual, which is refused here.

    Raises
    ------
    ClosureError or FloatingPointError
        With ``rows = (X[:k], R[:k])``: the samples before the bad sample ``k``.
    """
    closure = lay.record.split(R)["closure"]
    bad = np.flatnonzero(closure > CLOSURE_TOL)
    if bad.size:
        k = int(bad[0])
        try:
            plant.solve_closure(lay.state.split(X[k])["qf"])
        except ClosureError as exc:
            err: Exception = _left_reach(exc, t[k])
        else:
            err = FloatingPointError(
                f"state: closure residual {closure[k]:.3g} at t = {t[k]:.6g} s (the run "
                "diverged)"
            )
        err.rows = (X[:k], R[:k])  # type: ignore[attr-defined]
        raise err


def _closed_rows(lay: _StepLayouts, rows: tuple[np.ndarray, np.ndarray] | None):
    """``rows`` up to the first sample that does not close the chain (the check of
    :func:`_check_reach_along`); ``None`` when no sample is left."""
    if rows is None:
        return None
    X, R = rows
    bad = np.flatnonzero(lay.record.split(R)["closure"] > CLOSURE_TOL)
    m = int(bad[0]) if bad.size else len(X)
    return (X[:m], R[:m]) if m else None


def _compiled_result(
    scenario: Scenario, lay: _StepLayouts, cap: CaptureResult,
    controller: FuzzyHinfController | None, rows: tuple[np.ndarray, np.ndarray],
    t: np.ndarray, n_free: int,
) -> Result:
    """A :class:`Result` from the rollout's states ``X`` and records ``R`` (the first
    ``len(X)`` samples of the grid ``t``), read by field name."""
    X, R = rows
    t = t[: len(X)].copy()
    x, r = lay.state.split(X), lay.record.split(R)
    weights = x["weights"] if controller is not None else np.zeros((len(X), 0))
    return Result(
        t=t, qf=x["qf"], dqf=x["dqf"], q=r["q"], qm=r["qm"], tau=r["tau"],
        qf_desired=_desired(scenario, controller, t, n_free), momentum=r["momentum"],
        energy=r["energy"], closure=r["closure"], mass_centre=r["mass_centre"],
        weights=weights, capture=cap, scenario=scenario,
    )  # fmt: skip


class _Job:
    """Picklable worker task: simulate, then reduce in the worker or hand the arrays
    over through shared memory (pickling ~7 MB per result through a pipe would cost
    more than the simulation)."""

    def __init__(self, reduce: Callable[[Result], Any] | None, shared: bool) -> None:
        self.reduce = reduce
        self.shared = shared

    def __call__(self, scenario: Scenario) -> Any:
        result = simulate(scenario)
        if self.reduce is not None:
            return self.reduce(result)
        return _to_shared(result) if self.shared else result


def _to_shared(result: Result) -> tuple:
    """Copy the arrays of ``result`` into a new shared-memory block; return its handle."""
    from multiprocessing import shared_memory

    arrays = [(name, np.ascontiguousarray(getattr(result, name))) for name in Result.ARRAYS]
    size = sum(a.nbytes for _, a in arrays)
    shm = shared_memory.SharedMemory(create=True, size=max(size, 8))
    layout, offset = [], 0
    for name, a in arrays:
        np.ndarray(a.shape, a.dtype, buffer=shm.buf, offset=offset)[...] = a
        layout.append((name, offset, a.shape))
        offset += a.nbytes
    handle = shm.name
    shm.close()
    return handle, layout, result.capture, result.scenario


def _from_shared(packed: tuple) -> Result:
    """The inverse of :func:`_to_shared`: copy out, then free the block."""
    from multiprocessing import shared_memory

    handle, layout, cap, scenario = packed
    shm = shared_memory.SharedMemory(name=handle)
    try:
        arrays = {
            name: np.ndarray(shape, float, buffer=shm.buf, offset=offset).copy()
            for name, offset, shape in layout
        }
    finally:
        shm.close()
        shm.unlink()
    return Result(capture=cap, scenario=scenario, **arrays)


def _init_worker() -> None:
    # One BLAS thread per worker: the workers already fill every core, and idle OpenBLAS
    # threads spinning beside them cost throughput.
    from multiprocessing import resource_tracker

    from threadpoolctl import threadpool_limits

    # One resource tracker for parent and workers: the blocks a worker creates are the
    # parent's to free, not the worker's tracker's when the worker exits.
    resource_tracker.ensure_running()

    threadpool_limits(1)


def simulate_many(
    scenarios: Iterable[Scenario],
    processes: int | None = None,
    reduce: Callable[[Result], Any] | None = None,
) -> list[Any]:
    """Run many scenarios in parallel, one worker process per core.

    Parameters
    ----------
    scenarios : iterable of Scenario
    processes : int, optional
        Worker processes (default ``os.cpu_count()``); ``1`` runs in this process.
    reduce : callable, optional
        Applied to each :class:`Result` in the worker, e.g. ``Result.summary`` or a
        metric: only its (small) return value travels back. A full result of the paper
        scenario is ~7 MB, so for Monte Carlo studies of thousands of runs, reduce.
        Must be picklable (a module-level function or a method of Result).

    Returns
    -------
    list
        One entry per scenario, in order: the Result, or ``reduce(result)``.
    """
    import multiprocessing as mp
    import os

    scenarios = list(scenarios)
    for k, sc in enumerate(scenarios):
        if not isinstance(sc, Scenario):
            raise ValueError(f"scenarios[{k}]: expected dualarm.Scenario, got {type(sc).__name__}")
    if reduce is not None and not callable(reduce):
        raise ValueError(f"reduce: expected a callable, got {reduce!r}")
    n = processes if processes is not None else (os.cpu_count() or 1)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"processes: expected a whole number >= 1, got {processes!r}")
    n = min(n, len(scenarios)) or 1
    if n == 1:
        return [_Job(reduce, shared=False)(sc) for sc in scenarios]
    job = _Job(reduce, shared=reduce is None)
    # fork: workers inherit the loaded kernels, nothing is recompiled or re-imported.
    method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
    from multiprocessing import resource_tracker

    from threadpoolctl import threadpool_limits

    # One resource tracker for parent and workers: the blocks a worker creates are the
    # parent's to free, not the worker's tracker's when the worker exits.
    resource_tracker.ensure_running()

    # Limit BLAS threads before the fork too, so the workers start with one.
    with threadpool_limits(1), mp.get_context(method).Pool(n, initializer=_init_worker) as pool:
        out = pool.map(job, scenarios, chunksize=1)
    return out if reduce is not None else [_from_shared(packed) for packed in out]
