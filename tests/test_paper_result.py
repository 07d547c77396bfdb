"""The paper's result, reproduced: the closed chain calmed after the capture."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import dualarm
from dualarm.sim.scenario import scenarios_equal

REPO = Path(__file__).resolve().parents[1]
BOUND = 1e-3  # rad, rad/s and m over the last second


def test_shipped_scenario_file_is_scenario_paper():
    assert scenarios_equal(
        dualarm.Scenario.from_toml(REPO / "scenarios" / "paper.toml"), dualarm.Scenario.paper()
    )


def _last_second(r: dualarm.Result) -> dict[str, float]:
    last = r.t >= r.t[-1] - 1.0
    e = r.qf_desired - r.qf
    return {
        "attitude and joints": np.abs(e[last][:, 2:6]).max(),
        "target attitude": np.abs(r.qm[last, 2] - r.qm[0, 2]).max(),
        "rates": np.abs(r.dqf[last][:, 2:6]).max(),
        "target rate": np.abs(np.gradient(r.qm[:, 2], r.t)[last]).max(),
        "base position": np.abs(e[last][:, :2]).max(),
    }


PAPER = dualarm.Scenario.paper()
CASES = {
    "nominal": PAPER,
    "target -50 %": PAPER.replace(params=PAPER.params.replace(mm=25.0, Im=5.0)),
    "target +50 %": PAPER.replace(params=PAPER.params.replace(mm=75.0, Im=15.0)),
    "spin x2": PAPER.replace(dq_target=np.array([0.0, 0.0, 0.7])),
}


@pytest.mark.parametrize("name", list(CASES))
def test_controller_calms_the_closed_chain(name):
    sc = CASES[name]
    assert sc.controller is PAPER.controller  # same controller settings for every plant
    r = dualarm.simulate(sc)
    assert r.t[-1] >= 12.0
    errors = _last_second(r)
    assert max(errors.values()) < BOUND, errors
    # Before the controller the chain drifts: the bounds are the controller's doing.
    k = r.sample(sc.t_control)
    assert np.abs(r.qf_desired[k, 2:6] - r.qf[k, 2:6]).max() > 30 * BOUND
    # Zero linear momentum throughout: the mass centre never moves (to RK4's accuracy
    # through the switch-on transient, where the accelerations are largest).
    assert np.abs(r.momentum[:, :2]).max() < 1e-8
    assert np.abs(r.mass_centre - r.mass_centre[0]).max() < 1e-8
    assert r.closure.max() < 1e-10


def test_shipped_blended_scenario():
    sc = dualarm.Scenario.from_toml(REPO / "scenarios" / "paper_blended.toml")
    assert sc.controller.blend_time == 2.0
    assert scenarios_equal(
        sc.replace(name="paper", controller=sc.controller.replace(blend_time=0.0)),
        dualarm.Scenario.paper(),
    )
    r = dualarm.simulate(sc)
    assert max(_last_second(r).values()) < BOUND
    assert np.abs(r.tau).max() < 50.0
