"""Hostile and enormous inputs (issue #20): alias bombs, deep nesting, huge files, typo'd member
counts. Each is one line ``FILE:LINE: ...``, exit 2, in bounded memory (the subprocesses run under
an address-space limit of 1 GiB: today's failures needed 2-7 GB), never "internal error"."""

import resource
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from lcons.scenario.bounds import MAX_DEPTH, MAX_FILE_BYTES
from lcons.scenario.source import ScenarioError, check_bounds, parse_source

ROOT = Path(__file__).resolve().parent.parent

#: address space each command may use: importing lcons's numerics takes ~0.6 GiB of it
LIMIT = 1 << 30

SCENARIO_HEAD = "name: x\ngroup: SO3\nobjective: 1\n"


def _laughs(levels: int = 9) -> str:
    """Ten-fold aliases, ``levels`` deep: 10^levels values from a few hundred bytes."""
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


def _limited():
    resource.setrlimit(resource.RLIMIT_AS, (LIMIT, LIMIT))


def lcons(*args, cwd):
    return subprocess.run([sys.executable, "-m", "lcons", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          preexec_fn=_limited, timeout=120)


def _one_line(result, prefix: str) -> str:
    assert result.returncode == 2, (result.returncode, result.stderr[-2000:])
    assert result.stderr.count("\n") == 1 and result.stderr.startswith(prefix), result.stderr[-2000:]
    assert "internal error" not in result.stderr and result.stdout == ""
    return result.stderr.strip()


SWEEP_HEAD = "name: s\nbase: {base}\n"


def _cases(base):
    laughs = _laughs()
    return {
        # a5 (line 9: three lines of head, then a0 to a5) is the first to pass 10^6: a5 alone is 10^6 ones
        "laughs.yaml": (SCENARIO_HEAD + laughs, ":9: yaml: expands to more than 1,000,000 values"),
        "flow-deep.yaml": ("name: " + "[" * 100000 + "]" * 100000 + "\n", ":1: yaml: nested deeper than 64 levels"),
        "block-deep.yaml": (SCENARIO_HEAD + "".join("  " * k + f"k{k}:\n" for k in range(80)) + "  " * 80 + "1\n",
                            ":68: yaml: nested deeper than 64 levels"),  # level L opens on line L + 3: k(L-2)'s value
        "sweep-laughs.yaml": (SWEEP_HEAD.format(base=base) + laughs, ":8: yaml: expands to more than 1,000,000 values"),
        "typo.yaml": (SWEEP_HEAD.format(base=base) + "grid:\n  controller.Kp: {linspace: [1, 2, 100000]}\n"
                      "  controller.KD: {linspace: [1, 2, 100000]}\nmonte_carlo: {count: 1000, seed: 0}\n",
                      ":3: grid: 10,000,000,000,000 members (100,000 controller.Kp x 100,000 controller.KD x 1,000 "
                      "Monte Carlo): more than 10,000,000; if you mean it, pass --max-members 10000000000000"),
        "recursive.yaml": (SCENARIO_HEAD + "x: &a [1, [*a]]\n",
                           ":4: yaml: *a refers to the value it is part of (a recursive alias)"),
        "long-range.yaml": (SWEEP_HEAD.format(base=base) + "grid:\n  controller.Kp: {range: [0, 1.0e10, 1]}\n",
                            ":4: grid.controller.Kp: range [start, stop, step] gives 1e+10 values, more than an axis may have"),
    }


@pytest.mark.slow
@pytest.mark.subprocess
@pytest.mark.parametrize("name", ["laughs.yaml", "flow-deep.yaml", "block-deep.yaml", "sweep-laughs.yaml", "typo.yaml",
                                  "long-range.yaml", "recursive.yaml"])
def test_hostile_files_are_one_line_exit_2_in_bounded_memory(tmp_path, name):
    base = tmp_path / "base.yaml"
    base.write_text((ROOT / "configs" / "obj1.yaml").read_text())
    text, expected = _cases(base)[name]
    (tmp_path / name).write_text(text)
    commands = [("validate",), ("run",)] if "sweep" not in name and name not in ("typo.yaml", "long-range.yaml") else \
        [("validate",), ("sweep", "--dry-run")]
    for command in commands:
        line = _one_line(lcons(*command, name, cwd=tmp_path), name)
        assert expected in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["base.yaml", name])  # nothing written


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_file_past_the_size_bound_is_refused_before_it_is_read(tmp_path):
    big = tmp_path / "big.yaml"
    with open(big, "wb") as f:  # sparse: nothing is written, nothing need be read
        f.truncate(MAX_FILE_BYTES + 1)
    line = _one_line(lcons("validate", big.name, cwd=tmp_path), "big.yaml: ")
    assert line == f"big.yaml: {MAX_FILE_BYTES + 1:,} bytes: larger than a scenario or sweep file may be (16 MiB)"


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_file_without_an_end_is_read_no_further_than_the_bound(tmp_path):
    line = _one_line(lcons("validate", "/dev/zero", cwd=tmp_path), "/dev/zero: ")
    assert line == f"/dev/zero: over {MAX_FILE_BYTES:,} bytes: larger than a scenario or sweep file may be (16 MiB)"


@pytest.mark.slow
@pytest.mark.subprocess
def test_a_set_value_has_the_files_bounds(tmp_path):
    config = tmp_path / "obj1.yaml"
    config.write_text((ROOT / "configs" / "obj1.yaml").read_text())
    value = "[" * 70 + "]" * 70
    line = _one_line(lcons("validate", config.name, "--set", f"name={value}", cwd=tmp_path), "obj1.yaml: --set name: ")
    assert "nested deeper than 64 levels" in line


def test_the_max_members_ceiling_is_the_users_to_raise(tmp_path):
    from lcons.sweep.spec import read_sweep

    base = tmp_path / "base.yaml"
    base.write_text(SCENARIO_HEAD)
    sweep = tmp_path / "s.yaml"
    sweep.write_text(SWEEP_HEAD.format(base=base) + "grid:\n  controller.Kp: [1, 2, 3]\nmonte_carlo: {count: 4, seed: 0}\n")
    read_sweep(sweep, max_members=12)  # exactly the ceiling
    with pytest.raises(ScenarioError, match=r"s\.yaml:3: grid: 12 members \(3 controller\.Kp x 4 Monte Carlo\): more than 11;"):
        read_sweep(sweep, max_members=11)


# -- the bounds themselves, exactly -----------------------------------------------------------


def test_nesting_up_to_the_bound_is_read_and_one_more_level_is_refused():
    inside = MAX_DEPTH - 1  # the top-level mapping is the first level
    parse_source("name: " + "[" * inside + "]" * inside + "\n", "f.yaml")
    with pytest.raises(ScenarioError, match=r"^f\.yaml:1: yaml: nested deeper than 64 levels$"):
        parse_source("name: " + "[" * (inside + 1) + "]" * (inside + 1) + "\n", "f.yaml")


def test_alias_expansion_is_counted_exactly(monkeypatch):
    import lcons.scenario.bounds as bounds

    text = "a: &x [1, 2, 3]\nb: [*x, *x]\n"  # mapping 1, a 1, [1 2 3] 4, b 1, [..] 1, two aliases 4 each: 16
    monkeypatch.setattr(bounds, "MAX_NODES", 16)
    check_bounds(text, "f.yaml")
    assert yaml.safe_load(text) == {"a": [1, 2, 3], "b": [[1, 2, 3], [1, 2, 3]]}
    monkeypatch.setattr(bounds, "MAX_NODES", 15)
    with pytest.raises(ScenarioError, match=r"^f\.yaml:2: yaml: expands to more than 15 values"):
        check_bounds(text, "f.yaml")


def test_a_real_scenario_is_far_inside_the_bounds():
    from lcons.scenario.source import load_source

    root = ROOT
    for path in sorted((root / "configs").rglob("*.yaml")):
        load_source(path)  # raises if any bound were too tight for what lcons ships
