"""Shared fixtures: the paper's model, seeded random states, and the SymPy derivation
(run once per test session: every test that needs SymPy or CasADi objects of derive/
takes ``derivation`` or ``derived_kernels``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import dualarm

DEG = np.pi / 180.0
#: The paper's capture configuration (MODEL.md), q (9).
Q_CAPTURE = np.array([0.3, 0.3, 0.0, 120 * DEG, -60 * DEG, -60 * DEG, 60 * DEG, 60 * DEG, 60 * DEG])


def pytest_collection_modifyitems(config, items):
    """Every test that uses the derivation joins the xdist group ``derive``: under
    ``--dist loadgroup`` they all run on one worker, which derives once."""
    for item in items:
        if "derivation" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.xdist_group("derive"))


@pytest.fixture(scope="session")
def model() -> dualarm.Model:
    return dualarm.load_model()


@pytest.fixture(scope="session")
def derivation():
    """``derive.kernels.derive_symbolic()``, once per session (the slow part of derive).

    The tests only read it (SymPy matrices are mutable: never assign into one). Tests
    using it are in the ``derive`` xdist group, so under ``-n`` one worker derives.
    """
    pytest.importorskip("sympy")
    pytest.importorskip("casadi")
    from derive.kernels import derive_symbolic

    return derive_symbolic()


@pytest.fixture(scope="session")
def derived_kernels(derivation):
    """``derive.kernels.build_kernels(derivation)``: the CasADi kernels, once per session."""
    from derive.kernels import build_kernels

    return build_kernels(derivation)


def write_generated(out_dir: Path, derivation, kernels) -> dict:
    """``derive.codegen.write_generated(out_dir)`` from an existing derivation.

    ``write_generated`` derives by itself; until it accepts the derivation, its two
    derive steps are swapped for the session's results (if derive/ stops calling them by
    these names the patch is a no-op and it derives again: slower, never wrong). Once
    ``write_generated(out_dir, derivation=None, kernels=None)`` exists, the body is:
    ``return codegen.write_generated(out_dir, derivation=derivation, kernels=kernels)``.
    """
    from derive import codegen

    build = codegen.build_kernels
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(codegen, "derive_symbolic", lambda: derivation)
        mp.setattr(codegen, "build_kernels", lambda dv: kernels if dv is derivation else build(dv))
        return codegen.write_generated(out_dir)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


def random_state(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Open-chain state: angles in [-pi, pi], positions in [-2, 2], rates in [-1, 1]."""
    q = np.r_[rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi, 7)]
    return q, rng.uniform(-1, 1, 9)


def random_closed_state(
    model: dualarm.Model, rng: np.random.Generator, spread: float = 0.4
) -> tuple[np.ndarray, np.ndarray]:
    """A reachable closed-chain state near the capture configuration."""
    while True:
        qf = Q_CAPTURE[:6] + np.r_[rng.uniform(-1, 1, 2), rng.uniform(-spread, spread, 4)]
        try:
            model.solve_closure(qf)
        except dualarm.ClosureError:
            continue
        return qf, rng.uniform(-0.5, 0.5, 6)
