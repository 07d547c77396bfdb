"""``python -m derive --out generated``: regenerate the kernels (what `make derive` runs)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from .codegen import robot_topology, write_generated
from .kernels import derive_symbolic


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m derive", description=__doc__)
    parser.add_argument("--out", type=Path, default=Path("generated"),
                        help="output directory (replaced as a whole)")
    parser.add_argument("--robot", default="paper",
                        help="robot file whose topology the kernels are built for: a "
                        "packaged robot's name or a path (default: paper)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    try:  # a robot file that does not read, or a topology the control law cannot take
        derivation = derive_symbolic(robot_topology(args.robot))
    except ValueError as exc:
        print(f"python -m derive: error: {exc}", file=sys.stderr)
        return 2
    manifest = write_generated(args.out, derivation=derivation)
    ops = sum(k["operations"] for k in manifest["kernels"].values())
    print(f"derive: {len(manifest['kernels'])} kernels, {ops} operations, "
          f"written to {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
