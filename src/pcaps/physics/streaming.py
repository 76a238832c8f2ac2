"""The quasi-static streaming around a capsule held in place (paper, section 4.4).

The first-order field (:mod:`pcaps.physics.acoustics`) gives the acoustic stress
``S^a`` (2.11) (:mod:`pcaps.physics.stress`), which drives the time-averaged flow
(3.4)-(3.5), (3.10)-(3.11) of :class:`pcaps.physics.stokes.StokesProblem` with the
capsule held in place:

* an elastic capsule's membrane fixed in its shape (zero interface velocity): the
  acoustic stress jump ``Delta f^a`` (figure 17) and the acoustic moment
  ``M^a = e_z . int_C x x Delta f^a dl`` (figure 18), from the reaction;
* a rigid no-slip cylinder: held fixed, the torque per unit length on it is ``T0`` (the
  moment of the reaction); free to rotate, the flow is linear in the rotation rate, so
  with ``T1`` the torque of the solve with ``Omega = 1 rad/s`` and no acoustic forcing,
  the torque-free rotation rate is ``Omega* = -T0 / T1`` and its flow the superposition
  of the two solves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc
from scipy.special import j0

from pcaps import solvers
from pcaps.fem import assemble as fa
from pcaps.fem.element import LagrangeTriangle
from pcaps.fem.space import FieldSpec, Layout
from pcaps.physics.membrane import outward_normal
from pcaps.physics.stokes import StokesProblem, StokesSolution
from pcaps.physics.stress import acoustic_stress_of


def fixed_capsule_stokes(acoustics, center_m, solver: str = "schur",
                         prefix: str = "streaming_") -> StokesProblem:
    """Return the fixed-interface :class:`StokesProblem` on the mesh of ``acoustics`` (collective).

    ``acoustics`` (an :class:`~pcaps.physics.acoustics.AcousticProblem`) gives the mesh,
    its length unit, the fluids and whether the capsule is rigid; ``center_m`` is the
    pole of moments and rotations (m).  Stresses in Pa (``S0 = 1``).
    """
    inner = None if acoustics.rigid else acoustics.inner.viscosity
    return StokesProblem(acoustics.mesh, acoustics.length_scale, acoustics.outer.viscosity,
                         inner, interface="fixed", rigid=acoustics.rigid, center_m=center_m,
                         stress_scale_Pa=1.0, solver=solver, prefix=prefix)


@dataclass
class StreamingResult:
    """Fixed-capsule streaming of one acoustic solution (SI units).

    Attributes
    ----------
    fixed : StokesSolution
        The solve with the interface held at rest.
    moment_N : float
        ``M^a`` (elastic capsule) or the torque ``T0`` on the held rigid particle, per
        unit length (N), from the reaction (N m / m).
    rotation : StokesSolution or None
        Rigid particle: the solve with ``Omega = 1 rad/s`` and no acoustic forcing.
    torque_per_rate_N_s : float or None
        ``T1``: torque per unit length and unit rotation rate (N s).
    omega_rad_s : float or None
        Torque-free rotation rate ``Omega* = -T0 / T1`` (rad/s, counter-clockwise > 0).
    free_local : ndarray or None
        Local solution of the freely rotating particle, ``fixed + Omega* rotation``.
    stress_max_Pa : float
        Max of ``|S^a|`` over the quadrature points (Pa).
    """

    fixed: StokesSolution
    moment_N: float
    rotation: StokesSolution | None = None
    torque_per_rate_N_s: float | None = None
    omega_rad_s: float | None = None
    free_local: np.ndarray | None = None
    stress_max_Pa: float = 0.0


def solve_streaming(acoustics, stokes: StokesProblem,
                    rotation: StokesSolution | None = None) -> StreamingResult:
    """Acoustic stress (2.11) of ``acoustics`` and the fixed-capsule streaming (collective).

    Parameters
    ----------
    acoustics : AcousticProblem
        A solved first-order problem on the mesh of ``stokes``.
    stokes : StokesProblem
        From :func:`fixed_capsule_stokes`.
    rotation : StokesSolution or None
        A previous ``Omega = 1`` solve of the same ``stokes`` (rigid particle), reused: it
        does not depend on the acoustic field.
    """
    stress = acoustic_stress_of(acoustics, stokes.integrator)
    local_max = float(np.max(np.abs(stress))) if stress.size else 0.0
    smax = stokes.comm.tompi4py().allreduce(local_max, op=MPI.MAX)
    fixed = stokes.solve(stress)
    res = StreamingResult(fixed=fixed, moment_N=fixed.moment_N, stress_max_Pa=smax)
    if stokes.rigid:
        if rotation is None:
            rotation = stokes.solve(None, interface_velocity=stokes.rotation(1.0))
        t1 = rotation.moment_N
        res.rotation = rotation
        res.torque_per_rate_N_s = t1
        res.omega_rad_s = -fixed.moment_N / t1
        # the flow is linear in the interface velocity: superpose (same scaled units)
        res.free_local = fixed.local + res.omega_rad_s * rotation.local
    return res


def nodal_flow(stokes: StokesProblem, local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``<v2>`` (m/s, (nc, nn, 2)) and ``<p2>`` (Pa, (nc, nn)) on the P3 nodes (local)."""
    lay = stokes.layout
    v = lay.fields["v"].cell_values(local) * stokes.velocity_scale
    to_k = LagrangeTriangle(stokes.degree - 1).tabulate(LagrangeTriangle(stokes.degree).nodes)
    p = np.einsum("mn,cn->cm", to_k, lay.fields["p"].cell_values(local)[..., 0])
    act = stokes.active[:, None]
    return v * act[..., None], p * stokes.stress_scale * act


def background_velocity(acoustics, center_m, radius_m: float, n: int = 64) -> np.ndarray:
    """First-order velocity amplitude ``U`` (m/s, complex (2,)) the particle sits in.

    The mean of ``v1`` over a circle of radius ``radius_m`` about the centre: the
    scattered (dipole) potential field has zero mean over any circle about the body and
    its Stokes layer has decayed there, so the mean is that of the incident standing
    waves, ``U J0(k r)`` for ``v ~ cos(k (x - L/2))``; the Bessel factor is divided out
    (collective).
    """
    th = 2 * np.pi * np.arange(n) / n
    c = np.asarray(center_m, float)
    pts = np.stack([c[0] + radius_m * np.cos(th), c[1] + radius_m * np.sin(th)], axis=1)
    xi, _ = acoustics.point_values(pts)
    k = acoustics.omega / acoustics.outer.sound_speed
    return 1j * acoustics.omega * xi.mean(axis=0) / j0(k * radius_m)


def traction_jump(stokes: StokesProblem, solution: StokesSolution) -> dict[str, np.ndarray]:
    """``Delta f^a`` on the membrane: L2 projection of the reaction (collective).

    Returns, at the curve quadrature points of the owned interface elements (local),
    ``points_m``, ``angle_rad`` (position angle about the centre), ``normal_Pa``
    (curve mean removed), ``normal_raw_Pa``, ``tangential_Pa``, ``weights_m`` and
    ``vector_Pa`` (:func:`curve_traction`).
    """
    assert solution.reaction is not None, "traction_jump: a held (fixed-interface) solution"
    load = solution.reaction.copy()
    load.scale(-1.0)                      # R(w) = -int_C Delta f . w dl
    out = curve_traction(stokes, load)
    load.destroy()
    return out


def curve_traction(stokes: StokesProblem, nodal: PETSc.Vec) -> dict[str, np.ndarray]:
    """Return the traction ``f`` (Pa) whose nodal load is ``int_C f . w dl`` (collective).

    ``nodal`` is a global vector of ``stokes``'s layout in its scaled units; only its
    interface velocity DOFs are read.  ``f`` is their L2 projection onto the P_k vector
    fields on the curve (one solve of the curve mass matrix), evaluated at the curve
    quadrature points of the owned interface elements (local arrays): ``points_m``,
    ``angle_rad`` (position angle about the centre), ``normal_Pa`` (curve mean removed:
    a uniform normal load is the pressure level of the enclosed fluid), ``normal_raw_Pa``,
    ``tangential_Pa`` (counterclockwise tangent), ``weights_m`` and ``vector_Pa``.
    """
    lay = stokes.layout
    flay = Layout(stokes.mesh, [FieldSpec("f", stokes.degree, 2, support="interface")])
    cu = fa.CurveIntegrator(flay, stokes.integrator.degree)
    dmap = cu.dofmap("f")
    coo = fa.CooMatrix(flay, [(dmap, dmap)])
    mat = coo.assemble([cu.matrix(fa.CURVE_MASS, "f")])
    rloc = lay.global_to_local(nodal)
    floc = np.zeros(flay.local_size)
    floc[flay.fields["f"].edge_local] = rloc[lay.fields["v"].edge_local]
    rhs = flay.create_vec()
    rhs.zeroEntries()
    flay.local_to_global_insert(floc, rhs)
    x = flay.create_vec()
    ksp = solvers.direct_solver(mat, stokes.prefix + "traction_", stokes.comm)
    solvers.solve(ksp, rhs, x, detail="traction projection")
    val = cu.evaluate("f", flay.global_to_local(x)) * stokes.stress_scale
    xq, wl, tangent = cu.geometry()
    n = outward_normal(tangent)
    fn = np.sum(val * n, axis=-1)
    ft = np.sum(val * tangent, axis=-1)
    perim = cu.integrate(np.ones_like(fn))
    mean_n = cu.integrate(fn) / perim if perim > 0 else 0.0
    d = xq - stokes.center
    solvers.destroy(ksp, mat, rhs, x)
    flay.destroy()
    return {"points_m": xq * stokes.length_scale, "angle_rad": np.arctan2(d[..., 1], d[..., 0]),
            "normal_Pa": fn - mean_n, "normal_raw_Pa": fn, "tangential_Pa": ft,
            "weights_m": wl * stokes.length_scale, "vector_Pa": val}


def traction_curve(stokes: StokesProblem, sol: StokesSolution) -> dict:
    """``Delta f^a`` normal/tangential against the position angle, sorted (all ranks).

    Collective; ranks that hold no interface element contribute empty arrays.
    """
    return gathered_curve(stokes, traction_jump(stokes, sol))


def gathered_curve(stokes: StokesProblem, traction: dict) -> dict:
    """Gather a :func:`curve_traction` result on all ranks, sorted by the angle (collective).

    The keys ``angle_rad``, ``normal_Pa``, ``tangential_Pa``, ``normal_raw_Pa`` and
    ``weights_m``; two tractions on the same curve come back in the same order.
    """
    comm = stokes.comm.tompi4py()
    names = ("angle_rad", "normal_Pa", "tangential_Pa", "normal_raw_Pa", "weights_m")
    gathered = {n: np.concatenate(comm.allgather(traction[n].ravel())) for n in names}
    order = np.argsort(gathered["angle_rad"], kind="stable")
    return {n: v[order] for n, v in gathered.items()}
