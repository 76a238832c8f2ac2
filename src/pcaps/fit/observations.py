"""The observations of ``pcaps fit``: one row per experiment, read and checked.

A row of ``OBS.csv`` is one experiment.  Its columns are

* **settings**: any scene key that ``--set`` accepts (``drive.phase_rad``,
  ``drive.amplitude_m``, ...): that experiment's conditions; a number may be an
  expression of ``pi`` as for ``--set`` (``5*pi/64``);
* **steady observations**: ``D``, ``theta_rad``, ``omega_tt_rad_s`` -- the steady values
  the run reports in ``summary.json`` (``observables`` group), each with an optional
  ``sigma_<name>`` column (its standard deviation); an empty cell is not observed;
* ``series``: instead of steady values, a CSV file (relative to ``OBS.csv``) with a
  column ``t_s`` and observable columns (and optional ``sigma_<name>`` columns): the run's
  time series is compared at those times.

Every problem is collected and raised as one :class:`~pcaps.scene.SceneError` naming the
file, the row and the column, before any run.  Not collective.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

from pcaps.scene import KEYS, SceneError, arithmetic

#: what a row may observe: name -> (unit, what it is)
OBSERVABLES = {
    "D": ("", "Taylor deformation (L - B) / (L + B)"),
    "theta_rad": ("rad", "orientation of the long axis (modulo pi)"),
    "omega_tt_rad_s": ("rad/s", "membrane tank-treading rate"),
}
#: the periodic observables and their period (residuals are wrapped)
PERIODIC = {"theta_rad": math.pi}


@dataclass
class Row:
    """One experiment: its settings, observed values and standard deviations."""

    index: int
    settings: dict[str, str]
    observed: dict[str, list[float]]
    sigma: dict[str, list[float | None]]
    times: list[float] | None = None           # a series row: the observation times
    series_file: str | None = None

    @property
    def overrides(self) -> list[str]:
        """The ``--set`` texts of the settings."""
        return [f"{k}={v}" for k, v in self.settings.items()]

    @property
    def label(self) -> str:
        """A short description of the row (its settings)."""
        return ", ".join(f"{k}={v}" for k, v in self.settings.items()) or f"row {self.index}"

    def count(self) -> int:
        """Return the number of observed values."""
        return sum(len(v) for v in self.observed.values())


@dataclass
class Observations:
    """The rows of an observation file (:func:`read_observations`)."""

    path: Path
    rows: list[Row]
    setting_keys: list[str] = field(default_factory=list)

    def count(self) -> int:
        """Return the number of observed values over all rows."""
        return sum(r.count() for r in self.rows)

    def observed_names(self) -> list[str]:
        """Return the observables any row observes, in the order of :data:`OBSERVABLES`."""
        seen = {n for r in self.rows for n in r.observed}
        return [n for n in OBSERVABLES if n in seen]

    def has_sigma(self) -> bool:
        """Whether every observed value has its standard deviation."""
        return all(s is not None for r in self.rows for v in r.sigma.values() for s in v)


def _number(text: str, where: str, errors: list[str]) -> float | None:
    text = text.strip()
    if text == "":
        return None
    value = arithmetic(text)
    if value is None:
        try:
            value = float(text)
        except ValueError:
            errors.append(f"{where}: {text!r} is not a number")
            return None
    if not math.isfinite(value):
        errors.append(f"{where}: {text!r} is not a finite number")
        return None
    return value


def _read_csv(path: Path, what: str) -> tuple[list[str], list[dict[str, str]]]:
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            rows = [dict(r) for r in reader]
            header = [h.strip() for h in (reader.fieldnames or [])]
    except FileNotFoundError:
        raise SceneError([f"{what} {path}: no such file"]) from None
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise SceneError([f"{what} {path}: unreadable ({err})"]) from None
    rows = [{(k or "").strip(): (v or "") for k, v in r.items()} for r in rows]
    return header, rows


def _classify(header: list[str], path: Path, errors: list[str],
              extra: tuple[str, ...] = ()) -> list[str]:
    """Return the setting columns; name every column that is none of the known kinds."""
    settings = []
    for name in header:
        if name in OBSERVABLES or name in extra:
            continue
        if name.startswith("sigma_"):
            if name[6:] not in OBSERVABLES:
                errors.append(f"{path}: column '{name}': sigma_ of an unknown observable "
                              f"(observables: {', '.join(OBSERVABLES)})")
            elif name[6:] not in header:
                errors.append(f"{path}: column '{name}' without the column '{name[6:]}'")
            continue
        if name in KEYS:
            settings.append(name)
        else:
            errors.append(f"{path}: column '{name}' is neither a scene key (as --set takes) "
                          f"nor an observable ({', '.join(OBSERVABLES)}, sigma_<name>"
                          f"{', series' if 'series' in extra else ''})")
    if len(set(header)) != len(header):
        errors.append(f"{path}: a column is named twice")
    return settings


def _values(raw: dict[str, str], names: list[str], where: str,
            errors: list[str]) -> tuple[dict[str, float], dict[str, float | None]]:
    observed, sigma = {}, {}
    for name in names:
        value = _number(raw.get(name, ""), f"{where}, column '{name}'", errors)
        if value is None:
            continue
        observed[name] = value
        s = _number(raw.get(f"sigma_{name}", ""), f"{where}, column 'sigma_{name}'", errors)
        if s is not None and s <= 0:
            errors.append(f"{where}, column 'sigma_{name}': {s:g} must be > 0")
        sigma[name] = s
    return observed, sigma


def _read_series(path: Path, where: str, errors: list[str]):
    """Return the times, observed values and sigmas of a series file."""
    try:
        header, raw = _read_csv(path, f"{where}: series file")
    except SceneError as err:
        errors.extend(err.errors)
        return None
    if "t_s" not in header:
        errors.append(f"{where}: series file {path} has no column 't_s'")
        return None
    bad = [h for h in header if h != "t_s" and h not in OBSERVABLES
           and not (h.startswith("sigma_") and h[6:] in header and h[6:] in OBSERVABLES)]
    if bad:
        errors.append(f"{where}: series file {path}: unknown columns {bad} (t_s, "
                      f"{', '.join(OBSERVABLES)}, sigma_<name>)")
        return None
    names = [h for h in header if h in OBSERVABLES]
    if not names:
        errors.append(f"{where}: series file {path} observes nothing "
                      f"({', '.join(OBSERVABLES)})")
    times: list[float] = []
    observed: dict[str, list[float]] = {n: [] for n in names}
    sigma: dict[str, list[float | None]] = {n: [] for n in names}
    for i, line in enumerate(raw):
        at = f"{path}, line {i + 2}"
        t = _number(line.get("t_s", ""), f"{at}, column 't_s'", errors)
        obs, sig = _values(line, names, at, errors)
        if t is None or t <= 0 or set(obs) != set(names):
            errors.append(f"{at}: every line needs t_s > 0 and a value of "
                          f"{', '.join(names)}")
            continue
        times.append(t)
        for n in names:
            observed[n].append(obs[n])
            sigma[n].append(sig[n])
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        errors.append(f"{path}: t_s must increase from line to line")
    return times, observed, sigma


def read_observations(path: str | Path) -> Observations:
    """Read and check an observation file (module notes); SceneError naming every problem.

    Not collective; reads the file and the series files it names, writes nothing.
    """
    path = Path(path)
    header, raw = _read_csv(path, "--observed")
    errors: list[str] = []
    settings = _classify(header, path, errors, extra=("series",))
    names = [h for h in header if h in OBSERVABLES]
    if not names and "series" not in header:
        errors.append(f"{path}: no observed column (one of {', '.join(OBSERVABLES)} or "
                      f"series)")
    if not raw:
        errors.append(f"{path}: no rows")
    rows = []
    for i, line in enumerate(raw):
        where = f"{path}, row {i + 1}"
        values = {k: line[k].strip() for k in settings if line.get(k, "").strip() != ""}
        for key, text in values.items():
            if arithmetic(text) is not None:
                values[key] = repr(arithmetic(text))
        series = line.get("series", "").strip()
        observed, sigma = _values(line, names, where, errors)
        if series and observed:
            errors.append(f"{where}: names a series file and steady values: one or the other")
        elif series:
            got = _read_series(path.parent / series, where, errors)
            if got:
                rows.append(Row(i, values, got[1], got[2], times=got[0], series_file=series))
        elif observed:
            rows.append(Row(i, values, {k: [v] for k, v in observed.items()},
                            {k: [v] for k, v in sigma.items()}))
        else:
            errors.append(f"{where}: observes nothing (every observed cell is empty)")
    if errors:
        raise SceneError(errors)
    return Observations(path, rows, settings)
