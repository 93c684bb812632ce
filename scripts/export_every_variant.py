"""Export every ``model=`` choice with ``radet.export``'s check (docs/export.md's "Formats" table).

    python scripts/export_every_variant.py [OUT_DIR] [--ops native torch] [--format pt2|aoti] [--variants V..]

Each variant is built with seeded random weights and spread heat-maps (as ``radet.bench export`` does, so
decoding has boxes), exported to ``OUT_DIR/<variant>-<ops>.pt2`` (default: a temporary folder) with radet's
native ops as nodes of the graph (``native``) and with the torch forms only (``torch``: ``native_ops=false``),
and checked against eager radet on the probe frames of 0, 1 and 300 points; ``--format aoti`` compiles each
into an AOTInductor package instead (minutes each). Prints one line per export; exits 1 if any fails.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from radet.bench.export import random_detector
from radet.export import ARTIFACT_FORMATS, export_detector
from radet.variants import model_choices


def main() -> int:
    parser = argparse.ArgumentParser(prog="python scripts/export_every_variant.py", description=__doc__)
    parser.add_argument("out", nargs="?", type=Path, default=None, help="folder of the artifacts")
    parser.add_argument("--ops", nargs="+", choices=["native", "torch"], default=["native", "torch"])
    parser.add_argument("--format", choices=list(ARTIFACT_FORMATS), default="pt2")
    parser.add_argument("--variants", nargs="+", choices=model_choices(), default=model_choices())
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="radet-export-"))
    failed = 0
    for variant in args.variants:
        for ops in args.ops:
            started = time.perf_counter()
            try:
                report = export_detector(
                    random_detector(variant),
                    out / f"{variant}-{ops}.pt2",
                    args.format,
                    check=True,
                    native_ops=ops == "native",
                )
            except Exception as error:  # noqa: BLE001 - report every variant, then fail
                failed += 1
                print(f"{variant} ({ops}): FAILED {type(error).__name__}: {error}")
                continue
            checked = ", ".join(
                f"{f['points']} points: {f['detections']} boxes" for f in report["checked_frames"]
            )
            seconds, ops_used = time.perf_counter() - started, len(report["native_ops"])
            print(
                f"{variant} ({ops}, {ops_used} radet ops): ok, traced in {report['trace_s']:.1f} s, "
                f"{report['bytes'] / 1e6:.1f} MB, checked on {checked} ({seconds:.0f} s)",
                flush=True,
            )
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
