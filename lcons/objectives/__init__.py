"""The paper's three consensus objectives, one module each, all written once for a general group."""

from .base import ConsensusLaw, Evaluation, Gains
from .position import PositionConsensus
from .tracking import ReferenceTracking
from .velocity import VelocityConsensus

#: objective number (as in the paper and in scenario files) -> law
LAWS: dict[int, type[ConsensusLaw]] = {1: PositionConsensus, 2: VelocityConsensus, 3: ReferenceTracking}

__all__ = ["ConsensusLaw", "Evaluation", "Gains", "PositionConsensus", "VelocityConsensus", "ReferenceTracking", "LAWS"]
