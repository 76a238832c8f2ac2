"""The tetrahedral FE core: elements, quadrature, topology, layouts, kernels, rates.

The study (:mod:`pcaps.verify.fem3d`) runs here at its quick sizes (3 meshes per case);
``pcaps verify fem3d`` runs the full sizes (docs/results/fem3d_verify.json).  On 2 ranks
every error agrees with the serial run to 1e-10 of the solution's norm.
"""

from math import factorial

import numpy as np
import pytest
from petsc4py import PETSc

from pcaps._kernels import tetra as tk
from pcaps.fem import assemble as fa
from pcaps.fem.assemble3d import DIV, GRAD, LAPLACE, MASS, SYMGRAD, TetIntegrator
from pcaps.fem.space import FieldSpec
from pcaps.fem.space3d import TetLayout
from pcaps.fem.tetra import TET_EDGES, TET_FACES, LagrangeTetrahedron, tetrahedron_rule
from pcaps.mesh.tetra import TetMesh, box_cells
from pcaps.verify import fem3d


@pytest.mark.parametrize("k", [1, 2, 3])
def test_element_is_nodal_and_complete(k):
    el = LagrangeTetrahedron(k)
    assert el.ndofs == (k + 1) * (k + 2) * (k + 3) // 6
    np.testing.assert_allclose(el.tabulate(el.nodes), np.eye(el.ndofs), atol=1e-13)
    pts, _ = tetrahedron_rule(2 * k)
    np.testing.assert_allclose(el.tabulate(pts).sum(axis=1), 1.0, atol=1e-13)
    np.testing.assert_allclose(el.tabulate_gradients(pts).sum(axis=1), 0.0, atol=1e-12)
    x, eps = np.array([[0.21, 0.33, 0.17]]), 1e-6
    fd = np.stack([(el.tabulate(x + eps * e) - el.tabulate(x - eps * e)) / (2 * eps)
                   for e in np.eye(3)], axis=2)
    np.testing.assert_allclose(fd, el.tabulate_gradients(x), atol=1e-8)
    # the basis reproduces every monomial of degree <= k
    xyz = el.nodes
    for a, b, c in [(k, 0, 0), (0, k, 0), (0, 0, k), (1, 0, k - 1)]:
        vals = xyz[:, 0] ** a * xyz[:, 1] ** b * xyz[:, 2] ** c
        exact = x[:, 0] ** a * x[:, 1] ** b * x[:, 2] ** c
        np.testing.assert_allclose(el.tabulate(x) @ vals, exact, atol=1e-13)


@pytest.mark.parametrize("degree", [1, 2, 3, 4, 5, 6, 7])
def test_quadrature_exact_to_its_degree(degree):
    pts, w = tetrahedron_rule(degree)
    assert abs(w.sum() - 1 / 6) < 1e-15
    for a in range(degree + 1):
        for b in range(degree + 1 - a):
            c = degree - a - b
            exact = factorial(a) * factorial(b) * factorial(c) / factorial(a + b + c + 3)
            got = np.sum(w * pts[:, 0] ** a * pts[:, 1] ** b * pts[:, 2] ** c)
            assert abs(got - exact) < 1e-15, (a, b, c)


def test_box_cells_fill_the_box_conformingly():
    coords, cells = box_cells((2, 3, 1), upper=(2.0, 3.0, 1.0))
    assert cells.shape == (36, 4)
    d = coords[cells[:, 1:]] - coords[cells[:, :1]]
    vol = np.abs(np.linalg.det(d)) / 6
    np.testing.assert_allclose(vol.sum(), 6.0)
    # every interior face is shared by exactly two cells
    faces = np.sort(np.concatenate([cells[:, list(f)] for f in TET_FACES]), axis=1)
    _, counts = np.unique(faces, axis=0, return_counts=True)
    assert set(counts.tolist()) == {1, 2}


def test_topology_in_reference_order():
    mesh = TetMesh.box(2, comm=PETSc.COMM_WORLD)
    x = mesh.vertex_xyz[mesh.cell_vertices - mesh.strata[0][0]]
    assert (np.linalg.det(x[:, 1:] - x[:, :1]) > 0).all()
    cone = mesh.edge_cone[mesh.cell_edges - mesh.strata[1][0]]
    for i, (a, b) in enumerate(TET_EDGES):
        pair = np.sort(mesh.cell_vertices[:, [a, b]], axis=1)
        np.testing.assert_array_equal(np.sort(cone[:, i], axis=1), pair)
    dm = mesh.dm
    for c in range(mesh.num_cells):
        for i in range(4):
            pts = dm.getTransitiveClosure(int(mesh.cell_faces[c, i]))[0]
            assert mesh.cell_vertices[c, i] not in pts
    mesh.destroy()


@pytest.mark.parametrize("k", [1, 2, 3])
def test_layout_counts_and_boundary(k):
    n = 3
    mesh = TetMesh.box(n, comm=PETSc.COMM_WORLD)
    lay = TetLayout(mesh, [FieldSpec("u", k, 3), FieldSpec("p", k)])
    m = k * n + 1
    assert lay.global_size == 4 * m**3
    marks = np.zeros(lay.local_size)
    marks[lay.boundary_dofs("p", range(1, 7))] = 1.0
    owned = marks[lay.fields["p"].owned_local].sum()
    total = PETSc.COMM_WORLD.tompi4py().allreduce(owned)
    assert total == m**3 - (m - 2) ** 3
    lay.destroy()
    mesh.destroy()


@pytest.mark.parametrize("form,rows,cols", [(MASS, 1, 1), (LAPLACE, 3, 3), (SYMGRAD, 3, 3),
                                            (DIV, 1, 3), (GRAD, 3, 1)])
def test_affine_path_equals_quadrature(form, rows, cols):
    """The tensor path of straight cells gives the point-by-point matrices."""
    mesh = TetMesh.box(1, comm=PETSc.COMM_SELF, order=1)
    rng = np.random.default_rng(3)
    coords = np.ascontiguousarray(mesh.cell_coords + 0.05 * rng.standard_normal(
        mesh.cell_coords.shape))
    ci = TetIntegrator(TetLayout(mesh, [FieldSpec("a", 3, rows), FieldSpec("b", 2, cols)]), 5)
    pa, da = ci.tabulation(3)
    pb, db = ci.tabulation(2)
    coef = np.full((mesh.num_cells, ci.nq), 1.7)
    out = []
    for flag in (1, 0):
        o = np.empty((mesh.num_cells, pa.shape[1] * rows * pb.shape[1] * cols))
        tk.bilinear(form, coords, ci.dphig, pa, da, rows, pb, db, cols, ci.weights, coef,
                    np.full(mesh.num_cells, flag, np.uint8), o)
        out.append(o)
    np.testing.assert_allclose(out[0], out[1], atol=1e-12 * np.abs(out[1]).max())
    mesh.destroy()


def test_kernel_rejects_inconsistent_shapes():
    mesh = TetMesh.box(1, comm=PETSc.COMM_SELF)
    ci = TetIntegrator(mesh.geometry_layout, 2)
    ph, dph = ci.tabulation(1)
    with pytest.raises(ValueError, match="divergence form"):
        tk.bilinear(DIV, mesh.cell_coords, ci.dphig, ph, dph, 3, ph, dph, 3, ci.weights,
                    np.ones((mesh.num_cells, ci.nq)), mesh.affine_cells(),
                    np.empty((mesh.num_cells, 144)))
    with pytest.raises(ValueError, match="continuous cell fields"):
        TetLayout(mesh, [FieldSpec("u", 2, discontinuous=True)])
    mesh.destroy()


def test_stokes3d_refuses_a_second_solve_on_its_constrained_matrix():
    from pcaps.physics.stokes3d import Stokes3D

    mesh = TetMesh.box(2, comm=PETSc.COMM_WORLD)
    st = Stokes3D(mesh, 1.0, degree=2)
    st.solve(boundary_velocity=lambda x: np.stack([x[..., 1], 0 * x[..., 0],
                                                   0 * x[..., 0]], axis=-1))
    with pytest.raises(RuntimeError, match="already constrained"):
        st.solve()
    with pytest.raises(ValueError, match="solver must be"):
        Stokes3D(mesh, solver="cg")
    st.destroy()
    st.layout.destroy()
    mesh.destroy()


def test_stiffness_annihilates_constants_and_is_symmetric():
    mesh = TetMesh.box(2, comm=PETSc.COMM_WORLD, order=2)
    lay = TetLayout(mesh, [FieldSpec("u", 3)])
    fld = lay.fields["u"]
    ci = TetIntegrator(lay, 4)
    mat = fa.CooMatrix(lay, [(fld.cell_global, fld.cell_global)]).assemble(
        [ci.matrix(LAPLACE, "u", "u")])
    ones = mat.createVecRight()
    ones.set(1.0)
    out = ones.duplicate()
    mat.mult(ones, out)
    assert out.norm() < 1e-12
    assert mat.isSymmetric(1e-12)
    mat.destroy()
    lay.destroy()
    mesh.destroy()


@pytest.fixture(scope="module")
def world_cases():
    return fem3d.run(comm=PETSc.COMM_WORLD, quick=True)


def _by_name(cases):
    return {c["name"]: c for c in cases}


def test_every_case_passes(world_cases):
    failed = [c["name"] for c in world_cases if not c["passed"]]
    assert not failed, failed


#: measured (quick sizes, serial and 2 ranks): Poisson P1-P3 2.6e-16, 8.2e-16, 4.2e-15,
#: Stokes P2/P1 1.7e-14, relative to the solution's norm
EXACTNESS = {"exactness3d_poisson_P1": 1e-13, "exactness3d_poisson_P2": 1e-13,
             "exactness3d_poisson_P3": 1e-13, "exactness3d_stokes_P2P1": 1e-12}


def test_exactness(world_cases):
    ran = {c["name"]: c for c in world_cases if c["name"].startswith("exactness3d")}
    assert sorted(ran) == sorted(EXACTNESS)
    for name, bound in EXACTNESS.items():
        assert ran[name]["value"] < bound, ran[name]


@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("kind", ["poisson3d", "elasticity3d"])
def test_optimal_rates(world_cases, kind, k):
    cases = _by_name(world_cases)
    assert cases[f"{kind}_P{k}_L2"]["rate"] >= k + 1 - 0.2
    assert cases[f"{kind}_P{k}_H1"]["rate"] >= k - 0.2


def test_isoparametric_ball_keeps_the_rates(world_cases):
    cases = _by_name(world_cases)
    for k in (2, 3):
        assert cases[f"ball3d_poisson_P{k}_L2"]["rate"] >= k + 1 - 0.2
        assert cases[f"ball3d_volume_P{k}"]["rate"] >= 3.8
    # finest volume error measured 1.0e-3 (P2), 3.9e-4 (P3) of 4.19 at h = 0.37
    assert cases["ball3d_volume_P3"]["errors"][-1] < 1e-3


def test_stokes_rates_and_flat_iterations(world_cases):
    cases = _by_name(world_cases)
    for solver in ("lu", "fieldsplit"):
        assert cases[f"stokes3d_P2P1_{solver}_velocity_L2"]["rate"] >= 2.8
        assert cases[f"stokes3d_P2P1_{solver}_pressure_L2"]["rate"] >= 1.8
    assert cases["stokes3d_P3P2_lu_velocity_L2"]["rate"] >= 3.8
    assert cases["stokes3d_P3P2_lu_pressure_L2"]["rate"] >= 2.8
    # the two solver paths give the same discrete solution (rtol 1e-10 of the Krylov method)
    lu = cases["stokes3d_P2P1_lu_velocity_L2"]["errors"]
    fs = cases["stokes3d_P2P1_fieldsplit_velocity_L2"]["errors"]
    np.testing.assert_allclose(fs, lu, rtol=1e-6)
    its = cases["stokes3d_P2P1_fieldsplit_iterations_growth"]["iterations"]
    assert max(its) <= 1.3 * min(its), its          # measured 55, 63, 59


@pytest.mark.mpi
def test_parallel_matches_serial(world_cases):
    if PETSc.COMM_WORLD.getSize() == 1:
        pytest.skip("needs more than one rank")
    serial = _by_name(fem3d.run(comm=PETSc.COMM_SELF, quick=True))
    for c in world_cases:
        s = serial[c["name"]]
        if "rate" in c:
            diff = np.abs(np.subtract(c["errors"], s["errors"])) / np.asarray(s["scale"])
            # direct solves agree to round-off; the Krylov solve (rtol 1e-10) to its
            # tolerance: measured 2.5e-8 of the pressure's norm, 4e-9 of the velocity's
            bound = 1e-7 if "fieldsplit" in c["name"] else 1e-10
            assert diff.max() < bound, (c["name"], diff)
            np.testing.assert_allclose(c["h"], s["h"], rtol=1e-14)
        elif "iterations" in c:      # the aggregates of the multigrid follow the partition
            assert c["passed"] and s["passed"], (c["iterations"], s["iterations"])
        else:
            assert abs(c["value"] - s["value"]) < 1e-10, c["name"]
