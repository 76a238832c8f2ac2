"""Physical-group tags shared by the mesh generator, the DMPlex loader and the physics.

gmsh writes these tags as physical groups; DMPlex reads them into the ``Face Sets``
(curves) and ``Cell Sets`` (surfaces) labels.
"""

# Curves (dimension 1)
WALL_LEFT = 1
WALL_RIGHT = 2
WALL_BOTTOM = 3
WALL_TOP = 4
INTERFACE = 5          #: the capsule membrane C
BPRIME_BOUNDARY = 6    #: inner boundary of the wall strip = outer boundary of B'

# Surfaces (dimension 2)
INNER = 11             #: inside the capsule
OUTER = 12             #: outer fluid inside B'
WALL_STRIP = 13        #: outer fluid in the wall strip (B minus B')

WALLS = (WALL_LEFT, WALL_RIGHT, WALL_BOTTOM, WALL_TOP)

CURVE_NAMES = {
    WALL_LEFT: "wall_left",
    WALL_RIGHT: "wall_right",
    WALL_BOTTOM: "wall_bottom",
    WALL_TOP: "wall_top",
    INTERFACE: "interface",
    BPRIME_BOUNDARY: "bprime_boundary",
}
SURFACE_NAMES = {INNER: "inner", OUTER: "outer", WALL_STRIP: "wall_strip"}
