"""Scenario files: the YAML schema, reading with line numbers, and building a runnable problem.

Names load on first use, so that reading a file (``source``) and refusing a bad one does not wait
for the numerics that building imports (~0.7 s). The function ``build`` is
``lcons.scenario.build.build``: ``lcons.scenario.build`` is its module.
"""

import importlib

_HOMES = {
    "BuiltScenario": "build", "load_scenario": "build", "resolved_yaml": "build",
    "Scenario": "schema",
    "ScenarioError": "source", "load_source": "source", "parse_source": "source",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    if name in _HOMES:
        return getattr(importlib.import_module(f".{_HOMES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
