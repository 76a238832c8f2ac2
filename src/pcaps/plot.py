"""Figures of per-cell Lagrange fields and of curved meshes (matplotlib, Agg).

Both functions take the per-cell data of :mod:`pcaps.io` (node coordinates in
metres, nodal values in the ordering of :func:`pcaps.io.lagrange_lattice`),
gather it on rank 0 and draw there. Axes are in micrometres. Figures are built
on a :class:`matplotlib.figure.Figure` with an Agg canvas, so no display and no
pyplot global state are involved.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure
from matplotlib.tri import Triangulation
from numpy.typing import ArrayLike, NDArray

from pcaps.io.fields import _validate_collective
from pcaps.io.lattice import subtriangulation
from pcaps.io.parallel import _as_comm, _on_root, gather_cells

__all__ = ["plot_field", "plot_mesh", "plot_streamlines", "plot_traction_jump",
           "plot_time_series"]

_UM = 1e6  # metres -> micrometres


def _window(ax: Any, xlim: Sequence[float] | None, ylim: Sequence[float] | None) -> None:
    ax.set_aspect("equal")
    if xlim is not None:
        ax.set_xlim(xlim[0] * _UM, xlim[1] * _UM)
    if ylim is not None:
        ax.set_ylim(ylim[0] * _UM, ylim[1] * _UM)
    ax.set_xlabel(r"$x$ ($\mu$m)")
    ax.set_ylabel(r"$y$ ($\mu$m)")


def _overlay(ax: Any, curves: Sequence[ArrayLike] | None, color: str) -> None:
    for c in curves or ():
        c = np.asarray(c, dtype=float)
        if c.ndim != 2 or c.shape[1] != 2:
            raise ValueError(f"overlay curves must be (n, 2) arrays in metres, got {c.shape}")
        ax.plot(c[:, 0] * _UM, c[:, 1] * _UM, color=color, linewidth=1.0)


def _save(fig: Figure, path_png: str | os.PathLike[str], dpi: int) -> None:
    out = Path(path_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(out, dpi=dpi)


def plot_field(
    path_png: str | os.PathLike[str],
    k: int,
    cell_nodes: ArrayLike,
    values: ArrayLike,
    title: str,
    label: str,
    curves: Sequence[ArrayLike] | None = None,
    cmap: str = "viridis",
    comm: Any = None,
    *,
    xlim: Sequence[float] | None = None,
    ylim: Sequence[float] | None = None,
    vmin: float | None = None,
    vmax: float | None = None,
    dpi: int = 150,
) -> None:
    """Draw a per-cell Lagrange field as a Gouraud-shaded colour map.

    Collective on ``comm`` (the cells are gathered and rank 0 draws; an error
    on rank 0 is raised on every rank).

    Parameters
    ----------
    path_png : path-like
        Output PNG (parent directory created if missing).
    k : int
        Lagrange degree, 1, 2 or 3.
    cell_nodes : array_like
        ``(ncells, nn, 2)`` node coordinates (m) of the rank's cells.
    values : array_like
        ``(ncells, nn)`` nodal values, or ``(ncells, nn, ncomp)`` for a vector,
        whose Euclidean magnitude is drawn.
    title : str
        Figure title.
    label : str
        Colour-bar label, with units (e.g. ``"p1 (Pa)"``).
    curves : sequence of array_like, optional
        ``(n, 2)`` polylines in metres drawn in white on top (e.g. the membrane).
    cmap : str, optional
        Matplotlib colour map.
    comm : mpi4py.MPI.Comm or None, optional
        Communicator; None for serial.
    xlim, ylim : (float, float), optional
        Zoom window in metres.
    vmin, vmax : float, optional
        Colour range (default: data range).
    dpi : int, optional
        Resolution of the PNG.

    Notes
    -----
    Each cell is drawn as its ``k**2`` sub-triangles through the Lagrange nodes
    (:func:`pcaps.io.subtriangulation`) with the exact nodal values, linearly
    shaded in between; points are per cell, so jumps across an interface stay
    sharp.
    """
    comm = _as_comm(comm)
    kk, x, fields, _ = _validate_collective(comm, k, cell_nodes, {"values": values}, None)
    gathered = gather_cells(comm, x, fields["values"])

    def draw() -> None:
        assert gathered is not None
        gx, gv = gathered
        if gx.shape[0] == 0:
            raise ValueError(f"no cells to plot for {str(path_png)!r}")
        if gv.ndim == 3:
            gv = np.linalg.norm(gv, axis=2)
        nn = gx.shape[1]
        sub = subtriangulation(kk)
        tris = (np.arange(gx.shape[0])[:, None, None] * nn + sub[None]).reshape(-1, 3)
        pts = gx.reshape(-1, 2) * _UM
        tri = Triangulation(pts[:, 0], pts[:, 1], tris)
        fig = Figure(figsize=(6.4, 5.2), layout="constrained")
        ax = fig.add_subplot()
        art = ax.tripcolor(
            tri, gv.reshape(-1), shading="gouraud", cmap=cmap, vmin=vmin, vmax=vmax
        )
        fig.colorbar(art, ax=ax, label=label)
        _overlay(ax, curves, "white")
        _window(ax, xlim, ylim)
        ax.set_title(title)
        _save(fig, path_png, dpi)

    _on_root(comm, draw)


def _edge_polylines(x: NDArray[np.float64], k: int, samples: int) -> NDArray[np.float64]:
    """Points along the three (curved) edges of every cell, ``(ncells*3, samples, 2)``.

    Each edge is the degree-``k`` Lagrange interpolant through its vertices and
    edge nodes (the isoparametric edge of the cell), sampled at ``samples``
    equally spaced parameters.
    """
    verts = ((0, 1), (1, 2), (2, 0))
    nodes = []
    for e, (a, b) in enumerate(verts):
        inner = [3 + e * (k - 1) + j for j in range(k - 1)]
        nodes.append([a, *inner, b])
    edge_x = x[:, np.array(nodes), :]  # (ncells, 3, k+1, 2)
    tj = np.linspace(0.0, 1.0, k + 1)
    s = np.linspace(0.0, 1.0, samples)
    basis = np.ones((k + 1, samples))
    for j in range(k + 1):
        for m in range(k + 1):
            if m != j:
                basis[j] *= (s - tj[m]) / (tj[j] - tj[m])
    curve = np.einsum("cejd,js->cesd", edge_x, basis)
    return curve.reshape(-1, samples, 2)


def plot_mesh(
    path_png: str | os.PathLike[str],
    cell_nodes: ArrayLike,
    k: int,
    title: str | None = None,
    curves: Sequence[ArrayLike] | None = None,
    comm: Any = None,
    *,
    cell_region: ArrayLike | None = None,
    xlim: Sequence[float] | None = None,
    ylim: Sequence[float] | None = None,
    linewidth: float = 0.3,
    samples_per_edge: int | None = None,
    dpi: int = 150,
) -> None:
    """Draw the cell edges of a (curved) Lagrange mesh.

    Collective on ``comm`` (the cells are gathered and rank 0 draws; an error
    on rank 0 is raised on every rank).

    Parameters
    ----------
    path_png : path-like
        Output PNG (parent directory created if missing).
    cell_nodes : array_like
        ``(ncells, nn, 2)`` node coordinates (m) of the rank's cells.
    k : int
        Lagrange degree of the geometry, 1, 2 or 3.
    title : str, optional
        Figure title.
    curves : sequence of array_like, optional
        ``(n, 2)`` polylines in metres drawn in red on top.
    comm : mpi4py.MPI.Comm or None, optional
        Communicator; None for serial.
    cell_region : array_like, optional
        ``(ncells,)`` region tags; when given the cells are filled with a light
        colour per region.
    xlim, ylim : (float, float), optional
        Zoom window in metres.
    linewidth : float, optional
        Width of the cell edges.
    samples_per_edge : int, optional
        Points per drawn edge (default ``4k + 1``); curved edges are drawn as
        the degree-``k`` interpolant through their edge nodes.
    dpi : int, optional
        Resolution of the PNG.
    """
    comm = _as_comm(comm)
    kk, x, _, region = _validate_collective(comm, k, cell_nodes, {}, cell_region)
    arrays = [x] if region is None else [x, region]
    gathered = gather_cells(comm, *arrays)
    samples = 4 * kk + 1 if samples_per_edge is None else max(2, int(samples_per_edge))

    def draw() -> None:
        assert gathered is not None
        gx = gathered[0]
        if gx.shape[0] == 0:
            raise ValueError(f"no cells to plot for {str(path_png)!r}")
        fig = Figure(figsize=(6.4, 5.2), layout="constrained")
        ax = fig.add_subplot()
        lines = _edge_polylines(gx, kk, samples) * _UM
        if region is not None:
            gr = gathered[1]
            outline = lines.reshape(gx.shape[0], 3 * samples, 2)
            _, colour_index = np.unique(gr, return_inverse=True)
            palette = np.array(
                [[0.80, 0.88, 0.97], [0.99, 0.86, 0.74], [0.82, 0.93, 0.80], [0.93, 0.84, 0.93]]
            )
            ax.add_collection(
                PolyCollection(
                    outline,
                    facecolors=palette[colour_index % len(palette)],
                    edgecolors="none",
                )
            )
        ax.add_collection(LineCollection(lines, colors="k", linewidths=linewidth))
        ax.autoscale_view()
        _overlay(ax, curves, "tab:red")
        _window(ax, xlim, ylim)
        if title:
            ax.set_title(title)
        _save(fig, path_png, dpi)

    _on_root(comm, draw)


def plot_streamlines(path_png: str | os.PathLike[str], comm: Any, nodes: ArrayLike,
                     velocity: ArrayLike, centre: ArrayLike, half_width: float,
                     outline: ArrayLike | None, title: str, n: int = 160) -> None:
    """Streamlines of a velocity over its speed on a regular grid near the capsule.

    The P3 nodal values of the cells near the window are gathered on rank 0 and
    interpolated linearly (``scipy.interpolate.griddata``) onto an ``n x n`` grid
    (collective; rank 0 draws).  ``nodes`` (nc, nn, 2) and ``velocity`` (nc, nn, 2) in
    SI units, ``centre`` and ``half_width`` (m) the window.
    """
    comm = _as_comm(comm)
    nodes, velocity = np.asarray(nodes, float), np.asarray(velocity, float)
    c = np.asarray(centre, float)
    cen = nodes.mean(axis=1)
    near = np.all(np.abs(cen - c) < 1.3 * half_width, axis=1)
    pts = np.concatenate(comm.allgather(nodes[near].reshape(-1, 2)))
    vals = np.concatenate(comm.allgather(velocity[near].reshape(-1, 2)))

    def draw() -> None:
        from scipy.interpolate import griddata

        xs = np.linspace(c[0] - half_width, c[0] + half_width, n)
        ys = np.linspace(c[1] - half_width, c[1] + half_width, n)
        gx, gy = np.meshgrid(xs, ys)
        u = griddata(pts, vals[:, 0], (gx, gy), method="linear")
        v = griddata(pts, vals[:, 1], (gx, gy), method="linear")
        fig = Figure(figsize=(6.4, 5.4), layout="constrained")
        ax = fig.add_subplot()
        art = ax.pcolormesh(gx * _UM, gy * _UM, np.hypot(u, v), shading="auto",
                            cmap="viridis")
        fig.colorbar(art, ax=ax, label="|<v2>| (m/s)")
        ok = np.isfinite(u) & np.isfinite(v)
        ax.streamplot(xs * _UM, ys * _UM, np.where(ok, u, 0.0), np.where(ok, v, 0.0),
                      color="white", density=1.6, linewidth=0.6, arrowsize=0.7)
        if outline is not None:
            _overlay(ax, [outline], "red")
        _window(ax, None, None)
        ax.set_title(title)
        _save(fig, path_png, 100)

    _on_root(comm, draw)


def plot_traction_jump(path_png: str | os.PathLike[str], data: dict, title: str) -> None:
    """Plot the normal (mean removed) and tangential ``Delta f^a`` against alpha (fig. 17).

    Serial (rank 0 calls it).
    """
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot()
    alpha = np.mod(data["angle_rad"], 2 * np.pi)
    order = np.argsort(alpha)
    ax.plot(alpha[order] / np.pi, data["normal_Pa"][order], label="normal (mean removed)")
    ax.plot(alpha[order] / np.pi, data["tangential_Pa"][order],
            label=data.get("tangential_label", "tangential"))
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlabel(data.get("angle_label", "position angle alpha / pi"))
    ax.set_ylabel("Delta f^a (Pa)")
    ax.set_title(title)
    ax.legend()
    _save(fig, path_png, 100)


def plot_time_series(path_png: str | os.PathLike[str], t: ArrayLike,
                     series: Sequence[tuple[str, ArrayLike]], xlabel: str) -> None:
    """Curves side by side against ``t``: ``series`` = [(label, values), ...] (serial)."""
    fig = Figure(figsize=(4.5 * len(series), 3.5), layout="constrained")
    for i, (label, values) in enumerate(series):
        ax = fig.add_subplot(1, len(series), i + 1)
        ax.plot(np.asarray(t), np.asarray(values))
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
    _save(fig, path_png, 120)
