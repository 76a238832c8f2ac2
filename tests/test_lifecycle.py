"""Life cycle of the problem objects: remeshing releases the old mesh and its solvers.

The old mesh, its layouts, matrices, factorizations and the mesh motion are destroyed
explicitly (``CapsuleProblem.remesh`` / ``destroy``, collective), not left to the garbage
collector (PETSc objects referenced from Python contexts of other PETSc objects are never
collected).  Measured on the 2-core dev VM, capsule in shear (W = 8 a0, 32 curve
elements), a few steps between 20 remeshes: the resident memory grows by 1 % from the
2nd to the 20th remesh (before the redesign: +111 MB per remesh).
"""

import gc

from petsc4py import PETSc

from pcaps.memory import resident_mb
from pcaps.problem import CapsuleProblem
from pcaps.timestepper import Stepper
from pcaps.verify.shear import shear_scene


def _rss_mb() -> float:
    """Resident memory in use (MB): freed heap handed back first."""
    return resident_mb()[0]


def test_remeshing_does_not_grow_the_memory():
    pb = CapsuleProblem(shear_scene(0.05, 8.0, bulk_size=1.0, interface_cells=32),
                        PETSc.COMM_SELF)
    stepper = Stepper(pb, 1.0)
    rss, t = [], 0.0
    for _ in range(20):
        t += 1.0
        stepper.solve(t)
        pb.remesh()
        gc.collect()
        rss.append(_rss_mb())
    stepper.destroy()
    pb.destroy()
    print(f"resident memory after remesh 2: {rss[1]:.0f} MB, after 20: {rss[-1]:.0f} MB")
    assert pb.remeshes == 20
    assert rss[-1] < 1.10 * rss[1]
