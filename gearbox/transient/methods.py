"""The stepper methods by name, and the one way to create a stepper.

:data:`METHODS` is a static table (no registration by import side effect): a new method is a
subclass of :class:`~gearbox.transient.stepper.Stepper` implementing ``_step_impl``, listed here.
"""
from __future__ import annotations

from ..core.errors import SpecError
from .exponential import ExponentialStepper
from .scipy_rk import ScipyRKStepper
from .stepper import Stepper

#: method name -> stepper class
METHODS: dict[str, type[Stepper]] = {
    "fast": ExponentialStepper,
    "rk45": ScipyRKStepper,
    "dop853": ScipyRKStepper,
}


def create_stepper(system, method: str = "fast", *, t0: float = 0.0, theta0: float = 0.0,
                   q0=None, qdot0=None, **options) -> Stepper:
    """Stepper of ``method`` for ``system`` (an :class:`~gearbox.model.system.LTVSystem`).

    Parameters
    ----------
    method : str
        A key of :data:`METHODS`: ``"fast"``, ``"rk45"``, ``"dop853"``.
    t0 : float  [s];  theta0 : float  [rad]
    q0, qdot0 : array (n_dof,), optional
        Initial state (default at rest) [m, rad, m/s, rad/s].
    **options
        Method options, see each class's ``default_options``.

    Raises
    ------
    SpecError
        Unknown method or option, or a bad option value or initial state.
    """
    klass = METHODS.get(method) if isinstance(method, str) else None
    if klass is None:
        raise SpecError([("method", f"must be one of {sorted(METHODS)}", method)])
    unknown = sorted(set(options) - set(klass.default_options))
    if unknown:
        raise SpecError([(f"options.{k}", f"unknown option of method {method!r}; known: "
                          f"{sorted(klass.default_options)}", options[k]) for k in unknown])
    return klass(system, method, t0, theta0, q0, qdot0, {**klass.default_options, **options})
