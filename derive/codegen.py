"""Write ``generated/``: one C file per kernel, ``manifest.json`` and ``equations.md``.

Everything written here must be a pure function of the derive sources and the pinned
tool versions: ``make derive`` run twice writes byte-identical files.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from pathlib import Path

import casadi as ca
import sympy as sp

from dualarm.model.kernels import derive_sources_sha256

from . import symbolic as s
from .equations import equations_markdown
from .kernels import Kernel, build_kernels, derive_symbolic

PINNED = {"sympy": "1.14.0", "casadi": "3.8.2"}
COMMAND = "make derive"
DERIVE_DIR = Path(__file__).resolve().parent
#: generated/ ships inside the package as ``dualarm.generated`` (package data).
PACKAGE_DOC = (
    '"""What `make derive` wrote: C kernels, manifest.json, equations.md '
    '(package data of dualarm; the kernels are compiled into dualarm._kernels)."""\n'
)


def check_versions() -> None:
    """Refuse to derive with other tool versions than the pinned ones."""
    have = {"sympy": sp.__version__, "casadi": ca.__version__}
    if have != PINNED:
        raise SystemExit(
            f"derive needs the pinned tools {PINNED}, found {have}: "
            "reinstall with `pip install -e .` (pyproject.toml pins them)"
        )


def operation_count(f: ca.Function) -> int:
    """Elementary operations in the kernel (inputs, outputs and constants not counted)."""
    skip = {ca.OP_INPUT, ca.OP_OUTPUT, ca.OP_CONST}
    return sum(1 for k in range(f.n_instructions()) if f.instruction_id(k) not in skip)


def _signature(k: Kernel) -> str:
    ins = ", ".join(f"{n}{list(sh)}" for n, sh in k.inputs)
    outs = ", ".join(f"{n}{list(sh)}" for n, sh in k.outputs)
    return f"dualarm_{k.name}({ins}) -> ({outs})"


def _banner(k: Kernel, ops: int) -> str:
    lines = [
        f"Kernel dualarm_{k.name}: {k.doc}.",
        "",
        "GENERATED FILE - DO NOT EDIT.",
        f"Generated from derive/ (SymPy {PINNED['sympy']}, CasADi {PINNED['casadi']}) "
        f"by `{COMMAND}`.",
        "",
        f"Signature: {_signature(k)}",
        "Argument order: inputs as listed, p last = [" + ", ".join(s.PARAM_NAMES) + "].",
        "Vectors are n x 1, matrices are dense and column-major.",
        f"Operations: {ops}",
    ]
    body = "\n".join((" * " + line).rstrip() for line in lines)
    return "/*\n" + body + "\n */\n"


def write_generated(out_dir: Path) -> dict:
    """Derive everything and write it into ``out_dir`` (created; stale files removed).

    Files are first written into a temporary directory beside ``out_dir`` and then moved
    in, so an interrupted derive never leaves a half-written ``generated/``.
    """
    check_versions()
    dv = derive_symbolic()
    kernels = build_kernels(dv)
    out_dir = out_dir.resolve()
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out_dir.parent, prefix=".derive-") as tmp:
        tmp_dir = Path(tmp)
        stage = tmp_dir / "stage"
        stage.mkdir()
        manifest_kernels = {}
        for k in kernels:
            fname = f"dualarm_{k.name}.c"
            cg = ca.CodeGenerator(fname, {"with_header": False})
            cg.add(k.function)
            cg.generate(str(tmp_dir) + "/")
            code = (tmp_dir / fname).read_text()
            ops = operation_count(k.function)
            text = _banner(k, ops) + code
            (stage / fname).write_text(text)
            manifest_kernels[k.name] = {
                "symbol": f"dualarm_{k.name}",
                "file": fname,
                "sha256": hashlib.sha256(text.encode()).hexdigest(),
                "doc": k.doc,
                "inputs": [{"name": n, "shape": list(sh)} for n, sh in k.inputs],
                "outputs": [{"name": n, "shape": list(sh)} for n, sh in k.outputs],
                "operations": ops,
            }
        manifest = {
            "format": 1,
            "generated_by": COMMAND,
            "tools": dict(PINNED),
            "derive_sha256": derive_sources_sha256(DERIVE_DIR),
            "parameters": list(s.PARAM_NAMES),
            "kernels": manifest_kernels,
        }
        (stage / "manifest.json").write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        (stage / "equations.md").write_text(equations_markdown(dv, manifest))
        (stage / "__init__.py").write_text(PACKAGE_DOC)
        if out_dir.exists():
            shutil.rmtree(out_dir)
        shutil.move(str(stage), str(out_dir))
    return manifest
