"""``python -m lcons`` is the ``lcons`` console script."""

from .cli import entry

entry()
