"""A curve's fields (the membrane) as its own HDF5 + XDMF grid for ParaView.

``<basename>.h5`` has the layout of ``fields.h5`` (:mod:`pcaps.io`) with a polyline in
place of the triangulation: ``/mesh/points`` (N, 2) float64 in m, ``/mesh/segments``
(M, 2) int64, ``/fields/<name>`` (N,) or (N, 2) and ``/xdmf/<name>`` (N, 3) (the
vectors padded with z = 0); every field dataset carries its unit in the attribute
``units``.  A series keeps each step in ``/steps/<nnnnnn>/`` (attribute ``time``) with
the latest linked from the root, as ``fields.h5`` does, so the two files' steps
match.  ``<basename>.xdmf`` is its XDMF 3 description (a ``Polyline`` topology).
The curve is small and replicated: rank 0 writes, the others wait for its outcome.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from pcaps.io.fields import (
    FORMAT_NAME,
    FORMAT_VERSION,
    _append_step,
    _series_plan,
    _write_xdmf,
)
from pcaps.io.parallel import _as_comm, _on_root


def _checked(points: ArrayLike, segments: ArrayLike, fields: Mapping[str, ArrayLike],
             units: Mapping[str, str]) -> tuple[np.ndarray, np.ndarray, dict]:
    x = np.ascontiguousarray(points, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2 or not np.all(np.isfinite(x)):
        raise ValueError(f"points must be finite with shape (n, 2), got {x.shape}")
    seg = np.ascontiguousarray(segments, dtype=np.int64)
    if seg.ndim != 2 or seg.shape[1] != 2 or (seg.size and (seg.min() < 0 or
                                                            seg.max() >= len(x))):
        raise ValueError(f"segments must be (m, 2) indices of the {len(x)} points")
    out = {}
    for name, value in fields.items():
        v = np.ascontiguousarray(value, dtype=np.float64)
        if v.shape not in ((len(x),), (len(x), 2)):
            raise ValueError(f"curve field {name!r} must have shape ({len(x)},) or "
                             f"({len(x)}, 2), got {v.shape}")
        if name not in units:
            raise ValueError(f"curve field {name!r} has no unit (units[{name!r}])")
        out[name] = v
    return x, seg, out


def _write_group(g: Any, x: np.ndarray, seg: np.ndarray, fields: dict,
                 units: Mapping[str, str]) -> None:
    for sub in ("mesh", "fields", "xdmf"):
        g.require_group(sub)
    g.create_dataset("mesh/points", data=x).attrs["units"] = "m"
    g.create_dataset("mesh/segments", data=seg)
    for name, v in sorted(fields.items()):
        g.create_dataset(f"fields/{name}", data=v).attrs["units"] = units[name]
        if v.ndim == 2:
            pad = np.zeros((len(v), 3))
            pad[:, :2] = v
            g.create_dataset(f"xdmf/{name}", data=pad).attrs["units"] = units[name]


def write_curve(outdir: str | os.PathLike[str], comm: Any, points: ArrayLike,
                segments: ArrayLike, fields: Mapping[str, ArrayLike],
                units: Mapping[str, str], basename: str = "membrane",
                time: float | None = None) -> None:
    """Write a curve and its nodal fields to ``outdir/<basename>.h5`` and ``.xdmf``.

    Collective on ``comm`` (every rank passes the same, replicated data; rank 0
    writes).  ``time``: None writes a snapshot; a time appends a step to a series,
    replacing the steps at that time or later (a resumed run), as
    :func:`pcaps.io.write_fields` does.
    """
    import h5py

    comm = _as_comm(comm)
    x, seg, data = _checked(points, segments, fields, units)
    if time is not None and not math.isfinite(float(time)):
        raise ValueError(f"time must be finite, got {time!r}")
    out = Path(outdir)
    h5path = out / f"{basename}.h5"

    def write() -> None:
        out.mkdir(parents=True, exist_ok=True)
        plan: dict[str, Any] = ({"mode": "w", "delete": [], "index": 0} if time is None
                                else _series_plan(h5path, float(time)))
        with h5py.File(h5path, plan["mode"]) as f:
            f.attrs["format"] = FORMAT_NAME
            f.attrs["format_version"] = np.int64(FORMAT_VERSION)
            if time is None:
                f.attrs["layout"] = "snapshot"
                _write_group(f, x, seg, data, units)
            else:
                _append_step(f, plan, float(time), ("mesh", "fields", "xdmf"),
                             lambda group: _write_group(f.create_group(group), x, seg,
                                                        data, units))
        _write_xdmf(h5path, out / f"{basename}.xdmf")

    _on_root(comm, write)


def read_curve(path: str | os.PathLike[str], step: int | None = None) -> dict[str, Any]:
    """Read a curve written by :func:`write_curve` (serial).

    ``path``: the ``.h5`` or ``.xdmf`` file; ``step``: the index of a series' step
    (default the latest).  Returns ``points`` (N, 2), ``segments`` (M, 2), ``fields``
    (name -> array), ``units`` (name -> unit), ``time`` (None for a snapshot) and
    ``times`` (a series' step times).
    """
    import h5py

    h5path = Path(path).with_suffix(".h5")
    if not h5path.is_file():
        raise FileNotFoundError(f"{h5path}: no such file (a run without a membrane, or "
                                f"output.fields = false)")
    with h5py.File(h5path, "r") as f:
        times: list[float] = []
        group: Any = f
        time = None
        if f.attrs.get("layout") == "series":
            names = sorted(f["steps"], key=int)
            times = [float(f["steps"][n].attrs["time"]) for n in names]
            if step is not None and not -len(names) <= step < len(names):
                raise IndexError(f"{h5path}: step {step} of {len(names)}")
            group = f["steps"][names[-1 if step is None else step]]
            time = float(group.attrs["time"])
        fields = {n: group["fields"][n][()] for n in group["fields"]}
        units = {n: str(group["fields"][n].attrs.get("units", "")) for n in group["fields"]}
        return {"points": group["mesh/points"][()], "segments": group["mesh/segments"][()],
                "fields": fields, "units": units, "time": time, "times": times}
