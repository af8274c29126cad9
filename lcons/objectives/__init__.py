"""Consensus laws, one module each, all written once for a general group: the paper's three
objectives (``position``, ``velocity``, ``tracking``) and the literature's baselines (``chordal``,
``geodesic``, ``quaternion``, the edge-potential laws of ``gradient``),
all behind one base class (``ConsensusLaw``), chosen by ``controller.law``."""

from .base import ConsensusLaw, Evaluation, Gains, TorqueLaw
from .chordal import ChordalError, ChordalPosition, ChordalTracking, ChordalVelocity
from .geodesic import GeodesicError, GeodesicPosition, GeodesicTracking, GeodesicVelocity
from .gradient import AtRest, GradientLaw, RelativeDamping, Tracking
from .position import PositionConsensus
from .quaternion import QuaternionError, QuaternionPosition, QuaternionTracking, QuaternionVelocity
from .tracking import ReferenceTracking
from .velocity import VelocityConsensus

#: objective number (as in the paper and in scenario files) -> the paper's law
LAWS: dict[int, type[ConsensusLaw]] = {1: PositionConsensus, 2: VelocityConsensus, 3: ReferenceTracking}

#: law name (``controller.law``) -> objective -> law; the first is the default
FAMILIES: dict[str, dict[int, type[ConsensusLaw]]] = {
    "paper": LAWS,
    "chordal": {1: ChordalPosition, 2: ChordalVelocity, 3: ChordalTracking},
    "geodesic": {1: GeodesicPosition, 2: GeodesicVelocity, 3: GeodesicTracking},
    "quaternion": {1: QuaternionPosition, 2: QuaternionVelocity, 3: QuaternionTracking},
}


def law_title(name: str) -> str:
    """How legends name the law ``controller.law: name`` (a user's law: its class's name)."""
    family = FAMILIES.get(name)
    if family is None:
        return name.rsplit(":", 1)[-1]
    return next(iter(family.values())).title or name


def law_class(name: str, objective: int) -> type[ConsensusLaw]:
    """The law ``name`` for ``objective``; ValueError (a message for the user) where it has none."""
    family = FAMILIES.get(name)
    if family is None:
        raise ValueError(f"no law named {name!r}; the laws are {', '.join(FAMILIES)}")
    if objective not in family:
        have = ", ".join(str(k) for k in sorted(family))
        raise ValueError(f"law {name} is defined for objective{'s' if len(family) > 1 else ''} {have}, not {objective}")
    return family[objective]


__all__ = ["ConsensusLaw", "TorqueLaw", "Evaluation", "Gains", "PositionConsensus", "VelocityConsensus", "ReferenceTracking",
           "GradientLaw", "AtRest", "RelativeDamping", "Tracking", "ChordalError", "ChordalPosition", "ChordalVelocity",
           "ChordalTracking", "GeodesicError", "GeodesicPosition", "GeodesicVelocity", "GeodesicTracking", "QuaternionError",
           "QuaternionPosition", "QuaternionVelocity", "QuaternionTracking", "LAWS",
           "FAMILIES", "law_class", "law_title"]
