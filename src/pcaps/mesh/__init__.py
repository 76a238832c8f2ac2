"""Mesh generation, labels, quality measures and DMPlex loading for pcaps."""
