"""The acoustic part of the time-averaged second-order stress (2.11).

``<P2> = -<p2> I + mu (grad <v2> + grad <v2>^T) + S^a`` with the acoustic part
(``lambda = mu_b - 2/3 mu``, ``v1 = i omega xi``, ``<a b> = Re(a conj(b)) / 2``)

``S^a = - mu <grad v1 . grad xi + grad xi^T . grad v1^T> - lambda <grad xi^T : grad v1> I
+ <P1(xi) . [(div xi) I - grad xi^T]>``,

``grad xi[a, b] = d xi_a / d x_b``, and the sign-corrected first-order stress of
docs/design.md point 0 in its mixed form (point 0b),
``P1 = -beta p1 I + i omega mu (grad xi + grad xi^T)``,
``beta = 1 + i omega lambda / (rho0 c0^2)``, with ``div xi = -p1 / (rho0 c0^2)`` wherever
(2.11) needs the divergence (the P2 pressure of the mixed first-order solution, not the
divergence of the P3 displacement).  All coefficients are those of the cell's phase.
"""

from __future__ import annotations

import numpy as np

from pcaps.fem import assemble as fa


def _mean(a: np.ndarray, b: np.ndarray, subscripts: str) -> np.ndarray:
    """Time average ``<a b> = Re(a conj(b)) / 2`` of a contraction given by ``subscripts``."""
    return 0.5 * np.real(np.einsum(subscripts, a, np.conj(b)))


def acoustic_stress(grad_xi: np.ndarray, p1: np.ndarray, omega: float, mu, mu_b,
                    bulk_modulus) -> np.ndarray:
    """Return the acoustic part ``S^a`` of the time-averaged stress (2.11), SI units.

    Parameters
    ----------
    grad_xi : ndarray (..., 2, 2), complex
        ``d xi_a / d x_b`` of the displacement amplitude.
    p1 : ndarray (...), complex
        Pressure amplitude (Pa) of the mixed first-order solution; ``-p1 / (rho0 c0^2)``
        replaces ``div xi`` (docs/design.md 0b).
    omega : float
        Angular frequency (rad/s).
    mu, mu_b, bulk_modulus : float or ndarray broadcastable to (...)
        Shear and bulk viscosity (Pa s) and ``rho0 c0^2`` (Pa) of the local phase.

    Returns
    -------
    ndarray (..., 2, 2), real
        ``S^a[a, b]``; ``S^a : grad w`` is its action on a test function.
    """
    g = np.asarray(grad_xi, complex)
    p1 = np.asarray(p1, complex)
    mu = np.asarray(mu, float)[..., None, None]
    lam = np.asarray(mu_b, float)[..., None, None] - 2.0 / 3.0 * mu
    kb = np.asarray(bulk_modulus, float)[..., None, None]
    eye = np.eye(2)
    gv = 1j * omega * g                                   # grad v1
    # <grad v1 . grad xi> (second line of (2.11), first two terms)
    m = _mean(gv, g, "...ik,...kj->...ij")
    visc = -mu * (m + np.swapaxes(m, -1, -2))
    visc = visc - lam * np.trace(m, axis1=-2, axis2=-1)[..., None, None] * eye
    # P1 . [(div xi) I - grad xi^T] with the mixed pressure (docs/design.md 0, 0b)
    beta = 1.0 + 1j * omega * lam / kb
    pp = p1[..., None, None]
    sym = g + np.swapaxes(g, -1, -2)
    stress1 = -beta * pp * eye + 1j * omega * mu * sym
    cof = -(pp / kb) * eye - np.swapaxes(g, -1, -2)
    return visc + _mean(stress1, cof, "...ik,...kj->...ij")


def acoustic_stress_of(problem, integrator: fa.CellIntegrator) -> np.ndarray:
    """``S^a`` (2.11) of a solved :class:`~pcaps.physics.acoustics.AcousticProblem` (Pa).

    ``integrator`` is the streaming problem's cell integrator: the acoustic fields are
    evaluated with the same rule on the same mesh, so the points coincide (local).
    Zero on the cells the acoustic problem leaves out (a rigid particle).
    """
    ci = fa.CellIntegrator(problem.layout, integrator.degree)
    q = problem.quadrature_fields(ci)
    inner = problem.inner_cells[:, None]

    def prop(name: str) -> np.ndarray:
        return np.where(inner, getattr(problem.inner, name), getattr(problem.outer, name))

    stress = acoustic_stress(q.grad_xi, q.p1, problem.omega, prop("viscosity"),
                             prop("bulk_viscosity"), prop("bulk_modulus"))
    return stress * problem.active[:, None, None, None]
