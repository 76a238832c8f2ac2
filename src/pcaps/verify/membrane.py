"""Verification of the capsule membrane at rest (issue 5): curvature, Laplace law, relaxation.

``pcaps verify membrane`` runs, in scaled units (``a0 = mu = 1``, ``Es = 1 / Ca``):

Curvature (3.8) on the curved P3 geometry, a circle and a rotated ellipse (aspect 5:3)
in the unit square (:func:`pcaps.verify.fem.disk_mesh`), over 3 meshes, ``h`` = mean
curve element length.  The measures and their rates (curve degree ``k = 3``):

* ``L2`` and ``nodes`` (max at the element nodes): rate ``k - 1 = 2``, and no more.  The
  C0 interpolated curve has tangent jumps ``O(h^k)`` at its vertices; the weak curvature
  sees them as point loads ``O(h^k)`` which the projection onto P3 spreads over one
  element: a grid-scale oscillation of amplitude ``O(h^(k-1))`` (Dziuk's bound; the
  strong curvature of the element interpolant is ``O(h^(k-1))`` as well).  The issue's
  rate 3 is not reachable by any pointwise measure of the raw field.
* ``weak`` (``h`` tested against smooth vector fields), ``load`` (the uniform-tension
  membrane load ``int_C t . d_l phi dl`` of (3.6) against ``int_C h n . phi``) and
  ``means`` (element averages): rate ``k + 1 = 4``; the oscillation averages out over an
  element, and the geometric error of the interpolated curve is ``O(h^(k+1))``.
* ``recovered``: the field rebuilt per element from the 5 neighbouring element averages
  (a quartic in arc length, :func:`recovered_curvature`), L2 rate ``k + 1 = 4``
  asymptotically (on the ellipse only from about 100 elements on; coarser, it is worse
  than the raw field).

``h0`` (bending, moment form (2.13)/(2.16)): with ``h0`` the P3 projection of the initial
curvature, ``m = Eb (h - h0)`` vanishes and so does the bending load
``-int_C (d_l m) n . d_l v dl`` of (3.6) (1e-13 of the load of ``m = Eb h``), also after a
rigid rotation of the mesh (the curvature is rotation invariant; the round-off of the
rotated coordinates is amplified by about ``(a/h)^3`` through ``h`` and ``d_l m``:
3e-11 at 32, 3e-10 at 64 elements).  This checks the pieces
(:class:`~pcaps.physics.membrane.CurveProjection`,
:func:`~pcaps.physics.membrane.bending_moment`, ``membrane_load`` with ``d_l m``).
Taking the exact curvature as ``h0`` instead leaves the curvature error in ``m`` (an
``O(h^2)`` grid-scale oscillation), whose derivative gives a spurious bending load that
decreases only as ``O(h)``: 1.6e-2, 7.1e-3 of the ``h0 = 0`` load at 32, 64 elements
(``exact_h0_load_ratio``).  ``h0`` must be the discrete initial curvature.

Laplace law (``docs/references.md`` "Static checks"): a circle of radius ``a = 1``
pre-tensioned from ``a0 = 0.9`` at rest, Hooke and neo-Hookean: the pressure jump against
``tau(a/a0) / a`` to 1e-6 relative (measured 1.6e-9 at 192 curve elements), and the
spurious current ``max |u|`` relative to ``tau / mu``: 5.5e-7, 4.6e-8, 8.1e-9 at 48, 96,
192 elements (rate 3.0; both laws alike), so the 1e-8 target needs 192.  The current is
the part of the discrete load (curvature oscillation, ``J_c`` interpolation) that the
P2 pressure, discontinuous across C, cannot balance.

Stress-free ellipse (a1 = 1.2, a2 = 1/1.2): the material labels of
:class:`~pcaps.physics.membrane.MembraneModel` are set to the arc length on a reference circle of
the ellipse's perimeter, so that ``J_c = 1`` up to the P3 interpolation of the labels
(``O(h^3)``); at rest it stays put (velocity and displacement reported with their rates).

Relaxation: the same ellipse with the labels of a circle (``a_ref = 0.9``, so under
tension) relaxes at rest: the elastic energy decreases at every step (Hooke, three time
steps; neo-Hookean, one), and the enclosed area drifts by ``O(dt^2.7)`` over ``t = 4``
(the time error of the Lagrangian node motion): Hooke 4.5e-6, 6.8e-7, 1.1e-7 at
``dt = 0.2, 0.1, 0.05``; neo-Hookean (stiffer, ``tau'(1) = 3 Es``) 1.0e-5 at 0.1.

Curve ALE (:mod:`pcaps.verify.ale`): a profile carried 10 revolutions around the
membrane through a fixed and through a sliding mesh (issue: within 1 %; measured 3e-6 and
7e-6 at 48 elements, 100 steps per revolution), the transport's spatial rate (4.5 on
12, 24, 48 elements) and the winding material angle after one revolution (1.1e-5 rad).

The curvature cases run on ``comm``; the others solve the
:class:`~pcaps.problem.CapsuleProblem` of a membrane scene at rest with the production
stepper, serially (``PETSc.COMM_SELF``, repeated on every rank).
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from pcaps.fem.space import FieldSpec, Layout
from pcaps.mesh import labels
from pcaps.mesh.curve import EllipseCurve
from pcaps.physics import membrane as mb
from pcaps.verify import ale, comparison_case, convergence_case

CIRCLE = EllipseCurve((0.5, 0.5), 0.25, 0.25)
ELLIPSE = EllipseCurve((0.5, 0.5), 0.3, 0.18, 0.4)
SIZES = (0.05, 0.025, 0.0125)          #: disk_mesh sizes: 32, 64, 128 elements (circle)
LAPLACE_CELLS = (48, 96, 192)
PRESTRETCH = 1.0 / 0.9                  #: a / a0 of the pre-tensioned circle
ELLIPSE_AXIS = 1.2                      #: a1 of the capsule ellipse (a2 = 1 / a1)
BENDING = 1.0                           #: Eb of the h0 check


def _comm(comm):
    return PETSc.COMM_WORLD if comm is None else comm


def _gather(comm, arr: np.ndarray) -> np.ndarray:
    """Concatenate per-rank arrays along the first axis, on every rank."""
    parts = comm.tompi4py().allgather(np.ascontiguousarray(arr))
    return np.concatenate(parts, axis=0)


# -- exact curve quantities -------------------------------------------------------------
def _exact_tangent(curve: EllipseCurve, t: np.ndarray) -> np.ndarray:
    c, s = np.cos(curve.theta), np.sin(curve.theta)
    u, v = -curve.a1 * np.sin(t), curve.a2 * np.cos(t)
    d = np.stack([c * u - s * v, s * u + c * v], axis=-1)
    return d / np.linalg.norm(d, axis=-1)[..., None]


def exact_curvature(curve: EllipseCurve, t: np.ndarray) -> np.ndarray:
    """Signed curvature of the ellipse at parameters ``t``."""
    a1, a2 = curve.a1, curve.a2
    return a1 * a2 / (a1**2 * np.sin(t) ** 2 + a2**2 * np.cos(t) ** 2) ** 1.5


def exact_curvature_vector(curve: EllipseCurve, t: np.ndarray) -> np.ndarray:
    """Curvature vector ``h n`` (outward ``n``) at parameters ``t``."""
    return exact_curvature(curve, t)[..., None] * mb.outward_normal(_exact_tangent(curve, t))


def _test_fields(curve: EllipseCurve, x: np.ndarray):
    """Smooth vector fields and their gradients (..., 2, 2) at points ``x``."""
    r = np.sqrt(curve.a1 * curve.a2)
    X, Y = (x[..., 0] - curve.center[0]) / r, (x[..., 1] - curve.center[1]) / r
    one = np.ones_like(X)

    def grad(a, b, c, d):
        return np.stack([np.stack([a, b], -1), np.stack([c, d], -1)], -2) / r

    s1, c1 = np.sin(2 * X + Y), np.cos(2 * X + Y)
    s2, c2 = np.sin(X - 2 * Y), np.cos(X - 2 * Y)
    ex = np.exp(X)
    return [(np.stack([X**2 * Y, X - Y**3], -1), grad(2 * X * Y, X**2, one, -3 * Y**2)),
            (np.stack([s1, c2], -1), grad(2 * c1, c1, -s2, 2 * s2)),
            (np.stack([ex * Y, X * Y**2 + 1], -1), grad(ex * Y, ex, Y**2, 2 * X * Y))]


def _exact_weak(curve: EllipseCurve, n: int = 4096):
    """``int_C h n . phi ds`` and ``int_C |h phi| ds`` for the test fields (trapezoid)."""
    t = 2 * np.pi * np.arange(n) / n
    x = curve.point(t)
    speed = np.hypot(curve.a1 * np.sin(t), curve.a2 * np.cos(t))
    kn = exact_curvature_vector(curve, t)
    w = speed * 2 * np.pi / n
    out = []
    for f, _ in _test_fields(curve, x):
        out.append((float(np.sum(w * np.sum(kn * f, -1))),
                    float(np.sum(w * np.linalg.norm(kn, axis=-1) * np.linalg.norm(f, axis=-1)))))
    return out


# -- recovery ---------------------------------------------------------------------------
def _arc_length_at_points(coords: np.ndarray, points: np.ndarray, order: int) -> np.ndarray:
    """Arc length from each element's start to its quadrature points (ne, nq)."""
    from pcaps.fem.element import LagrangeLine

    line = LagrangeLine(order)
    gx, gw = np.polynomial.legendre.leggauss(16)
    out = np.zeros((coords.shape[0], len(points)))
    for q, xi in enumerate(points):
        dx = np.einsum("pn,end->epd", line.tabulate_derivatives(0.5 * xi * (gx + 1)), coords)
        out[:, q] = np.linalg.norm(dx, axis=2) @ (0.5 * xi * gw)
    return out


def _element_order(coords: np.ndarray) -> np.ndarray:
    """Consecutive order of the curve elements (each one's end is the next one's start)."""
    dist = np.linalg.norm(coords[:, 1][:, None] - coords[:, 0][None], axis=2)
    nxt = np.argmin(dist, axis=1)
    if dist[np.arange(len(nxt)), nxt].max() > 1e-10 * np.abs(coords).max():
        raise RuntimeError("interface elements do not form one oriented closed curve")
    order = [0]
    for _ in range(len(nxt) - 1):
        order.append(int(nxt[order[-1]]))
    if len(set(order)) != len(order):
        raise RuntimeError("interface elements do not form one closed curve")
    return np.array(order)


def recovered_curvature(coords: np.ndarray, points: np.ndarray, weights_l: np.ndarray,
                        kappa: np.ndarray, width: int = 2, order: int = 3) -> np.ndarray:
    """Curvature rebuilt from element averages (all elements of the curve, one rank).

    On each element, the polynomial of degree ``2 width`` in arc length whose averages
    over the element and its ``width`` neighbours on each side equal those of ``kappa``
    is evaluated at the quadrature points.  The averages converge at ``O(h^(k+1))``, so
    the rebuilt field does too (in L2), where the raw field converges at ``O(h^(k-1))``.

    Parameters
    ----------
    coords : ndarray (ne, k+1, 2)
        Geometry nodes of every curve element.
    points : ndarray (nq,)
        Reference quadrature points in [0, 1].
    weights_l : ndarray (ne, nq)
        Arc-length quadrature weights.
    kappa : ndarray (ne, nq)
        Scalar curvature at the quadrature points.
    """
    seq = _element_order(coords)
    length = weights_l.sum(axis=1)
    means = np.sum(weights_l * kappa, axis=1) / length
    s_q = _arc_length_at_points(coords, points, order)
    ne, deg = len(seq), 2 * width
    out = np.empty_like(kappa)
    powers = np.arange(deg + 1)
    for i in range(ne):
        idx = seq[(i + np.arange(-width, width + 1)) % ne]
        e = seq[i]
        lo = -length[idx[:width]].sum()
        edges = (lo + np.concatenate([[0.0], np.cumsum(length[idx])])) / length[e]
        a, b = edges[:-1, None], edges[1:, None]
        mat = (b ** (powers + 1) - a ** (powers + 1)) / ((powers + 1) * (b - a))
        coef = np.linalg.solve(mat, means[idx])
        out[e] = np.polynomial.polynomial.polyval(s_q[e] / length[e], coef)
    return out


# -- curvature --------------------------------------------------------------------------
def curvature_errors(curve: EllipseCurve, sizes=SIZES, comm=None) -> dict:
    """Errors of the weak curvature (3.8) on P3 meshes of ``curve`` (collective).

    All errors are relative: ``L2`` and ``recovered`` to ``||h||_L2``, ``nodes`` and
    ``means`` to ``max h``, ``weak`` and ``load`` to ``int_C |h phi| dl`` (max over the
    test fields).
    """
    from pcaps.verify.fem import disk_mesh

    comm = _comm(comm)
    exact_weak = _exact_weak(curve)
    kmax = max(curve.a1, curve.a2) / min(curve.a1, curve.a2) ** 2
    out: dict[str, list[float]] = {k: [] for k in ("h", "elements", "L2", "nodes", "means",
                                                   "weak", "load", "recovered")}
    mcomm = comm.tompi4py()
    for size in sizes:
        mesh = disk_mesh(size, order=3, comm=comm, curve=curve)
        lay = Layout(mesh, [FieldSpec("h", 3, 2, support="interface")])
        cs = _curvature_solver(lay)
        loc = cs.solve()
        ci = cs.integrator
        kappa = cs.scalar_curvature(loc)
        xq, wl, tangent = ci.geometry()
        ex = exact_curvature(curve, curve.parameter(xq))
        hv = ci.evaluate("h", loc)
        ne = mcomm.allreduce(len(wl))
        perim = ci.integrate(np.ones_like(ex))
        out["h"].append(perim / ne)
        out["elements"].append(ne)
        out["L2"].append(np.sqrt(ci.integrate((kappa - ex) ** 2) / ci.integrate(ex**2)))
        nodes = lay.fields["h"].edge_values(loc)[ci.owned]
        exn = exact_curvature_vector(curve, curve.parameter(ci.coords))
        out["nodes"].append(mcomm.allreduce(
            float(np.linalg.norm(nodes - exn, axis=-1).max(initial=0.0)), op=_max()) / kmax)
        means = np.sum(wl * (kappa - ex), axis=1) / wl.sum(axis=1)
        out["means"].append(mcomm.allreduce(float(np.abs(means).max(initial=0.0)),
                                            op=_max()) / kmax)
        weak, load = [], []
        for (f, g), (ref, scale) in zip(_test_fields(curve, xq), exact_weak, strict=True):
            weak.append(abs(ci.integrate(np.sum(hv * f, -1)) - ref) / scale)
            dlf = np.einsum("eqij,eqj->eqi", g, tangent)
            load.append(abs(ci.integrate(np.sum(tangent * dlf, -1)) - ref) / scale)
        out["weak"].append(max(weak))
        out["load"].append(max(load))
        rec = recovered_curvature(_gather(comm, ci.coords), ci.points, _gather(comm, wl),
                                  _gather(comm, kappa))
        exg = _gather(comm, ex)
        wg = _gather(comm, wl)
        out["recovered"].append(float(np.sqrt(np.sum(wg * (rec - exg) ** 2)
                                              / np.sum(wg * exg**2))))
    return out


def _max():
    from mpi4py import MPI

    return MPI.MAX


def _curvature_solver(layout):
    return mb.CurvatureSolver(layout, prefix="verify_membrane_curvature_")


CURVATURE_MEASURES = {      # measure: (expected rate, note)
    "L2": (2.0, "C0 P3 curve: k - 1 (issue target 3 not reachable pointwise)"),
    "nodes": (2.0, "max at the element nodes: k - 1, as L2"),
    "means": (4.0, "element averages: k + 1"),
    "weak": (4.0, "h tested against smooth fields: k + 1"),
    "load": (4.0, "uniform-tension membrane load vs int h n . phi: k + 1"),
    "recovered": (4.0, "rebuilt from 5 element averages: k + 1"),
}


def curvature_cases(comm=None, sizes=SIZES) -> list[dict]:
    """Convergence of the curvature of a circle and an ellipse in every measure."""
    cases = []
    for tag, curve in (("circle", CIRCLE), ("ellipse", ELLIPSE)):
        err = curvature_errors(curve, sizes, comm)
        for measure, (rate, note) in CURVATURE_MEASURES.items():
            cases.append(convergence_case(
                f"curvature_{tag}_{measure}", err["h"], err[measure], rate, slack=0.3,
                measure=measure, note=note, issue_target_rate=3.0,
                elements=err["elements"]))
    return cases


def _bending_load_norm(ci, projection, kappa, reference_q):
    """Norm of the bending load of (3.6) for ``m = Eb (h - h0)``, and the ``m`` array."""
    m_loc = projection.project(mb.bending_moment(kappa, reference_q, BENDING))
    _, dm = ci.evaluate("m", m_loc, derivative=True)
    vec = mb.membrane_load(ci, "h", np.zeros_like(kappa), dm[..., 0])
    return np.sqrt(ci.mesh.comm.tompi4py().allreduce(float(np.sum(vec**2)))), m_loc


def reference_curvature_cases(comm=None, size: float = 0.025) -> list[dict]:
    """``h0`` = the initial curvature: ``m = Eb (h - h0)`` and the bending load vanish.

    On the ellipse mesh: ``h0`` is the P3 projection of the initial scalar curvature;
    the curvature is recomputed (after a rigid rotation of the whole mesh by 0.7 rad for
    the second case) and the bending load ``-int_C (d_l m) n . d_l v dl`` on the P3
    trace space is compared with the load of ``m = Eb h`` (``h0 = 0``).  The exact
    curvature as ``h0`` gives a load of the size of the curvature error (reported).
    """
    from pcaps.verify.fem import disk_mesh

    comm = _comm(comm)
    mcomm = comm.tompi4py()
    cases = []
    for angle in (0.0, 0.7):
        mesh = disk_mesh(size, order=3, comm=comm, curve=ELLIPSE)
        lay = Layout(mesh, [FieldSpec("h", 3, 2, support="interface"),
                            FieldSpec("h0", 3, 1, support="interface"),
                            FieldSpec("m", 3, 1, support="interface")])
        cs = _curvature_solver(lay)
        ci = cs.integrator
        h0_loc = mb.CurveProjection(lay, "h0", ci, "verify_membrane_h0_").project(
            cs.scalar_curvature(cs.solve()))
        h0_q = ci.evaluate("h0", h0_loc)[..., 0]
        exact0 = exact_curvature(ELLIPSE, ELLIPSE.parameter(ci.geometry()[0]))
        if angle:
            c, s = np.cos(angle), np.sin(angle)
            rot = np.array([[c, -s], [s, c]])
            center = np.asarray(ELLIPSE.center)
            mesh.set_geometry(center + (mesh.cell_coords - center) @ rot.T)
        kappa = cs.scalar_curvature(cs.solve(reassemble=True))
        proj_m = mb.CurveProjection(lay, "m", ci, "verify_membrane_m_")
        zero_h0, _ = _bending_load_norm(ci, proj_m, kappa, np.zeros_like(kappa))
        consistent, m_loc = _bending_load_norm(ci, proj_m, kappa, h0_q)
        exact_h0, _ = _bending_load_norm(ci, proj_m, kappa, exact0)
        m_q = ci.evaluate("m", m_loc)[..., 0]
        m_max = mcomm.allreduce(float(np.abs(m_q).max(initial=0.0)), op=_max())
        name = "bending_h0_initial" + (f"_rotated{angle:g}" if angle else "")
        cases.append(comparison_case(
            name, consistent / zero_h0, 0.0, 1e-8 if angle else 1e-12, absolute=True,
            quantity="|bending load| / |load with h0 = 0|", max_abs_moment_over_Eb=m_max,
            exact_h0_load_ratio=exact_h0 / zero_h0, rotation_rad=angle,
            note="h0 = P3 projection of the initial curvature (the pieces of "
                 "MembraneModel's bending load)"))
    return cases


# -- capsule at rest (the CapsuleProblem of a membrane scene, serial) ------------------
def _pressure_jump(pb, loc) -> float:
    ci = pb.stokes.integrator
    _, wdet, _ = ci.geometry()
    p = ci.evaluate("p", loc)[..., 0]
    inner = pb.mesh.cell_region == labels.INNER
    return float(np.sum(wdet[inner] * p[inner]) / np.sum(wdet[inner])
                 - np.sum(wdet[~inner] * p[~inner]) / np.sum(wdet[~inner]))


def _at_rest(cells: int, box: float, **options):
    """Return the CapsuleProblem of a membrane scene at rest (serial; units a0, mu, Es)."""
    from pcaps.problem import CapsuleProblem
    from pcaps.verify.shear import shear_scene

    scene = shear_scene(1.0, box, shear=False, interface_cells=cells, **options)
    return CapsuleProblem(scene, PETSc.COMM_SELF)


def laplace_rows(law: str, cells=LAPLACE_CELLS, box: float = 4.0) -> list[dict]:
    """Pre-tensioned circle at rest: pressure jump and spurious current per mesh."""
    rows = []
    for n in cells:
        with _at_rest(n, box, bulk_size=box / 8, law=law, prestretch=PRESTRETCH) as pb:
            loc = pb.solve_flow()
            tau = float(mb.tension(law, PRESTRETCH, pb.membrane.es))
            speed = np.linalg.norm(pb.stokes.integrator.evaluate("v", loc), axis=-1).max()
            rows.append({"interface_cells": n, "h": 2 * np.pi / n,
                         "jump": _pressure_jump(pb, loc), "reference": tau,
                         "spurious_over_tau": float(speed / tau),
                         "max_abs_J_error": float(np.abs(pb.membrane.stretch(pb.state)
                                                         - PRESTRETCH).max()),
                         "cells": int(pb.mesh.global_num_cells())})
    return rows


def laplace_cases(cells=LAPLACE_CELLS) -> list[dict]:
    """Laplace jump (1e-6 relative) and spurious current (1e-8 of tau/mu, rate 3)."""
    cases = []
    for law in ("hooke", "neo-hookean"):
        rows = laplace_rows(law, cells)
        last = rows[-1]
        cases.append(comparison_case(f"laplace_jump_{law}", last["jump"], last["reference"],
                                     1e-6, rows=rows, formula="tau(a/a0) / a"))
        cases.append(convergence_case(f"laplace_spurious_rate_{law}",
                                      [r["h"] for r in rows],
                                      [r["spurious_over_tau"] for r in rows], 3.0,
                                      quantity="max |u| mu / tau"))
        cases.append(comparison_case(f"laplace_spurious_{law}", last["spurious_over_tau"],
                                     0.0, 1e-8, absolute=True,
                                     interface_cells=last["interface_cells"],
                                     quantity="max |u| mu / tau"))
    return cases


def ellipse_problem(cells: int, reference_radius: float | None = None, law="hooke",
                    box: float = 8.0, stress_free: bool = False):
    """Return the capsule ellipse (a1 = 1.2, a2 = 1/1.2) at rest, Ca = 1 (serial).

    ``stress_free``: the reference circle has the ellipse's perimeter and the labels are
    arc lengths (the elliptical rest shape of the scene), so that ``J_c = 1`` up to the
    interpolation of the labels.  Otherwise the labels are the polar angles on a
    reference circle of radius ``reference_radius`` (default 1: the ellipse is stretched
    and compressed).
    """
    pb = _at_rest(cells, box, law=law, aspect_ratio=ELLIPSE_AXIS**-2)
    if not stress_free:
        rel = pb.positions() - pb.center
        pb.state.nodal["labels"] = np.arctan2(rel[:, 1], rel[:, 0])
        pb.membrane.a_ref = reference_radius or 1.0
    return pb


def energy(pb) -> float:
    """Membrane strain energy ``int_C W(J_c) / J_c dl`` for the problem's law."""
    m = pb.membrane
    jc = m.stretch(pb.state)
    return m.integrator.integrate(mb.strain_energy(m.law, jc, m.es) / jc)


def stress_free_ellipse_row(cells: int, dt: float = 0.1, steps: int = 3) -> dict:
    """Run the stress-free ellipse at rest for ``steps`` steps; velocity, displacement."""
    from pcaps.verify.shear import shear_records

    with ellipse_problem(cells, stress_free=True) as pb:
        x0 = pb.positions().copy()
        d0 = pb.observables()["D"]
        jerr = float(np.abs(pb.membrane.stretch(pb.state) - 1).max())
        recs = shear_records(pb, dt, steps * dt, capillary=1.0)
        # the velocity at the ends of the steps dt, 2 dt, ... (the start's smaller steps,
        # dt/16 .. dt/2, see the transient of the slightly unbalanced discrete shape)
        on_grid = [r for r in recs[1:] if r["t"] >= dt * (1 - 1e-9)]
        vmax = max(r["max_velocity"] for r in on_grid)
        return {"interface_cells": cells, "h": pb.observables()["perimeter"] / cells,
                "max_abs_J_minus_1": jerr, "max_velocity_over_Es": vmax / pb.membrane.es,
                "max_displacement": float(np.abs(pb.positions() - x0).max()),
                "D_change": pb.observables()["D"] - d0, "steps": len(on_grid), "dt": dt}


def stress_free_ellipse_cases(cells=(32, 64, 128), dt: float = 0.1, steps: int = 3):
    """Check that a stress-free ellipse at rest stays put (velocity, displacement)."""
    rows = [stress_free_ellipse_row(n, dt, steps) for n in cells]
    hs = [r["h"] for r in rows]
    last = rows[-1]
    return [convergence_case("stress_free_ellipse_velocity_rate", hs,
                             [r["max_velocity_over_Es"] for r in rows], 3.0, slack=0.5,
                             rows=rows, note="J_c - 1 = O(h^3) from the P3 labels"),
            comparison_case("stress_free_ellipse_displacement", last["max_displacement"],
                            0.0, 1e-7, absolute=True, steps=steps, dt=dt,
                            interface_cells=last["interface_cells"])]


def relaxation_run(law: str, dt: float, t_end: float, cells: int = 32,
                   reference_radius: float = 0.9) -> dict:
    """Relax the pre-tensioned, stretched ellipse at rest: energy, area, D per step."""
    from pcaps.verify.shear import shear_records

    with ellipse_problem(cells, reference_radius=reference_radius, law=law) as pb:
        recs = shear_records(pb, dt, t_end, capillary=1.0)
        remeshes = pb.remeshes
    e = np.array([r["energy_elastic"] for r in recs])
    a = np.array([r["area"] for r in recs])
    ds = np.array([r["D"] for r in recs])
    return {"law": law, "dt": dt, "t_end": t_end, "interface_cells": cells,
            "energy": [float(e[0]), float(e[-1])],
            "max_energy_increase": float(np.diff(e).max()),
            "energy_monotone": bool(np.all(np.diff(e) < 0)),
            "D": [float(ds[0]), float(ds[-1])], "D_monotone": bool(np.all(np.diff(ds) < 0)),
            "area_drift": float(np.abs(a / a[0] - 1).max()), "remeshes": remeshes,
            "steps": len(recs) - 1}


def relaxation_cases(dts=(0.2, 0.1, 0.05), t_end: float = 4.0) -> list[dict]:
    """Energy decreases every step; the area drift against dt (1e-6 at the finest)."""
    cases, runs = [], []
    for dt in dts:
        run_ = relaxation_run("hooke", dt, t_end)
        runs.append(run_)
        cases.append({"name": f"relax_energy_monotone_hooke_dt{dt:g}",
                      "passed": run_["energy_monotone"], **run_})
    neo = relaxation_run("neo-hookean", dts[1], t_end)
    cases.append({"name": f"relax_energy_monotone_neo-hookean_dt{dts[1]:g}",
                  "passed": neo["energy_monotone"], **neo})
    cases.append(convergence_case("relax_area_drift_vs_dt", list(dts),
                                  [r["area_drift"] for r in runs], 2.0,
                                  quantity="max |A / A(0) - 1| over the run"))
    cases.append(comparison_case(f"relax_area_drift_dt{dts[-1]:g}", runs[-1]["area_drift"],
                                 0.0, 1e-6, absolute=True, t_end=t_end))
    return cases


def run(comm=None, quick: bool = False) -> list[dict]:
    """All cases (the capsule-at-rest ones are serial, on ``PETSc.COMM_SELF``).

    ``quick`` shortens the stress-free and relaxation runs (about 45 s instead of 2 min
    on the 2-core VM); the curvature and Laplace cases are the same.
    """
    cases = curvature_cases(comm, SIZES)          # a few seconds; coarser is preasymptotic
    cases += reference_curvature_cases(comm, SIZES[1])
    cases += laplace_cases(LAPLACE_CELLS)          # the 1e-8 target needs 192 elements
    cases += stress_free_ellipse_cases((24, 32, 48) if quick else (32, 64, 128))
    cases += relaxation_cases((0.2, 0.1) if quick else (0.2, 0.1, 0.05),
                              2.0 if quick else 4.0)
    cases += ale.cases(quick)                      # profile carried 10 revolutions
    return cases
