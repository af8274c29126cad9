"""lcons: second-order consensus of mechanical systems on Lie groups (CDC 2025), as an experiment runner.

From Python (docs/python.md): ``lcons.run``, ``lcons.sweep``, ``lcons.open_trace``,
``lcons.load_sweep``; errors are ``lcons.LconsError``. They load on first use (lcons.api), so
``import lcons`` stays light for the command line and for sweep workers.
"""

__version__ = "0.1.0"

_API = ("LconsError", "LconsWarning", "Run", "load_sweep", "open_trace", "run")


def __getattr__(name: str):
    if name in _API:
        from . import api

        return getattr(api, name)
    if name == "sweep":  # the package lcons.sweep, which runs a sweep when called (lcons.sweep(...))
        import importlib

        return importlib.import_module(".sweep", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_API, "sweep"])
