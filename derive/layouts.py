"""The flat vectors of the kernels, each declared once, by field name and size.

``make derive`` writes every layout into ``manifest.json["layouts"]`` and names the
layout of each kernel port that has one (``"layout"`` of the port); the C banners print
them (:func:`derive.codegen._banner`); the runtime builds them back from the manifest
(:class:`dualarm.model.layout.Layout`) and reads the state and the record of the
compiled closed-loop step by name.

The controller constants are the law's own: :data:`dualarm.sim.law.CONSTANTS`, which the
runtime's :func:`dualarm.sim.law.pack` / :func:`~dualarm.sim.law.unpack` and the traced
kernel both use; it is re-exported here, not declared again.
"""

from __future__ import annotations

import casadi as ca

from dualarm.model.layout import Field, Layout
from dualarm.sim import law

from . import symbolic as s

#: Sizes of the coordinate vectors: q (robot), qf (closed chain), qm (target), tau.
NQ, NQF, NQM, NTAU = 9, 6, 3, 7
#: Length of the physical parameter vector p (order :data:`derive.symbolic.PARAM_NAMES`).
NP = len(s.PARAM_NAMES)

PARAMETERS = Layout(
    "parameters",
    tuple(Field(name, (), "") for name in s.PARAM_NAMES),
    doc="Physical parameters p of robot and target, the last input of every kernel "
    "(SI units: m, kg, kg m^2; order manifest['parameters'])",
)

CLOSED_LOOP_STATE = Layout(
    "closed_loop_state",
    (
        Field("qf", (NQF,), "closed-chain coordinates [x0, y0, th0, th1, th2, th3] [m, rad]"),
        Field("dqf", (NQF,), "their rates [m/s, rad/s]"),
        Field("weights", (law.N_SUBSYSTEMS * law.N_RULES_COMPILED,),
              "adaptive fuzzy weights W of th0, th1, th2, th3, one per rule each [rad/s^2]"),
        Field("t", (), "time since the impact (the reference may depend on it) [s]"),
        Field("tau", (NTAU,), "torques [tau0, tau1..tau6] held since the last sample of the "
              "law [N m]"),
    ),
    doc="State x of the closed-loop RK4 step",
)  # fmt: skip

STEP_INPUT = Layout(
    "step_input",
    (
        Field("active", (), "controller switch: 1 on, 0 off (zero torques, frozen weights)"),
        Field("dt", (), "step [s]"),
        Field("sample", (), "1: the law runs at the start of this step, from the measured "
              "state; 0: the torques and weights are held"),
        Field("noise", (law.N_MEASURED,),
              "sensor noise of this sample, added to the measured th0..th3 [rad] and their "
              "rates [rad/s]"),
    ),
    doc="Input u of the closed-loop RK4 step: held over a rollout, or one row per step",
)  # fmt: skip

DISTURBANCE = Layout(
    "disturbance_parameters",
    (
        Field("viscous", (6,), "viscous friction of th1..th6 [N m s/rad]"),
        Field("coulomb", (6,), "Coulomb friction of th1..th6 [N m]"),
        Field("coulomb_velocity", (), "velocity scale of the smoothed Coulomb friction, "
              "coulomb tanh(dq / coulomb_velocity) [rad/s]"),
        Field("base_torque", (), "constant external torque on the base [N m]"),
    ),
    doc="What acts on the plant besides the motors (never seen by the controller)",
)  # fmt: skip

STEP_RECORD = Layout(
    "step_record",
    (
        Field("tau", (NTAU,), "torques [tau0, tau1..tau6] held over the step [N m]"),
        Field("q", (NQ,), "robot configuration [x0, y0, th0, th1..th6] [m, rad]"),
        Field("qm", (NQM,), "target pose [xm, ym, thm] [m, m, rad]"),
        Field("momentum", (3,), "[px, py, Lz about O] of robot + target [N s, N m s]"),
        Field("energy", (), "kinetic energy of robot + target [J]"),
        Field("closure", (), "largest closure residual |c_R - c_L| [m or rad]"),
        Field("mass_centre", (2,), "mass centre of robot + target [m]"),
    ),
    doc="Record of the closed-loop RK4 step, at the state the step starts from",
)

CONTROLLER_CONSTANTS = law.CONSTANTS

CLOSED_LOOP_PARAMETERS = Layout(
    "closed_loop_parameters",
    (
        Field("plant", (NP,), "the plant's physical parameters (what the dynamics see)",
              layout=PARAMETERS.name),
        Field("nominal", (NP,), "the controller's nominal parameters (its own model)",
              layout=PARAMETERS.name),
        Field("controller", (CONTROLLER_CONSTANTS.size,),
              "controller constants (dualarm.sim.law.pack)", layout=CONTROLLER_CONSTANTS.name),
        Field("disturbance", (DISTURBANCE.size,),
              "friction and external base torque of the plant", layout=DISTURBANCE.name),
    ),
    doc="Parameter vector p of the closed-loop RK4 step",
)  # fmt: skip

#: Every layout, by name: what ``manifest.json["layouts"]`` holds.
LAYOUTS: dict[str, Layout] = {
    lay.name: lay
    for lay in (
        PARAMETERS, CLOSED_LOOP_STATE, STEP_INPUT, STEP_RECORD, CLOSED_LOOP_PARAMETERS,
        CONTROLLER_CONSTANTS, DISTURBANCE,
    )
}  # fmt: skip


def vertcat(layout: Layout, **parts: ca.SX | ca.MX | float) -> ca.SX | ca.MX:
    """The CasADi column of ``layout`` made of its fields' parts, by name.

    Parameters
    ----------
    layout : Layout
        The layout of the result.
    **parts : casadi.SX, casadi.MX or float
        One part per field, with as many entries as the field.

    Returns
    -------
    casadi.SX or casadi.MX, shape (layout.size, 1)

    Raises
    ------
    ValueError
        When a field is missing or unknown, or a part has another number of entries.
    """
    if set(parts) != set(layout.names):
        raise ValueError(f"{layout.name}: parts {sorted(parts)}, fields {list(layout.names)}")
    for f in layout.fields:
        part = parts[f.name]
        n = part.numel() if isinstance(part, (ca.SX, ca.MX)) else ca.SX(part).numel()
        if n != f.size:
            raise ValueError(f"{layout.name}.{f.name}: {n} entries, the field has {f.size}")
    return ca.vertcat(*(parts[name] for name in layout.names))
