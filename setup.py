"""Build the compiled kernels: one extension module, ``dualarm._kernels``.

Every C file that ``make derive`` wrote into ``generated/`` (checked against
``generated/manifest.json`` first) is compiled and linked together with the call shim
``dualarm/model/_kcall.c``. Beside the extension goes its build record
(``dualarm/model/_buildrecord.py``): the runtime checks the file's SHA-256 against it before
loading, and the manifest hash compiled into the module against the manifest it ships.
The compile routine is ``dualarm/model/_compile.py``, which ``dualarm build`` uses too
(any robot's kernels, at run time).

Everything else about the package is in ``pyproject.toml``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

from setuptools import setup

ROOT = Path(__file__).resolve().parent
GENERATED = "generated"
EXTENSION = "dualarm._kernels"


def _compile():
    """``dualarm/model/_compile.py``, loaded by path (the package cannot be imported yet)."""
    spec = importlib.util.spec_from_file_location(
        "_dualarm_compile", ROOT / "dualarm" / "model" / "_compile.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


_COMPILE = _compile()
try:
    SOURCES, MANIFEST_SHA256 = _COMPILE.kernel_sources(ROOT / GENERATED, relative_to=ROOT)
except FileNotFoundError:
    raise SystemExit(f"{GENERATED}/manifest.json is missing: run `make derive`") from None
except ValueError as exc:
    raise SystemExit(f"{exc}; run `make derive`") from None

setup(
    ext_modules=[
        _COMPILE.extension(EXTENSION, SOURCES, MANIFEST_SHA256, kcall="dualarm/model/_kcall.c")
    ],
    cmdclass={"build_ext": _COMPILE.BuildKernels},
)
