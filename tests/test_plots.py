"""The post-run figures: which files, that they are real PNGs, atomic writes, lazy import."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import dualarm
from dualarm.viz import plots

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ALWAYS = {
    "base_attitude.png",
    "joint_angles.png",
    "target_attitude.png",
    "checks.png",
    "capture_geometry.png",
}
WITH_CONTROLLER = {
    "torques.png",
    "figure3_attitude_errors.png",
    "figure4_left_arm_errors.png",
    "figure5_right_arm_errors.png",
}


def _check_pngs(paths: list[Path], out: Path, expected: set[str]) -> None:
    assert {p.name for p in paths} == expected
    assert {p.name for p in out.iterdir()} == expected  # nothing else, no .tmp left over
    assert not list(out.glob(".*"))
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == PNG_SIGNATURE, p.name
        assert len(data) > 10_000, f"{p.name}: only {len(data)} bytes"


@pytest.mark.parametrize(
    ("changes", "expected"),
    [
        ({"controller": None, "t_end": 0.5}, ALWAYS),
        ({"t_control": 0.2, "t_end": 0.5}, ALWAYS | WITH_CONTROLLER),
    ],
    ids=["no-controller", "controller"],
)
def test_write_figures(tmp_path: Path, changes: dict, expected: set[str]) -> None:
    scenario = dualarm.Scenario.paper().replace(**changes)
    result = dualarm.simulate(scenario)
    model = dualarm.load_model(result.scenario.params)
    out = tmp_path / "figs"
    paths = plots.write_figures(result, model, out)
    _check_pngs(paths, out, expected)
    assert set(plots.figure_names(scenario.controller is not None)) == expected
    assert all(p.parent == out for p in paths)


def test_import_dualarm_does_not_import_matplotlib() -> None:
    code = "import sys, dualarm; print('matplotlib' in sys.modules)"
    root = Path(__file__).resolve().parents[1]
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=root, check=True
    )
    assert run.stdout.strip() == "False"
