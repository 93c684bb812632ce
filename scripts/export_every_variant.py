"""Export every ``model=`` choice with ``radet.export``'s check (docs/export.md's "Formats" table).

    python scripts/export_every_variant.py [OUT_DIR]

Each variant is built with seeded random weights and spread heat-maps (as ``radet.bench export`` does, so
decoding has boxes), exported to ``OUT_DIR/<variant>.pt2`` (default: a temporary folder) and checked against
eager radet on the probe frames of 0, 1 and 300 points. Prints one line per variant; exits 1 if any fails.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from radet.bench.export import random_detector
from radet.export import export_detector
from radet.variants import model_choices


def main() -> int:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="radet-export-"))
    failed = 0
    for variant in model_choices():
        started = time.perf_counter()
        try:
            report = export_detector(random_detector(variant), out / f"{variant}.pt2", check=True)
        except Exception as error:  # noqa: BLE001 - report every variant, then fail
            failed += 1
            print(f"{variant}: FAILED {type(error).__name__}: {error}")
            continue
        frames = ", ".join(f"{f['points']} points: {f['detections']} boxes" for f in report["checked_frames"])
        print(
            f"{variant}: ok, traced in {report['trace_s']:.1f} s, {report['bytes'] / 1e6:.1f} MB, checked on "
            f"{frames} ({time.perf_counter() - started:.0f} s)"
        )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
