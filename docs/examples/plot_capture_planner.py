"""
The capture planner
===================

Which pose should the robot take when its hands close on the target? The paper fixes
one (``th1..th6 = 120, -60, -60, 60, 60, 60 deg``). :func:`dualarm.plan_capture` keeps
the target (its pose and spin) and the robot at rest, and searches the poses that put
both hands on their grasp frames for the one that minimizes

- ``"impulse"``: the linear impulse on the hands ``|P_L| + |P_R|`` [N s],
- ``"energy_loss"``: the kinetic energy the impact dissipates [J], or
- ``"base_rate"``: the base's angular rate after the impact ``|dth0+|`` [rad/s],

with both elbows away from singularity (``|sin th2|, |sin th5| >= elbow_margin``),
optionally within joint limits, and optionally with a base that does not rotate at all
after the impact (``zero_base_rotation=True``: the reaction null space).

The decision is the closed chain's independent joints (the paper's ``th1..th3``); the
base pose and the right arm follow from the closure. The planner draws a Sobol' set of
decisions, then runs SLSQP with exact gradients from the best of them. This example
draws 2048 decisions instead of the default 8192, which finds the same optimum here.
"""

# %%
# Plan the paper's capture
# ------------------------
import matplotlib.pyplot as plt
import numpy as np

import dualarm
from dualarm.viz import planplots

scenario = dualarm.Scenario.paper()
plan = dualarm.plan_capture(scenario, "impulse", samples=2048, starts=10)
print(
    f"planned in {plan.elapsed:.2f} s: {plan.searches} local searches, "
    f"{len(plan.candidates)} distinct local optima, "
    f"{plan.samples.impulse.size} of {plan.samples.drawn} sampled poses feasible"
)
print(
    f"impulse |P_L| + |P_R|: paper's pose {plan.original.impulse:.4f} N s, "
    f"plan {plan.plan.impulse:.4f} N s"
)
print(
    f"energy lost:           paper's pose {plan.original.energy_loss:.4f} J, "
    f"plan {plan.plan.energy_loss:.4f} J"
)
print(
    f"base rate dth0+:       paper's pose {plan.original.base_rate:+.2e} rad/s, "
    f"plan {plan.plan.base_rate:+.2e} rad/s"
)
print(
    f"decision {', '.join(plan.decision_joints)} [deg]:",
    np.round(np.degrees(plan.plan.decision), 2),
)

# %%
# The trade-off
# -------------
# :func:`~dualarm.viz.planplots.plot_pareto` draws every feasible sampled pose: its
# impulse against its base rate (log scale), coloured by the energy lost, with their
# non-dominated front, the paper's pose (star) and the plan (diamond).
fig, ax = plt.subplots(figsize=(8, 6), layout="constrained")
planplots.plot_pareto(plan, ax=ax)

# %%
# A base that does not turn
# -------------------------
# With ``zero_base_rotation=True`` the impact must leave the base's rate unchanged, zero
# here (to round-off): the impact then does not turn the base at all. It costs little
# impulse.
still = dualarm.plan_capture(scenario, "impulse", zero_base_rotation=True, samples=2048, starts=10)
print(
    f"impulse {still.value:.4f} N s (unconstrained plan {plan.value:.4f} N s), "
    f"base rate after the impact {still.capture.base_rate_jump:+.1e} rad/s"
)

# %%
# :func:`~dualarm.viz.planplots.plot_plan_geometry` draws the paper's pose beside the
# planned one, on the same target, with the impulse on each hand as arrows (one scale).
fig, axes = plt.subplots(1, 2, figsize=(11, 6), layout="constrained")
planplots.plot_plan_geometry(still, ax=axes)
fig.suptitle("The paper's capture pose and the plan with zero base rotation")

# %%
# The plan runs
# -------------
# :attr:`CapturePlan.scenario <dualarm.CapturePlan.scenario>` is the input scenario with
# the planned ``q_capture``: it simulates as any other (the planner already checked that
# it runs through). The impact leaves the planned robot's base at rest, but the closed
# chain's drift that follows, with the target still spinning in the hands, sets it
# turning: zero base rotation is a property of the impact map, not of the motion after
# it. The controller, from ``t = 2 s``, brings both runs back to their capture pose.
runs = {"paper's pose": dualarm.simulate(scenario), "planned": dualarm.simulate(still.scenario)}
fig, ax = plt.subplots(figsize=(8, 4), layout="constrained")
for label, run in runs.items():
    ax.plot(run.t, np.degrees(run.dqf[:, 2]), label=label)
    k = run.sample(scenario.t_control)
    print(
        f"{label:13s} dth0 at t = 0: {run.dqf[0, 2]:+.1e} rad/s, at t = 2 s: "
        f"{run.dqf[k, 2]:+.1e} rad/s; th0 turned by "
        f"{np.degrees(run.qf[k, 2] - run.qf[0, 2]):+.3f} deg by then"
    )
ax.axvline(scenario.t_control, color="0.5", ls="--", lw=0.8, label="controller on")
ax.set_xlabel("t [s]")
ax.set_ylabel(r"base rate $\dot\theta_0$ [deg/s]")
ax.grid(True, alpha=0.3)
ax.legend()
plt.show()
