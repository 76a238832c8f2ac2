"""Element self-tests: nodality, partition of unity, derivatives, quadrature exactness."""

from math import factorial

import numpy as np
import pytest

from pcaps.fem.element import LagrangeLine, LagrangeTriangle, line_nodes, triangle_nodes
from pcaps.fem.quadrature import line_rule, triangle_rule

RNG = np.random.default_rng(7)


def _random_points(n):
    p = RNG.random((n, 2))
    flip = p.sum(axis=1) > 1
    p[flip] = 1 - p[flip]
    return p


@pytest.mark.parametrize("k", [1, 2, 3])
def test_triangle_layout(k):
    el = LagrangeTriangle(k)
    assert el.ndofs == (k + 1) * (k + 2) // 2
    assert el.dofs_per_entity == (1, k - 1, (k - 1) * (k - 2) // 2)
    nodes = triangle_nodes(k)
    # edge nodes run from the edge's first vertex to its second
    if k > 1:
        np.testing.assert_allclose(nodes[3], [1 / k, 0.0])
        np.testing.assert_allclose(nodes[3 + (k - 1)], [1 - 1 / k, 1 / k])


@pytest.mark.parametrize("k", [1, 2, 3])
def test_triangle_nodality_and_partition_of_unity(k):
    el = LagrangeTriangle(k)
    np.testing.assert_allclose(el.tabulate(el.nodes), np.eye(el.ndofs), atol=1e-13)
    pts = _random_points(50)
    np.testing.assert_allclose(el.tabulate(pts).sum(axis=1), 1.0, atol=1e-13)
    np.testing.assert_allclose(el.tabulate_gradients(pts).sum(axis=1), 0.0, atol=1e-12)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_triangle_gradients_against_finite_differences(k):
    el = LagrangeTriangle(k)
    pts = _random_points(20) * 0.9 + 0.03
    eps = 1e-6
    for d in range(2):
        shift = np.zeros(2)
        shift[d] = eps
        fd = (el.tabulate(pts + shift) - el.tabulate(pts - shift)) / (2 * eps)
        np.testing.assert_allclose(el.tabulate_gradients(pts)[:, :, d], fd, atol=1e-8)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_triangle_reproduces_polynomials_of_degree_k(k):
    el = LagrangeTriangle(k)
    pts = _random_points(30)
    for i in range(k + 1):
        for j in range(k + 1 - i):
            f = el.nodes[:, 0] ** i * el.nodes[:, 1] ** j
            exact = pts[:, 0] ** i * pts[:, 1] ** j
            np.testing.assert_allclose(el.tabulate(pts) @ f, exact, atol=1e-13)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_line_element(k):
    el = LagrangeLine(k)
    np.testing.assert_allclose(el.tabulate(line_nodes(k)), np.eye(k + 1), atol=1e-13)
    pts = RNG.random(30)
    np.testing.assert_allclose(el.tabulate(pts).sum(axis=1), 1.0, atol=1e-13)
    eps = 1e-6
    fd = (el.tabulate(pts + eps) - el.tabulate(pts - eps)) / (2 * eps)
    np.testing.assert_allclose(el.tabulate_derivatives(pts), fd, atol=1e-8)
    for p in range(k + 1):
        np.testing.assert_allclose(el.tabulate(pts) @ el.nodes**p, pts**p, atol=1e-13)


@pytest.mark.parametrize("degree", range(0, 12))
def test_triangle_rule_exact(degree):
    pts, w = triangle_rule(degree)
    for i in range(degree + 1):
        j = degree - i
        exact = factorial(i) * factorial(j) / factorial(i + j + 2)
        assert abs(np.sum(w * pts[:, 0] ** i * pts[:, 1] ** j) - exact) < 1e-15
    assert np.all(w > 0)
    assert np.all(pts >= 0) and np.all(pts.sum(axis=1) <= 1)


@pytest.mark.parametrize("degree", range(0, 12))
def test_line_rule_exact(degree):
    pts, w = line_rule(degree)
    assert abs(np.sum(w * pts**degree) - 1.0 / (degree + 1)) < 1e-15


def test_bad_degree():
    with pytest.raises(ValueError, match="degree"):
        LagrangeTriangle(4)


@pytest.mark.parametrize("k", [1, 2, 3])
def test_output_lattice_uses_the_element_ordering(k):
    """io.py's sub-triangulation relies on the same node ordering as the elements."""
    from pcaps import io

    np.testing.assert_allclose(io.lagrange_lattice(k), triangle_nodes(k), atol=1e-15)
