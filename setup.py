"""Build the compiled kernels: one extension module, ``dualarm._kernels``.

Every C file that ``make derive`` wrote into ``generated/`` (checked against
``generated/manifest.json`` first) is compiled and linked together with the call shim
``dualarm/model/_kcall.c``. Beside the extension goes its build record
(``dualarm/model/_buildrecord.py``): the runtime checks the file's SHA-256 against it before
loading, and the manifest hash compiled into the module against the manifest it ships.

Everything else about the package is in ``pyproject.toml``.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
GENERATED = "generated"
EXTENSION = "dualarm._kernels"
# Portable code (no -march=native): a wheel runs on any CPU of its platform.
UNIX_FLAGS = ["-O3", "-g0", "-fno-math-errno", "-Wno-unused-variable"]


def _buildrecord():
    """``dualarm/model/_buildrecord.py``, loaded by path (the package cannot be imported yet)."""
    spec = importlib.util.spec_from_file_location(
        "_dualarm_buildrecord", ROOT / "dualarm" / "model" / "_buildrecord.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _kernel_sources() -> tuple[list[str], str]:
    """The generated C files, in manifest order, each checked against the manifest, and
    the manifest's SHA-256."""
    manifest_path = ROOT / GENERATED / "manifest.json"
    try:
        raw = manifest_path.read_bytes()
    except FileNotFoundError:
        raise SystemExit(f"{GENERATED}/manifest.json is missing: run `make derive`") from None
    manifest = json.loads(raw)
    sources = []
    for name, entry in manifest["kernels"].items():
        rel = f"{GENERATED}/{entry['file']}"
        digest = hashlib.sha256((ROOT / rel).read_bytes()).hexdigest()
        if digest != entry["sha256"]:
            raise SystemExit(
                f"{rel} (kernel {name}) does not match {GENERATED}/manifest.json: "
                "edited or stale; run `make derive`"
            )
        sources.append(rel)
    return sources, hashlib.sha256(raw).hexdigest()


SOURCES, MANIFEST_SHA256 = _kernel_sources()


class BuildKernels(build_ext):
    """build_ext with NumPy's headers, portable optimisation flags and a build record."""

    def build_extension(self, ext: Extension) -> None:
        import numpy

        ext.include_dirs.append(numpy.get_include())
        if self.compiler.compiler_type == "unix":
            ext.extra_compile_args = [*UNIX_FLAGS, *ext.extra_compile_args]
        super().build_extension(ext)
        self._record(Path(self.get_ext_fullpath(ext.name)), ext)

    def copy_extensions_to_source(self) -> None:
        # Editable installs and --inplace: the copy in the source tree needs its record.
        super().copy_extensions_to_source()
        build_py = self.get_finalized_command("build_py")
        for ext in self.extensions:
            package = ".".join(ext.name.split(".")[:-1])
            filename = os.path.basename(self.get_ext_filename(ext.name))
            self._record(Path(build_py.get_package_dir(package)) / filename, ext)

    def _record(self, built: Path, ext: Extension) -> None:
        compiler = getattr(self.compiler, "compiler_so", None) or []
        _buildrecord().write_record(
            built,
            MANIFEST_SHA256,
            compiler=Path(compiler[0]).name if compiler else "",
            flags=list(ext.extra_compile_args),
        )


setup(
    ext_modules=[
        Extension(
            EXTENSION,
            sources=["dualarm/model/_kcall.c", *SOURCES],
            define_macros=[("DUALARM_MANIFEST_SHA256", f'"{MANIFEST_SHA256}"')],
            libraries=["m"] if os.name == "posix" else [],
        )
    ],
    cmdclass={"build_ext": BuildKernels},
)
