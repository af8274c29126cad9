"""A sweep expanded into members: grid points (the product of the grid axes, times the zip rows),
each with ``monte_carlo.count`` random initial states, and how a member becomes a runnable problem.

Members are numbered in expansion order: grid axes in file order (the last varies fastest), then
the zip rows, then the Monte Carlo replicate. A grid point is built once (YAML, schema, graph
checks); its Monte Carlo members only draw their initial states (``lcons.sampling``) and replace
them in the built problem, so building costs per point, not per member. Replicate ``r`` draws
from the same seed at every grid point (common random numbers: points compare on the same
initial conditions).
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
import operator
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..sampling import member_seed, random_states, random_states_batch
from ..scenario.build import BuiltScenario, build, group_of, random_settings, scenario_yaml
from ..scenario.schema import schema_has_path
from ..scenario.source import ScenarioError, Source, load_source, set_value
from ..schedule import GraphSchedule
from ..simulate import Problem, resolve_backend
from .spec import SweepSpec, axis_values, base_path

#: grid keys under this prefix vary the Monte Carlo distribution, not a scenario key
MC_PREFIX = "monte_carlo.initial."
#: where a member's seed goes in the text its uid hashes (seeds are 32-bit: this is no seed)
_SEED_MARK = 987654321987654321987


@dataclass(frozen=True)
class Member:
    index: int  #: 0-based, expansion order
    point: int  #: grid point
    replicate: int  #: Monte Carlo replicate (0 without Monte Carlo)
    values: dict[str, Any]  #: swept key -> value at this member
    seed: int | None  #: the initial states' seed (Monte Carlo members)


def replicate_seed(seed: int, replicate: int) -> int:
    """The initial-state seed of Monte Carlo replicate ``replicate`` (a 32-bit integer)."""
    return int(np.random.SeedSequence([seed, replicate]).generate_state(1, np.uint32)[0])


def _key_loc(key: str) -> tuple:
    return tuple(int(p) if p.isdigit() else p for p in key.split("."))


#: grid points whose built scenario (and its text) a process keeps: a task's members are consecutive,
#: so a few points serve it, and a plan of 10^6 points does not keep 10^6 built scenarios (~40 KB each)
KEPT_POINTS = 64


class _Recent(OrderedDict):
    """A dictionary that keeps its KEPT_POINTS most recently used entries."""

    def get_or_make(self, key, make):
        if key in self:
            self.move_to_end(key)
            return self[key]
        value = self[key] = make()
        if len(self) > KEPT_POINTS:
            self.popitem(last=False)
        return value


#: plans of more grid points than this are validated by shape (:class:`Shapes`), not point by point
FULL_VALIDATION_POINTS = 4096


class Shapes:
    """A large plan's points by shape, so that none needs building to be checked or named.

    A *value axis* is a numeric grid axis whose values change the point's resolved scenario at its
    own key only: every one of its values is built once, beside point 0, and the resolved scenario
    compared with point 0's everywhere else. Every other axis (text, a zip, Monte Carlo keys, a
    number that changes other keys, as ``rtol`` changes the default ``atol``) shapes the point: one
    point per shape is built, its value axes at their first values. A point's resolved scenario is
    then its shape's with its values put in, as building it gives (tested on every point of
    plans of each kind). What is left unchecked is a combination of value-axis values that none
    makes invalid alone (a step longer than a delay, both swept): that member's build fails when it
    runs, and its row says why.
    """

    def __init__(self, plan: "Plan"):
        self.points = plan.points
        first = plan.point_dump(0)
        self.values: dict[int, tuple[tuple, list]] = {}  #: value axis -> (its key path, its values as dumped)
        base_digits, base_row = self.points.digits(0)
        for a, (key, values) in enumerate(plan.grid_axes):
            loc = _key_loc(key)
            if len(values) < 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values) \
                    or _dig(first, loc) is None:
                continue
            dumped, rest = [], _without(first, loc)  # point 0 less this key, once per axis
            for k in range(len(values)):
                digits = list(base_digits)
                digits[a] = k
                d = plan.point_dump(self.points.index(digits, base_row))
                if _dig(d, loc) is None or _without(d, loc) != rest:
                    break
                dumped.append(_dig(d, loc))
            else:
                self.values[a] = (loc, dumped)
        self._dumps: dict[tuple, dict] = {}
        for index in self._representatives():
            self._dumps[self._shape(index)] = plan.point_dump(index)

    def _shape(self, index: int) -> tuple:
        digits, row = self.points.digits(index)
        return tuple(0 if a in self.values else k for a, k in enumerate(digits)) + (row,)

    def _representatives(self):
        """One point per shape: the value axes at their first values."""
        axes = [range(1) if a in self.values else range(len(v)) for a, (_, v) in enumerate(self.points.grid_axes)]
        for digits in itertools.product(*axes):
            for row in range(len(self.points.zip_rows)):
                yield self.points.index(list(digits), row)

    def dump(self, index: int) -> dict:
        """Point ``index``'s resolved scenario: its shape's, with its value axes' values put in."""
        data = copy.deepcopy(self._dumps[self._shape(index)])
        digits, _ = self.points.digits(index)
        for a, (loc, dumped) in self.values.items():
            _dig(data, loc[:-1])[loc[-1]] = copy.deepcopy(dumped[digits[a]])
        return data


def _without(data: dict, loc: tuple) -> dict:
    """``data`` less the entry at key path ``loc``."""
    out = copy.deepcopy(data)
    parent = _dig(out, loc[:-1]) if len(loc) > 1 else out
    if isinstance(parent, dict):
        parent.pop(loc[-1], None)
    return out


class GridPoints(Sequence):
    """The grid points in order (the product of the grid axes, the last fastest, times the zip rows),
    each made from its index when asked for: a 1000 x 1000 grid is two lists of 1000 values, not
    10^6 dictionaries."""

    def __init__(self, grid_axes: list[tuple[str, list]], zip_keys: list[str], zip_rows: list[tuple]):
        self.grid_axes, self.zip_keys, self.zip_rows = grid_axes, zip_keys, zip_rows
        self._length = math.prod(len(values) for _, values in grid_axes) * len(zip_rows)

    def __len__(self) -> int:
        return self._length

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        index = operator.index(index)
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError(index)
        digits, row = self.digits(index)
        point = {key: values[k] for (key, values), k in zip(self.grid_axes, digits)}
        point.update(zip(self.zip_keys, self.zip_rows[row]))
        return point

    def digits(self, index: int) -> tuple[list[int], int]:
        """Point ``index`` as its value's position on each grid axis, and its zip row."""
        combo, row = divmod(index, len(self.zip_rows))
        digits = []
        for _, values in reversed(self.grid_axes):  # mixed radix, the last axis the fastest digit
            combo, k = divmod(combo, len(values))
            digits.append(k)
        return digits[::-1], row

    def index(self, digits: list[int], row: int) -> int:
        """The point at ``digits`` on the grid axes and zip row ``row`` (the inverse of :meth:`digits`)."""
        combo = 0
        for (_, values), k in zip(self.grid_axes, digits):
            combo = combo * len(values) + k
        return combo * len(self.zip_rows) + row

    def values(self, key: str) -> list:
        """The values ``key`` takes over the points (each once per axis entry; what kinds of value it takes)."""
        for name, values in self.grid_axes:
            if name == key:
                return list(values)
        return [row[self.zip_keys.index(key)] for row in self.zip_rows]


class Plan:
    """The expanded sweep: members, their scenarios, and the problems they run."""

    def __init__(self, spec: SweepSpec, source: Source):
        self.spec = spec
        self.sweep_file = source.file
        self.sweep_lines = source.lines
        self.sweep_overridden = {tuple(o) for o in source.overridden}  #: keys --set gave (errors name them)
        self.base_file = str(base_path(spec, source))
        try:
            base = load_source(self.base_file)
        except ScenarioError as exc:
            raise source.error(("base",), f"{self.base_file}: {exc.message}") from None
        self.base_data, self.base_lines = base.data, base.lines
        group = self._group_of(self.base_data)
        if group is not None:
            angular = group.parts.angular_distance
            wrong, right = ("disagreement", "disagreement_deg") if angular else ("disagreement_deg", "disagreement")
            if getattr(spec.converged, wrong) is not None:
                raise source.error(("converged", wrong), f"the base scenario is on {group.name}: give converged.{right}")
        self.grid_axes = [(key, axis_values(axis)) for key, axis in spec.grid.items()]
        self.zip_keys = list(spec.zip)
        self.points = GridPoints(self.grid_axes, self.zip_keys, list(zip(*spec.zip.values())) if spec.zip else [()])
        self.count = spec.monte_carlo.count if spec.monte_carlo is not None else 1
        self.axes = [k for k, _ in self.grid_axes] + self.zip_keys

    def __len__(self) -> int:
        return len(self.points) * self.count

    def axis_kind(self, key: str) -> str:
        """How a swept key's values go into the table: "bool", "number", "text" or "json" (anything else)."""
        values = self.points.values(key)
        if all(isinstance(v, bool) for v in values):
            return "bool"
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            return "number"
        if all(isinstance(v, str) for v in values):
            return "text"
        return "json"

    def member(self, index: int) -> Member:
        if not 0 <= index < len(self):
            raise IndexError(index)
        point, replicate = divmod(index, self.count)
        mc = self.spec.monte_carlo
        return Member(index, point, replicate, dict(self.points[point]),
                      None if mc is None else replicate_seed(mc.seed, replicate))

    def members(self):
        return (self.member(i) for i in range(len(self)))

    # -- scenarios -----------------------------------------------------------------------------
    def _initial_spec(self, point: dict, seed: int, data: dict) -> dict:
        mc = self.spec.monte_carlo.initial.model_dump()
        for key, value in point.items():
            if key.startswith(MC_PREFIX):
                mc[key[len(MC_PREFIX):]] = value
        group = self._group_of(data)
        # the keys the point's group draws with (a group that cannot be had: building the point says why)
        keep = group.parts.random_keys if group is not None else tuple(mc)
        return {"random": {"seed": seed, **{k: mc[k] for k in keep if k in mc}}}

    def _group_of(self, data: dict):
        """The group scenario ``data`` names, once per distinct ``group``/``dimension`` (None: none that
        can be had; building says why). Kept per process: a user's group is loaded, not pickled."""
        cache = self.__dict__.setdefault("_groups", {})
        if not isinstance(data, dict):
            return None
        key = json.dumps([data.get("group"), data.get("dimension")], sort_keys=True, default=str)
        if key not in cache:
            cache[key] = group_of(data, self.base_file)
        return cache[key]

    def point_source(self, point_index: int) -> Source:
        """The base scenario with the point's overrides (replicate 0's initial states for Monte Carlo)."""
        source = Source(file=self.base_file, data=copy.deepcopy(self.base_data), lines=self.base_lines)
        point = self.points[point_index]
        for key, value in list(self.spec.set.items()) + [(k, v) for k, v in point.items() if not k.startswith(MC_PREFIX)]:
            set_value(source, _key_loc(key), copy.deepcopy(value), schema_has_path)
        if self.spec.monte_carlo is not None:
            agents = source.data.get("agents") if isinstance(source.data.get("agents"), dict) else {}
            initial = agents.get("initial")
            count = agents.get("count") or (len(initial) if isinstance(initial, list) else None)
            set_value(source, ("agents", "count"), count, schema_has_path)
            initial = self._initial_spec(point, replicate_seed(self.spec.monte_carlo.seed, 0), source.data)
            set_value(source, ("agents", "initial"), initial,
                      schema_has_path)
        return source

    def build_point(self, point_index: int) -> BuiltScenario:
        """Build grid point ``point_index`` (once per process); a :class:`ScenarioError` names the
        sweep key and the values."""
        def make() -> BuiltScenario:
            try:
                return build(self.point_source(point_index))
            except ScenarioError as exc:
                raise self._member_error(point_index, exc) from None

        return self.__dict__.setdefault("_built", _Recent()).get_or_make(point_index, make)

    def batched_law(self, point_index: int, members: int, backend: str):
        """The point's law on ``members`` copies of its graph (what a batch runs on the compiled
        kernels), kept for the last batch size; None on numpy, where members are a leading axis."""
        if backend != "compiled":
            return None
        cache = self.__dict__.setdefault("_batched", {})
        key = (point_index, members)
        if key not in cache:
            cache.clear()  # batches of a task mostly share one size; keep one law, not one per point
            cache[key] = self.build_point(point_index).problem.law.copies(members)
        return cache[key]

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        # what stays in its process; workers build their own
        for cached in ("_built", "_dumped", "_batched", "_uid_text", "_classes", "_groups", "_shapes"):
            state.pop(cached, None)
        return state

    def _member_error(self, point_index: int, exc: ScenarioError) -> ScenarioError:
        point = self.points[point_index]
        member = point_index * self.count
        values = ", ".join(f"{k} = {v!r}" for k, v in point.items())
        where = f"member {member}" + (f" ({values})" if values else "")
        path = exc.path if isinstance(exc.path, str) else None
        for section in ("grid", "zip", "set"):
            for key in getattr(self.spec, section):
                if path is not None and (path == key or path.startswith(key + ".") or path.startswith(key + "[")):
                    if (section, key) in self.sweep_overridden:
                        return ScenarioError(self.sweep_file, None, f"{section}.{key}", f"{where}: {exc.message}",
                                             from_override=True)
                    return ScenarioError(self.sweep_file, self.sweep_lines.get((section, key)), f"{section}.{key}",
                                         f"{where}: {exc.message}")
        return ScenarioError(self.sweep_file, self.sweep_lines.get(("base",)), "base",
                             f"{where}: {exc}")

    def validate(self) -> None:
        """Build every grid point (which checks every member: Monte Carlo members differ only in seeds);
        past FULL_VALIDATION_POINTS points, one point per shape and each value of a value axis
        (:class:`Shapes`), which also gives every point's resolved scenario without building it."""
        if len(self.points) > FULL_VALIDATION_POINTS:
            self._shapes = Shapes(self)
            return
        for p in range(len(self.points)):
            self.build_point(p)

    def point_dump(self, point_index: int) -> dict:
        """Point ``point_index``'s resolved scenario as data (``model_dump``): its shape's, with its values
        put in, where the plan has shapes; else from building it."""
        shapes = self.__dict__.get("_shapes")
        if shapes is not None:
            return shapes.dump(point_index)
        return self.__dict__.setdefault("_dumped", _Recent()).get_or_make(
            point_index, lambda: self.build_point(point_index).scenario.model_dump(mode="json", exclude_none=True))

    # -- members -----------------------------------------------------------------------------------
    def backend(self, built: BuiltScenario) -> str:
        """What a member runs on: ``auto`` means the compiled kernels where the law has them (a
        sweep process loads them once for many members, so the short-run rule of ``lcons run``
        does not apply)."""
        if built.problem.loop is not None:
            return "numpy"  # real links and actuators (lcons.plant) run on numpy
        return resolve_backend(built.problem.law, built.scenario.integrator.backend)

    def member_scenario(self, member: Member, built: BuiltScenario) -> dict:
        """The member's resolved scenario (what ``lcons run`` of it reproduces), as data."""
        # the point's scenario as data, once: members differ in name and seed only
        dumped = self.__dict__.setdefault("_dumped", _Recent()).get_or_make(
            member.point, lambda: built.scenario.model_dump(mode="json", exclude_none=True))
        data = self._member_data(dumped, member)
        data["integrator"]["backend"] = self.backend(built)
        return data

    def _member_data(self, dumped: dict, member: Member) -> dict:
        """The point's resolved scenario ``dumped`` made the member's: its name and its seeds."""
        data = copy.deepcopy(dumped)
        data["name"] = f"{self.spec.name}-{member.index}"
        if member.seed is not None:
            data["agents"]["initial"]["random"]["seed"] = member.seed
            failures = data["graph"].get("failures")
            if failures is not None:  # so that lcons run of it draws the member's own failures
                failures["seed"] = member_seed(failures["seed"], member.seed)
            for path in MEMBER_SEEDS:  # and its own noise, jitter and random disturbances
                parent = _dig(data, path[:-1])
                if parent is not None and path[-1] in parent:
                    parent[path[-1]] = member_seed(parent[path[-1]], member.seed)
        return data

    def member_yaml(self, member: Member, built: BuiltScenario) -> str:
        return scenario_yaml(self.member_scenario(member, built))

    def uid(self, member: Member, built: BuiltScenario | None = None) -> str:
        """A hash of the member's resolved scenario, less its name: what decides its numbers (``built``:
        its point, if at hand; a plan with shapes needs none)."""
        def text() -> list[str]:  # the point's text, with a stand-in for the seed that members differ in
            marked = dataclasses.replace(member, seed=None if member.seed is None else _SEED_MARK)
            if built is not None and "_shapes" not in self.__dict__:
                dumped = built.scenario.model_dump(mode="json", exclude_none=True)
            else:
                dumped = self.point_dump(member.point)
            # the backend asked for (as dumped), not the one this process resolves (a worker without numba would differ)
            data = self._member_data(dumped, marked)
            data.pop("name")
            data.get("integrator", {}).pop("threads", None)  # the numbers are the same on any number of threads
            dumped = json.dumps(data, sort_keys=True, separators=(",", ":"), ensure_ascii=False)  # 30x faster than YAML
            return dumped.split(str(_SEED_MARK))

        parts = self.__dict__.setdefault("_uid_text", _Recent()).get_or_make(member.point, text)
        text = parts[0] if len(parts) == 1 else str(member.seed).join(parts)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def member_problem(self, member: Member, built: BuiltScenario) -> Problem:
        """The member's problem: the point's, with its own initial states (and, with random link
        failures, its own failure history, from the seeds ``(failures.seed, member seed)``) and the
        sweep's backend."""
        problem = dataclasses.replace(built.problem, backend=self.backend(built), threads=SWEEP_THREADS)
        if member.seed is None:
            return problem
        if problem.loop is not None and any(_dig(built.scenario.model_dump(), path) is not None for path in MEMBER_SEEDS):
            # the member's own noise, jitter or disturbance: its scenario built as lcons run builds it
            # (a member with a loop runs alone and takes seconds: building it is a small part of that)
            data = self.member_scenario(member, built)
            source = Source(file=self.base_file, data=data, lines=self.base_lines)
            return dataclasses.replace(build(source).problem, backend=self.backend(built), threads=SWEEP_THREADS)
        # the point's random spec (as the scenario builder reads it), with the member's seed
        settings = random_settings(built.scenario.agents.initial.random)
        g0, v0 = random_states(built.problem.law.group, built.problem.law.agents.n, member.seed, **settings)
        failures = built.scenario.graph.failures
        if failures is not None:
            schedule = GraphSchedule.link_failures(problem.law.graph, failures.rate_hz, failures.mean_outage_s,
                                                   member_seed(failures.seed, member.seed), problem.t0, problem.t_final)
            return dataclasses.replace(problem, g0=g0, v0=v0, schedule=schedule)
        return dataclasses.replace(problem, g0=g0, v0=v0)

    def member_states(self, members: list[Member], built: BuiltScenario) -> tuple[np.ndarray, np.ndarray]:
        """The initial states of Monte Carlo ``members`` of one point, ``(B, n, ...)``: each what
        :meth:`member_problem` gives it, drawn together."""
        settings = random_settings(built.scenario.agents.initial.random)
        law = built.problem.law
        return random_states_batch(law.group, law.agents.n, [m.seed for m in members], **settings)


#: the compiled kernels' threads in a sweep: one per worker, the workers are the parallelism
SWEEP_THREADS = 1


#: the seeds of a loop's random parts, which each Monte Carlo member draws for itself (as its failures)
MEMBER_SEEDS = (("communication", "noise", "seed"), ("communication", "jitter_seed"),
                ("disturbance", "torque", "random", "seed"), ("disturbance", "force", "random", "seed"))


def _dig(data, path: tuple):
    """``data[path[0]][path[1]]...``, or None where a key is missing."""
    for key in path:
        if not isinstance(data, dict) or data.get(key) is None:
            return None
        data = data[key]
    return data


def describe(plan: Plan) -> list[tuple[str, str]]:
    """Rows ``lcons validate SWEEP`` prints."""
    rows = [("sweep", f"{plan.spec.name}: {len(plan)} members ({len(plan.points)} grid points"
                      + (f" x {plan.count} Monte Carlo" if plan.spec.monte_carlo else "") + ")"),
            ("base", str(Path(plan.base_file)))]
    for key, values in plan.grid_axes:
        rows.append((f"grid {key}", f"{len(values)} values: {_short(values)}"))
    for key in plan.zip_keys:
        rows.append((f"zip {key}", f"{len(plan.spec.zip[key])} values: {_short(plan.spec.zip[key])}"))
    if plan.spec.monte_carlo is not None:
        mc = plan.spec.monte_carlo
        rows.append(("monte carlo", f"{mc.count} per point, seed {mc.seed}, {mc.initial.distribution} "
                                    f"up to {mc.initial.max_angle_deg:g} deg, |omega| <= {mc.initial.max_omega_deg_s:g} deg/s"))
    return rows


def _short(values: list) -> str:
    shown = ", ".join(f"{v:g}" if isinstance(v, float) else repr(v) for v in values[:6])
    return f"[{shown}{', ...' if len(values) > 6 else ''}]"


def default_directory(plan: Plan, root: Path = Path("results")) -> Path:
    """Where a sweep writes when no directory is given: ``results/sweeps/<name>``."""
    return root / "sweeps" / plan.spec.name


def member_rows(plan: Plan, indices=None):
    """``(member, uid, *axis values, seed)`` of the members ``indices`` (default: all), in order
    (what ``--dry-run`` lists)."""
    for m in (plan.member(i) for i in indices) if indices is not None else plan.members():
        yield (m.index, plan.uid(m), *(m.values[k] for k in plan.axes),
               m.seed if m.seed is not None else "")


#: ``--dry-run`` lists every member up to this many; past it, the first DRY_HEAD and the last DRY_TAIL
DRY_SCREEN, DRY_HEAD, DRY_TAIL = 40, 20, 5


def dry_run_indices(plan: Plan, every: bool = False) -> tuple[range | list[int], str | None]:
    """The members ``--dry-run`` lists, and the line that says which when not all."""
    n = len(plan)
    if every or n <= DRY_SCREEN:
        return range(n), None
    return [*range(DRY_HEAD), *range(n - DRY_TAIL, n)], (
        f"# {n:,} members; the first {DRY_HEAD} and the last {DRY_TAIL} are listed (--all lists every member)")
