"""Shared pieces of numpydoc docstrings: each coordinate vector's meaning and units,
written once, and the parameter and return entries that several functions share.

A docstring line that holds only ``{name}`` (indented as a parameter entry would be) is
replaced, at import, by the entry of that name below, at that indentation; an entry may
itself hold such lines (filled the same way), so a whole ``Parameters`` section can be
made of shared entries::

    @shared_docs
    def mass_matrix(self, q):
        '''D(q).

        Parameters
        ----------
        {q}
        '''
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)


def _parameters_then_returns(*names: str) -> str:
    """A ``Parameters`` section of the entries `names`, then the ``Returns`` header."""
    tokens = [f"{{{name}}}" for name in names]
    return "\n".join(["Parameters", "----------", *tokens, "", "Returns", "-------"])


ENTRIES: dict[str, str] = {
    # The coordinate vectors.
    "q": "q : array_like, shape (nq,)\n"
    "    Robot coordinates ``[x0, y0, th0, th1..thN]``, ``nq = 3 + N`` (the paper's robot:\n"
    "    9) [m, rad].",
    "dq": "dq : array_like, shape (nq,)\n    Robot rates [m/s, rad/s].",
    "qm": "qm : array_like, shape (3,)\n    Target pose ``[xm, ym, thm]`` [m, m, rad].",
    "dqm": "dqm : array_like, shape (3,)\n    Target rates [m/s, m/s, rad/s].",
    "qf": "qf : array_like, shape (nqf,)\n"
    "    Closed-chain coordinates ``q[:N]``, ``nqf = N`` (the paper's robot:\n"
    "    ``[x0, y0, th0, th1, th2, th3]``) [m, rad].",
    "dqf": "dqf : array_like, shape (nqf,)\n    Closed-chain rates [m/s, rad/s].",
    "tau": "tau : array_like, shape (N + 1,)\n"
    "    Torques ``[tau0, tau1..tauN]``: base attitude torque and joint torques [N m].",
    "closure_raises": "Raises\n------\nClosureError\n"
    "    When ``qf`` is not a closable configuration.",
    "reach_raises": "Raises\n------\nClosureError\n"
    "    When the second arm cannot reach the wrist point the independent joints set.",
    # The impact.
    "dq_before": "dq : array_like, shape (nq,)\n    Robot rates before the impact [m/s, rad/s].",
    "dqm_before": "dqm : array_like, shape (3,)\n"
    "    Target rates before the impact [m/s, m/s, rad/s].",
    "q_contact": "q : array_like (nq,)\n"
    "    Robot configuration at which the hands touch the grasp points [m, rad].",
    "qm_dqm": "qm, dqm : array_like (3,)\n"
    "    Target pose ``[xm, ym, thm]`` and velocity [m, rad, m/s, rad/s].",
    # The controller.
    "z": "z : ndarray, shape (4 N,)\n"
    "    Adaptive weights ``W_i`` of th0, th1, th2, th3, flattened [rad/s^2].",
    "t_or_goal": "t : float or None\n"
    "    Time since the impact [s]; ``None``: the reference at its goal.",
    "K": "K : array_like, shape (2,)\n    ``[k1, k2]`` of the subsystem [1/s^2, 1/s].",
    "lam": "lam : float\n    :math:`\\lambda` (> 0).",
    "rho": "rho : float\n"
    "    H-infinity attenuation level :math:`\\rho` (``2 rho^2 > lambda``).",
    "Q": "Q : ndarray, shape (2, 2)\n    Symmetric positive definite weight.",
    "riccati_settings": "{K}\n{lam}\n{rho}\n{Q}",
    # Runs, sweeps and their figures.
    "result": "result : Result\n    A run.",
    "run": "result : dualarm.Result\n    A simulated run.",
    "controlled_run": "result : dualarm.Result\n"
    "    A simulated run (meaningful with a controller).",
    "ax": "ax : matplotlib.axes.Axes, optional\n    Where to draw; default: a new figure.",
    "returns_axes": "Returns\n-------\nmatplotlib.axes.Axes\n    The axes drawn into.",
    "error_plot_params": "Parameters\n----------\n{controlled_run}\n{ax}\n\n{returns_axes}",
    "sweep_ds": "ds : xarray.Dataset\n    A sweep.",
    "varied_inputs": "inputs : list of str\n    The varied keys.",
    "returns_figure": "Returns\n-------\nmatplotlib.figure.Figure\n    The figure drawn.",
    # Files.
    "atomic_file": "path : str or Path\n"
    "    The file (replaced if it exists); its directory must exist.",
    "returns_given_path": "Returns\n-------\nPath\n    ``path``.",
    "returns_written": "Returns\n-------\nPath\n    The written file.",
    # Whole ``Parameters`` sections, with the ``Returns`` header that follows them.
    "params_q_returns": _parameters_then_returns("q"),
    "params_q_dq_returns": _parameters_then_returns("q", "dq"),
    "params_qm_returns": _parameters_then_returns("qm"),
    "params_qf_returns": _parameters_then_returns("qf"),
    "params_qf_dqf_returns": _parameters_then_returns("qf", "dqf"),
    "params_state_returns": _parameters_then_returns("q", "dq", "qm", "dqm"),
    "params_impact_returns": _parameters_then_returns("q", "dq_before", "dqm_before"),
    "params_law_returns": _parameters_then_returns("qf", "dqf", "z", "t_or_goal"),
    "params_result_returns": _parameters_then_returns("result"),
}


_TOKEN = re.compile(r"^(?P<indent>[ \t]*)\{(?P<name>\w+)\}[ \t]*$", re.M)


def fill(doc: str) -> str:
    """`doc` with every ``{name}`` line replaced by its entry (filled too), indented like it.

    Parameters
    ----------
    doc : str
        A docstring.

    Returns
    -------
    str
    """

    def entry(m: re.Match[str]) -> str:
        indent = m.group("indent")
        lines = fill(ENTRIES[m.group("name")]).splitlines()
        return "\n".join(indent + line if line else line for line in lines)

    return _TOKEN.sub(entry, doc)


def shared_docs(obj: F) -> F:
    """Decorator: fill the docstring of a function, or of a class and its methods.

    Parameters
    ----------
    obj : function or class
        What to document.

    Returns
    -------
    function or class
        `obj`, its docstrings filled.
    """
    if isinstance(obj, type):
        for value in vars(obj).values():
            target = value.fget if isinstance(value, property) else value
            if callable(target) and getattr(target, "__doc__", None):
                target.__doc__ = fill(target.__doc__)
    if obj.__doc__:
        obj.__doc__ = fill(obj.__doc__)
    return obj
