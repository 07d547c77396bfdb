"""A run that starts at once: what `import dualarm` and `dualarm run --no-figures` load.

The libraries of studies, figures and reading results back (Dask, distributed, Zarr,
SALib, xarray, pandas, Matplotlib) cost more start-up than a short run takes; they are
imported by the functions that need them, never by the package or by a plain run. The
time itself is measured by `make bench` against `python -c "import numpy, scipy.linalg,
h5py"`.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: Never loaded by `import dualarm` or by a run without figures.
HEAVY = ("dask", "distributed", "zarr", "SALib", "xarray", "pandas", "matplotlib")


def _loaded_after(code: str, cwd: Path) -> list[str]:
    probe = (f"{code}\nimport sys, json\n"
             f"print(json.dumps(sorted(m for m in {HEAVY!r} if m in sys.modules)))")
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         cwd=cwd, check=True, timeout=120)  # fmt: skip
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_import_dualarm_loads_no_study_figure_or_dataframe_library(tmp_path):
    assert _loaded_after("import dualarm", tmp_path) == []


@pytest.mark.slow
def test_a_run_without_figures_loads_none_of_them_and_still_writes_cf_netcdf(tmp_path):
    out = tmp_path / "run"
    code = ("from dualarm.cli import main\n"
            f"assert main(['run', '--no-figures', '--quiet', '--out', {str(out)!r}]) == 0")
    assert _loaded_after(code, tmp_path) == []
    import xarray as xr

    with xr.open_dataset(out / "result.nc", engine="h5netcdf") as ds:
        assert ds.attrs["Conventions"] == "CF-1.10"
        assert ds["joint_angle"].encoding["fletcher32"]
