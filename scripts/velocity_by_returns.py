"""Where a model's box velocities beat the radar physics, and where not: the errors by returns per box.

    python scripts/velocity_by_returns.py CKPT [CKPT ...] [--root data/synthetic] [--version v1.0-mini]
        [--split mini_val] [--label car] [--match 2.0] [--prior-ridge 1.0 ...]

For each checkpoint, on every sample of the split: the model's detections (``radet.Detector``), the
velocity-profile fit of each detected box (:func:`radet.data.velocity_profile.fit_velocities`, the reference
settings of ``radet.eval``: sweeps within 0.25 s, the returns in the footprint, ridge 0.1) and the ground
truth. Each predicted box of the label, in descending score, is matched to the nearest unmatched ground-truth
box of the label within ``--match`` metres of its centre (the devkit's matching for its true-positive errors).
For the matched boxes, the velocity error |v - v_true| (m/s) of the model, of the fit and of zero, by how many
returns the fit of the box had (0: the fit keeps the model's velocity), as means over the matched boxes (the
devkit's AVE averages them along the recall curve instead, so the "all" row is close to it, not equal). With
``--prior-ridge R ...``, a column per R: the fit with the model's velocity as its prior (ridge R toward it
instead of toward zero, ``fit_velocities(..., prior=)``): the returns fix what they see, the model the rest.
Prints one markdown table per checkpoint.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from radet import Detector
from radet.data.nuscenes.dataset import NuScenesRadarDataset
from radet.data.velocity_profile import VELOCITY_PROFILE_COLUMNS, VelocityProfileFit, fit_velocities

#: Return-count buckets: (label, low, high) inclusive.
BUCKETS = (("0", 0, 0), ("1", 1, 1), ("2-3", 2, 3), ("4-9", 4, 9), ("10+", 10, 10**9))


def match(pred: np.ndarray, scores: np.ndarray, truth: np.ndarray, within: float) -> list[tuple[int, int]]:
    """(prediction, truth) pairs: predictions by descending score, each to its nearest unmatched truth
    within ``within`` m (centres, bird's eye view)."""
    pairs, taken = [], np.zeros(len(truth), dtype=bool)
    for k in np.argsort(-scores, kind="stable"):
        if not len(truth):
            break
        distance = np.hypot(truth[:, 0] - pred[k, 0], truth[:, 1] - pred[k, 1])
        distance[taken] = np.inf
        j = int(np.argmin(distance))
        if distance[j] <= within:
            taken[j] = True
            pairs.append((int(k), j))
    return pairs


def errors(
    detector: Detector, dataset: NuScenesRadarDataset, label: str, within: float, prior_ridges: list[float]
) -> dict[str, np.ndarray]:
    """Per matched box: ``returns`` (the fit's), ``speed`` (true, m/s: also zero's error) and the errors
    ``model``, ``fit`` and ``prior <R>`` (m/s). ``dataset`` reads the model's columns and the fit's."""
    want = detector.class_names.index(label)
    model_columns = [dataset.point_features.index(c) for c in detector.point_features]
    fit_columns = {c: dataset.point_features.index(c) for c in VELOCITY_PROFILE_COLUMNS}
    keys = ("returns", "speed", "model", "fit", *(f"prior {r:g}" for r in prior_ridges))
    rows: dict[str, list[float]] = {k: [] for k in keys}
    for index in range(len(dataset)):
        sample = dataset[index]  # one aggregation of the sweeps serves the model and the fit
        points = np.asarray(sample["points"])
        found = detector(points[:, model_columns], columns=detector.point_features)
        keep = found.labels == want
        boxes, scores = found.boxes[keep], found.scores[keep]
        truth = np.asarray(sample["gt_boxes"], dtype=np.float64)[np.asarray(sample["gt_labels"]) == want]
        if not len(boxes) or not len(truth):
            continue
        columns = {name: points[:, i] for name, i in fit_columns.items()}
        fit = fit_velocities(boxes, columns)
        fused = {
            r: fit_velocities(boxes, columns, VelocityProfileFit(ridge=r), prior=boxes[:, 7:9]).velocity
            for r in prior_ridges
        }
        for k, j in match(boxes, scores, truth, within):
            true_v = truth[j, 7:9]
            rows["returns"].append(fit.points[k])
            rows["speed"].append(float(np.hypot(*true_v)))
            rows["model"].append(float(np.hypot(*(boxes[k, 7:9] - true_v))))
            rows["fit"].append(float(np.hypot(*(fit.velocity[k] - true_v))))
            for r, velocity in fused.items():
                rows[f"prior {r:g}"].append(float(np.hypot(*(velocity[k] - true_v))))
    return {k: np.asarray(v, dtype=np.float64) for k, v in rows.items()}


def table(found: dict[str, np.ndarray]) -> list[str]:
    """Markdown rows: per return bucket (and all), boxes, share, mean true speed, the mean errors."""
    found = {**found, "zero": found["speed"]}  # at rest, a box's error is its true speed
    errors_shown = ["model", "fit", "zero", *(k for k in found if k.startswith("prior "))]
    lines = [
        "| returns in the box | boxes | share | true speed | " + " | ".join(errors_shown) + " |",
        "| --- | --: | --: | --: | " + " | ".join("--:" for _ in errors_shown) + " |",
    ]
    total = len(found["returns"])
    groups = [(name, (found["returns"] >= low) & (found["returns"] <= high)) for name, low, high in BUCKETS]
    for name, mask in [*groups, ("all", np.ones(total, dtype=bool))]:
        n = int(mask.sum())
        if not n:
            lines.append(f"| {name} | 0 | 0 % | |" + " |" * len(errors_shown))
            continue
        means = [found[k][mask].mean() for k in ("speed", *errors_shown)]
        lines.append(
            f"| {name} | {n} | {100 * n / max(total, 1):.0f} % | "
            + " | ".join(f"{m:.2f}" for m in means)
            + " |"
        )
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(prog="python scripts/velocity_by_returns.py", description=__doc__)
    parser.add_argument("ckpt", nargs="+", type=Path)
    parser.add_argument("--root", type=Path, default=Path("data/synthetic"))
    parser.add_argument("--version", default="v1.0-mini")
    parser.add_argument("--split", default="mini_val")
    parser.add_argument("--label", default="car")
    parser.add_argument("--match", type=float, default=2.0, help="centre distance of a match (m)")
    parser.add_argument("--prior-ridge", type=float, nargs="*", default=[], help="ridges toward the model")
    args = parser.parse_args()
    missing = [str(p) for p in args.ckpt if not p.is_file()]
    if missing:
        parser.error(f"no such checkpoint {missing[0]}")
    for path in args.ckpt:
        detector = Detector.from_checkpoint(path)
        if args.label not in detector.class_names:
            parser.error(f"--label {args.label}: not a class of {path} ({detector.class_names})")
        columns = tuple(dict.fromkeys([*detector.point_features, *VELOCITY_PROFILE_COLUMNS]))
        dataset = NuScenesRadarDataset(args.root, args.version, args.split, point_features=columns)
        found = errors(detector, dataset, args.label, args.match, args.prior_ridge)
        inputs = list(detector.point_features)
        print(f"\n{path} ({detector.name}, inputs {inputs}): {args.label} velocity error [m/s]")
        print("\n".join(table(found)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
