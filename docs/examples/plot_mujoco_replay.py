"""
The MuJoCo replay
=================

The package integrates the closed chain in its own reduced coordinates: the right arm's
last three joints and the target's pose follow from the closure at every step, so the
chain cannot drift apart. MuJoCo integrates the same system another way: twelve planar
joints (robot base, six arm joints, target) held together by two ``weld`` equality
constraints, solved at every step. Two engines that agree on the motion, one of them
written by other people, are a strong check of both.

:func:`dualarm.io.mjcf.write_mjcf` writes a scenario's captured system as a MuJoCo model:
``qpos = [x0, y0, th0, th1..th6, xm, ym, thm]`` (the package's ``[q, qm]``), the scenario's
masses, inertias and ``dt``, motors ``tau0..tau6``, and the keyframe ``captured`` holding
the state just after :func:`dualarm.capture`'s impact map. This example writes it, steps
MuJoCo from that keyframe, and compares with :func:`dualarm.simulate`: first torque-free,
then with the controller's torques replayed on MuJoCo's motors. It needs the
``[mujoco]`` extra (``pip install 'dualarm[mujoco]'``).
"""

# %%
# Export the model
# ----------------
# The MJCF file is plain XML; writing it needs no MuJoCo.
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import mujoco
import numpy as np

import dualarm
from dualarm.io import mjcf

scenario = dualarm.Scenario.paper().replace(controller=None, t_end=2.0)  # torque-free, 2 s
tmp = tempfile.TemporaryDirectory()
path = mjcf.write_mjcf(scenario, Path(tmp.name, "paper.xml"))
model = mujoco.MjModel.from_xml_path(str(path))
print(f"{path.name}: {path.stat().st_size} bytes; MuJoCo {mujoco.__version__}")
print(
    f"nq = {model.nq}, nv = {model.nv}, {model.nu} motors, {model.neq} welds, "
    f"timestep {model.opt.timestep:g} s"
)
print("joints:", [model.joint(i).name for i in range(model.njnt)])

# %%
# The torque-free drift
# ---------------------
# Start MuJoCo from the keyframe ``captured`` and step it at the scenario's ``dt`` with
# its motors off, beside the package's run of the same scenario. The package's run holds
# the reduced rates ``dqf``; the full robot and target rates follow from them through
# the closed chain's velocity maps, ``dq = U^T dqf`` and ``dqm = T_m dqf``
# (:meth:`dualarm.Model.velocity_maps`).
run = dualarm.simulate(scenario)
plant = scenario.robot.model(scenario.params)
data = mujoco.MjData(model)
mujoco.mj_resetDataKeyframe(model, data, model.key(mjcf.KEYFRAME).id)
qpos_error, qvel_error = np.zeros(run.t.size), np.zeros(run.t.size)
for k in range(run.t.size):
    if k:
        mujoco.mj_step(model, data)
    Ut, Tm = plant.velocity_maps(run.qf[k])
    qpos_error[k] = np.abs(data.qpos - np.r_[run.q[k], run.qm[k]]).max()
    qvel_error[k] = np.abs(data.qvel - np.r_[Ut @ run.dqf[k], Tm @ run.dqf[k]]).max()
print(
    f"over {run.t[-1]:g} s: max |qpos difference| = {qpos_error.max():.1e} (m, rad), "
    f"max |qvel difference| = {qvel_error.max():.1e} (m/s, rad/s)"
)

# %%
# The controlled run, replayed
# ----------------------------
# MuJoCo has no copy of the controller, but its motors can apply the torques the
# package's controller applied: ``tau[k]`` held from ``t[k]`` to ``t[k + 1]``, one
# ``mj_step`` each. The controller starts at 2 s; four seconds cover its switch-on,
# where the torques jump to their peak.
controlled = dualarm.simulate(dualarm.Scenario.paper().replace(t_end=4.0))
model_c = mujoco.MjModel.from_xml_string(mjcf.mjcf_text(controlled.scenario))
data_c = mujoco.MjData(model_c)
mujoco.mj_resetDataKeyframe(model_c, data_c, model_c.key(mjcf.KEYFRAME).id)
replay_error = np.zeros(controlled.t.size)
for k in range(controlled.t.size - 1):
    data_c.ctrl[:] = controlled.tau[k]  # tau0..tau6 [N m]
    mujoco.mj_step(model_c, data_c)
    reference = np.r_[controlled.q[k + 1], controlled.qm[k + 1]]
    replay_error[k + 1] = np.abs(data_c.qpos - reference).max()
print(
    f"replayed over {controlled.t[-1]:g} s (peak torque "
    f"{np.abs(controlled.tau).max():.1f} N m): max |qpos difference| = "
    f"{replay_error.max():.1e} (m, rad)"
)

# %%
# The difference over time
# ------------------------
# The difference appears in MuJoCo's first step, where its constraint solver settles the
# welds (stiff, not rigid: impedance 0.9999), and then stays flat: both engines
# integrate the same motion. Until 2 s the replayed run is the torque-free one (its
# curve lies on it); at the controller's switch-on the soft welds lag the torque step
# for a moment, and the difference jumps, then decays.
fig, ax = plt.subplots(figsize=(8, 4.5), layout="constrained")
floor = 1e-17
ax.semilogy(controlled.t, np.maximum(replay_error, floor), color="C2", lw=3, alpha=0.5,
            label="torques replayed: |qpos|")  # fmt: skip
ax.semilogy(run.t, np.maximum(qpos_error, floor), color="C0", label="torque-free: |qpos|")
ax.semilogy(run.t, np.maximum(qvel_error, floor), color="C1", label="torque-free: |qvel|")
ax.axvline(controlled.scenario.t_control, color="0.5", ls="--", lw=0.8, label="controller on")
ax.set_xlabel("t [s]")
ax.set_ylabel("max |MuJoCo - dualarm| [m, rad; m/s, rad/s]")
ax.set_title("MuJoCo against dualarm.simulate, from the keyframe 'captured'")
ax.grid(True, which="both", alpha=0.3)
ax.legend()
tmp.cleanup()
plt.show()
