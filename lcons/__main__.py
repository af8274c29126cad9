"""``python -m lcons`` is the ``lcons`` console script."""

from .cli import app

app(prog_name="lcons")
