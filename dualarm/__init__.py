"""dualarm: capture dynamics and post-capture control of planar dual-arm space robots.

The runtime on top of the C kernels that ``derive/`` (SymPy -> CasADi) writes into
``generated/``. It never imports SymPy or CasADi.

>>> import dualarm
>>> model = dualarm.load_model()              # Params.paper()
>>> model.mass_matrix(q)                      # D(q), (9, 9)
"""

from ._version import __version__
from .io.results import ResultError, load_result, save_result
from .model.kernels import KernelError
from .model.model import ClosureError, Model, load_model
from .model.params import PARAM_NAMES, Params
from .sim.control import ControllerConfig, FuzzyHinfController
from .sim.impact import CaptureError, CaptureResult, capture, capture_kkt
from .sim.plan import CapturePlan, plan_capture
from .sim.scenario import Disturbance, Scenario
from .sim.simulate import Result, simulate, simulate_many
from .sim.study import StudySpec
from .sim.sweep import open_sweep, sensitivity, sweep

__all__ = [
    "PARAM_NAMES",
    "CaptureError",
    "CaptureResult",
    "CapturePlan",
    "ControllerConfig",
    "FuzzyHinfController",
    "Result",
    "ResultError",
    "Scenario",
    "Disturbance",
    "capture",
    "capture_kkt",
    "plan_capture",
    "load_result",
    "save_result",
    "simulate",
    "simulate_many",
    "StudySpec",
    "open_sweep",
    "sensitivity",
    "sweep",
    "ClosureError",
    "KernelError",
    "Model",
    "Params",
    "load_model",
    "__version__",
]
