"""The processes of a sweep's cases: started, watched for a time limit, stopped, judged.

:class:`Job` is one case's ``pcaps run`` process of :meth:`pcaps.sweep.Sweep.run` with its
log file; :meth:`Job.watch` applies ``pcaps sweep --case-timeout`` (SIGTERM after the
limit: a run finishes its current step and writes its checkpoint, so a later sweep
continues it with ``--resume``; SIGKILL :data:`KILL_GRACE_S` later if it has not ended);
:func:`outcome` says what the end of a process means for its row of the sweep:

========== =================================================================
status     reason
========== =================================================================
done       exit status 0 and a readable ``summary.json`` (a JSON object)
failed     ``timeout``: stopped after ``--case-timeout`` seconds
failed     ``signal``: killed by a signal from elsewhere (e.g. the kernel's
           out-of-memory killer's SIGKILL)
failed     ``error``: a non-zero exit status (the error line of its log)
failed     ``no summary``: exit status 0 but no readable ``summary.json``
========== =================================================================

Not collective (no MPI in the sweep's process).
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pcaps.scene import SceneError

#: seconds a case stopped with SIGTERM (a timeout, an interrupted sweep) has to end
#: before it is killed (a run ends after its current step, with a checkpoint)
KILL_GRACE_S = 30.0


def check_case_timeout(value: float | None) -> None:
    """SceneError unless ``value`` (``--case-timeout``) is None or a positive number."""
    if value is None:
        return
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise SceneError([f"--case-timeout {value!r}: the time one case may run must be a "
                          f"positive number of seconds, e.g. --case-timeout 3600"])


@dataclass
class Job:
    """A case's running process, its log file and when it was started or stopped."""

    case: Any                       # pcaps.sweep.Case
    proc: subprocess.Popen
    log: Any
    start: float
    stopped_at: float | None = None
    killed: bool = False

    @classmethod
    def launch(cls, case, command: list[str], log_path: Path, env: dict) -> Job:
        """Start ``command``, its output (stdout and stderr) into ``log_path``."""
        fh = open(log_path, "w")
        proc = subprocess.Popen(command, stdout=fh, stderr=subprocess.STDOUT, env=env)
        return cls(case, proc, fh, time.perf_counter())

    def watch(self, case_timeout: float | None, log) -> None:
        """Stop the case when it has run for ``case_timeout`` (SIGTERM, later SIGKILL)."""
        if case_timeout is None or self.proc.poll() is not None:
            return
        now = time.perf_counter()
        if self.stopped_at is None and now - self.start > case_timeout:
            log(f"case {self.case.index} ({', '.join(self.case.overrides)}): still running "
                f"after --case-timeout {case_timeout:g} s: stopping it")
            self.stopped_at = now
            self.terminate()
        elif self.stopped_at is not None and not self.killed \
                and now - self.stopped_at > KILL_GRACE_S:
            self.killed = True
            self.proc.kill()

    def terminate(self) -> None:
        """Send SIGTERM if the process still runs."""
        if self.proc.poll() is None:
            self.proc.terminate()

    def end(self) -> None:
        """Wait for the process to end (SIGKILL after :data:`KILL_GRACE_S`), close the log."""
        try:
            self.proc.wait(timeout=KILL_GRACE_S)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.log.close()


def outcome(job: Job, summary: Path, log_path: Path,
            case_timeout: float | None) -> tuple[str, str, str]:
    """Return the status, reason and error of a case whose process has ended (module notes).

    A run that completed (exit status 0, its summary written) is ``done`` even when its
    timeout came in its last moments.
    """
    code = job.proc.returncode
    problem = ""
    if code == 0:
        try:
            if isinstance(json.loads(summary.read_text()), dict):
                return "done", "", ""
            problem = f"{summary} is not a JSON object"
        except FileNotFoundError:
            problem = f"no {summary}"
        except (OSError, ValueError) as err:
            problem = f"{summary} unreadable ({err})"
    tail = log_tail(log_path)
    if job.stopped_at is not None:
        how = "SIGKILL" if job.killed else "SIGTERM"
        return "failed", "timeout", (f"timeout: still running after --case-timeout "
                                     f"{case_timeout:g} s, stopped with {how}; last output: "
                                     f"{tail}")
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return "failed", "signal", f"killed by {name}; last output: {tail}"
    if code != 0:
        return "failed", "error", f"exit status {code}: {tail}"
    return "failed", "no summary", f"exit status 0 but {problem}; last output: {tail}"


def log_tail(path: Path) -> str:
    """Return the error line of a case's log (its last 'pcaps: ' line, or last line)."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return "no log"
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    marked = [ln for ln in lines if ln.startswith("pcaps: ")] or lines[-1:]
    return marked[-1][:500] if marked else "no output"
