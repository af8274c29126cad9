"""Parameter studies and Monte Carlo ensembles over scenarios, mapped over Dask workers.

``spec`` reads sweep files, ``plan`` expands them into members, ``members`` runs members and
summarises each as a row (the science: a plain function), ``results`` keeps a sweep's directory
(Parquet parts, resume), ``engine`` maps members over a local or remote Dask cluster.
"""

from .plan import Member, Plan, describe
from .spec import SweepSpec, is_sweep_file, read_sweep

__all__ = ["Member", "Plan", "SweepSpec", "describe", "is_sweep_file", "read_sweep", "load_plan"]


def load_plan(path, overrides=()) -> Plan:
    """Read, validate and expand a sweep file; every member's scenario is checked (ScenarioError)."""
    spec, source = read_sweep(path, overrides)
    plan = Plan(spec, source)
    plan.validate()
    return plan
