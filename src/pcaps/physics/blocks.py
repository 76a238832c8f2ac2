"""Weak-form blocks by name: a COO matrix whose element blocks and their values share keys.

A bilinear form on a mixed layout is a sum of element blocks, one per pair of test and
trial fields (``("v", "p")``: the velocity test functions against the pressure trial
functions) or per other group of entries (``("idle", "idle")``: identity rows).  A
:class:`BlockMatrix` is built from the pattern of each block, by key, and refilled from
the element matrices of each block, by the same keys, so that a form lists its terms
where they are written and nothing has to line up by position.  The blocks are
assembled in the order of the pattern's keys (:class:`pcaps.fem.assemble.CooMatrix`:
entries that meet in one matrix entry are summed in that order).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from petsc4py import PETSc

from pcaps.fem import assemble as fa

#: the key of a block: (test, trial), field names or the name of a group of entries
Block = tuple[str, str]


class BlockMatrix:
    """A PETSc AIJ matrix whose pattern is the union of named element blocks (collective).

    Parameters
    ----------
    layout : pcaps.fem.space.Layout
        Layout giving the global numbering of rows and columns.
    blocks : mapping
        For each block key, the global row map (nelem, R) and column map (nelem, C);
        :meth:`assemble` takes values (nelem, R*C) under the same keys.
    prefix : str, optional
        Options prefix of the matrix.
    """

    def __init__(self, layout, blocks: Mapping[Block, tuple[np.ndarray, np.ndarray]],
                 prefix: str | None = None):
        #: the block keys, in the order their entries are assembled
        self.keys: tuple[Block, ...] = tuple(blocks)
        self._coo = fa.CooMatrix(layout, [blocks[k] for k in self.keys], prefix=prefix)
        self.mat: PETSc.Mat = self._coo.mat

    def assemble(self, values: Mapping[Block, np.ndarray]) -> PETSc.Mat:
        """Refill the matrix with the element values of every block, by key (collective).

        Raises ``ValueError`` naming the blocks missing from ``values`` or unknown.
        """
        missing = [k for k in self.keys if k not in values]
        unknown = [k for k in values if k not in self.keys]
        if missing or unknown:
            raise ValueError(f"BlockMatrix.assemble: blocks missing {missing}, "
                             f"unknown {unknown}")
        return self._coo.assemble([values[k] for k in self.keys])

    def destroy(self) -> None:
        """Free the matrix (collective)."""
        self._coo.destroy()
