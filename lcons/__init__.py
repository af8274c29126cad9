"""lcons: second-order consensus of mechanical systems on Lie groups (CDC 2025), as an experiment runner."""

__version__ = "0.1.0"
