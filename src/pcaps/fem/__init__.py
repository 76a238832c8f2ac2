"""Finite-element core: Lagrange P1-P3 elements, quadrature, DOF layouts and assembly."""
