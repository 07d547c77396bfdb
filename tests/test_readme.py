"""The README's example runs, and its capture numbers are today's numbers."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import dualarm

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()


def python_blocks(text: str) -> list[str]:
    """Every fenced ```python block of a Markdown text, verbatim."""
    return re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)


BLOCKS = python_blocks(README)


def test_the_readme_has_python_examples():
    assert BLOCKS, "README.md has no ```python block"


# One test per block: the examples run side by side on the suite's workers.
@pytest.mark.parametrize("i", range(len(BLOCKS)))
@pytest.mark.slow
def test_every_python_block_runs_verbatim_from_the_repo_root(tmp_path, i):
    code = BLOCKS[i]
    script = tmp_path / f"readme_block_{i}.py"
    script.write_text(code)  # exactly the block's text: nothing added or replaced
    run = subprocess.run(
        [sys.executable, str(script)], cwd=REPO, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, f"README block {i} failed:\n{code}\n{run.stderr[-3000:]}"


def test_capture_numbers_in_readme_are_current():
    model = dualarm.load_model()
    sc = dualarm.Scenario.paper()
    cap = dualarm.capture(
        model, sc.q_capture, sc.dq_robot, model.target_pose(sc.q_capture[:6]), sc.dq_target
    )
    table = README[README.index("## The paper's capture in numbers") :]
    table = table[: table.index("\n## ")]
    px, py, mz = cap.impulse[:3]
    for text in (
        f"[{px:+.4f} N s, {py:+.4f} N s, {mz:+.4f} N m s]",
        f"{cap.energy_loss:.4f} J of {cap.energy_before:.4f} J",
        f"{cap.base_rate_jump:+.6f} rad/s",
        f"{np.hypot(*cap.mean_impact_force(0.01)[:2]):.1f} N per hand",
    ):
        assert text.replace("+", "") in table.replace("+", ""), text
    r = dualarm.simulate(sc.replace(t_end=sc.t_control))
    assert f"{np.degrees(r.qf[-1, 2]):+.4f} deg" in table
