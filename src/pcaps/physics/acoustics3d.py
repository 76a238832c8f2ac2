"""First-order viscous acoustics on tetrahedral meshes: the 3-D form of (2.8)-(2.9), (3.1).

The same weak form, scaled units and real form as the 2-D problem
(:mod:`pcaps.physics.acoustics`; the blocks, their coefficients and the constrained
operator with its lift are shared: :func:`~pcaps.physics.acoustics_operator.real_form`,
:class:`~pcaps.physics.acoustics_operator.AcousticOperator`): the displacement ``xi``
(vector P2) and the pressure ``p1`` (scalar P1) with the consistent grad-div term, time
dependence ``e^{+i omega t}``, lengths in mesh units of ``length_scale_m``, the
displacement in units of ``u0`` and the pressure in units of
``p_ref = rho c^2 u0 / length_scale``.

Walls.  Each tagged face set (``Face Sets``) gets a :class:`Wall`: a complex
displacement amplitude (in units of ``u0``) along an axis, ``no-slip`` (every
component given: the moving wall of (3.2)-(3.3) with its tangential no-slip) or
``slip`` (the normal component given, tangential traction zero; planar walls normal to
a coordinate axis).  Where walls of both kinds meet, the constrained components are
the union, each with its own wall's value.

Solver: MUMPS LU under the options prefix (default ``acoustics3d_``); any PETSc KSP/PC
the options name instead (``-acoustics3d_ksp_type gmres -acoustics3d_pc_type asm``).
Collective on the mesh's communicator.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from pcaps.fem.assemble3d import TetIntegrator
from pcaps.fem.space import FieldSpec
from pcaps.fem.space3d import TetLayout
from pcaps.linalg.core import direct_solver, solve
from pcaps.materials import Fluid
from pcaps.physics.acoustics_operator import AcousticOperator, real_form, unit_matrices

#: the fields of the real form, in section order
FIELDS = ("xi_re", "xi_im", "p_re", "p_im")


@dataclass(frozen=True)
class Wall:
    """The first-order condition on one tagged face set.

    Parameters
    ----------
    axis : int
        0, 1 or 2: the direction of the prescribed displacement (a slip wall's normal).
    amplitude : complex
        The displacement along ``axis``, in units of ``u0`` (``e^{i phi}`` for (3.3)).
    kind : str
        ``"no-slip"`` (the other components zero) or ``"slip"`` (free tangentially).
    """

    axis: int
    amplitude: complex
    kind: str = "no-slip"

    def __post_init__(self):
        if self.axis not in (0, 1, 2):
            raise ValueError(f"Wall: axis must be 0, 1 or 2, got {self.axis}")
        if self.kind not in ("no-slip", "slip"):
            raise ValueError(f"Wall: kind must be 'no-slip' or 'slip', got '{self.kind}'")


class Acoustics3D:
    """The first-order acoustic problem on a :class:`~pcaps.mesh.tetra.TetMesh`.

    Parameters
    ----------
    mesh : pcaps.mesh.tetra.TetMesh
        The fluid domain, in units of ``length_scale_m``.
    fluid : pcaps.materials.Fluid
        The fluid (one phase).
    frequency_Hz : float
        Drive frequency.
    walls : dict
        ``{face tag: Wall}``.
    length_scale_m : float
        Metres per mesh unit.
    degree : int
        Displacement degree (2 or 3); the pressure has ``degree - 1``.
    grad_div : float
        The grad-div factor ``g`` (1: ``gamma = rho c^2``).
    prefix : str
        Options prefix of the solver.
    """

    def __init__(self, mesh, fluid: Fluid, frequency_Hz: float, walls: dict,
                 length_scale_m: float, degree: int = 2, grad_div: float = 1.0,
                 prefix: str = "acoustics3d_"):
        if degree not in (2, 3):
            raise ValueError(f"Acoustics3D: displacement degree 2 or 3, got {degree}")
        self.mesh, self.fluid, self.degree = mesh, fluid, degree
        self.omega = 2.0 * np.pi * float(frequency_Hz)
        self.length_scale = float(length_scale_m)
        self.walls = dict(walls)
        self.prefix = prefix
        specs = [FieldSpec("xi_re", degree, 3), FieldSpec("xi_im", degree, 3),
                 FieldSpec("p_re", degree - 1), FieldSpec("p_im", degree - 1)]
        self.layout = TetLayout(mesh, specs)
        self.integrator = TetIntegrator(self.layout, 2 * degree)
        t0 = time.perf_counter()
        self._bc_local, self._bc_values = self._wall_values()
        self.operator = AcousticOperator(self.layout, prefix, self._bc_local)
        on = np.ones((mesh.num_cells, 1))
        self.operator.refill(real_form(unit_matrices(self.integrator), self.coefficients(),
                                       on, grad_div))
        self.assembly_s = time.perf_counter() - t0
        self._ksp: PETSc.KSP | None = None
        self.factorization_s = 0.0

    def coefficients(self) -> dict[str, np.ndarray]:
        """Dimensionless per-cell ``m, nu, b, s`` (the 2-D problem's definitions)."""
        f, w, nc = self.fluid, self.omega, self.mesh.num_cells
        one = np.ones(nc)
        return {"m": one * (w * self.length_scale / f.sound_speed) ** 2,
                "nu": one * w * f.viscosity / f.bulk_modulus,
                "b": one * w * (f.bulk_viscosity - 2.0 / 3.0 * f.viscosity) / f.bulk_modulus,
                "s": one}

    def _wall_values(self) -> tuple[np.ndarray, np.ndarray]:
        """Constrained local DOFs of the walls and their values (collective)."""
        lay = self.layout
        values = np.zeros(lay.local_size)
        picked = []
        for tag in sorted(self.walls):
            wall = self.walls[tag]
            axes = (wall.axis,) if wall.kind == "slip" else (0, 1, 2)
            for part, value in (("xi_re", wall.amplitude.real), ("xi_im", wall.amplitude.imag)):
                dofs = lay.boundary_dofs(part, [tag])
                comp = self._component(part, dofs)
                for axis in axes:
                    sel = dofs[comp == axis]
                    # a DOF another wall drives along its own axis keeps that value
                    if axis != wall.axis:
                        sel = sel[values[sel] == 0.0]
                    values[sel] = value if axis == wall.axis else 0.0
                    picked.append(sel)
        bc = np.unique(np.concatenate(picked)) if picked else np.zeros(0, np.int32)
        return bc.astype(np.int32), values

    def _component(self, field: str, dofs: np.ndarray) -> np.ndarray:
        """Return the vector component (0-2) of each local DOF of a vector field."""
        fld = self.layout.fields[field]
        comp = np.full(self.layout.local_size, -1)
        comp[fld.cell_local] = np.arange(fld.cell_local.shape[1])[None, :] % 3
        return comp[dofs]

    def solve(self) -> np.ndarray:
        """Solve for the first-order field; return the local array (collective)."""
        lay = self.layout
        xbc = lay.create_vec()
        lay.local_to_global_insert(self._bc_values, xbc)
        rhs = self.operator.lifted(xbc)
        if self._ksp is None:
            self._ksp = direct_solver(self.operator.matrix, self.prefix, self.mesh.comm)
            t0 = time.perf_counter()
            self._ksp.setUp()
            self.factorization_s = time.perf_counter() - t0
        x = lay.create_vec()
        solve(self._ksp, rhs, x, detail="3-D first-order acoustics")
        self.iterations = self._ksp.getIterationNumber()
        local = lay.global_to_local(x)
        for v in (x, rhs, xbc):
            v.destroy()
        return local

    @property
    def ksp(self) -> PETSc.KSP | None:
        """The solver (after the first :meth:`solve`)."""
        return self._ksp

    def pressure_scale_Pa(self, u0_m: float) -> float:
        """``p_ref = rho c^2 u0 / length_scale`` (Pa) of a drive amplitude ``u0``."""
        return self.fluid.bulk_modulus * u0_m / self.length_scale

    def destroy(self) -> None:
        """Free the solver, the operator and the layout (collective)."""
        if self._ksp is not None:
            self._ksp.destroy()
        self.operator.destroy()
        self.layout.destroy()
