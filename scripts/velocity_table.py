"""The velocity study's table: car AVE of each input set beside zero and the velocity-profile fit.

    python scripts/velocity_table.py SWEEP_DIR [--out FILE] [--split val]

Reads every job folder ``SWEEP_DIR/<inputs>_seed<seed>/metrics.json`` of ``experiment=velocity`` (its
``velocity`` record, written by the ``velocity_references`` callback, and its ``<split>`` metrics) and prints
one markdown row per input set, in the order the sweep lists them (then any other, by name): the seeds, car
AP4.0 [%], the car AVE of the model, of zero and of the velocity-profile fit on the same boxes (m/s), and the
model's AVE over zero's and over the fit's, each as mean ± sample std (ddof=1) over the seeds ("–" for one
seed). A job without a ``velocity`` record is listed below the table as missing. Exit status 0, 1 when no job
has a record.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import statistics
import sys
from pathlib import Path

#: Columns: header, digits, how to get the value from (metrics, velocity, split) of a job.
COLUMNS = (
    ("car AP4.0 [%]", 2, lambda metrics, velocity, split: 100 * metrics[split][f"{split}/car_AP_4.0"]),
    ("car AVE model [m/s]", 3, lambda metrics, velocity, split: velocity["model"]["car_AVE"]),
    ("zero [m/s]", 3, lambda metrics, velocity, split: velocity["zero"]["car_AVE"]),
    ("profile fit [m/s]", 3, lambda metrics, velocity, split: velocity["profile"]["car_AVE"]),
    (
        "model / zero",
        2,
        lambda metrics, velocity, split: velocity["model"]["car_AVE"] / velocity["zero"]["car_AVE"],
    ),
    (
        "model / fit",
        2,
        lambda metrics, velocity, split: velocity["model"]["car_AVE"] / velocity["profile"]["car_AVE"],
    ),
)
_JOB = re.compile(r"^(?P<inputs>.+)_seed(?P<seed>\d+)$")


def _cell(values: list[float], digits: int) -> str:
    if not values:
        return "n/a"
    spread = f"{statistics.stdev(values):.{digits}f}" if len(values) > 1 else "–"
    return f"{statistics.fmean(values):.{digits}f} ± {spread}"


def table(sweep: Path, split: str = "val", label: str = "inputs") -> tuple[list[str], int]:
    """The table's lines and how many jobs it holds; ``label`` heads the first column (what the job folders'
    ``<name>_seed<seed>`` names: the input set, or the model of an evaluation per checkpoint)."""
    rows: dict[str, list[tuple[dict, dict]]] = {}
    missing = []
    for job in sorted(p for p in sweep.iterdir() if p.is_dir() and _JOB.match(p.name)):
        path = job / "metrics.json"
        metrics = json.loads(path.read_text()) if path.is_file() else {}
        if not metrics.get("velocity"):
            missing.append(job.name)
            continue
        rows.setdefault(_JOB.match(job.name)["inputs"], []).append((metrics, metrics["velocity"]))
    listed = [name for name in _sweep_order(sweep) if name in rows]
    order = listed + sorted(set(rows) - set(listed))  # rows of other sweeps in the folder after the listed
    headers = [label, "seeds", *(header for header, _, _ in COLUMNS)]
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for inputs in order:
        cells = []
        for _, digits, get in COLUMNS:
            values = [float(get(m, v, split)) for m, v in rows[inputs]]
            cells.append(_cell([x for x in values if math.isfinite(x)], digits))
        lines.append(f"| {inputs} | {len(rows[inputs])} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append(
        f"{sweep}: {sum(map(len, rows.values()))} jobs; {split} split; mean ± sample std over the seeds; the "
        "three AVEs are the devkit's on the same boxes, only the velocities replaced"
    )
    if missing:
        lines.append(f"missing (no velocity record): {', '.join(missing)}")
    return lines, sum(map(len, rows.values()))


def _sweep_order(sweep: Path) -> list[str]:
    """The input sets in the order the sweep's ``multirun.yaml`` lists them (empty: no such file)."""
    path = sweep / "multirun.yaml"
    if not path.is_file():
        return []
    import yaml

    params = (yaml.safe_load(path.read_text()).get("hydra") or {}).get("sweeper", {}).get("params", {})
    return [name.strip() for name in str(params.get("inputs", "")).split(",") if name.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python scripts/velocity_table.py", description=__doc__.splitlines()[0]
    )
    parser.add_argument("sweep", type=Path, help="the sweep folder (logs/velocity/synthetic)")
    parser.add_argument("--out", type=Path, help="write the table here too")
    parser.add_argument("--split", default="val")
    parser.add_argument("--label", default="inputs", help="the first column's header (e.g. model)")
    args = parser.parse_args(argv)
    if not args.sweep.is_dir():
        print(f"error: {args.sweep} is not a folder", file=sys.stderr)
        return 2
    lines, count = table(args.sweep, args.split, args.label)
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out is not None:
        args.out.write_text(text)
    return 0 if count else 1


if __name__ == "__main__":
    sys.exit(main())
