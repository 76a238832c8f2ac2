"""``pcaps sweep``: the grid, validation before anything is written, resume, failures, plots.

The cases are small shear runs (a few seconds each); the failing case is a real one: a
shear rate that folds a cell of the mesh with ``mesh_motion.remesh = false`` stops its run
with exit status 3.  The sweep runs its cases as processes, so these tests run serially
only (``pcaps sweep`` refuses ``mpirun``).
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from mpi4py import MPI

from pcaps.scene import SceneError
from pcaps.sweep import Sweep, parse_vary, plot, split_values

serial_only = pytest.mark.skipif(MPI.COMM_WORLD.size > 1,
                                 reason="pcaps sweep starts its own processes")

SMALL = ["time.end_s=1e-3", "time.dt_s=5e-4", "mesh.interface_size_m=0.5e-6",
         "mesh.bulk_size_m=4e-6", "mesh.interface_layer_cells=1",
         "mesh.wall_layer_thickness_m=4e-6", "output.plots=false", "output.fields=false",
         "mesh_motion.remesh=false"]
#: the longest a process started here may take (a few seconds measured)
TIMEOUT_S = 300
#: 100 1/s runs; 20000 1/s folds a cell in the second step (remesh off): a failed case
RATES = "flow.shear_rate_1_s=100,20000"


def test_values_split_outside_brackets_and_pi_expressions():
    assert split_values("1, [2, 3], \"a,b\"") == ["1", "[2, 3]", "\"a,b\""]
    (key, values), = parse_vary(["drive.phase_rad=0,5*pi/64, pi/2"])
    assert key == "drive.phase_rad"
    assert [float(v) for v in values] == [0.0, 5 * math.pi / 64, math.pi / 2]


@pytest.mark.parametrize("vary, match", [
    (["drive.phse_rad=0,1"], "unknown key 'drive.phse_rad'"),
    (["drive.phase_rad"], "malformed --vary"),
    (["drive.phase_rad=0,,1"], "empty value"),
    (["drive.phase_rad=0,0"], "given twice"),
    (["drive.phase_rad=0", "drive.phase_rad=1"], "varied twice"),
    ([], "at least one --vary"),
])
def test_bad_vary_options_are_named(vary, match):
    with pytest.raises(SceneError, match=match):
        parse_vary(vary)


def test_every_case_is_validated_before_anything_is_written(tmp_path):
    out = tmp_path / "never"
    with pytest.raises(SceneError) as err:
        Sweep.define("scenes/shear.toml", [RATES, "membrane.law=hooke,bogus,stiff"], SMALL,
                     out)
    text = str(err.value)
    assert "case 1 (flow.shear_rate_1_s=100, membrane.law=bogus)" in text
    assert "membrane.law" in text and text.count("must be one of") == 4
    with pytest.raises(SceneError, match="both varied"):
        Sweep.define("scenes/shear.toml", [RATES], [*SMALL, "flow.shear_rate_1_s=5"], out)
    assert not out.exists()


@serial_only
def test_sweep_runs_records_a_failure_and_resumes(tmp_path):
    out = tmp_path / "sw"
    sweep = Sweep.define("scenes/shear.toml", [RATES, "membrane.law=hooke,neo-hookean"],
                         SMALL, out)
    assert [c.folder for c in sweep.cases][:2] == [
        "cases/000-shear_rate_1_s=100-law=hooke", "cases/001-shear_rate_1_s=100-law=neo-hookean"]
    lines = []
    rows = sweep.run(jobs=2, log=lines.append)
    assert [r["status"] for r in rows] == ["done", "done", "failed", "failed"]
    # fixed steps, 1 ms: D measured 0.05030986042771997 (Hooke), 0.05058799949298449
    # (neo-Hookean), the same bit for bit run to run; 1e-8 leaves room for another BLAS
    for r, measured in zip(rows[:2], (0.05030986042771997, 0.05058799949298449),
                           strict=True):
        summary = json.loads((out / r["folder"] / "summary.json").read_text())
        assert r["D"] == summary["observables"]["D"]
        assert r["D"] == pytest.approx(measured, rel=1e-8)
        assert r["state"] == summary["shear"]["state"] == "undecided"   # 1 ms: too short
        assert r["summary"]["shear.accepted_steps"] == summary["shear"]["accepted_steps"]
    assert rows[0]["D"] != rows[1]["D"]                      # Hooke against neo-Hookean
    assert "exit status 3" in rows[2]["error"] and "quality threshold" in rows[2]["error"]
    table = (out / "sweep.csv").read_text().splitlines()
    assert table[0].startswith("case,flow.shear_rate_1_s,membrane.law,status,state,D,")
    assert len(table) == 5 and ",failed," in table[3]
    assert any("[4/4]" in ln and "2 failed" in ln for ln in lines)

    # the same sweep again: the done cases are kept as they are, the failed ones re-run
    stamp = (out / rows[0]["folder"] / "summary.json").stat().st_mtime_ns
    again = Sweep.define("scenes/shear.toml", [RATES, "membrane.law=hooke,neo-hookean"],
                         SMALL, out).run(jobs=2, log=lines.append)
    assert "2 done before, 2 to run" in lines[-3]
    assert (out / rows[0]["folder"] / "summary.json").stat().st_mtime_ns == stamp
    assert [r["status"] for r in again] == ["done", "done", "failed", "failed"]
    assert again[0]["D"] == rows[0]["D"]

    # another definition in the same folder is refused, naming what differs
    with pytest.raises(SceneError, match="holds another sweep.*vary"):
        Sweep.define("scenes/shear.toml", [RATES], SMALL, out).run(jobs=1)

    diagram = plot(out, "flow.shear_rate_1_s", "membrane.law")
    curve = plot(out, "flow.shear_rate_1_s", "D")
    assert diagram.stat().st_size > 1000 and curve.name == "D-vs-flow.shear_rate_1_s.png"
    with pytest.raises(SceneError, match="neither a varied key"):
        plot(out, "flow.shear_rate_1_s", "Dee")


@serial_only
def test_sweep_command_line(tmp_path):
    out = tmp_path / "cli"
    sets = [a for s in SMALL for a in ("--set", s)]
    res = subprocess.run([sys.executable, "-m", "pcaps", "sweep", "scenes/shear.toml",
                          "--vary", "flow.shear_rate_1_s=100", *sets, "-o", str(out)],
                         capture_output=True, text=True, timeout=TIMEOUT_S)
    assert res.returncode == 0, res.stderr
    assert "[1/1] case 0 (flow.shear_rate_1_s=100)" in res.stderr
    res = subprocess.run([sys.executable, "-m", "pcaps", "sweep", str(out), "--plot",
                          "flow.shear_rate_1_s", "theta_rad"], capture_output=True, text=True,
                         timeout=TIMEOUT_S)
    assert res.returncode == 0 and "theta_rad-vs-flow.shear_rate_1_s.png" in res.stdout
    res = subprocess.run([sys.executable, "-m", "pcaps", "sweep", "scenes/shear.toml",
                          "--vary", "flow.shear_rate=1,2", "-o", str(tmp_path / "x")],
                         capture_output=True, text=True, timeout=TIMEOUT_S)
    assert res.returncode == 2 and "unknown key 'flow.shear_rate'" in res.stderr
    assert not (tmp_path / "x").exists()


# -- failure paths: a crash, a kill, a hang, no summary, the exit status -------------------
def _python(code: str) -> list[str]:
    return [sys.executable, "-c", code]


#: the case commands that fail in each way (in place of ``pcaps run``), by name
FAKES = {
    # the real run with the fault hook of pcaps.faults: a RuntimeError at the first step
    "crash": lambda real: ["env", "PCAPS_FAULT=attempt=1,kind=exception", *real],
    "signal": lambda real: _python("import os, signal; print('pcaps: about to be killed', "
                                   "flush=True); os.kill(os.getpid(), signal.SIGKILL)"),
    "no summary": lambda real: _python("print('a run that wrote nothing')"),
    "hang": lambda real: _python("import time; print('hanging', flush=True); "
                                 "time.sleep(600)"),
    # deaf to SIGTERM: killed KILL_GRACE_S after it
    "deaf": lambda real: _python("import signal, time; signal.signal(signal.SIGTERM, "
                                 "signal.SIG_IGN); print('deaf', flush=True); "
                                 "time.sleep(600)"),
    # a quick case that completes: its summary written, exit status 0
    "quick": lambda real: _python(
        "import json, pathlib, sys; out = pathlib.Path(sys.argv[1]); out.mkdir("
        "parents=True, exist_ok=True); (out / 'summary.json').write_text(json.dumps("
        "{'observables': {'D': 0.125}, 'shear': {'state': 'undecided'}}))")
    + [real[real.index("-o") + 1]],
}


def _fake_cases(monkeypatch, kinds: dict[int, str]) -> None:
    """Run the case ``i`` as ``FAKES[kinds[i]]`` (the others as they are)."""
    real = Sweep._command

    def command(self, case):
        cmd = real(self, case)
        return FAKES[kinds[case.index]](cmd) if case.index in kinds else cmd

    monkeypatch.setattr(Sweep, "_command", command)


@serial_only
def test_failed_cases_are_recorded_with_their_reason_and_the_others_finish(tmp_path,
                                                                           monkeypatch):
    _fake_cases(monkeypatch, {1: "crash", 2: "signal", 3: "no summary"})
    out = tmp_path / "sw"
    lines = []
    rows = Sweep.define("scenes/shear.toml", ["flow.shear_rate_1_s=100,101,102,103"],
                        SMALL, out).run(jobs=2, log=lines.append)
    assert [r["status"] for r in rows] == ["done", "failed", "failed", "failed"]
    assert [r["reason"] for r in rows] == ["", "error", "signal", "no summary"]
    assert rows[0]["D"] is not None and rows[0]["error"] == ""
    assert rows[1]["error"].startswith("exit status 1: RuntimeError: injected failure")
    assert rows[2]["error"] == "killed by SIGKILL; last output: pcaps: about to be killed"
    assert rows[3]["error"].startswith("exit status 0 but no ") and \
        rows[3]["error"].endswith("summary.json; last output: a run that wrote nothing")
    saved = json.loads((out / "sweep.json").read_text())["cases"]
    assert [(r["status"], r["reason"]) for r in saved] == \
        [(r["status"], r["reason"]) for r in rows]
    table = (out / "sweep.csv").read_text().splitlines()
    assert table[0].endswith(",folder,reason,error") and ",signal,killed by SIGKILL" in table[3]
    assert any("[4/4]" in ln and "3 failed" in ln for ln in lines)
    assert any("FAILED (no summary)" in ln for ln in lines)


@serial_only
def test_a_case_that_hangs_is_stopped_after_the_case_timeout(tmp_path, monkeypatch):
    from pcaps import sweep_process

    monkeypatch.setattr(sweep_process, "KILL_GRACE_S", 1.0)
    _fake_cases(monkeypatch, {0: "hang", 1: "deaf", 2: "quick"})
    lines = []
    rows = Sweep.define("scenes/shear.toml", ["flow.shear_rate_1_s=100,101,102"], SMALL,
                        tmp_path / "sw").run(jobs=3, log=lines.append, case_timeout=1.5)
    assert [r["status"] for r in rows] == ["failed", "failed", "done"]
    assert [r["reason"] for r in rows] == ["timeout", "timeout", ""]
    assert rows[0]["error"] == ("timeout: still running after --case-timeout 1.5 s, stopped "
                                "with SIGTERM; last output: hanging")
    assert rows[1]["error"] == ("timeout: still running after --case-timeout 1.5 s, stopped "
                                "with SIGKILL; last output: deaf")
    assert rows[2]["D"] == 0.125 and rows[0]["wall_time_s"] >= 1.5
    assert "at most 1.5 s each" in lines[0]
    assert sum("still running after --case-timeout 1.5 s: stopping it" in ln
               for ln in lines) == 2


@serial_only
@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf", "ten"])
def test_a_bad_case_timeout_is_refused_naming_the_option(tmp_path, value):
    res = subprocess.run([sys.executable, "-m", "pcaps", "sweep", "scenes/shear.toml",
                          "--vary", "flow.shear_rate_1_s=100", "--case-timeout", value,
                          "-o", str(tmp_path / "x")], capture_output=True, text=True,
                         timeout=TIMEOUT_S)
    assert res.returncode == 2
    assert f"--case-timeout {value}" in res.stderr or \
        f"argument --case-timeout: invalid float value: '{value}'" in res.stderr, res.stderr
    assert not (tmp_path / "x").exists()
    with pytest.raises(SceneError, match="positive number of seconds"):
        Sweep.define("scenes/shear.toml", ["flow.shear_rate_1_s=100"], SMALL,
                     tmp_path / "y").run(case_timeout=0)
    assert not (tmp_path / "y").exists()


@serial_only
def test_the_sweep_command_fails_listing_the_failed_cases(tmp_path):
    """A real run stopped by ``--case-timeout``: exit status 1, the case named."""
    out = tmp_path / "t"
    sets = [a for s in [*SMALL, "time.end_s=1"] for a in ("--set", s)]   # 2000 steps
    res = subprocess.run([sys.executable, "-m", "pcaps", "sweep", "scenes/shear.toml",
                          "--vary", "flow.shear_rate_1_s=100", *sets, "--case-timeout", "1",
                          "-o", str(out)], capture_output=True, text=True, timeout=TIMEOUT_S)
    assert res.returncode == 1, res.stderr
    assert "pcaps: error: 1 of 1 cases failed:\n  case 0 (flow.shear_rate_1_s=100): timeout: " \
        "still running after --case-timeout 1 s, stopped with SIGTERM" in res.stderr
    row, = json.loads((out / "sweep.json").read_text())["cases"]
    assert (row["status"], row["reason"]) == ("failed", "timeout")


def test_case_folders_are_short_and_an_older_sweep_keeps_its_own(tmp_path):
    from pcaps.sweep import axis

    vary = ["flow.shear_rate_1_s=100.123456789,5*pi"]
    sweep = Sweep.define("scenes/shear.toml", vary, SMALL, tmp_path / "new")
    assert [c.folder for c in sweep.cases] == ["cases/000-shear_rate_1_s=100.1",
                                               "cases/001-shear_rate_1_s=15.71"]
    assert sweep.cases[1].values == {"flow.shear_rate_1_s": repr(5 * np.pi)}  # exact
    # a sweep folder of an earlier pcaps (full values in the names) is resumed in place
    old = tmp_path / "old" / "cases" / f"001-shear_rate_1_s={5 * np.pi!r}"
    old.mkdir(parents=True)
    again = Sweep.define("scenes/shear.toml", vary, SMALL, tmp_path / "old")
    assert [c.folder for c in again.cases] == ["cases/000-shear_rate_1_s=100.1",
                                               f"cases/001-shear_rate_1_s={5 * np.pi!r}"]
    # plot axes: angles as fractions of pi, other quantities with their unit
    assert axis("drive.phase_rad") == (pytest.approx(1 / np.pi), "drive.phase_rad / $\\pi$")
    assert axis("omega_tt_rad_s") == (1.0, "omega_tt_rad_s (rad/s)")
    assert axis("capsule.state_period_s") == (1.0, "capsule.state_period_s (s)")
    assert axis("D") == (1.0, "D")
