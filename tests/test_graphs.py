"""Graphs: builders, the edge-list convention, checks as data, generations, Laplacian pseudo-inverse."""

import networkx as nx
import numpy as np
import pytest

from lcons import graphs
from lcons.graphs import CommunicationGraph
from lcons.objectives.laplacian import LaplacianPseudoInverse


def test_undirected_edges_hold_both_directions():
    g = graphs.path(3)
    assert g.edges().tolist() == [[0, 1], [1, 0], [1, 2], [2, 1]]
    np.testing.assert_array_equal(g.degree, [1, 2, 1])
    assert not g.directed and g.reference is None


def test_directed_arcs_mean_b_receives_from_a():
    # the paper's §V.2 graph r->1, 1->2, 1->3, 3->4 in 0-based agents, reference = 4
    g = CommunicationGraph.directed_from_arcs(4, [(4, 0), (0, 1), (0, 2), (2, 3)])
    assert sorted(map(tuple, g.edges().tolist())) == [(0, 4), (1, 0), (2, 0), (3, 2)]
    np.testing.assert_array_equal(g.degree, [1, 1, 1, 1])
    assert [a.tolist() for a in g.generations] == [[0], [1, 2], [3]]
    check = g.check(3)
    assert check.tree and check.connected and check.theorem == "Theorem 3" and check.problems == ()


TREE_BUILDERS = {
    "path": lambda n, directed: graphs.path(n, directed=directed),
    "star": lambda n, directed: graphs.star(n, directed=directed),
    "random-tree": lambda n, directed: graphs.random_tree(n, seed=3, directed=directed),
}


@pytest.mark.parametrize("builder", TREE_BUILDERS.values(), ids=TREE_BUILDERS.keys())
@pytest.mark.parametrize("n", [1, 2, 7, 40])
def test_tree_builders_give_trees_in_both_forms(builder, n):
    g = builder(n, False)
    assert g.n_edges == 2 * (n - 1)
    c = g.check(2)
    assert c.tree and c.connected and c.theorem == "Theorem 2"
    assert g.check(1).theorem == "Theorem 1"
    d = builder(n, True)
    assert d.n_edges == n
    dc = d.check(3)
    assert dc.tree and dc.theorem == "Theorem 3" and set(dc.in_degrees) == {1}
    # the directed form is the undirected tree oriented away from the reference
    und = {frozenset(e) for e in g.edges().tolist()}
    assert {frozenset(e) for e in d.edges().tolist() if d.n_agents not in e} == und


def test_random_tree_is_seeded_and_varies():
    a, b, c = graphs.random_tree(30, 1), graphs.random_tree(30, 1), graphs.random_tree(30, 2)
    np.testing.assert_array_equal(a.edges(), b.edges())
    assert not np.array_equal(a.edges(), c.edges())
    assert nx.is_tree(a.to_networkx())


def test_graphs_outside_the_theorems_run_with_a_reason():
    c = graphs.complete(4).check(2)
    assert c.connected and not c.tree and c.theorem is None and c.runnable
    assert "Theorem 2 needs an undirected connected tree" in c.problems


def test_disconnected_and_unreachable_graphs_are_not_runnable():
    c = CommunicationGraph.undirected(4, [(0, 1), (2, 3)]).check(1)
    assert not c.connected and not c.runnable and "not connected" in c.problems[0]
    d = CommunicationGraph.directed_from_arcs(3, [(3, 0), (1, 2)]).check(3)
    assert not d.connected and not d.runnable


def test_directed_dag_with_in_degree_two_runs_but_is_not_covered():
    g = CommunicationGraph.directed_from_arcs(3, [(3, 0), (3, 1), (0, 2), (1, 2)])
    c = g.check(3)
    assert c.runnable and not c.tree and c.theorem is None and c.in_degrees == (1, 1, 2)
    assert [a.tolist() for a in g.generations] == [[0, 1], [2]]


def test_cycles_are_an_error_for_objective_3():
    g = CommunicationGraph.directed_from_arcs(3, [(3, 0), (0, 1), (1, 2), (2, 1)])
    assert not g.check(3).runnable
    with pytest.raises(ValueError, match="cycle"):
        g.generations  # noqa: B018 - the property raises


def test_wrong_kind_of_graph_for_the_objective():
    assert "objective 3 needs a directed graph" in graphs.path(3).check(3).problems
    assert "objective 2 needs an undirected graph" in graphs.path(3, directed=True).check(2).problems


@pytest.mark.parametrize(
    "edges, message",
    [([(0, 0)], "self-loops"), ([(0, 5)], "outside"), ([(0, 1), (0, 1)], "repeated")],
)
def test_malformed_edge_lists_are_rejected(edges, message):
    with pytest.raises(ValueError, match=message):
        CommunicationGraph.undirected(3, edges)


def test_reference_cannot_receive():
    with pytest.raises(ValueError, match="reference receives"):
        CommunicationGraph.directed_from_arcs(2, [(0, 2)])


def test_receiver_sum_adds_edges_into_receivers():
    g = graphs.star(4)
    x = np.arange(g.n_edges, dtype=float)[:, None]
    expected = np.zeros(4)
    np.add.at(expected, g.receiver, x[:, 0])
    np.testing.assert_array_equal(g.receiver_sum @ x, expected[:, None])


@pytest.mark.parametrize("kind", ["path", "star", "hub-and-path", "isolated", "dense"])
def test_each_agents_sum_runs_over_its_edges_in_order_whatever_the_graph_around_it(kind, monkeypatch):
    """``EdgeKernel.to_receivers``: each agent's sum is ``0 + x_e1 + x_e2 + ...`` over its edges in edge
    order, by ``np.add.at`` (few edges) and by the sparse product alike, so a member
    of a union (or of copies) sums as its solo run does, whatever the union's size: numpy's reduceat,
    used before for small graphs, associated otherwise, and a union past its edge limit took the sparse
    product (47 of 64 star members differed by ulps). Agents receiving from no one get zeros."""
    from lcons.error_functions import default_error_function
    from lcons.groups import SO3
    from lcons.objectives import pairs

    edges = {"path": [(0, 1), (1, 2), (2, 3)], "star": [(0, k) for k in range(1, 12)],
             "hub-and-path": [(0, k) for k in range(1, 20)] + [(k, k + 1) for k in range(1, 19)],
             "isolated": [(0, 1), (0, 2), (1, 2)], "dense": [(a, b) for a in range(6) for b in range(a + 1, 6)]}[kind]
    n = 5 if kind == "isolated" else 1 + max(max(e) for e in edges)
    graph = CommunicationGraph.undirected(n, edges)
    psi = default_error_function(SO3)
    rng = np.random.default_rng(0)
    for members in (1, 3, 70):  # 70 copies: past the old reduceat limit of 256 edges
        union = CommunicationGraph.union([graph] * members)
        E = members * graph.n_edges
        x = rng.standard_normal((2, E, 3)) * 10.0 ** rng.integers(-6, 6, size=(1, E, 1))
        sums = {}
        for path, limit in (("add.at", 10 ** 9), ("sparse", -1)):
            monkeypatch.setattr(pairs, "ADD_AT_MAX_EDGES", limit)
            kernel, solo = pairs.EdgeKernel(union, psi, members=members), pairs.EdgeKernel(graph, psi)
            assert kernel._few == solo._few == (path == "add.at")
            sums[path] = kernel.to_receivers(x)
            for b in range(members):
                np.testing.assert_array_equal(sums[path][:, b * n:(b + 1) * n],
                                              solo.to_receivers(x[:, b * graph.n_edges:(b + 1) * graph.n_edges]))
        np.testing.assert_array_equal(sums["add.at"], sums["sparse"])
        expected = np.zeros((2, members * n, 3))
        for e in range(E):  # from zero, edge after edge
            expected[:, union.receiver[e]] = expected[:, union.receiver[e]] + x[:, e]
        np.testing.assert_array_equal(sums["add.at"], expected)
    if kind == "isolated":
        assert not sums["add.at"][:, 3:5].any()


@pytest.mark.parametrize(
    "graph",
    [graphs.path(5), graphs.random_tree(60, seed=4), graphs.complete(5),
     CommunicationGraph.undirected(5, [(0, 1), (2, 3), (3, 4)])],
    ids=["path", "random-tree", "complete", "two-components"],
)
def test_laplacian_pseudo_inverse_matches_dense_pinv(graph, rng):
    n = graph.n_agents
    A = np.zeros((n, n))
    A[graph.receiver, graph.sender] = 1.0
    L = np.diag(A.sum(axis=1)) - A
    x = rng.normal(size=(2, n, 3))
    ours = LaplacianPseudoInverse(graph).solve(x)
    expected = np.einsum("ij,bjk->bik", np.linalg.pinv(L), x)
    np.testing.assert_allclose(ours, expected, atol=1e-11)
