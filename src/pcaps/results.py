"""Results you can hold in Python: :class:`Run`, :class:`SweepResults` and :func:`open`.

:func:`pcaps.run` returns a :class:`Run`; ``pcaps.open(folder)`` gives the same for a
finished or interrupted run's folder, and a :class:`SweepResults` for a sweep folder::

    import pcaps

    run = pcaps.open("runs/demo")
    run.observables.D                  # attribute access ...
    run["observables"]["D"]            # ... and dict access (a Run is the summary)
    ts = run.timeseries()              # pandas DataFrame, units in the column names
    ts.plot(x="t_s", y="D")
    run.scene["drive.phase_rad"]       # the scene it ran (scene.resolved.toml)
    run.plots["shape"]                 # Path of plots/shape.png
    sweep = pcaps.open("runs/phases")
    sweep.table()                      # one row per case; sweep.cases: the Runs

Reading is not collective (rank 0's files, or any process's on a shared disk).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any


class Summary(dict):
    """A ``summary.json`` as a dict whose groups are also attributes (``s.capsule.state``)."""

    def __getattr__(self, name: str) -> Any:
        try:
            value = self[name]
        except KeyError:
            raise AttributeError(f"the summary has no {name!r}; it has: "
                                 f"{', '.join(self)}") from None
        return Summary(value) if isinstance(value, dict) else value

    def __dir__(self) -> list[str]:
        return [*super().__dir__(), *(k for k in self if k.isidentifier())]


def _frame(path: Path):
    import pandas as pd

    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file (the run wrote none, or has not yet)")
    return pd.read_csv(path)


class Run(Summary):
    """The outputs of one run: its summary, and its files read on demand (module notes).

    A Run *is* its summary -- a dict (``run["observables"]["D"]``, ``json.dumps(run)``,
    as :func:`pcaps.run` returned before) whose groups are also attributes
    (``run.observables.D``) -- with the run's folder and methods for its other outputs.

    Parameters
    ----------
    outdir : path
        The run's folder (``pcaps run -o OUTDIR``).
    summary : dict, optional
        The summary (default: read from ``outdir/summary.json``; empty for an
        interrupted run).
    """

    def __init__(self, outdir: str | Path, summary: Mapping[str, Any] | None = None):
        path = Path(outdir)
        if summary is None:
            if not path.is_dir():
                raise FileNotFoundError(f"{path}: no such run folder")
            file = path / "summary.json"
            summary = json.loads(file.read_text()) if file.is_file() else {}
        super().__init__(summary)
        self.__dict__["outdir"] = path

    def __repr__(self) -> str:
        return f"pcaps.Run({str(self.outdir)!r}, status={self.status!r})"

    @property
    def status(self) -> str:
        """``done`` (a summary), ``interrupted`` (a checkpoint, no summary) or ``empty``."""
        if (self.outdir / "summary.json").is_file():
            return "done"
        if (self.outdir / "checkpoint").is_dir():
            return "interrupted"
        return "empty"

    @property
    def summary(self) -> Summary:
        """The summary as a plain :class:`Summary` (the Run itself without its folder)."""
        return Summary(self)

    @property
    def scene(self):
        """The scene the run ran (:class:`pcaps.scene.Scene` of ``scene.resolved.toml``)."""
        from pcaps.scene import Scene

        return Scene.load(self.outdir / "scene.resolved.toml")

    def timeseries(self):
        """Return ``timeseries.csv`` as a pandas DataFrame (one row per step).

        The columns carry their SI unit in their names (``t_s``, ``theta_rad``,
        ``omega_tt_rad_s``, ``area_m2``, ...); an interrupted run's rows so far.
        """
        return _frame(self.outdir / "timeseries.csv")

    def traction_jump(self):
        """Return ``traction_jump.csv`` (coupled runs) as a pandas DataFrame."""
        return _frame(self.outdir / "traction_jump.csv")

    def fields(self, step: int | None = None) -> dict[str, Any]:
        """Return the fields of output ``step`` (default the last) as arrays on the mesh.

        See :func:`pcaps.io.read_fields` for the keys (``fields``, ``points``,
        ``triangles``, ``point_fields``, ``time``, ``times``).
        """
        from pcaps.io.fields import read_fields

        return read_fields(self.outdir, step)

    def membrane(self, step: int | None = None):
        """Return the membrane at output ``step`` (default the last) as a DataFrame.

        One row per membrane node, in order round the curve (counter-clockwise):
        ``x_m``, ``y_m`` and the fields of ``membrane.h5`` (vectors as ``_x``/``_y``
        columns); ``.attrs`` holds ``time_s`` and ``units``.  Coupled runs with
        ``output.fields`` only.
        """
        import pandas as pd

        from pcaps.io.curve import read_curve

        data = read_curve(self.outdir / "membrane.h5", step)
        following = dict(data["segments"].tolist())
        order = [int(data["segments"][0, 0])]
        while len(order) < len(following):
            order.append(following[order[-1]])
        columns = {"x_m": data["points"][order, 0], "y_m": data["points"][order, 1]}
        for name, value in sorted(data["fields"].items()):
            if value.ndim == 1:
                columns[name] = value[order]
            else:
                columns[f"{name}_x"], columns[f"{name}_y"] = value[order, 0], value[order, 1]
        frame = pd.DataFrame(columns)
        frame.attrs.update(time_s=data["time"], units=data["units"])
        return frame

    @property
    def plots(self) -> dict[str, Path]:
        """The run's figures by name (``plots/NAME.png``)."""
        return {p.stem: p for p in sorted((self.outdir / "plots").glob("*.png"))}


class SweepResults:
    """The cases of a sweep folder (``pcaps sweep -o DIR``) as :class:`Run` objects.

    Parameters
    ----------
    outdir : path
        The sweep folder (with ``sweep.json``).
    """

    def __init__(self, outdir: str | Path):
        from pcaps.sweep import read_rows

        self.outdir = Path(outdir)
        self.definition, self.rows = read_rows(self.outdir)

    def __repr__(self) -> str:
        done = sum(r["status"] == "done" for r in self.rows)
        return f"pcaps.SweepResults({str(self.outdir)!r}, {len(self.rows)} cases, {done} done)"

    @property
    def cases(self) -> list[Run]:
        """Every case's run (in case order)."""
        return [Run(self.outdir / r["folder"]) for r in self.rows
                if (self.outdir / r["folder"]).is_dir()]

    def table(self):
        """Return the rows of ``sweep.csv`` as a pandas DataFrame (one row per case)."""
        return _frame(self.outdir / "sweep.csv")


def open(outdir: str | Path) -> Run | SweepResults:  # noqa: A001 (pcaps.open, as io.open)
    """Open a run folder (:class:`Run`) or a sweep folder (:class:`SweepResults`)."""
    path = Path(outdir)
    if (path / "sweep.json").is_file():
        return SweepResults(path)
    return Run(path)
