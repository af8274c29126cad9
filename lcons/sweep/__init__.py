"""Parameter studies and Monte Carlo ensembles over scenarios, mapped over Dask workers.

``spec`` reads sweep files, ``plan`` expands them into members, ``members`` runs members and
summarises each as a row (the science: a plain function), ``results`` keeps a sweep's directory
(Parquet parts, resume), ``engine`` maps members over a local or remote Dask cluster.

Called, the package runs a sweep: ``lcons.sweep("configs/sweeps/basin-obj1.yaml", workers=2)`` is
:func:`lcons.api.sweep` (the notebook API's name for the command, on the package that does it).
"""

import sys
import types

from .plan import Member, Plan, describe
from .spec import MAX_MEMBERS, SweepSpec, is_sweep_file, read_sweep

__all__ = ["MAX_MEMBERS", "Member", "Plan", "SweepSpec", "describe", "is_sweep_file", "read_sweep", "load_plan"]


def load_plan(path, overrides=(), max_members: int = MAX_MEMBERS) -> Plan:
    """Read, validate and expand a sweep file; every member's scenario is checked (ScenarioError)."""
    spec, source = read_sweep(path, overrides, max_members)
    plan = Plan(spec, source)
    plan.validate()
    return plan


class _Callable(types.ModuleType):
    """This package's module type: calling it is :func:`lcons.api.sweep`."""

    def __call__(self, config, output=None, set=None, workers=None, scheduler=None, resume=False, overwrite=False,
                 dry_run=False, max_members=None):
        """Run a sweep file as ``lcons sweep`` does (lcons.api.sweep); returns its rows as a DataFrame."""
        from ..api import sweep

        return sweep(config, output, set, workers, scheduler, resume, overwrite, dry_run, max_members)


sys.modules[__name__].__class__ = _Callable
