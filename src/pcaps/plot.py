"""Figures of per-cell Lagrange fields, curved meshes, flows and curves (matplotlib, Agg).

The field functions take the per-cell data of :mod:`pcaps.io` (node coordinates in
metres, nodal values in the ordering of :func:`pcaps.io.lagrange_lattice`), gather it
on rank 0 and draw there, on the exact sub-triangulation of the cells (a P3 cell as its
nine sub-triangles through its nodes), so that boundary layers keep their width.
Conventions of every figure: axes in micrometres, values with an SI prefix chosen from
their range (:func:`si_unit`: kPa, um/s), labels in mathtext, phases as fractions of
pi (:func:`phase_text`), a title; a colour scale that a few isolated nodes would
dominate (the corner values of the first-order pressure, where the two walls' motions
meet) is capped at the 99.9th percentile, with the true maximum and where it is said
under the colour bar.  Every function returns its :class:`matplotlib.figure.Figure`
(on rank 0; None on the others) for scripts that restyle or save it elsewhere.
Figures are built with an Agg canvas: no display and no pyplot global state.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from fractions import Fraction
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

__all__ = ["phase_text", "plot_field", "plot_mesh", "plot_streamlines", "plot_time_series",
           "plot_traction_jump", "si_unit"]

_UM = 1e6  # metres -> micrometres
_PREFIXES = {-9: "n", -6: "\u00b5", -3: "m", 0: "", 3: "k", 6: "M", 9: "G"}
#: the percentile a colour scale is capped at when the maximum stands out
ROBUST_PERCENTILE = 99.9
#: ... by more than this factor
ROBUST_FACTOR = 1.2


def si_unit(magnitude: float, unit: str) -> tuple[float, str]:
    """Return ``(factor, prefixed unit)`` for values of about ``magnitude`` in ``unit``.

    The prefix (n, u, m, k, M, G) puts ``magnitude * factor`` in [1, 1000); it applies
    to the first symbol: ``si_unit(4.9e5, "Pa") == (1e-3, "kPa")``,
    ``si_unit(2e-6, "m/s") == (1e6, "um/s")`` (with the micro sign).
    """
    if not math.isfinite(magnitude) or magnitude <= 0.0:
        return 1.0, unit
    exponent = int(3 * math.floor(math.log10(magnitude) / 3))
    exponent = min(max(exponent, -9), 9)
    return 10.0**-exponent, _PREFIXES[exponent] + unit


def phase_text(phi: float) -> str:
    r"""Return a phase as a mathtext fraction of pi (``$15\pi/64$``), else in rad."""
    f = Fraction(phi / math.pi).limit_denominator(256)
    if abs(float(f) * math.pi - phi) > 1e-9 * max(1.0, abs(phi)):
        return f"{phi:.4g} rad"
    if f == 0:
        return "$0$"
    top = {1: "", -1: "-"}.get(f.numerator, str(f.numerator))
    return f"${top}\\pi$" if f.denominator == 1 else f"${top}\\pi/{f.denominator}$"


def _robust_range(values: NDArray[np.float64], points: NDArray[np.float64],
                  vmin: float | None, vmax: float | None) -> tuple[float, float, str]:
    """Colour range and a note: capped at ROBUST_PERCENTILE when a few nodes stand out."""
    lo = float(np.min(values)) if vmin is None else vmin
    if vmax is not None:
        return lo, vmax, ""
    top = float(np.max(values))
    cap = float(np.percentile(values, ROBUST_PERCENTILE))
    if cap > 0 and top > ROBUST_FACTOR * cap:
        where = points[int(np.argmax(values))] * _UM
        return lo, cap, f"max {{}} at ({where[0]:.3g}, {where[1]:.3g}) $\\mu$m"
    return lo, top, ""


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
    unit: str | None = None,
    dpi: int = 150,
) -> Figure | None:
    """Draw a per-cell Lagrange field as a Gouraud-shaded colour map; return the figure.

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
        Colour-bar label: the quantity (mathtext), with its unit unless ``unit`` is
        given (e.g. ``"p1 (Pa)"``).
    curves : sequence of array_like, optional
        ``(n, 2)`` polylines in metres drawn in white on top (e.g. the membrane).
    cmap : str, optional
        Matplotlib colour map.
    comm : mpi4py.MPI.Comm or None, optional
        Communicator; None for serial.
    xlim, ylim : (float, float), optional
        Zoom window in metres.
    vmin, vmax : float, optional
        Colour range in ``unit`` (SI; default: the data's, capped at the 99.9th
        percentile when the maximum stands out by a factor 1.2, the maximum and its
        place then written under the colour bar).
    unit : str, optional
        The SI unit of ``values``: the colour bar then shows them with a prefix
        (:func:`si_unit`) and ``label (prefixed unit)``.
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
        pts = gx.reshape(-1, 2)
        tri = Triangulation(pts[:, 0] * _UM, pts[:, 1] * _UM, tris)
        flat = gv.reshape(-1)
        shown = _in_window(pts, xlim, ylim)
        lo, hi, note = _robust_range(flat[shown], pts[shown], vmin, vmax)
        factor, prefixed = si_unit(max(abs(lo), abs(hi)), unit) if unit else (1.0, "")
        fig = Figure(figsize=(6.4, 5.2), layout="constrained")
        ax = fig.add_subplot()
        art = ax.tripcolor(tri, flat * factor, shading="gouraud", cmap=cmap,
                           vmin=lo * factor, vmax=hi * factor)
        bar = fig.colorbar(art, ax=ax, label=f"{label} ({prefixed})" if unit else label,
                           extend="max" if note else "neither")
        if note:
            top = float(np.max(flat[shown])) * factor
            bar.ax.set_xlabel(note.format(f"{top:.3g} {prefixed}"), fontsize=7,
                              rotation=0, ha="right")
        _overlay(ax, curves, "white")
        _window(ax, xlim, ylim)
        ax.set_title(title)
        _save(fig, path_png, dpi)
        return fig

    return _on_root(comm, draw)


def _in_window(points: NDArray[np.float64], xlim: Sequence[float] | None,
               ylim: Sequence[float] | None) -> NDArray[np.bool_]:
    """Return which points (m) are inside the zoom window (all without one)."""
    inside = np.ones(len(points), bool)
    for axis, lim in ((0, xlim), (1, ylim)):
        if lim is not None:
            inside &= (points[:, axis] >= lim[0]) & (points[:, axis] <= lim[1])
    return inside if inside.any() else np.ones(len(points), bool)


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
) -> Figure | None:
    """Draw the cell edges of a (curved) Lagrange mesh; return the figure.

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
        return fig

    return _on_root(comm, draw)


def plot_streamlines(path_png: str | os.PathLike[str], comm: Any, nodes: ArrayLike,
                     velocity: ArrayLike, centre: ArrayLike, half_width: float,
                     outline: ArrayLike | None, title: str, n: int = 160,
                     label: str = r"$|\langle \mathbf{v}_2 \rangle|$") -> Figure | None:
    """Streamlines of a velocity over its speed near the capsule; return the figure.

    The speed is drawn on the exact sub-triangulation of the P3 cells near the window
    (so the membrane's boundary layer keeps its width); the streamlines follow the
    nodal values interpolated linearly (``scipy.interpolate.griddata``) onto an
    ``n x n`` grid.  Collective; rank 0 draws.  ``nodes`` (nc, nn, 2) and ``velocity``
    (nc, nn, 2) in SI units, ``centre`` and ``half_width`` (m) the window.
    """
    comm = _as_comm(comm)
    nodes, velocity = np.asarray(nodes, float), np.asarray(velocity, float)
    c = np.asarray(centre, float)
    near = np.all(np.abs(nodes.mean(axis=1) - c) < 1.5 * half_width, axis=1)
    cells = np.concatenate(comm.allgather(nodes[near]))
    cell_velocity = np.concatenate(comm.allgather(velocity[near]))

    def draw() -> Figure:
        from scipy.interpolate import griddata

        nn = cells.shape[1]
        k = int(round((math.sqrt(8 * nn + 1) - 3) / 2))
        tris = (np.arange(len(cells))[:, None, None] * nn
                + subtriangulation(k)[None]).reshape(-1, 3)
        pts, vals = cells.reshape(-1, 2), cell_velocity.reshape(-1, 2)
        speed = np.hypot(vals[:, 0], vals[:, 1])
        window = [(c[0] - half_width, c[0] + half_width), (c[1] - half_width,
                                                            c[1] + half_width)]
        shown = _in_window(pts, *window)
        factor, prefixed = si_unit(float(speed[shown].max()), "m/s")
        fig = Figure(figsize=(6.4, 5.4), layout="constrained")
        ax = fig.add_subplot()
        art = ax.tripcolor(Triangulation(pts[:, 0] * _UM, pts[:, 1] * _UM, tris),
                           speed * factor, shading="gouraud", cmap="viridis",
                           vmin=0.0, vmax=float(speed[shown].max()) * factor)
        fig.colorbar(art, ax=ax, label=f"{label} ({prefixed})")
        xs = np.linspace(*window[0], n)
        ys = np.linspace(*window[1], n)
        gx, gy = np.meshgrid(xs, ys)
        u = griddata(pts, vals[:, 0], (gx, gy), method="linear")
        v = griddata(pts, vals[:, 1], (gx, gy), method="linear")
        ok = np.isfinite(u) & np.isfinite(v)
        ax.streamplot(xs * _UM, ys * _UM, np.where(ok, u, 0.0), np.where(ok, v, 0.0),
                      color="white", density=1.6, linewidth=0.6, arrowsize=0.7)
        if outline is not None:
            _overlay(ax, [outline], "red")
        _window(ax, *window)
        ax.set_title(title)
        _save(fig, path_png, 120)
        return fig

    return _on_root(comm, draw)


def plot_traction_jump(path_png: str | os.PathLike[str], data: dict,
                       title: str) -> Figure:
    """Plot the normal (mean removed) and tangential ``Delta f^a`` against alpha (fig. 17).

    Serial (rank 0 calls it); returns the figure.  ``data``: ``angle_rad``,
    ``normal_Pa``, ``tangential_Pa`` and optionally ``tangential_label``,
    ``angle_label`` (mathtext).
    """
    fig = Figure(figsize=(6.4, 4.2), layout="constrained")
    ax = fig.add_subplot()
    alpha = np.mod(data["angle_rad"], 2 * np.pi)
    order = np.argsort(alpha)
    scale = max(float(np.max(np.abs(data["normal_Pa"]))),
                float(np.max(np.abs(data["tangential_Pa"]))))
    factor, prefixed = si_unit(scale, "Pa")
    ax.plot(alpha[order] / np.pi, data["normal_Pa"][order] * factor,
            label=r"normal, $\Delta f^a_n - \langle \Delta f^a_n \rangle$")
    ax.plot(alpha[order] / np.pi, data["tangential_Pa"][order] * factor,
            label=data.get("tangential_label", r"tangential, $\Delta f^a_t$"))
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_xlim(0.0, 2.0)
    ax.set_xlabel(data.get("angle_label", r"position angle $\alpha / \pi$"))
    ax.set_ylabel(f"$\\Delta f^a$ ({prefixed})")
    ax.grid(alpha=0.3)
    # the legend between the title and the axes, never over the curves
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.01, 1.0, 0.1), mode="expand",
              ncol=2, fontsize=8, frameon=False, borderaxespad=0.0)
    ax.set_title(title, pad=24)
    _save(fig, path_png, 120)
    return fig


def plot_time_series(path_png: str | os.PathLike[str], t: ArrayLike,
                     series: Sequence[tuple[str, ArrayLike]], xlabel: str,
                     title: str = "") -> Figure:
    """Curves side by side against ``t``: ``series`` = [(label, values), ...] (serial).

    Returns the figure; labels in mathtext.
    """
    fig = Figure(figsize=(4.5 * len(series), 3.6), layout="constrained")
    for i, (label, values) in enumerate(series):
        ax = fig.add_subplot(1, len(series), i + 1)
        ax.plot(np.asarray(t), np.asarray(values))
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    _save(fig, path_png, 120)
    return fig
