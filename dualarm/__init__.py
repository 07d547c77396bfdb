"""dualarm: capture dynamics and post-capture control of planar dual-arm space robots.

The runtime on top of the C kernels that ``derive/`` (SymPy -> CasADi) writes into
``generated/``. It never imports SymPy or CasADi.

>>> import dualarm
>>> model = dualarm.load_model()              # Params.paper()
>>> model.mass_matrix(q)                      # D(q), (9, 9)
"""

from .control import ControllerConfig, FuzzyHinfController
from .impact import CaptureError, CaptureResult, capture, capture_kkt
from .kernels import KernelError
from .model import ClosureError, Model, load_model
from .params import PARAM_NAMES, Params
from .results import ResultError, load_result, save_result
from .scenario import Scenario
from .simulate import Result, simulate, simulate_many

__version__ = "0.1.0"

__all__ = [
    "PARAM_NAMES",
    "CaptureError",
    "CaptureResult",
    "ControllerConfig",
    "FuzzyHinfController",
    "Result",
    "ResultError",
    "Scenario",
    "capture",
    "capture_kkt",
    "load_result",
    "save_result",
    "simulate",
    "simulate_many",
    "ClosureError",
    "KernelError",
    "Model",
    "Params",
    "load_model",
    "__version__",
]
