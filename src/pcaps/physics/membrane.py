"""Capsule membrane on the interface curve C: curvature, tension, bending, load.

Curve fields are Lagrange fields with ``support="interface"`` (DOFs on the interface
vertices and edges only, see :mod:`pcaps.fem.space`).  Implemented here:

* the curvature vector ``h`` from its weak definition (3.8),
  ``int_C h . dh dl = int_C i_c : grad_c dh dl = int_C t . d_l dh dl``, which needs only
  first derivatives of the (isoparametric) geometry, and ``h = h . n`` (2.17);
* tension laws: neo-Hookean (2.14) ``tau = Es (J^(3/2) - J^(-3/2))`` and Hooke's law
  ``tau = Es (J - 1)``, with their strain energies per reference length ``W(J)``
  (``tau = dW/dJ``); the bending moment (2.16) ``m = Eb (h - h0)``, made a P3 curve
  field by an L2 projection (:class:`CurveProjection`) so that ``d_l m`` exists;
* the membrane term of the momentum balance (3.6),
  ``-int_C (tau t (x) t + n (x) grad_c m) : grad dv dl
  = -int_C (tau t + (d_l m) n) . d_l dv dl``, as element vectors on the velocity field.

Sign conventions: ``t`` points along increasing arc length (counter-clockwise), ``n``
is the outward normal ``(t_y, -t_x)``; for a circle of radius R, ``h = n / R`` and
``h = 1/R``.
"""

from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.element import LagrangeLine


def tension(law: str, stretch: np.ndarray | float, shear_modulus: float) -> np.ndarray:
    """In-plane tension for a stretch ratio ``J_c``: (2.14) or Hooke's law.

    Parameters
    ----------
    law : str
        ``"neo-hookean"`` or ``"hooke"``.
    stretch : ndarray
        Stretch ratio ``J_c`` at any set of points.
    shear_modulus : float
        ``Es`` (N/m, or scaled).
    """
    j = np.asarray(stretch, float)
    if law == "neo-hookean":
        return shear_modulus * (j**1.5 - j**-1.5)
    if law == "hooke":
        return shear_modulus * (j - 1.0)
    raise ValueError(f"membrane.law must be 'neo-hookean' or 'hooke', got {law!r}")


def strain_energy(law: str, stretch: np.ndarray | float, shear_modulus: float) -> np.ndarray:
    """Strain energy per unit reference length ``W(J_c)`` of a tension law.

    ``tau = dW/dJ`` and ``W(1) = 0``: Hooke ``W = Es (J - 1)^2 / 2``; neo-Hookean (2.14)
    ``W = Es (2/5 J^(5/2) + 2 J^(-1/2) - 12/5)``.  The membrane energy is
    ``int_C W(J_c) dS = int_C W(J_c) / J_c dl``.
    """
    j = np.asarray(stretch, float)
    if law == "neo-hookean":
        return shear_modulus * (0.4 * j**2.5 + 2.0 * j**-0.5 - 2.4)
    if law == "hooke":
        return 0.5 * shear_modulus * (j - 1.0) ** 2
    raise ValueError(f"membrane.law must be 'neo-hookean' or 'hooke', got {law!r}")


def bending_moment(curvature: np.ndarray, reference_curvature: np.ndarray,
                   bending_modulus: float) -> np.ndarray:
    """Helfrich bending moment (2.16) ``m = Eb (h - h0)`` (scalar curvatures, any points)."""
    return bending_modulus * (np.asarray(curvature, float)
                              - np.asarray(reference_curvature, float))


def outward_normal(tangent: np.ndarray) -> np.ndarray:
    """Outward normal ``(t_y, -t_x)`` of a counter-clockwise curve."""
    return np.stack([tangent[..., 1], -tangent[..., 0]], axis=-1)


class _CurveMass:
    """Curve mass matrix of one interface field, identity on the other DOFs (collective).

    The other fields' DOFs (bulk fields, other curve fields) have no curve entries; they
    get a unit diagonal in the pattern itself (a ``zeroRowsColumns`` on rows missing
    from the pattern fails), so that the layout-wide system is regular.
    """

    def __init__(self, layout, field: str, integrator: fa.CurveIntegrator):
        self.layout, self.field, self.integrator = layout, field, integrator
        dmap = integrator.dofmap(field)
        others = np.setdiff1d(layout.owned_local, layout.fields[field].owned_local)
        other_rows = layout.local_to_global[others].astype(dmap.dtype)[:, None]
        self._ones = np.ones((len(others), 1))
        self._coo = fa.CooMatrix(layout, [(dmap, dmap), (other_rows, other_rows)])

    def assemble(self) -> PETSc.Mat:
        """Assemble on the current geometry."""
        return self._coo.assemble([self.integrator.matrix(fa.CURVE_MASS, self.field),
                                   self._ones])

    def destroy(self) -> None:
        """Free the matrix (collective)."""
        self._coo.destroy()


class _CurveSolve:
    """A curve mass matrix on one interface field and its direct solver (collective)."""

    def __init__(self, layout, field: str, integrator: fa.CurveIntegrator, prefix: str):
        self.layout, self.field, self.integrator, self.prefix = layout, field, integrator, prefix
        self._mass = _CurveMass(layout, field, integrator)
        self._ksp: PETSc.KSP | None = None
        self.assemble()

    def assemble(self) -> None:
        """(Re)assemble the curve mass matrix on the current geometry (collective)."""
        self._mat = self._mass.assemble()
        if self._ksp is None:
            self._ksp = solvers.direct_solver(self._mat, self.prefix, self.layout.mesh.comm)
        else:
            self._ksp.setOperators(self._mat)

    def _solve(self, element_vectors: np.ndarray) -> np.ndarray:
        ci = self.integrator
        rhs = fa.assemble_vector(self.layout, [(ci.local_dofmap(self.field), element_vectors)])
        x = self.layout.create_vec()
        solvers.solve(self._ksp, rhs, x, detail=f"curve mass of {self.field!r}")
        out = self.layout.global_to_local(x)
        solvers.destroy(rhs, x)
        return out

    def destroy(self) -> None:
        """Free the solver and the matrix (collective)."""
        solvers.destroy(self._ksp)
        self._mass.destroy()
        self._ksp = None


class CurvatureSolver(_CurveSolve):
    """Curvature vector ``h`` of the interface from (3.8), in a vector curve field.

    Collective.  The curve mass matrix is assembled once per geometry; call
    :meth:`solve` after the geometry changes with ``reassemble=True``.

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
        Layout containing a 2-component interface field ``field``.
    field : str
        Name of the curvature-vector field.
    prefix : str
        Options prefix of the mass solve.
    """

    def __init__(self, layout, field: str = "h", prefix: str = "membrane_curvature_"):
        fld = layout.fields[field]
        if fld.spec.support != "interface" or fld.ncomp != 2:
            raise ValueError("CurvatureSolver needs a 2-component interface field")
        super().__init__(layout, field,
                         fa.CurveIntegrator(layout, 2 * fld.degree + 2 * layout.mesh.order),
                         prefix)

    def solve(self, reassemble: bool = False) -> np.ndarray:
        """Return the local array of the layout with ``h`` filled in (collective)."""
        if reassemble:
            self.assemble()
        _, _, tangent = self.integrator.geometry()
        return self._solve(self.integrator.flux(self.field, tangent))

    def scalar_curvature(self, local: np.ndarray) -> np.ndarray:
        """Signed curvature ``h = h . n`` at the curve quadrature points (ne, nq)."""
        ci = self.integrator
        _, _, tangent = ci.geometry()
        hvec = ci.evaluate(self.field, local)
        return np.sum(hvec * outward_normal(tangent), axis=-1)


class CurveProjection(_CurveSolve):
    """L2 projection of values at curve quadrature points onto an interface field.

    Collective.  ``project(values_q)`` solves ``int_C f v dl = int_C values v dl`` for the
    field ``f`` (scalar or vector, ``support="interface"``) and returns the local array of
    the layout with ``f`` filled in (other fields zero).  Used for ``h0`` and the bending
    moment ``m`` (a P3 field, so that ``d_l m`` of (3.6) is defined).

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
    field : str
        Name of the interface field.
    integrator : CurveIntegrator, optional
        Quadrature of the values (default: exact for the mass matrix on the geometry).
    prefix : str
        Options prefix of the mass solve.
    """

    def __init__(self, layout, field: str, integrator: fa.CurveIntegrator | None = None,
                 prefix: str = "membrane_projection_"):
        fld = layout.fields[field]
        if fld.spec.support != "interface":
            raise ValueError("CurveProjection needs an interface field")
        self.ncomp = fld.ncomp
        super().__init__(layout, field, integrator or fa.CurveIntegrator(
            layout, 2 * fld.degree + 2 * layout.mesh.order), prefix)

    def project(self, values_q: np.ndarray) -> np.ndarray:
        """Local array with the projection of ``values_q`` (ne, nq[, ncomp]) (collective)."""
        return self._solve(self.integrator.source(self.field, values_q))


def membrane_load(integrator: fa.CurveIntegrator, velocity: str, tension_q: np.ndarray,
                  moment_derivative_q: np.ndarray | None = None) -> np.ndarray:
    """Element vectors of the membrane term of (3.6) on the velocity field.

    Returns the element vectors of ``-int_C (tau t + (d_l m) n) . d_l dv dl`` on the
    owned interface elements, to be added to the momentum residual's right-hand side
    (local; use ``integrator.local_dofmap(velocity)`` to scatter them).

    Parameters
    ----------
    integrator : CurveIntegrator
        Integrator over the interface of the velocity layout.
    velocity : str
        Name of the velocity field.
    tension_q : ndarray, shape (ne, nq)
        Tension at the curve quadrature points.
    moment_derivative_q : ndarray, shape (ne, nq), optional
        ``d_l m`` at the curve quadrature points (bending), or None.
    """
    _, _, tangent = integrator.geometry()
    g = np.asarray(tension_q)[..., None] * tangent
    if moment_derivative_q is not None:
        g = g + np.asarray(moment_derivative_q)[..., None] * outward_normal(tangent)
    return -integrator.flux(velocity, g)


def tension_tangent_tensor(law: str, stretch: np.ndarray, shear_modulus: float,
                           tangent: np.ndarray) -> np.ndarray:
    """Tangent tensor ``M`` of the tension line force with respect to a displacement.

    For a material displacement ``dx`` of the membrane, the tension term of (3.6) changes
    by ``-int_C d_l v . M d_l dx dl`` with
    ``M = J tau'(J) t (x) t + tau (I - t (x) t)`` (stretching along ``t``, rotation of the
    tangent under the current tension).  The compressive part (``tau < 0``) of the
    second term is dropped, so that ``M`` is positive semi-definite: it is used as the
    implicit operator of the time step (a consistent Jacobian where the membrane is in
    tension, and a stable approximation where it is not).  Shape (ne, nq, 2, 2).
    """
    j = np.asarray(stretch, float)
    tau = tension(law, j, shear_modulus)
    if law == "hooke":
        dtau = np.full_like(j, shear_modulus)
    else:
        dtau = shear_modulus * 1.5 * (j**0.5 + j**-2.5)
    tt = tangent[..., :, None] * tangent[..., None, :]
    eye = np.eye(2)
    return (j * dtau)[..., None, None] * tt + np.maximum(tau, 0.0)[..., None, None] * (eye - tt)


def curve_tensor_stiffness(integrator: fa.CurveIntegrator, field: str,
                           tensor_q: np.ndarray) -> np.ndarray:
    """Element matrices of ``int_C d_l v . M d_l u dl`` on a vector field (ne, (2n)^2).

    ``tensor_q`` (ne, nq, 2, 2) at the curve quadrature points; DOFs node-major as in
    ``integrator.dofmap(field)``.
    """
    fld = integrator.layout.fields[field]
    _, dph = integrator.tabulation(fld.degree)
    dx = np.einsum("qn,end->eqd", integrator.dphig, integrator.coords)
    speed = np.linalg.norm(dx, axis=2)
    w = integrator.weights[None, :] / speed
    mat = np.einsum("eq,qa,qb,eqij->eaibj", w, dph, dph, np.asarray(tensor_q))
    n = dph.shape[1] * 2
    return np.ascontiguousarray(mat.reshape(mat.shape[0], n * n))


class BendingLoad:
    """Bending part of the membrane load of (3.6), ``-int_C d_l m (n . d_l v) dl`` (serial).

    ``m = Eb (h - h0)`` (2.16), the signed curvature ``h`` from the weak curvature vector
    (3.8) (:class:`CurvatureSolver`), ``m`` projected onto a P3 curve field so that
    ``d_l m`` exists (:class:`CurveProjection`): the moment form (2.13) of the paper
    (``n (x) grad_c m`` under the curve divergence, integrated by parts).  ``h0`` is a
    material field given by its P3 nodal values per curve element, shape (ne, 4) (with
    Lagrangian membrane nodes it is fixed per node, (3.9) exactly).

    Parameters
    ----------
    mesh : pcaps.mesh.plex.Mesh
        The mesh whose interface is the membrane (its current geometry is used).
    integrator : CurveIntegrator
        The integrator of the velocity layout (the load is assembled with it).
    prefix : str
        Options prefix of its curve solves (``<prefix>h_``, ``<prefix>m_``).
    """

    def __init__(self, mesh, integrator: fa.CurveIntegrator, prefix: str = "membrane_bending_"):
        from pcaps.fem.space import FieldSpec, Layout

        self.layout = Layout(mesh, [FieldSpec("h", 3, 2, support="interface"),
                                    FieldSpec("m", 3, 1, support="interface")])
        self.target = integrator
        self.curvature = CurvatureSolver(self.layout, "h", prefix=prefix + "h_")
        self.projection = CurveProjection(self.layout, "m", prefix=prefix + "m_")

    def destroy(self) -> None:
        """Free the curve solvers and their layout (collective)."""
        self.curvature.destroy()
        self.projection.destroy()
        self.layout.destroy()

    def curvature_nodes(self) -> np.ndarray:
        """Signed curvature ``h . n`` of the current curve at the P3 nodes per element."""
        from pcaps.fem.element import LagrangeLine

        local = self.curvature.solve(reassemble=True)
        ci = self.curvature.integrator
        nodal = self.layout.fields["h"].edge_values(local)[ci.owned]        # (ne, 4, 2)
        dx = np.einsum("mn,end->emd", LagrangeLine(self.layout.mesh.order)
                       .tabulate_derivatives(LagrangeLine(3).nodes), ci.coords)
        normal = outward_normal(dx / np.linalg.norm(dx, axis=2)[..., None])
        return np.sum(nodal * normal, axis=-1)

    def _at(self, integrator: fa.CurveIntegrator, nodes: np.ndarray) -> np.ndarray:
        ph, _ = integrator.tabulation(3)
        return np.einsum("qa,ea->eq", ph, nodes)

    def moment_nodes(self, h0_nodes: np.ndarray, bending_modulus: float) -> np.ndarray:
        """Nodal values per element of the P3 moment ``m = Eb (h - h0)`` (ne, 4)."""
        tq = self.projection.integrator
        m_q = bending_modulus * self._at(tq, self.curvature_nodes() - h0_nodes)
        self.projection.assemble()
        local = self.projection.project(m_q)
        return self.layout.fields["m"].edge_values(local)[tq.owned][..., 0]

    def load(self, field: str, h0_nodes: np.ndarray, bending_modulus: float) -> np.ndarray:
        """Element vectors of ``-int_C d_l m (n . d_l v) dl`` on ``field`` (ne, 2n)."""
        ci = self.target
        m_nodes = self.moment_nodes(h0_nodes, bending_modulus)          # (ne, 4)
        _, dph_m = ci.tabulation(3)
        dm = np.einsum("qa,ea->eq", dph_m, m_nodes)                     # dm/dxi
        dx = np.einsum("qn,end->eqd", ci.dphig, ci.coords)
        speed = np.linalg.norm(dx, axis=2)
        normal = outward_normal(dx / speed[..., None])
        fld = ci.layout.fields[field]
        _, dph = ci.tabulation(fld.degree)
        vec = -np.einsum("q,eq,qa,eqi->eai", ci.weights, dm / speed, dph, normal)
        # (ne, 2n), also on a rank without interface elements (ne = 0)
        return np.ascontiguousarray(vec.reshape(vec.shape[0], 2 * dph.shape[1]))

    def tangent(self, field: str, bending_modulus: float) -> np.ndarray:
        """Approximate bending stiffness ``int_C Eb (n . d_ss u)(n . d_ss v) dl`` (ne, n, n).

        The leading (fourth-order) part of the linearized bending load, element by
        element (the second derivatives of the C0 curve field are broken at the
        vertices, and the variation of the metric is dropped): a preconditioner for the
        Newton-Krylov step, not the exact tangent.
        """
        ci = self.target
        fld = ci.layout.fields[field]
        line = LagrangeLine(fld.degree)
        # second reference derivatives of the Lagrange basis (exact polynomial fit)
        coef = np.linalg.solve(np.vander(line.nodes, fld.degree + 1),
                               np.eye(fld.degree + 1))            # columns: basis coeffs
        d2 = np.stack([np.polyval(np.polyder(coef[:, a], 2), ci.points)
                       for a in range(fld.degree + 1)], axis=1)     # (nq, n)
        dx = np.einsum("qn,end->eqd", ci.dphig, ci.coords)
        speed = np.linalg.norm(dx, axis=2)
        normal = outward_normal(dx / speed[..., None])
        w = bending_modulus * ci.weights[None, :] / speed**3
        mat = np.einsum("eq,qa,qb,eqi,eqj->eaibj", w, d2, d2, normal, normal)
        n = 2 * (fld.degree + 1)
        return np.ascontiguousarray(mat.reshape(mat.shape[0], n, n))

    def energy(self, h0_nodes: np.ndarray, bending_modulus: float) -> float:
        """Bending energy ``Eb/2 int_C (h - h0)^2 dl`` (appendix A) (collective)."""
        ci = self.target
        diff = self._at(ci, self.curvature_nodes() - h0_nodes)
        return 0.5 * bending_modulus * ci.integrate(diff**2)


class MembraneModel:
    """The capsule membrane's mechanics on the nodes of a :class:`MembraneState`.

    The material description: every node carries the label ``Theta`` of the material
    point at it (``state.nodal["labels"]``, the angle on the stress-free reference
    circle of radius ``a_ref``), so that on a curve element
    ``J_c = |dx/dxi| / (a_ref |dTheta/dxi|)`` at the quadrature points -- the exact
    stretch of the discrete membrane, (2.15) without an advection equation.  The tension
    is neo-Hookean (2.14) or Hooke's; with ``Eb > 0`` the Helfrich moment (2.16) enters
    in the moment form (2.13) (:class:`BendingLoad`), ``h0`` per node
    (``state.nodal["h0"]``, the initial curvature).

    Parameters
    ----------
    law : {"neo-hookean", "hooke"}
        Tension law.
    shear_modulus : float
        ``Es`` (scaled: 1 in the units of :class:`pcaps.materials.Scales`).
    bending_modulus : float
        ``Eb`` (scaled, in units of ``Es a0^2``).
    """

    def __init__(self, law: str, shear_modulus: float, bending_modulus: float = 0.0):
        tension(law, 1.0, 1.0)                      # validates the law
        self.law = law
        self.es = float(shear_modulus)
        self.eb = float(bending_modulus)
        self.a_ref = 1.0
        self.bending: BendingLoad | None = None
        self.integrator: fa.CurveIntegrator | None = None

    def attach(self, mesh, integrator: fa.CurveIntegrator, prefix: str) -> None:
        """Use the curve ``integrator`` of the velocity layout of ``mesh`` (collective)."""
        self.integrator = integrator
        self.bending = BendingLoad(mesh, integrator, prefix) if self.eb > 0 else None

    def detach(self) -> None:
        """Free what depends on the mesh (collective)."""
        if self.bending is not None:
            self.bending.destroy()
        self.bending = self.integrator = None

    def rest_shape(self, state, curve, prestretch: float = 1.0) -> None:
        """Set the labels, ``a_ref`` and ``h0`` of the rest shape ``curve`` (collective).

        ``curve`` (an :class:`~pcaps.mesh.curve.EllipseCurve`, mesh units) is the
        stress-free shape stretched by ``prestretch``: ``Theta = 2 pi s / P`` (``s`` the arc
        length, ``P`` the perimeter; the polar angle for a circle) and
        ``a_ref = P / (2 pi prestretch)``, so ``J_c = prestretch`` up to the P3
        interpolation of the labels.  A line membrane without bending only remembers
        lengths: an elliptical rest shape behaves as a circle of the same perimeter (a
        deflated capsule) unless ``Eb > 0`` gives it shape memory through ``h0``.
        """
        x = state.positions()
        if curve.a1 == curve.a2:
            rel = x - np.asarray(curve.center)
            state.nodal["labels"] = np.arctan2(rel[:, 1], rel[:, 0])
            self.a_ref = curve.a1 / prestretch
        else:
            perimeter = curve.perimeter
            state.nodal["labels"] = 2 * np.pi * curve.arc_length(curve.parameter(x)) / perimeter
            self.a_ref = perimeter / (2 * np.pi * prestretch)
        if self.bending is not None:
            state.nodal["h0"] = state.node_average(self.bending.curvature_nodes())

    def _curve(self) -> fa.CurveIntegrator:
        if self.integrator is None:
            raise RuntimeError("MembraneModel: attach() it to a mesh first")
        return self.integrator

    def stretch(self, state) -> np.ndarray:
        """``J_c`` at the curve quadrature points of the current geometry (ne_own, nq)."""
        cu = self._curve()
        dx = np.einsum("qn,end->eqd", cu.dphig, cu.coords)
        dtheta = np.einsum("qn,en->eq", cu.dphig,
                           state.element_labels(state.nodal["labels"], state.own_nodes))
        return np.linalg.norm(dx, axis=2) / (self.a_ref * np.abs(dtheta))

    def tension_tangent(self, state) -> np.ndarray:
        """Tangent tensor of the tension at the curve points (no load computed)."""
        _, _, tangent = self._curve().geometry()
        return tension_tangent_tensor(self.law, self.stretch(state), self.es, tangent)

    def load(self, state, field: str = "v") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Element vectors of the membrane load of (3.6) on the current curve (local).

        Returns the load (tension and, with ``Eb > 0``, the bending moment), the tangent
        tensor of the tension at the curve points (:func:`tension_tangent_tensor`) and
        ``J_c`` there.
        """
        cu = self._curve()
        jc = self.stretch(state)
        _, _, tangent = cu.geometry()
        tau = tension(self.law, jc, self.es)
        mtens = tension_tangent_tensor(self.law, jc, self.es, tangent)
        load = membrane_load(cu, field, tau)
        if self.bending is not None:
            load = load + self.bending.load(field, state.nodal["h0"][state.own_nodes], self.eb)
        return load, mtens, jc

    def tangent(self, mtens: np.ndarray, field: str = "v", bending: bool = True) -> np.ndarray:
        """Element matrices (ne_own, n, n) of the linearized load (``K = -dL/dx``).

        The tension part is exact; with ``bending`` the element-wise bending stiffness of
        :meth:`BendingLoad.tangent` is added (a preconditioner, not the exact tangent).
        """
        kmat = curve_tensor_stiffness(self._curve(), field, mtens)
        m = int(np.sqrt(kmat.shape[1]))
        kmat = kmat.reshape(-1, m, m)
        if bending and self.bending is not None:
            kmat = kmat + self.bending.tangent(field, self.eb)
        return kmat

    def nodal_tangent(self, state, positions: np.ndarray, curve_at, band: int = 24,
                      spacing: int = 50, eps: float = 1e-7) -> np.ndarray:
        """``K = -dL/dX`` on the membrane nodes at ``positions``, (2 nn, 2 nn) (collective).

        The operator of the implicit step (the same on every rank).  The tension part
        is exact (the element matrices of :meth:`tangent`); the bending part is the
        finite-difference Jacobian of the bending load, by colouring: the nodes ``P``
        apart along the curve (``P >= spacing``) are perturbed together, and the change
        of the load at a node is credited to the nearest perturbed node within ``band``
        nodes.  The moment (2.16) reaches other nodes through the curvature and moment
        projections, whose influence decays by about 2 per node: ``band = 24`` keeps it to
        1e-7 of the diagonal, the colouring pollution (distance ``>= P - band``) below
        that, for ``2 P`` load evaluations.  The band matters: the soft modes of the
        membrane (translation, inflation, low wavenumbers) are resisted by the fluid
        only, so an error of 2e-4 of the stiff entries (``band = 12``) left a Newton
        contraction of ~0.6 per iteration at the paper's Eb and 1 ms steps; ``band = 24``
        gives ~0.03 (measured on the bending test scene: 2-4 iterations a step).
        ``curve_at(x)`` is a context manager that places the membrane curve at ``x``
        (nn, 2).
        """
        nn = state.nn
        comm = state.comm
        kmat = np.zeros((2 * nn, 2 * nn))
        with curve_at(positions):
            kt = self.tangent(self.tension_tangent(state), bending=False)
        nodes = state.own_nodes
        if comm.size > 1:
            kt = np.concatenate(comm.allgather(kt))
            nodes = np.concatenate(comm.allgather(nodes))
        dofs = (2 * nodes[:, :, None] + np.arange(2)).reshape(len(nodes), -1)
        np.add.at(kmat, (dofs[:, :, None], dofs[:, None, :]), kt)
        if self.bending is None:
            return kmat
        h0 = state.nodal["h0"][state.own_nodes]
        bending = self.bending
        assert bending is not None

        def bending_load(x: np.ndarray) -> np.ndarray:
            with curve_at(x):
                el = bending.load("v", h0, self.eb)
            out = np.zeros((nn, 2))
            np.add.at(out, state.own_nodes.ravel(), el.reshape(-1, 2))
            return comm.allreduce(out) if comm.size > 1 else out

        base = bending_load(positions)
        where = state.traversal.astype(np.int64)
        groups = max(1, nn // spacing)
        period = -(-nn // groups)
        colour = where % period
        for c in range(period):
            hit = np.flatnonzero(colour == c)
            gap = np.abs(where[:, None] - where[hit][None, :])
            gap = np.minimum(gap, nn - gap)
            nearest = np.argmin(gap, axis=1)
            close = np.flatnonzero(gap[np.arange(nn), nearest] <= band)
            source = hit[nearest[close]]
            for comp in range(2):
                x = np.array(positions, float)
                x[hit, comp] += eps
                change = (bending_load(x) - base) / eps
                kmat[2 * close, 2 * source + comp] -= change[close, 0]
                kmat[2 * close + 1, 2 * source + comp] -= change[close, 1]
        return kmat

    def bending_energy(self, state) -> float:
        """Helfrich energy ``Eb/2 int_C (h - h0)^2 dl`` (appendix A) (collective)."""
        if self.bending is None:
            return 0.0
        return self.bending.energy(state.nodal["h0"][state.own_nodes], self.eb)
