"""Parameter studies and Monte Carlo ensembles over scenarios, mapped over Dask workers.

``spec`` reads sweep files, ``plan`` expands them into members, ``members`` runs members and
summarises each as a row (the science: a plain function), ``results`` keeps a sweep's directory
(Parquet parts, resume), ``engine`` maps members over a local or remote Dask cluster.

Called, the package runs a sweep: ``lcons.sweep("configs/sweeps/basin-obj1.yaml", workers=2)`` is
:func:`lcons.api.sweep` (the notebook API's name for the command, on the package that does it).
"""

import sys
import types

from .spec import MAX_MEMBERS, SweepSpec, is_sweep_file, read_sweep

__all__ = ["MAX_MEMBERS", "Member", "Plan", "SweepSpec", "describe", "is_sweep_file", "read_sweep", "load_plan"]


def load_plan(path, overrides=(), max_members: int = MAX_MEMBERS):
    """Read, validate and expand a sweep file (a :class:`~lcons.sweep.plan.Plan`); every member's
    scenario is checked (ScenarioError). The file is read and its member count checked before the
    numerics that building imports (~0.7 s)."""
    spec, source = read_sweep(path, overrides, max_members)
    from .plan import Plan

    plan = Plan(spec, source)
    plan.validate()
    return plan


def __getattr__(name: str):
    if name in ("Member", "Plan", "describe"):  # the plan needs the scenario builder: loaded on first use
        from . import plan

        return getattr(plan, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class _Callable(types.ModuleType):
    """This package's module type: calling it is :func:`lcons.api.sweep`."""

    def __call__(self, config, output=None, set=None, workers=None, scheduler=None, resume=False, overwrite=False,
                 dry_run=False, max_members=None):
        """Run a sweep file as ``lcons sweep`` does (lcons.api.sweep); returns its rows as a DataFrame."""
        from ..api import sweep

        return sweep(config, output, set, workers, scheduler, resume, overwrite, dry_run, max_members)


sys.modules[__name__].__class__ = _Callable
