"""Graph schedules (lcons.schedule): segments, topologies, connectivity per segment and jointly,
and random link failures against the two-state Markov process they claim to be."""

import numpy as np
import pytest

from lcons import graphs
from lcons.graphs import CommunicationGraph
from lcons.schedule import GraphSchedule


def path_broken(n=4, at=1):
    """The path 0-1-2-3 with the link (at, at + 1) missing."""
    return CommunicationGraph.undirected(n, [(i, i + 1) for i in range(n - 1) if i != at])


def test_piecewise_segments_topologies_and_lookup():
    P = graphs.path(4)
    s = GraphSchedule.piecewise([(0.0, P), (1.0, path_broken()), (2.0, path_broken()), (3.0, P)])
    # equal neighbours merge; the path appears twice but is one topology (built once)
    np.testing.assert_array_equal(s.starts, [0.0, 1.0, 3.0])
    assert s.n_segments == 3 and s.n_topologies == 2
    np.testing.assert_array_equal(s.topology_of, [0, 1, 0])
    np.testing.assert_array_equal(s.switch_times(), [1.0, 3.0])
    assert s.graph(0) is s.graph_at(3.5) and s.graph_at(0.99) is s.graph(0)
    assert s.segment_at(1.0) == 1 and s.segment_at(0.999999) == 0  # right-continuous
    np.testing.assert_array_equal(s.graph_at(1.5).edges(), path_broken().edges())
    np.testing.assert_array_equal(s.union().edges(), P.edges())
    np.testing.assert_allclose(s.up_fraction(4.0), [1.0, 0.5, 1.0])  # link (1, 2) down on [1, 3)


def test_periodic_switching():
    A, B = graphs.path(4), graphs.star(4)
    s = GraphSchedule.periodic([A, B], 0.5, 0.0, 2.2)
    np.testing.assert_allclose(s.starts, [0.0, 0.5, 1.0, 1.5, 2.0])
    np.testing.assert_array_equal(s.topology_of, [0, 1, 0, 1, 0])
    np.testing.assert_array_equal(s.graph_at(0.75).edges(), B.edges())


def test_check_reports_each_segment_and_joint_connectivity():
    s = GraphSchedule.piecewise([(0.0, graphs.path(4)), (1.0, path_broken()), (2.0, path_broken(at=0))])
    c = s.check(3.0)
    assert [seg.connected for seg in c.segments] == [True, False, False]
    assert [seg.active_links for seg in c.segments] == [3, 2, 2]
    assert (c.segments[1].start, c.segments[1].end) == (1.0, 2.0) and c.segments[2].end == 3.0
    assert c.jointly_connected  # each later segment is broken, their union is not
    never = GraphSchedule.piecewise([(0.0, path_broken()), (1.0, path_broken(at=1))])
    assert not never.check(2.0).jointly_connected
    # directed: who cannot be reached from the reference (node 4)
    tree = graphs.path(4, directed=True)
    cut = CommunicationGraph.directed_from_arcs(4, [(4, 0), (0, 1), (2, 3)])
    d = GraphSchedule.piecewise([(0.0, tree), (1.0, cut)]).check(2.0)
    assert d.segments[0].unreached == () and d.segments[1].unreached == (2, 3)


def test_schedules_refuse_mixed_graphs_and_unordered_times():
    with pytest.raises(ValueError, match="same agents"):
        GraphSchedule.piecewise([(0.0, graphs.path(4)), (1.0, graphs.path(5))])
    with pytest.raises(ValueError, match="increasing"):
        GraphSchedule.piecewise([(0.0, graphs.path(4)), (0.0, graphs.star(4))])


def test_link_failures_are_reproducible_and_start_intact():
    base = graphs.random_tree(12, seed=2)
    a = GraphSchedule.link_failures(base, 0.3, 0.5, seed=9, t0=0.0, t_final=50.0)
    b = GraphSchedule.link_failures(base, 0.3, 0.5, seed=9, t0=0.0, t_final=50.0)
    c = GraphSchedule.link_failures(base, 0.3, 0.5, seed=10, t0=0.0, t_final=50.0)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.masks, b.masks)
    assert not np.array_equal(a.starts[: min(a.n_segments, c.n_segments)], c.starts[: min(a.n_segments, c.n_segments)])
    assert a.masks[0].all() and a.n_segments > 20
    # a longer run extends each link's history without changing its start
    longer = GraphSchedule.link_failures(base, 0.3, 0.5, seed=9, t0=0.0, t_final=80.0)
    np.testing.assert_array_equal(longer.starts[: a.n_segments], a.starts)
    assert GraphSchedule.link_failures(base, 0.0, 0.5, seed=9, t0=0.0, t_final=50.0).n_segments == 1


def test_lookups_at_many_times_are_the_lookups_at_each():
    """segments_at, topologies_at and active_links_at (a chunk of records at once) give what
    segment_at, topology_at and active_links give at each time: at the switches themselves
    (right-continuous), an ulp either side, before the first segment, past the last, float32 times."""
    from pathlib import Path

    from lcons.scenario.build import load_scenario

    problem = load_scenario(Path(__file__).parent.parent / "configs" / "obj1.yaml", [
        "graph.failures={rate_hz: 1.0, mean_outage_s: 0.5, seed: 3}", "integrator.t_final=20"]).problem
    schedule, switched = problem.schedule, problem.switched
    starts = schedule.starts
    assert schedule.n_segments > 20 and schedule.n_topologies > 4
    times = np.concatenate([starts, np.nextafter(starts, -np.inf), np.nextafter(starts, np.inf), [-1.0, 25.0],
                            np.random.default_rng(0).uniform(0.0, 20.0, 200)])
    segments = schedule.segments_at(times)
    assert segments.tolist() == [schedule.segment_at(t) for t in times]
    float32 = times.astype(np.float32)
    assert schedule.segments_at(float32).tolist() == [schedule.segment_at(t) for t in float32]
    assert switched.topologies_at(times).tolist() == [switched.topology_at(t) for t in times]
    assert switched.active_links_at(times).tolist() == [switched.active_links(t) for t in times]


def test_link_failures_match_the_two_state_markov_process():
    """Up -> down at rate lam, down -> up at mu = 1 / mean outage: stationary fraction up
    p = 1 / (1 + lam * mean_outage). The time average over T of one link has variance
    2 p (1 - p) / ((lam + mu) T) (its autocovariance is p (1 - p) exp(-(lam + mu) tau)); links
    are independent, and starting up biases the average by (1 - p) / ((lam + mu) T). The bounds
    are 4 standard deviations (a false alarm about once in 16,000 seeds; this seed is fixed)."""
    lam, outage, T, L = 0.5, 0.4, 2000.0, 20
    mu = 1.0 / outage
    p = 1.0 / (1.0 + lam * outage)
    base = graphs.path(L + 1)
    s = GraphSchedule.link_failures(base, lam, outage, seed=3, t0=0.0, t_final=T)
    frac = s.up_fraction(T)
    bias = (1 - p) / ((lam + mu) * T)
    sigma_link = np.sqrt(2 * p * (1 - p) / ((lam + mu) * T))
    assert abs(frac.mean() - (p + bias)) <= 4 * sigma_link / np.sqrt(L)
    assert np.all(np.abs(frac - (p + bias)) <= 4.5 * sigma_link)  # each link alone, 20 tries
    # holding times: exponential with means 1 / lam (up) and the mean outage (down)
    iv = s.up_intervals(T)
    gaps, ups = [], []
    for l in range(L):
        rows = iv[iv[:, 0] == l]
        gaps.append(rows[1:, 1] - rows[:-1, 2])
        ups.append((rows[:-1, 2] - rows[:-1, 1]))  # the last up interval is cut by T
    gaps, ups = np.concatenate(gaps), np.concatenate(ups)
    assert abs(gaps.mean() - outage) <= 4 * outage / np.sqrt(gaps.size)
    assert abs(ups.mean() - 1 / lam) <= 4 * (1 / lam) / np.sqrt(ups.size)


def test_up_intervals_reconstruct_the_schedule():
    base = graphs.star(6)
    s = GraphSchedule.link_failures(base, 0.4, 0.7, seed=1, t0=0.0, t_final=30.0)
    iv = s.up_intervals(30.0)
    mids = 0.5 * (s.segment_bounds(30.0)[:, 0] + s.segment_bounds(30.0)[:, 1])
    for k, t in enumerate(mids):
        up = {int(l) for l, a, b in iv if a <= t < b}
        assert up == set(np.flatnonzero(s.masks[k]).tolist())
    np.testing.assert_allclose(
        [iv[iv[:, 0] == l][:, 2].sum() - iv[iv[:, 0] == l][:, 1].sum() for l in range(5)], s.up_fraction(30.0) * 30.0)
