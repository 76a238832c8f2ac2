"""Kernel-level checks: the affine tensor path equals point-by-point quadrature."""

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps._kernels import assembly as k
from pcaps.fem import assemble as fa
from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.verify.fem import disk_mesh

CASES = [
    ("mass P3 vector", fa.MASS, ("u", 3, 2), ("u", 3, 2)),
    ("laplace P2", fa.LAPLACE, ("p", 2, 1), ("p", 2, 1)),
    ("mass P2", fa.MASS, ("p", 2, 1), ("p", 2, 1)),
    ("symgrad P3", fa.SYMGRAD, ("u", 3, 2), ("u", 3, 2)),
    ("div P2-P3", fa.DIV, ("p", 2, 1), ("u", 3, 2)),
    ("grad P3-P2", fa.GRAD, ("u", 3, 2), ("p", 2, 1)),
    ("divdiv P3", fa.DIVDIV, ("u", 3, 2), ("u", 3, 2)),
]


@pytest.fixture(scope="module")
def setup():
    mesh = disk_mesh(0.2, order=3, comm=PETSc.COMM_SELF)
    lay = Layout(mesh, [FieldSpec("u", 3, 2), FieldSpec("p", 2, 1)])
    return mesh, lay


@pytest.mark.parametrize("name,form,row,col", CASES)
def test_affine_path_equals_quadrature(setup, name, form, row, col):
    mesh, lay = setup
    ci = fa.CellIntegrator(lay, 6)
    affine = ci.affine_cells()
    # curved cells exist (next to the interface) and are not flagged
    assert 0 < affine.sum() < len(affine)
    coef = fa.region_coefficient(mesh, {labels.INNER: 7.0, labels.OUTER: 1.0})
    fast = ci.matrix(form, row[0], col[0], coef)
    phr, dphr = ci.tabulation(row[1])
    phc, dphc = ci.tabulation(col[1])
    slow = np.empty_like(fast)
    k.bilinear(form, ci.coords, ci.dphig, phr, dphr, row[2], phc, dphc, col[2], ci.weights,
               np.ascontiguousarray(np.repeat(coef[:, None], ci.nq, 1)),
               np.zeros(mesh.num_cells, np.uint8), slow)
    summed = ci.matrix([(form, coef), (form, 2.0)], row[0], col[0])
    np.testing.assert_allclose(summed, fast + ci.matrix(form, row[0], col[0], 2.0),
                               atol=1e-13 * np.abs(fast).max())
    scale = np.abs(slow).max()
    assert np.abs(fast - slow).max() < 1e-13 * scale


def test_symgrad_matrix_is_symmetric_with_rigid_kernel(setup):
    mesh, lay = setup
    ci = fa.CellIntegrator(lay, 6)
    vals = ci.matrix(fa.SYMGRAD, "u", "u", 1.0).reshape(mesh.num_cells, 20, 20)
    np.testing.assert_allclose(vals, vals.transpose(0, 2, 1), atol=1e-12)
    # rigid motions (translations, rotation) have zero strain energy on every cell
    xn = ci.node_coordinates("u")
    for mode in (np.array([1.0, 0.0]), np.array([0.0, 1.0])):
        u = np.broadcast_to(mode, xn.shape).reshape(mesh.num_cells, -1)
        assert np.abs(np.einsum("cij,cj->ci", vals, u)).max() < 1e-11
    rot = np.stack([-xn[..., 1], xn[..., 0]], axis=-1).reshape(mesh.num_cells, -1)
    assert np.abs(np.einsum("cij,cj->ci", vals, rot)).max() < 1e-11


def test_unknown_form_is_refused(setup):
    mesh, lay = setup
    ci = fa.CellIntegrator(lay, 6)
    with pytest.raises(ValueError, match="unknown form"):
        ci.matrix(17, "u", "u")


def test_divdiv_equals_product_of_divergences(setup):
    mesh, lay = setup
    ci = fa.CellIntegrator(lay, 6)
    kern = ci.matrix(fa.DIVDIV, "u", "u", 3.0)
    _, dph = ci.tabulation(3)
    _, wdet, inv = ci.geometry()
    div = np.einsum("qnb,cqba->cqna", dph, inv).reshape(mesh.num_cells, ci.nq, -1)
    ref = 3.0 * np.einsum("cq,cqi,cqj->cij", wdet, div, div).reshape(mesh.num_cells, -1)
    assert np.abs(kern - ref).max() < 1e-12 * np.abs(ref).max()
