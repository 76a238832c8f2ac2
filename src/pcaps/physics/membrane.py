"""Capsule membrane on the interface curve C: curvature, tension, bending, load.

Curve fields are Lagrange fields with ``support="interface"`` (DOFs on the interface
vertices and edges only, see :mod:`pcaps.fem.space`).  Implemented here:

* the curvature vector ``h`` from its weak definition (3.8),
  ``int_C h . dh dl = int_C i_c : grad_c dh dl = int_C t . d_l dh dl``, which needs only
  first derivatives of the (isoparametric) geometry, and ``h = h . n`` (2.17);
* tension laws: neo-Hookean (2.14) ``tau = Es (J^(3/2) - J^(-3/2))`` and Hooke's law
  ``tau = Es (J - 1)``; the bending moment (2.16) ``m = Eb (h - h0)``;
* the membrane term of the momentum balance (3.6),
  ``-int_C (tau t (x) t + n (x) grad_c m) : grad dv dl
  = -int_C (tau t + (d_l m) n) . d_l dv dl``, as element vectors on the velocity field.

Sign conventions: ``t`` points along increasing arc length (counter-clockwise), ``n``
is the outward normal ``(t_y, -t_x)``; for a circle of radius R, ``h = n / R`` and
``h = 1/R``.
"""

from __future__ import annotations

import numpy as np

from pcaps.fem import assemble as fa


def tension(law: str, stretch: np.ndarray, shear_modulus: float) -> np.ndarray:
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


def outward_normal(tangent: np.ndarray) -> np.ndarray:
    """Outward normal ``(t_y, -t_x)`` of a counter-clockwise curve."""
    return np.stack([tangent[..., 1], -tangent[..., 0]], axis=-1)


class CurvatureSolver:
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
        self.layout = layout
        self.field = field
        fld = layout.fields[field]
        if fld.spec.support != "interface" or fld.ncomp != 2:
            raise ValueError("CurvatureSolver needs a 2-component interface field")
        self.integrator = fa.CurveIntegrator(layout, 2 * fld.degree + 2 * layout.mesh.order)
        dmap = self.integrator.dofmap(field)
        self._coo = fa.CooMatrix(layout, [(dmap, dmap)])
        self.prefix = prefix
        self._ksp = None
        self._assemble()

    def _assemble(self) -> None:
        mat = self._coo.assemble([self.integrator.matrix(fa.CURVE_MASS, self.field)])
        self._mat = self._fill_unused_rows(mat)
        if self._ksp is None:
            self._ksp = fa.direct_solver(self._mat, self.prefix, self.layout.mesh.comm)
        else:
            self._ksp.setOperators(self._mat)

    def _fill_unused_rows(self, mat):
        """Put ones on the diagonal of DOFs of other fields (they have no curve entries)."""
        lay = self.layout
        others = np.setdiff1d(lay.owned_local, lay.fields[self.field].owned_local)
        if len(others):
            rows = lay.local_to_global[others].astype(np.int32)
            mat.zeroRowsColumns(rows, 1.0)
        return mat

    def solve(self, reassemble: bool = False) -> np.ndarray:
        """Return the local array of the layout with ``h`` filled in (collective)."""
        if reassemble:
            self._assemble()
        ci = self.integrator
        _, _, tangent = ci.geometry()
        rhs = fa.assemble_vector(self.layout, [(ci.local_dofmap(self.field),
                                                ci.flux(self.field, tangent))])
        x = self.layout.create_vec()
        fa.solve(self._ksp, rhs, x)
        return self.layout.global_to_local(x)

    def scalar_curvature(self, local: np.ndarray) -> np.ndarray:
        """Signed curvature ``h = h . n`` at the curve quadrature points (ne, nq)."""
        ci = self.integrator
        _, _, tangent = ci.geometry()
        hvec = ci.evaluate(self.field, local)
        return np.sum(hvec * outward_normal(tangent), axis=-1)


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
