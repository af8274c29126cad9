"""Reading a scenario file: YAML data with the line of every key, ``--set`` overrides, one-line errors.

Every problem with a scenario is a :class:`ScenarioError` whose text is
``FILE:LINE: key.path: message`` (or ``FILE: --set key.path: message`` for an override), so the
command line can print it as it is and exit 2.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from . import bounds

Loc = tuple[Any, ...]


def format_path(loc: Loc) -> str:
    """``("agents", "initial", 2, "euler_deg")`` -> ``agents.initial[2].euler_deg``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out or "(top level)"


class ScenarioError(Exception):
    """A bad scenario: where (file, line, key path) and what is wrong, as one line."""

    def __init__(self, file: str, line: int | None, loc: Loc | str | None, message: str, from_override: bool = False):
        self.file, self.line, self.message, self.from_override = file, line, message, from_override
        self.path = loc if isinstance(loc, str) or loc is None else format_path(loc)
        super().__init__(str(self))

    def __str__(self) -> str:
        if self.from_override:
            return _one_line(f"{self.file}: --set {self.path}: {self.message}")
        where = f"{self.file}:{self.line}" if self.line is not None else self.file
        return _one_line(f"{where}: {self.message}" if self.path is None else f"{where}: {self.path}: {self.message}")


#: line breaks and other control characters, which a key or value quoted in a message may contain
_CONTROL = re.compile(r"[\x00-\x1f\x7f\x85\u2028\u2029]")


def _one_line(text: str) -> str:
    """The message with control characters escaped (``\\n``), so it stays one line."""
    return _CONTROL.sub(lambda m: repr(m.group())[1:-1], text)


@dataclass
class Source:
    """Parsed scenario data, the line of each key path, and which paths came from ``--set``."""

    file: str
    data: dict
    lines: dict[Loc, int]
    overridden: list[Loc] = field(default_factory=list)

    def line_of(self, loc: Loc) -> int | None:
        """Line of the longest prefix of ``loc`` that the file has (a missing key: its parent)."""
        loc = tuple(loc)
        while loc:
            if loc in self.lines:
                return self.lines[loc]
            loc = loc[:-1]
        return self.lines.get((), 1) if self.lines else None  # data given as a mapping (the Python API) has no lines

    def error(self, loc: Loc, message: str) -> ScenarioError:
        """The error for ``loc``, attributed to an override when one set or contains it."""
        loc = tuple(loc)
        for o in self.overridden:
            if loc[: len(o)] == o:
                return ScenarioError(self.file, None, loc, message, from_override=True)
        return ScenarioError(self.file, self.line_of(loc), loc, message)


def _line_map(node: yaml.Node, loc: Loc, out: dict[Loc, int]) -> None:
    out[loc] = node.start_mark.line + 1
    if isinstance(node, yaml.MappingNode):
        for key, value in node.value:
            k = key.value
            out[loc + (k,)] = key.start_mark.line + 1
            _line_map(value, loc + (k,), out)
            out[loc + (k,)] = key.start_mark.line + 1  # the key's line, not its value's
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _line_map(item, loc + (i,), out)


class _UniqueKeyLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first on line {seen[key]})", key_node.start_mark
            )
        seen[key] = key_node.start_mark.line + 1
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)

# YAML 1.1 (PyYAML) reads 1e-3 as a string: it wants a dot in the mantissa. Scenario files are
# full of such numbers, so read them as YAML 1.2 does.
_FLOAT_12 = re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)(?:[eE][-+]?[0-9]+)?$"
                       r"|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$")
_UniqueKeyLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag != "tag:yaml.org,2002:float"]
    for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_UniqueKeyLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12, list("-+0123456789."))


def _yaml_error(file: str, exc: yaml.YAMLError) -> ScenarioError:
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    return ScenarioError(file, mark.line + 1 if mark else None, "yaml", f"syntax error: {problem}")


class _Unbounded(yaml.YAMLError):
    """YAML that asks more of the reader than the bounds allow."""

    def __init__(self, line: int, problem: str):
        super().__init__(problem)
        self.line, self.problem = line, problem


def check_bounds(text: str, file: str) -> None:
    """Refuse ``text`` whose nesting or alias expansion exceeds the bounds (ScenarioError)."""
    try:
        _check_events(text)
    except _Unbounded as exc:
        raise ScenarioError(file, exc.line, "yaml", exc.problem) from None
    except yaml.YAMLError as exc:
        raise _yaml_error(file, exc) from None


def _check_events(text: str) -> None:
    """Count nesting and alias expansion from the parser's events (one pass, no recursion, one
    number per anchor), before anything builds the data; raises :class:`_Unbounded`."""
    expanded = 0
    open_at: list[tuple[str | None, int]] = []  #: per open collection: its anchor, the count when it opened
    anchors: dict[str, int] = {}  #: anchor -> nodes its value expands to
    for event in yaml.parse(text, Loader=_UniqueKeyLoader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            open_at.append((event.anchor, expanded))
            expanded += 1
            if len(open_at) > bounds.MAX_DEPTH:
                raise _Unbounded(event.start_mark.line + 1, f"nested deeper than {bounds.MAX_DEPTH} levels")
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            anchor, start = open_at.pop()
            if anchor is not None:
                anchors[anchor] = expanded - start
        elif isinstance(event, yaml.ScalarEvent):
            expanded += 1
            if event.anchor is not None:
                anchors[event.anchor] = 1
        elif isinstance(event, yaml.AliasEvent):
            if any(anchor == event.anchor for anchor, _ in open_at):  # inside its own anchor: expands without end
                raise _Unbounded(event.start_mark.line + 1, f"*{event.anchor} refers to the value it is part of "
                                                            "(a recursive alias)")
            expanded += anchors.get(event.anchor, 1)
        if expanded > bounds.MAX_NODES:
            raise _Unbounded(event.start_mark.line + 1,
                             f"expands to more than {bounds.MAX_NODES:,} values (aliases: *name repeats &name's value)")


def load_source(path: str | Path) -> Source:
    """Parse ``path`` into data and a line map; errors are :class:`ScenarioError`."""
    file = str(path)

    def too_large(size: str) -> ScenarioError:
        return ScenarioError(file, None, None, f"{size} bytes: larger than a scenario or sweep file may be "
                                               f"({bounds.MAX_FILE_BYTES // 2**20} MiB)")

    try:
        size = Path(path).stat().st_size
        if size > bounds.MAX_FILE_BYTES:  # said from its size, unread
            raise too_large(f"{size:,}")
        with open(path, "rb") as f:  # and read no further than the bound: /dev/zero, a pipe, a growing file
            raw = f.read(bounds.MAX_FILE_BYTES + 1)
        if len(raw) > bounds.MAX_FILE_BYTES:
            raise too_large(f"over {bounds.MAX_FILE_BYTES:,}")
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise ScenarioError(file, None, None, "no such file") from None
    except (IsADirectoryError, PermissionError, UnicodeDecodeError) as exc:
        raise ScenarioError(file, None, None, f"cannot read: {exc.__class__.__name__}") from None
    return parse_source(text, file)


def parse_source(text: str, file: str = "<string>") -> Source:
    """Like :func:`load_source`, from text."""
    check_bounds(text, file)
    try:
        node = yaml.compose(text, Loader=_UniqueKeyLoader)
        data = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as exc:
        raise _yaml_error(file, exc) from None
    if node is None or not isinstance(data, dict):
        raise ScenarioError(file, 1, "(top level)", "a scenario is a YAML mapping of keys (name, group, objective, ...)")
    lines: dict[Loc, int] = {}
    _line_map(node, (), lines)
    return Source(file=file, data=data, lines=lines)


# -- schema errors as file lines ----------------------------------------------------------------


def _clean_loc(data, loc: tuple) -> tuple:
    """The real key path of a pydantic error location (without the union and tag names it adds)."""
    out, node = [], data
    for i, part in enumerate(loc):
        if isinstance(node, dict) and isinstance(part, str):
            if part in node:
                out.append(part)
                node = node[part]
            elif i == len(loc) - 1:  # a missing or an unknown key
                out.append(part)
        elif isinstance(node, list) and isinstance(part, int) and part < len(node):
            out.append(part)
            node = node[part]
    return tuple(out)


#: what the mapping branch of a union says of a name
_OTHER_BRANCH = ("model_type", "dict_type", "model_attributes_type")


def _message(err: dict) -> str:
    kind, msg = err["type"], err["msg"]
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required key is missing"
    if "input" in err and kind not in ("missing",):
        shown = repr(err["input"])
        if len(shown) > 40:
            shown = shown[:37] + "..."
        return f"{msg[0].lower()}{msg[1:]} (got {shown})"
    return msg


def validate_model(source: Source, model):
    """``model.model_validate(source.data)``; the most specific error as one :class:`ScenarioError`."""
    try:
        return model.model_validate(source.data)
    except ValidationError as exc:
        errors = exc.errors()
        # Report the most specific error: the one with the deepest real location.
        cleaned = [(_clean_loc(source.data, tuple(e["loc"])), e) for e in errors]
        # a union of names and a mapping ({python: ...}): a name that is not one is one problem, not
        # also "not a mapping" (that branch's complaint at the same key)
        named = {loc for loc, e in cleaned if e["type"] == "literal_error"}
        cleaned = [(loc, e) for loc, e in cleaned if not (loc in named and e["type"] in _OTHER_BRANCH)]
        errors = [e for _, e in cleaned]
        loc, err = max(cleaned, key=lambda c: len(c[0]))
        error = source.error(loc, _message(err))
        if len(errors) > 1:
            error.message += f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})"
        raise error from None


def _parse_key_path(text: str) -> Loc:
    parts: list[Any] = []
    for piece in text.split("."):
        if not piece:
            raise ValueError("empty key in the path")
        parts.append(int(piece) if piece.isdigit() else piece)
    return tuple(parts)


def parse_value(raw: str):
    """A value written as YAML (``--set`` values), read as scenario files are, within the same
    bounds; raises yaml.YAMLError."""
    _check_events(raw)
    return yaml.load(raw, Loader=_UniqueKeyLoader)


def apply_override(source: Source, assignment: str, is_known: "callable") -> None:
    """Apply ``key.path=value`` (value parsed as YAML) to ``source``.

    ``is_known(loc)`` says whether the schema has that key path; an unknown one is an error,
    even if the file does not set it (a typo must not pass silently).
    """
    if "=" not in assignment:
        raise ScenarioError(source.file, None, assignment, "expected key.path=value", from_override=True)
    key, _, raw = assignment.partition("=")
    key = key.strip()
    try:
        value = parse_value(raw)
    except yaml.YAMLError as exc:
        raise ScenarioError(source.file, None, key, f"value is not valid YAML ({getattr(exc, 'problem', exc)})",
                            from_override=True) from None
    apply_value(source, key, value, is_known)


def apply_value(source: Source, key: str, value, is_known: "callable") -> None:
    """Set ``key.path`` of ``source`` to the value itself (the Python API's ``set={key: value}``)."""
    try:
        loc = _parse_key_path(key.strip())
    except ValueError as exc:
        raise ScenarioError(source.file, None, key, str(exc), from_override=True) from None
    set_value(source, loc, value, is_known)


def set_value(source: Source, loc: Loc, value, is_known: "callable") -> None:
    """Set key path ``loc`` of ``source`` to ``value``, creating mappings on the way; recorded as an override."""
    key = ".".join(str(p) for p in loc)
    if not is_known(loc):
        raise ScenarioError(source.file, None, key, "no such key in the scenario schema", from_override=True)
    node: Any = source.data
    for i, part in enumerate(loc[:-1]):
        nxt = loc[i + 1]
        if isinstance(node, dict):
            if part not in node or node[part] is None:
                node[part] = [] if isinstance(nxt, int) else {}
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int):
            if part >= len(node):
                raise ScenarioError(
                    source.file, None, key,
                    f"index {part} is out of range ({format_path(loc[:i])} has {len(node)} entries)", from_override=True,
                )
            node = node[part]
        else:
            raise ScenarioError(source.file, None, key, f"cannot set inside {format_path(loc[: i + 1])}", from_override=True)
    last = loc[-1]
    if isinstance(node, dict):
        node[last] = value
    elif isinstance(node, list) and isinstance(last, int) and last < len(node):
        node[last] = value
    else:
        size = f" ({format_path(loc[:-1])} has {len(node)} entries)" if isinstance(node, list) else ""
        raise ScenarioError(source.file, None, key, f"index {last} is out of range{size}", from_override=True)
    source.overridden.append(loc)
