"""Time stepping on ``G^n x R^{nm}``: a generic RKMK stepper driven by Butcher tableaux."""

from . import tableau
from .rkmk import RKMK, State, Trajectory, integrate, iterate, step_times
from .tableau import HEUN, KUTTA3, LIE_EULER, RK4, TABLEAUX, ButcherTableau, DenseOutput, get_tableau

__all__ = [
    "RKMK",
    "State",
    "Trajectory",
    "integrate",
    "iterate",
    "step_times",
    "ButcherTableau",
    "get_tableau",
    "TABLEAUX",
    "LIE_EULER",
    "HEUN",
    "KUTTA3",
    "RK4",
    "DOPRI5",
    "DOP853",
    "DenseOutput",
]

from .adaptive import AdaptiveRKMK, StepSizeTooSmall, StepStats  # noqa: E402

__all__ += ["AdaptiveRKMK", "StepSizeTooSmall", "StepStats"]


def __getattr__(name: str):
    """``DOPRI5`` and ``DOP853``, built on first use (lcons.integrators.tableau.TABLEAUX)."""
    if name in ("DOPRI5", "DOP853"):
        return getattr(tableau, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), "DOPRI5", "DOP853"])
