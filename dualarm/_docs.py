"""Shared pieces of numpydoc docstrings: each coordinate vector's meaning and units,
written once.

A docstring line that holds only ``{name}`` (indented as a parameter entry would be) is
replaced, at import, by the entry of that name below, at that indentation::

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

ENTRIES: dict[str, str] = {
    "q": "q : array_like, shape (9,)\n    Robot coordinates ``[x0, y0, th0, th1..th6]`` [m, rad].",
    "dq": "dq : array_like, shape (9,)\n    Robot rates [m/s, rad/s].",
    "qm": "qm : array_like, shape (3,)\n    Target pose ``[xm, ym, thm]`` [m, m, rad].",
    "dqm": "dqm : array_like, shape (3,)\n    Target rates [m/s, m/s, rad/s].",
    "qf": "qf : array_like, shape (6,)\n"
    "    Closed-chain coordinates ``[x0, y0, th0, th1, th2, th3]`` [m, rad].",
    "dqf": "dqf : array_like, shape (6,)\n    Closed-chain rates [m/s, rad/s].",
    "tau": "tau : array_like, shape (7,)\n"
    "    Torques ``[tau0, tau1..tau6]``: base attitude torque and joint torques [N m].",
    "z": "z : ndarray, shape (4 N,)\n"
    "    Adaptive weights ``W_i`` of th0, th1, th2, th3, flattened [rad/s^2].",
    "t_or_goal": "t : float or None\n"
    "    Time since the impact [s]; ``None``: the reference at its goal.",
    "K": "K : array_like, shape (2,)\n    ``[k1, k2]`` of the subsystem [1/s^2, 1/s].",
    "lam": "lam : float\n    :math:`\\lambda` (> 0).",
    "rho": "rho : float\n"
    "    H-infinity attenuation level :math:`\\rho` (``2 rho^2 > lambda``).",
    "Q": "Q : ndarray, shape (2, 2)\n    Symmetric positive definite weight.",
    "closure_raises": "Raises\n------\nClosureError\n"
    "    When ``qf`` is not a closable configuration.",
}

_TOKEN = re.compile(r"^(?P<indent>[ \t]*)\{(?P<name>\w+)\}[ \t]*$", re.M)


def fill(doc: str) -> str:
    """`doc` with every ``{name}`` line replaced by its entry, indented like the token.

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
        return "\n".join(indent + line for line in ENTRIES[m.group("name")].splitlines())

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
