"""pcaps assembly benchmark alone (serial or under ``mpirun -n N``): see pcaps.benchmarks.

Kept for the old command line; ``make bench`` runs ``bench/harness.py``, which adds the
peers, the 2-rank scaling and bench/RESULTS.md.
"""

from __future__ import annotations

import sys

from pcaps.benchmarks.__main__ import main

if __name__ == "__main__":
    raise SystemExit(main(["assembly", *sys.argv[1:]]))
