"""Scenario files: the YAML schema, reading with line numbers, and building a runnable problem."""

from .build import BuiltScenario, build, load_scenario, resolved_yaml
from .schema import Scenario
from .source import ScenarioError, load_source, parse_source

__all__ = ["BuiltScenario", "Scenario", "ScenarioError", "build", "load_scenario", "load_source", "parse_source", "resolved_yaml"]
