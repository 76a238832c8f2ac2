"""Physics modules of pcaps, one field each (docs/design.md section 2).

:mod:`pcaps.physics.acoustics` holds the first-order (fast time scale) viscous acoustic
field of section 2.1 and equations (3.1)-(3.3) of the paper.
"""
