"""Matrix Lie groups: one abstract base, batched over leading axes, and its instances."""

from .base import MatrixLieGroup
from .euler import euler_deg_from_matrix, euler_from_matrix, matrix_from_euler, matrix_from_euler_deg
from .rn import Rn, RnGroup
from .se2 import SE2, SE2Group
from .se3 import SE3, SE3Group
from .so2 import SO2, SO2Group
from .so3 import SO3, SO3Group

__all__ = [
    "MatrixLieGroup",
    "SO3",
    "SO3Group",
    "SO2",
    "SO2Group",
    "SE2",
    "SE2Group",
    "SE3",
    "SE3Group",
    "Rn",
    "RnGroup",
    "matrix_from_euler",
    "matrix_from_euler_deg",
    "euler_from_matrix",
    "euler_deg_from_matrix",
]
