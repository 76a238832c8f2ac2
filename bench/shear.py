"""Speed against error of the capsule in shear (serial): see pcaps.benchmarks.shear.

.venv/bin/python bench/shear.py [--json FILE] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import json

from pcaps.benchmarks import shear


def main(argv=None) -> int:
    """Run the benchmark, print a table and optionally write JSON and a plot."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the results to this file")
    ap.add_argument("--plot", help="write the error-vs-time plot to this PNG")
    ap.add_argument("--quick", action="store_true", help="two tiny settings only")
    args = ap.parse_args(argv)
    out = (shear.run(sizes=shear.QUICK_SIZES, t_end=0.5) if args.quick
           else shear.run(sizes=shear.SIZES))
    print(shear.table(out["cases"]))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)
    if args.plot:
        shear.plot(out["cases"], args.plot)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
