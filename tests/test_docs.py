"""The documentation points inside the repository, at files that exist.

Every repository-relative path cited in ``src/**/*.py``, ``README.md`` and
``docs/**/*.md`` must exist in the checkout (``CHANGELOG.md`` is left out: its entries
record paths as they were when written).  A cited path is a string that starts with one
of :data:`TOP` and a slash, e.g. ``docs/results/long_runs.json``, ``scenes/demo.toml``,
``tests/test_restart.py``; a glob (``scenes/*.toml``) or a brace list
(``docs/results/capsule_fig12a.{json,png}``) must match at least one file for each
alternative.  Paths that a command *writes* and the checkout therefore lacks are listed
in :data:`ALLOWED` with the reason.

And nothing in the project cites the team's notes outside it (the design, platform,
reference and style notes and the paper's file): those citations now read ``docs/...``.
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: the top-level folders a cited path starts with
TOP = ("docs", "scenes", "bench", "src", "tests", "scripts", "csrc", "build", "runs")

#: cited paths that need not exist (regular expressions, full match) and why
ALLOWED = {
    r"runs/.*": "output folders of the runs the README and docstrings tell a user to make "
                "(pcaps run -o, pcaps sweep -o); created by the commands, not in git",
    r"build/.*": "made by the Makefile (build/constraints.txt, build/bench-venv, "
                 "build/bench/meshes), not in git",
    r"bench/results/capsule-pareto": "the output prefix given to python -m "
                                     "pcaps.benchmarks.pareto (it writes .json and .png)",
}

_PATH = re.compile(r"(?<![\w./\-])((?:" + "|".join(TOP) + r")/[\w.*{},/+\-]*[\w*}])")
_BRACES = re.compile(r"\{([^{}]*)\}")

#: the notes that live outside the repository (built so that this file does not cite them)
_OUTSIDE = re.compile("|".join([r"\b(?:DESIGN|PLATFORM|REFERENCES|STYLE)\.md\b",
                                r"\.\./shared\b", r"(?<![\w.])shared/",
                                "capsules-in-standing" + "-waves"]))


def documents() -> list[Path]:
    """Return the files whose citations are checked."""
    files = sorted((ROOT / "src").rglob("*.py")) + [ROOT / "README.md"]
    return files + sorted((ROOT / "docs").rglob("*.md"))


def cited_paths(text: str) -> list[str]:
    """Return the repository-relative paths cited in ``text``, in order."""
    return [m.group(1) for m in _PATH.finditer(text)]


def _alternatives(path: str) -> list[str]:
    """Expand the brace lists of ``path`` (``a.{json,png}`` -> ``a.json``, ``a.png``)."""
    parts = _BRACES.split(path)
    choices = [[p] if i % 2 == 0 else p.split(",") for i, p in enumerate(parts)]
    return ["".join(c) for c in itertools.product(*choices)]


def _exists(path: str) -> bool:
    """Whether every alternative of ``path`` names a file or folder (or matches a glob)."""
    for alt in _alternatives(path):
        if any(ch in alt for ch in "*?["):
            if not any(ROOT.glob(alt)):
                return False
        elif not (ROOT / alt).exists():
            return False
    return True


def missing_paths(text: str) -> list[str]:
    """Return the paths cited in ``text`` that neither exist nor are allowed."""
    return [p for p in cited_paths(text)
            if not any(re.fullmatch(rx, p) for rx in ALLOWED) and not _exists(p)]


def test_cited_paths_exist():
    missing = [f"{f.relative_to(ROOT)}:{n}: {p}"
               for f in documents()
               for n, line in enumerate(f.read_text().splitlines(), 1)
               for p in missing_paths(line)]
    assert not missing, "cited paths that do not exist:\n" + "\n".join(missing)


def test_the_check_finds_a_made_up_path():
    text = ("see docs/results/no_such_study.json and scenes/demo.toml, "
            "docs/results/long_runs.json, scenes/*.toml, docs/results/capsule_fig12a.{json,png}"
            " and docs/results/capsule_fig12a.{json,pdf}; runs/demo is written by make demo")
    assert cited_paths(text)[:2] == ["docs/results/no_such_study.json", "scenes/demo.toml"]
    assert missing_paths(text) == ["docs/results/no_such_study.json",
                                   "docs/results/capsule_fig12a.{json,pdf}"]
    assert missing_paths("the scenes in `scenes/nothing-*.toml`.") == ["scenes/nothing-*.toml"]


def test_nothing_cites_the_notes_outside_the_repository():
    here = Path(__file__).resolve()
    files = [ROOT / "README.md", ROOT / "Makefile"]
    for folder in ("src", "tests", "bench", "scripts", "scenes", "docs", "csrc"):
        files += [f for f in (ROOT / folder).rglob("*")
                  if f.suffix in {".py", ".md", ".toml", ".sh", ".pyx", ".pxd", ".txt"}
                  and f.resolve() != here]
    found = [f"{f.relative_to(ROOT)}:{n}: {line.strip()}"
             for f in files if f.is_file()
             for n, line in enumerate(f.read_text(errors="replace").splitlines(), 1)
             if _OUTSIDE.search(line)]
    assert not found, ("cite docs/design.md, docs/platform.md, docs/references.md, "
                       "docs/style.md or docs/model.md instead:\n" + "\n".join(found))
