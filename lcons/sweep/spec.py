"""The sweep file: its schema and reading, with every error one ``FILE:LINE: key: message`` line.

A sweep names a base scenario and says which scenario keys vary: ``set`` (fixed overrides),
``grid`` (a cartesian product), ``zip`` (keys that vary together) and ``monte_carlo`` (random
initial states, ``count`` per grid point). Keys are the scenario's key paths, as for ``--set``;
grid keys may also be ``monte_carlo.initial.*``, to sweep the random initial states' bounds.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal, Union

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..scenario.bounds import MAX_AGENTS, MAX_MEMBERS
from ..scenario.source import ScenarioError, Source, apply_override, load_source, parse_value, validate_model

#: the top-level keys of a sweep file (``--set`` on one of these edits the sweep, else the scenario)
SWEEP_KEYS = ("name", "description", "base", "set", "grid", "zip", "monte_carlo", "converged", "keep_traces")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)


class Linspace(_Strict):
    linspace: list[float] = Field(min_length=3, max_length=3)  #: start, stop (included), count


class Logspace(_Strict):
    logspace: list[float] = Field(min_length=3, max_length=3)  #: start, stop (both > 0, included), count: geometric


class Range(_Strict):
    range: list[float] = Field(min_length=3, max_length=3)  #: start, stop (excluded), step, as Python's range


Axis = Union[list[Any], Linspace, Logspace, Range]


class MonteCarloInitial(_Strict):
    """The distribution of each member's random initial states (``agents.initial: {random: ...}``)."""

    distribution: Literal["haar", "uniform_angle"] = "haar"  #: SO(3)
    max_angle_deg: float = Field(default=60.0, ge=0, le=180)  #: SO(3)
    max_omega_deg_s: float = Field(default=0.0, ge=0)  #: SO(3)
    max_position: float = Field(default=1.0, ge=0)  #: R^n
    max_velocity: float = Field(default=0.0, ge=0)  #: R^n


class MonteCarlo(_Strict):
    count: int = Field(ge=1, le=MAX_AGENTS)  #: members per grid point
    seed: int = Field(ge=0)
    initial: MonteCarloInitial = MonteCarloInitial()


class Converged(_Strict):
    """A member converged if its disagreement at ``t_final`` is below this (SO(3): deg; R^n: units)."""

    disagreement_deg: float | None = Field(default=None, gt=0)
    disagreement: float | None = Field(default=None, gt=0)


class SweepSpec(_Strict):
    name: str = Field(pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]*$", max_length=100)
    description: str = ""
    base: str  #: a scenario file, relative to the sweep file
    set: dict[str, Any] = {}
    grid: dict[str, Axis] = {}
    zip: dict[str, list[Any]] = {}
    monte_carlo: MonteCarlo | None = None
    converged: Converged = Converged()
    keep_traces: Union[bool, Literal["failed"]] = False


def axis_values(axis) -> list:
    """The values of a grid axis, in order (numbers as Python floats)."""
    if isinstance(axis, list):
        return list(axis)
    if isinstance(axis, Linspace):
        a, b, n = axis.linspace
        return [float(x) for x in np.linspace(a, b, int(n))]
    if isinstance(axis, Logspace):
        a, b, n = axis.logspace
        return [float(x) for x in np.geomspace(a, b, int(n))]
    start, stop, step = axis.range
    return [float(x) for x in np.arange(start, stop, step)]


def is_sweep_file(source: Source) -> bool:
    """A sweep names a ``base`` scenario; a scenario names its ``group``."""
    return isinstance(source.data, dict) and "base" in source.data and "group" not in source.data


#: sections whose keys are dotted scenario key paths
KEYED_SECTIONS = ("set", "grid", "zip")


def _set_entry(source: Source, section: str, key: str, text: str) -> None:
    """``--set SECTION.KEY=VALUE`` for a section keyed by scenario key paths; ``null`` removes the key."""
    source.data.setdefault(section, {})
    if not isinstance(source.data[section], dict):
        raise source.error((section,), f"{section} must be a mapping of scenario key paths to values")
    try:
        value = parse_value(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(source.file, None, f"{section}.{key}" if section != "set" else key,
                            f"value is not valid YAML ({exc})", from_override=True) from None
    if value is None and section in ("grid", "zip"):
        if key not in source.data[section]:
            raise ScenarioError(source.file, None, f"{section}.{key}",
                                f"no axis {key} in {section} to drop (axes: {', '.join(source.data[section]) or 'none'})",
                                from_override=True)
        source.data[section].pop(key)  # drop an axis
        return
    source.data[section][key] = value
    source.overridden.append((section, key))


def member_factors(spec: SweepSpec) -> list[tuple[str, int]]:
    """The factors of the member count, each with what it counts, without expanding any axis."""
    factors = []
    for key, axis in spec.grid.items():
        if isinstance(axis, list):
            n = len(axis)
        elif isinstance(axis, Range):
            start, stop, step = axis.range
            n = max(0, int(np.ceil((stop - start) / step)))
        else:
            n = int(axis_values_count(axis))
        factors.append((key, n))
    if spec.zip:
        factors.append(("zip", len(next(iter(spec.zip.values())))))
    if spec.monte_carlo is not None:
        factors.append(("Monte Carlo", spec.monte_carlo.count))
    return factors


def read_sweep(path: str | Path, overrides: list[str] = (), max_members: int = MAX_MEMBERS) -> tuple[SweepSpec, Source]:
    """Read and validate a sweep file; ``--set`` overrides edit the sweep or, for scenario keys, its ``set``;
    more than ``max_members`` members is an error."""
    source = load_source(path)
    for assignment in overrides:
        key = assignment.partition("=")[0].strip()
        if "=" not in assignment or not key:
            raise ScenarioError(source.file, None, assignment, "expected key.path=value", from_override=True)
        head, _, rest = key.partition(".")
        text = assignment.partition("=")[2]
        if head in KEYED_SECTIONS and rest:  # grid.controller.Kp: the axis "controller.Kp", not a nested key
            _set_entry(source, head, rest, text)
        elif head in SWEEP_KEYS:
            apply_override(source, assignment, lambda loc: True)
        else:  # a scenario key: one more fixed override, kept as the dotted key the sweep file uses
            _set_entry(source, "set", key, text)
    spec = validate_model(source, SweepSpec)
    for key, axis in spec.grid.items():
        if isinstance(axis, (Linspace, Logspace)):
            count = axis_values_count(axis)
            if count != int(count) or count < 1 or count > 1e6:
                raise source.error(("grid", key), f"[start, stop, count] needs a whole count from 1 to 10^6, got {count:g}")
        if isinstance(axis, Logspace) and min(axis.logspace[:2]) <= 0:
            raise source.error(("grid", key), "logspace endpoints must be positive")
        if isinstance(axis, Range):
            start, stop, step = axis.range
            if step == 0 or not np.isfinite((stop - start) / step):
                raise source.error(("grid", key), "range [start, stop, step] needs a finite, non-zero step")
            if abs((stop - start) / step) > 1e6:
                raise source.error(("grid", key), f"range [start, stop, step] gives {abs((stop - start) / step):.3g} values, "
                                                  "more than an axis may have (10^6)")
            if not axis_values(axis):
                raise source.error(("grid", key), "range [start, stop, step] gives no values")
        if isinstance(axis, list) and not axis:
            raise source.error(("grid", key), "an axis needs at least one value")
    lengths = {key: len(values) for key, values in spec.zip.items()}
    if len(set(lengths.values())) > 1:
        first = next(iter(lengths))
        other = next(k for k, n in lengths.items() if n != lengths[first])
        raise source.error(("zip", other),
                           f"zip keys vary together: {other} has {lengths[other]} values, {first} has {lengths[first]}")
    if any(n == 0 for n in lengths.values()):
        raise source.error(("zip",), "zip lists need at least one value")
    for where in ("grid", "zip"):
        for key in getattr(spec, where):
            if key in spec.set:
                raise source.error((where, key), f"{key} is also in set: a key is fixed or swept, not both")
    for where in ("grid", "zip"):
        for key in getattr(spec, where):
            if key.startswith("monte_carlo."):
                field = key[len("monte_carlo.initial."):] if key.startswith("monte_carlo.initial.") else None
                if spec.monte_carlo is None:
                    raise source.error((where, key), "sweeps the Monte Carlo initial states, but there is no monte_carlo section")
                if field not in MonteCarloInitial.model_fields:
                    raise source.error((where, key), f"not a Monte Carlo key: monte_carlo.initial takes "
                                                     f"{', '.join(MonteCarloInitial.model_fields)}")
                for value in (axis_values(getattr(spec, where)[key]) if where == "grid" else spec.zip[key]):
                    try:
                        MonteCarloInitial.model_validate({field: value})
                    except ValidationError as exc:
                        raise source.error((where, key), f"{value!r}: {exc.errors()[0]['msg']}") from None
    both = set(spec.grid) & set(spec.zip)
    if both:
        key = sorted(both)[0]
        raise source.error(("zip", key), f"{key} is both a grid axis and a zip key")
    if spec.converged.disagreement_deg is not None and spec.converged.disagreement is not None:
        raise source.error(("converged",), "give disagreement_deg (SO3) or disagreement (Rn), not both")
    factors = member_factors(spec)
    total = int(np.prod([n for _, n in factors], dtype=object)) if factors else 1
    if total > max_members:
        where = ("grid",) if spec.grid else ("zip",) if spec.zip else ("monte_carlo", "count")
        raise source.error(where, f"{total:,} members ({' x '.join(f'{n:,} {what}' for what, n in factors)}): more than "
                                  f"{max_members:,}; if you mean it, pass --max-members {total}")
    return spec, source


def axis_values_count(axis) -> int:
    return axis.linspace[2] if isinstance(axis, Linspace) else axis.logspace[2]


def base_path(spec: SweepSpec, source: Source) -> Path:
    """The base scenario's path: relative to the sweep file."""
    base = Path(spec.base)
    return (base if base.is_absolute() else Path(source.file).resolve().parent / base).resolve()
