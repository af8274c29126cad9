"""Real communication and actuation around any law: delays, sampled data, noise, saturation,
disturbances and model mismatch (docs/design.md#real-loops)."""

from .actuation import Actuation, ConstantDisturbance, RandomDisturbance, Saturation, SinusoidDisturbance
from .communication import Communication, LinkEnds, Links, Noise
from .integration import adaptive_steps, fixed_steps
from .loop import Loop

__all__ = ["Actuation", "Communication", "ConstantDisturbance", "LinkEnds", "Links", "Loop", "Noise",
           "RandomDisturbance", "Saturation", "SinusoidDisturbance", "adaptive_steps", "fixed_steps"]
