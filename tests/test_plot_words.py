"""Sweep figures read like a paper's: axes in words with units, log axes for logspace grids,
legends that name laws (with their source) and groups (as written in papers)."""

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
import yaml

from lcons.plot.sweep import LABELS, axis_figure, comparison_figure, label, value_words
from lcons.sweep.spec import axis_values

ROOT = Path(__file__).resolve().parent.parent


def _swept_keys():
    for path in sorted((ROOT / "configs" / "sweeps").glob("*.yaml")):
        spec = yaml.safe_load(path.read_text())
        yield from (spec.get("grid") or {})
        yield from (spec.get("zip") or {})


@pytest.mark.parametrize("key", sorted(set(_swept_keys())))
def test_every_shipped_sweep_axis_is_labelled_in_words(key):
    words = label(key)
    assert "." not in words.replace("...", "") and "_" not in words.replace("$K_p$", "").replace("$K_D$", ""), words


@pytest.mark.parametrize("key, words", [
    ("monte_carlo.initial.max_position", "max position"),
    ("graph.failures.mean_outage_s", "mean outage [s]"),
    ("agents.initial.spin_deg_s", "spin [deg/s]"),
    ("reference.omega_rad_s", "omega [rad/s]"),
    ("x.rate_hz", "rate [Hz]"),
    ("controller.Kp", "$K_p$"),
])
def test_keys_without_a_label_are_words_with_the_unit_their_name_ends_in(key, words):
    assert label(key) == words


def test_labels_have_units_in_brackets_where_a_unit_applies():
    for key, words in LABELS.items():
        if key.endswith(("_deg", "_s", "_m", "_hz", "_deg_s", "_m_s")) or key == "integrator.dt":
            assert words.endswith("]"), (key, words)


@pytest.mark.parametrize("key, value, words", [
    ("controller.law", "paper", "paper (CDC 2025)"),
    ("controller.law", "chordal", "chordal (Sarlette et al. 2009)"),
    ("controller.law", "geodesic", "geodesic (Tron et al. 2013)"),
    ("controller.law", "quaternion", "quaternion (Ren 2007)"),
    ("controller.law", "mylaws.py:Damped", "Damped"),
    ("group", "SO3", "SO(3)"),
    ("group", "SE2", "SE(2)"),
    ("group", "Rn", "Rn"),  # its dimension is another key
    ("controller.Kp", 0.25, "0.25"),
    ("graph.kind", "path", "path"),
])
def test_legends_name_laws_and_groups(key, value, words):
    assert value_words(key, value) == words


def _table(axis, values, laws=("paper",)):
    rows = [dict(member=k, **{axis: v, "controller.law": law}, converged=True, certified=False, settle_time_s=1.0 + v,
                 peak_torque=2.0, initial_spread_deg=10.0)
            for k, (law, v) in enumerate((law, v) for law in laws for v in values)]
    return pd.DataFrame(rows)


@pytest.mark.parametrize("grid, log", [
    ({"logspace": [0.1, 1.0, 5]}, True),  # 10x: only its spacing asks for a log axis
    ({"linspace": [0.1, 0.5, 5]}, False),
    ([0.1, 0.2, 0.3], False),
    ([1.0, 2.0, 100.0], True),  # not geometric, but wider than 30x
])
def test_logspace_grids_are_drawn_on_log_axes(grid, log):
    from lcons.sweep.spec import Linspace, Logspace

    values = axis_values({"logspace": Logspace, "linspace": Linspace}[next(iter(grid))](**grid)
                         if isinstance(grid, dict) else grid)
    table = _table("communication.delay.seconds", values)
    for monte_carlo in (False, True):
        fig = axis_figure(table, "communication.delay.seconds", monte_carlo)
        assert fig.axes[-1 if monte_carlo else 0].get_xscale() == ("log" if log else "linear")
        plt.close(fig)
    fig = comparison_figure(_table("communication.delay.seconds", values, ("paper", "chordal")), ["controller.law"],
                            "communication.delay.seconds", True)
    assert fig.axes[-1].get_xscale() == ("log" if log else "linear")
    legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert legend == ["paper (CDC 2025)", "chordal (Sarlette et al. 2009)"]
    assert fig.axes[0].get_legend().get_title().get_text() == "law"
    assert fig.axes[-1].get_xlabel() == "communication delay [s]"
    plt.close(fig)
    assert np.all(np.diff(values) > 0)
