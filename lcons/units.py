"""A dataset's unit when its components differ in unit (an SE(3) twist: m/s and rad/s).

Apart from lcons.trace (which imports h5py): the simulation states units without the writer.
"""

from __future__ import annotations


class ComponentUnits(str):
    """A ``units`` string that also names each component's unit (``"m/s"`` for ``vx``, ...): the
    trace writer stores both, the description as ``units``, the list as ``component_units``."""

    per_component: tuple[str, ...]

    def __new__(cls, description: str, per_component: tuple[str, ...]):
        obj = super().__new__(cls, description)
        obj.per_component = tuple(per_component)
        return obj
