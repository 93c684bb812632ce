"""A trained model outside the harness: ``radet.Detector`` and ``python -m radet.predict``.

One smoke-trained spp_sscn checkpoint (the session's ``smoke_run``) serves every test. The main oracle:
``radet.eval``'s ``results_nusc.json`` (global frame) moved back into each sample's reference frame with
the devkit's own ``Box`` and the ego pose from the devkit's tables, against ``radet.predict``'s JSONs.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from nuscenes import NuScenes
from nuscenes.utils.data_classes import Box
from pyquaternion import Quaternion

import radet.eval
import radet.predict
from radet import Detector
from radet.cli import compose
from radet.data.collate import collate_samples
from radet.data.frames import FrameError
from radet.data.nuscenes.dataset import NuScenesRadarDataset

VERSION = "v1.0-mini"
#: Boxes per sample in the eval comparison (the devkit's matching dominates its time).
CUT = 100


def _paths(root: Path, output: Path) -> list[str]:
    return [f"paths.root_dir={root}", f"paths.log_dir={root / 'logs'}", f"paths.output_dir={output}"]


def _predict(smoke_run: dict, output: Path, *overrides: str) -> dict:
    cfg = compose(
        "predict",
        [
            f"ckpt_path={smoke_run['checkpoint']}",
            "progress=false",
            *overrides,
            *_paths(smoke_run["root"], output),
        ],
    )
    return radet.predict.predict(cfg)


@pytest.fixture(scope="module")
def detector(smoke_run: dict) -> Detector:
    return Detector.from_checkpoint(smoke_run["checkpoint"], device="cpu")


@pytest.fixture(scope="module")
def val_frames(smoke_run: dict, detector: Detector) -> list:
    tokens = [str(t) for t in _val_dataset(smoke_run).index.tokens]
    return [detector.sample_frame(smoke_run["data_root"], t, version=VERSION) for t in tokens[:3]]


def _val_dataset(smoke_run: dict) -> NuScenesRadarDataset:
    return NuScenesRadarDataset(smoke_run["data_root"], VERSION, "mini_val")


def test_three_lines_run_a_checkpoint_on_a_numpy_array(smoke_run: dict, detector: Detector) -> None:
    # Oracle: the network's own forward and decoding on the collated dataset sample (the eval path).
    dataset = _val_dataset(smoke_run)
    sample = dataset[0]
    out = detector(sample["points"], columns=dataset.point_features)
    with torch.no_grad():
        batch = collate_samples([sample])
        expected = detector.net.decode(detector.net(batch.points, batch.batch_index, 1), 1)[0]
    assert len(out) == len(expected.scores) > 0
    np.testing.assert_array_equal(out.boxes, expected.boxes.numpy())
    np.testing.assert_array_equal(out.scores, expected.scores.numpy())
    assert out.class_names == [detector.class_names[k] for k in expected.labels.tolist()]
    assert isinstance(out.centers, np.ndarray) and out.centers.shape == (len(out), 3)
    assert (np.diff(out.scores) <= 0).all()  # best first


def test_the_checkpoint_says_how_its_training_frames_were_built(
    smoke_run: dict, detector: Detector, tmp_path: Path, caplog
) -> None:
    data = compose("train", ["experiment=smoke", f"paths.data_dir={smoke_run['root'] / 'data'}"]).data
    settings = detector.settings  # from the checkpoint's radet_data
    assert settings.point_features == tuple(data.point_features) == detector.point_features
    assert (settings.nsweeps, settings.min_distance) == (data.nsweeps, data.min_distance)
    assert settings.point_range == tuple(float(v) for v in data.point_range)
    checkpoint = torch.load(smoke_run["checkpoint"], map_location="cpu", weights_only=False)
    assert checkpoint["radet_data"] == settings.as_dict()
    del checkpoint["radet_data"]  # a checkpoint of an earlier radet: the defaults, with a warning
    torch.save(checkpoint, tmp_path / "old.ckpt")
    with caplog.at_level("WARNING"):
        old = Detector.from_checkpoint(tmp_path / "old.ckpt")
    assert "stores no data settings" in caplog.text and old.settings == settings


def test_frames_by_name_in_any_order_batched_or_not(smoke_run: dict, detector: Detector, val_frames) -> None:
    columns = detector.point_features
    for frame in val_frames:
        single = detector(frame)
        reordered = detector(torch.from_numpy(frame.points[:, ::-1].copy()), columns=columns[::-1])
        mapping = detector({c: frame.points[:, i] for i, c in enumerate(columns)})
        for other in (reordered, mapping):  # the model's columns by name: the same input, the same output
            np.testing.assert_array_equal(other.boxes, single.boxes)
            np.testing.assert_array_equal(other.scores, single.scores)
    # A batch against one frame at a time. The untrained model scores many cells exactly alike and topk
    # orders exact ties arbitrarily, so without a top-K / max_detections cut (which would cut a tied group
    # differently) the boxes are the same up to float32 rounding, in some order.
    uncut = Detector.from_checkpoint(
        smoke_run["checkpoint"], overrides=["model.head.top_k=100000", "model.head.max_detections=100000"]
    )
    for single, together in zip([uncut(f) for f in val_frames], uncut(val_frames), strict=True):
        assert len(together) == len(single) > 0
        _assert_same_rows(
            np.c_[together.scores, together.boxes],
            np.c_[single.scores, single.boxes],
            together.labels,
            single.labels,
        )


def _assert_same_rows(a: np.ndarray, b: np.ndarray, labels_a: np.ndarray, labels_b: np.ndarray) -> None:
    """Every row of ``a`` has a row of ``b`` of its label within 1e-5 (and as many rows per label)."""
    for label in np.union1d(labels_a, labels_b):
        rows_a, rows_b = a[labels_a == label], b[labels_b == label]
        assert len(rows_a) == len(rows_b), label
        for start in range(0, len(rows_a), 256):
            chunk = rows_a[start : start + 256]
            gap = np.abs(chunk[:, None, :] - rows_b[None, :, :]).max(axis=2).min(axis=1)
            assert gap.max() < 1e-5, (label, gap.max())


def test_bad_frames_are_one_line_errors_and_an_empty_frame_has_no_boxes(detector: Detector) -> None:
    points = np.zeros((5, 4), dtype=np.float32)
    with pytest.raises(FrameError, match="needs its column names"):
        detector(points)
    with pytest.raises(FrameError, match="no column 'rcs'"):
        detector(points[:, :3], columns=["x", "y", "v_r"])
    with pytest.raises(FrameError, match="column 'dt' is not one the model reads"):
        detector(np.zeros((5, 5), dtype=np.float32), columns=["x", "y", "v_r", "rcs", "dt"])
    points[2, 3] = np.inf
    with pytest.raises(FrameError, match="non-finite value.*'rcs'"):
        detector(points, columns=detector.point_features)
    empty = detector(np.zeros((0, 4), dtype=np.float32), columns=detector.point_features)
    assert len(empty) == 0 and empty.boxes.shape == (0, 9) and empty.class_names == []


def _devkit_reference_frame(nusc: NuScenes, record: dict) -> np.ndarray:
    """A submission record moved into its sample's reference frame by the devkit's Box and ego pose."""
    sample = nusc.get("sample", record["sample_token"])
    pose = nusc.get("ego_pose", nusc.get("sample_data", sample["data"]["LIDAR_TOP"])["ego_pose_token"])
    box = Box(
        record["translation"],
        record["size"],
        Quaternion(record["rotation"]),
        velocity=(*record["velocity"], 0.0),
    )
    box.translate(-np.asarray(pose["translation"]))
    box.rotate(Quaternion(pose["rotation"]).inverse)
    return np.array([*box.center, *box.wlh, box.orientation.yaw_pitch_roll[0], *box.velocity[:2]])


def test_predict_on_a_split_writes_the_boxes_radet_eval_scores(smoke_run: dict, tmp_path: Path) -> None:
    cfg = compose(
        "eval",
        [
            "experiment=smoke",
            "model=spp_sscn",
            f"ckpt_path={smoke_run['checkpoint']}",
            "logger=csv",
            "~callbacks.progress_bar",
            "split=val",
            "render_curves=false",
            "callbacks.velocity_references.enabled=false",  # two devkit runs this test does not need
            f"model.head.max_detections={CUT}",
            f"paths.data_dir={smoke_run['root'] / 'data'}",
            *_paths(smoke_run["root"], tmp_path / "eval"),
        ],
    )
    content = radet.eval.evaluate(cfg)
    results = json.loads((tmp_path / "eval" / "results_nusc.json").read_text())["results"]
    # The same batches as the evaluation pass (its data.batch_size), so the same computation.
    summary = _predict(
        smoke_run,
        tmp_path / "predict",
        f"input={smoke_run['data_root']}",
        "split=mini_val",
        f"batch_size={cfg.data.batch_size}",
        f"model_overrides=['model.head.max_detections={CUT}']",
    )
    assert (
        summary["frames"] == content["samples"] == len(results) and summary["boxes"] == content["boxes"] > 0
    )
    nusc = NuScenes(VERSION, str(smoke_run["data_root"]), verbose=False)
    for token, records in results.items():
        predicted = json.loads((tmp_path / "predict" / "predictions" / f"{token}.json").read_text())
        assert predicted["frame"] == token and len(predicted["boxes"]) == len(records)
        for ours, theirs in zip(predicted["boxes"], records, strict=True):
            expected = _devkit_reference_frame(nusc, theirs)
            box = [*ours["center"], *ours["size"], ours["yaw"], *ours["velocity"]]
            np.testing.assert_allclose(box[:6], expected[:6], atol=1e-4)
            assert abs(math.remainder(box[6] - expected[6], 2 * math.pi)) < 1e-5
            np.testing.assert_allclose(box[7:], expected[7:], atol=1e-3)  # the devkit's 3D velocity turn
            assert ours["class_name"] == theirs["detection_name"]
            assert ours["score"] == pytest.approx(theirs["detection_score"], abs=1e-7)


def test_predict_on_raw_files_counts_bad_ones_and_a_silent_model_writes_empty_jsons(
    smoke_run: dict, detector: Detector, val_frames: list, tmp_path: Path
) -> None:
    frames = tmp_path / "frames"
    frames.mkdir()
    layout = ["x", "y", "z", "rcs", "v_r"]  # a file layout with a column the model does not read
    order = [0, 1, 0, 3, 2]  # layout column -> the frame's (x, y, v_r, rcs); z filled with x
    np.save(frames / "a.npy", val_frames[0].points[:, order])
    val_frames[1].points[:, order].astype("<f4").tofile(frames / "b.bin")
    (frames / "c.bin").write_bytes(b"\x00" * 12)  # not a whole row of 5 columns
    (frames / "notes.txt").write_text("ignored")
    with pytest.raises(FrameError, match="c.bin: 12 bytes"):
        _predict(smoke_run, tmp_path / "strict", f"input={frames}", f"columns=[{','.join(layout)}]")
    # a.npy and b.bin were predicted before c.bin failed: a failed run leaves none of its outputs
    assert not [
        p.name for p in (tmp_path / "strict").rglob("*") if p.suffix in (".json", ".png") or p.is_dir()
    ]
    summary = _predict(
        smoke_run,
        tmp_path / "out",
        f"input={frames}",
        f"columns=[{','.join(layout)}]",
        "on_bad_file=skip",
        "plot=true",
    )
    assert summary["frames"] == 2 and summary["skipped"] == {"bad_frame": 1} and summary["frames_listed"] == 3
    for name, frame in (("a", val_frames[0]), ("b", val_frames[1])):
        written = json.loads((tmp_path / "out" / "predictions" / f"{name}.json").read_text())
        expected = detector(frame)
        assert len(written["boxes"]) == len(expected) > 0 and written["reference_to_global"] is None
        np.testing.assert_allclose([b["center"] for b in written["boxes"]], expected.centers, atol=1e-5)
        assert (tmp_path / "out" / "plots" / f"{name}.png").stat().st_size > 0
    assert not (tmp_path / "out" / "predictions" / "c.json").exists()
    silent = _predict(
        smoke_run,
        tmp_path / "silent",
        f"input={frames / 'a.npy'}",
        f"columns=[{','.join(layout)}]",
        "score_threshold=1.01",
    )
    assert silent["frames"] == 1 and silent["boxes"] == 0
    assert json.loads((tmp_path / "silent" / "predictions" / "a.json").read_text())["boxes"] == []
