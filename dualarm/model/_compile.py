"""The one compile routine of the kernels: a kernel directory's C files, the call shim
``_kcall.c`` and the manifest hash, compiled into one extension module with its build
record (:mod:`dualarm.model._buildrecord`).

``setup.py`` uses it when the package is built (the paper's kernels of ``generated/``
into ``dualarm._kernels``), ``dualarm build`` at run time (any robot's kernels into
their kernel directory, :func:`compile_kernels`). The compiler and its flags are
setuptools' (``build_ext``, ``distutils.ccompiler`` as set up by ``sysconfig``), with
NumPy's headers.

Standard library and setuptools only, no import of the package: ``setup.py`` loads this
file by path, before the package can be imported.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import io
import json
import os
import shutil
import tempfile
from pathlib import Path
from types import ModuleType

from setuptools import Distribution, Extension
from setuptools.command.build_ext import build_ext

#: The call shim compiled into every kernel extension.
KCALL = Path(__file__).resolve().with_name("_kcall.c")
#: The name of the extension's file (``PyInit__kernels``) in a kernel directory.
MODULE = "_kernels"
# Portable code (no -march=native): a wheel runs on any CPU of its platform.
UNIX_FLAGS = ["-O3", "-g0", "-fno-math-errno", "-Wno-unused-variable"]
_MANIFEST_MACRO = "DUALARM_MANIFEST_SHA256"


def _buildrecord() -> ModuleType:
    """``_buildrecord.py`` beside this file (imported, or loaded by path from setup.py)."""
    if __package__:
        from . import _buildrecord

        return _buildrecord
    spec = importlib.util.spec_from_file_location(
        "_dualarm_buildrecord", Path(__file__).resolve().with_name("_buildrecord.py")
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def kernel_sources(gen_dir: Path, relative_to: Path | None = None) -> tuple[list[str], str]:
    """The C files of a kernel directory, in manifest order, each checked against the
    manifest, and the manifest's SHA-256.

    Parameters
    ----------
    gen_dir : Path
        The directory of ``manifest.json`` and the C files (``generated/``, or a
        kernel directory being built).
    relative_to : Path, optional
        Give the files relative to this directory (``setup.py``: the project root);
        default: absolute paths.

    Returns
    -------
    (list of str, str)
        The files and the hex SHA-256 of ``manifest.json``.

    Raises
    ------
    FileNotFoundError
        No ``manifest.json``.
    ValueError
        A C file differs from its manifest entry (edited or stale), naming it.
    """
    gen_dir = Path(gen_dir)
    raw = (gen_dir / "manifest.json").read_bytes()
    manifest = json.loads(raw)
    sources = []
    for name, entry in manifest["kernels"].items():
        path = gen_dir / entry["file"]
        if hashlib.sha256(path.read_bytes()).hexdigest() != entry["sha256"]:
            raise ValueError(
                f"{path} (kernel {name}) does not match {gen_dir / 'manifest.json'}: "
                "edited or stale"
            )
        sources.append(str(path.relative_to(relative_to) if relative_to else path))
    return sources, hashlib.sha256(raw).hexdigest()


def extension(name: str, sources: list[str], manifest_sha256: str,
              kcall: str | Path = KCALL) -> Extension:
    """The kernel extension: the shim, the kernels, the manifest hash compiled in.

    Parameters
    ----------
    name : str
        Its module name (``"dualarm._kernels"`` in the package, ``"_kernels"`` in a
        kernel directory; the shim's init function is ``PyInit__kernels``).
    sources : list of str
        The kernels' C files (:func:`kernel_sources`).
    manifest_sha256 : str
        The manifest's hash, the module's ``MANIFEST_SHA256``.
    kcall : str or Path
        The call shim (``setup.py`` names it relative to the project root).

    Returns
    -------
    setuptools.Extension
    """
    return Extension(
        name,
        sources=[str(kcall), *sources],
        define_macros=[(_MANIFEST_MACRO, f'"{manifest_sha256}"')],
        libraries=["m"] if os.name == "posix" else [],
    )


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
        manifest_sha256 = dict(ext.define_macros)[_MANIFEST_MACRO].strip('"')
        _buildrecord().write_record(
            built,
            manifest_sha256,
            compiler=Path(compiler[0]).name if compiler else "",
            flags=list(ext.extra_compile_args),
        )


def find_compiler() -> str | None:
    """The C compiler setuptools would use here, if it is installed.

    Returns
    -------
    str or None
        Its path, or ``None`` when there is none (nothing is compiled).
    """
    from setuptools._distutils.ccompiler import new_compiler
    from setuptools._distutils.sysconfig import customize_compiler

    compiler = new_compiler()
    if compiler.compiler_type != "unix":  # MSVC: setuptools finds it when it compiles
        return compiler.compiler_type
    customize_compiler(compiler)
    command = (getattr(compiler, "compiler_so", None) or [""])[0]
    return shutil.which(command) if command else None


def _usable_cores() -> int:
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def compile_kernels(gen_dir: Path, out_dir: Path, parallel: int | None = None) -> Path:
    """Compile a kernel directory's C files into its extension, with its build record.

    Parameters
    ----------
    gen_dir : Path
        The directory of ``manifest.json`` and the C files.
    out_dir : Path
        Where the extension (``_kernels<EXT_SUFFIX>``) and its record go.
    parallel : int, optional
        Files compiled at once (default: the usable cores).

    Returns
    -------
    Path
        The extension.

    Raises
    ------
    ValueError
        A C file differs from the manifest.
    setuptools.errors.CCompilerError, setuptools.errors.CompileError
        The compiler failed (its messages went to stderr).
    """
    sources, manifest_sha256 = kernel_sources(gen_dir)
    dist = Distribution({"name": "dualarm-kernels", "script_name": "setup.py",
                         "ext_modules": [extension(MODULE, sources, manifest_sha256)]})
    cmd = BuildKernels(dist)
    with tempfile.TemporaryDirectory(prefix=".dualarm-compile-", dir=out_dir) as tmp:
        cmd.build_lib = str(out_dir)
        cmd.build_temp = tmp
        cmd.force = True
        cmd.parallel = parallel or _usable_cores()
        cmd.ensure_finalized()
        with contextlib.redirect_stdout(io.StringIO()):  # distutils' command echo
            cmd.run()
    return Path(cmd.get_ext_fullpath(MODULE))
