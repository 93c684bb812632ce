"""``radet.export``: artifacts that run where radet cannot be imported, and compute what eager radet computes.

The oracle is the eager detector in this process (its forms are tested against dense convolutions and
brute-force KPConv elsewhere), on the same frames: the embedded set's val frames, a frame without points and
one with a single point. The artifact runs in a subprocess in which ``import radet`` fails. Raw head outputs
must agree to 1e-5 relative (:func:`radet.export.compare_outputs`), detections after NMS box for box.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate

import radet.export
from radet import Detector
from radet.bench.export import random_detector
from radet.cli import compose
from radet.data.frames import FrameSettings
from radet.data.nuscenes.dataset import NuScenesRadarDataset
from radet.errors import ConfigError
from radet.export import compare_outputs, eager_outputs, export_detector
from radet.modules import native

CHILD = r"""
import json, sys
sys.modules["radet"] = None  # every import of radet (and of its submodules) fails in this process
try:
    import radet  # noqa: F401
except ImportError:
    pass
else:
    raise SystemExit("radet is importable")
import os, zipfile
import torch
artifact, frames_path, out_path = sys.argv[1:]
with zipfile.ZipFile(artifact) as archive:  # the description first: it names the op library, if any
    meta = json.loads(archive.read(next(n for n in archive.namelist() if n.endswith("/extra/radet.json"))))
libraries = []
if "op_library" in meta:
    torch.ops.load_library(os.path.join(os.path.dirname(artifact), meta["op_library"]["file"]))
    libraries.append(meta["op_library"]["file"])
extra = {"radet.json": ""}
module = torch.export.load(artifact, extra_files=extra).module()
frames = torch.load(frames_path)
with torch.no_grad():
    outputs = [list(module(frame)) for frame in frames]
loaded = sorted(name for name in sys.modules if name.startswith("radet") and sys.modules[name] is not None)
torch.save({"meta": json.loads(extra["radet.json"]), "outputs": outputs, "radet_modules": loaded,
            "libraries": libraries}, out_path)
"""


def run_without_radet(artifact: Path, frames: list[np.ndarray], work: Path) -> dict:
    torch.save([torch.from_numpy(f) for f in frames], work / "frames.pt")
    script = work / "child.py"
    script.write_text(CHILD)
    subprocess.run(
        [sys.executable, str(script), str(artifact), str(work / "frames.pt"), str(work / "out.pt")],
        check=True,
        cwd=work,
        # the parent's thread count: a GEMM's sums (and so near-tied scores) depend on it
        env={"PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": str(torch.get_num_threads())},
    )
    return torch.load(work / "out.pt")


def val_frames(root: Path, count: int = 2) -> list[np.ndarray]:
    dataset = NuScenesRadarDataset(root, "v1.0-mini", "mini_val")
    return [np.asarray(dataset[k]["points"], dtype=np.float32) for k in range(count)]


# SKPP-DPVCN's export and run take ~100 s of the fast suite's budget (the slowest test, 2026-12-22): it runs
# in `make test-all`; SPP-SSCN keeps the sparse ops' checks in `make test`, PointPillars the torch-only
# artifact.
@pytest.mark.parametrize(
    ("variant", "native_ops"),
    [pytest.param("skpp_dpvcn", None, marks=pytest.mark.slow), ("spp_sscn", None), ("pointpillars", False)],
)
def test_an_artifact_runs_without_radet_and_equals_eager(
    variant: str, native_ops: bool | None, synthetic_root: Path, tmp_path: Path
) -> None:
    detector = random_detector(variant)  # paper config, heat-maps spread: NMS has boxes to keep and drop
    net = detector.net
    # this test checks it
    report = export_detector(detector, tmp_path / f"{variant}.pt2", check=False, native_ops=native_ops)
    assert Path(report["artifact"]).is_file() and not list(tmp_path.glob("*partial*"))
    library = tmp_path / f"{variant}.radet_ops.so"
    with_ops = native_ops is not False and native.available()
    assert library.is_file() == with_ops and (report["op_library"] is not None) == with_ops
    if with_ops:  # the sparse ops and NMS as nodes of the graph, not re-expressed in torch
        assert {"radet::nms_rotated", "radet::pairs_conv_forward", "radet::offset_rulebook"} <= set(
            report["native_ops"]
        )
    real = val_frames(synthetic_root)
    frames = [*real, np.zeros((0, 4), np.float32), real[0][:1]]
    child = run_without_radet(tmp_path / f"{variant}.pt2", frames, tmp_path)
    assert child["radet_modules"] == []
    meta = child["meta"]
    assert ("op_library" in meta) == with_ops and child["libraries"] == ([library.name] if with_ops else [])
    assert meta["point_features"] == list(net.renderer.point_features)
    assert meta["class_names"] == list(net.head.class_names) and meta["variant"] == net.name
    names = meta["output_names"]
    assert names[:3] == ["boxes", "scores", "labels"] and len(names) == 3 + 3 * len(net.head.branches)
    detections = []
    for frame, produced in zip(frames, child["outputs"], strict=True):
        eager = eager_outputs(detector, frame)
        assert compare_outputs(produced, eager, names) == [], f"frame of {len(frame)} points"
        detections.append(len(eager[0]))
    assert min(detections[:2]) >= 5  # NMS had candidates to suppress and keep
    if variant == "skpp_dpvcn":
        assert detections[2] == 0  # no points, no sites, no boxes
        assert child["outputs"][2][3].shape == (0, 3)


def test_the_export_command_writes_a_checked_artifact_and_refuses_bad_settings(
    smoke_run: dict, tmp_path: Path
) -> None:
    def config(*overrides: str):
        root = smoke_run["root"]
        return compose(
            "export",
            [
                f"ckpt_path={smoke_run['checkpoint']}",
                f"paths.root_dir={root}",
                f"paths.log_dir={root / 'logs'}",
                f"paths.output_dir={tmp_path / 'run'}",
                *overrides,
            ],
        )

    report = radet.export.export(config())
    artifact = tmp_path / "run" / "spp_sscn.pt2"
    assert Path(report["artifact"]) == artifact and artifact.is_file()
    assert [f["points"] for f in report["checked_frames"]] == [0, 1, 300]
    assert json.loads((tmp_path / "run" / "export.json").read_text())["bytes"] == artifact.stat().st_size
    extra = {"radet.json": ""}
    torch.export.load(artifact, extra_files=extra)
    assert (
        json.loads(extra["radet.json"])["frame_settings"]["nsweeps"]
        == Detector.from_checkpoint(smoke_run["checkpoint"]).settings.nsweeps
    )
    with pytest.raises(ConfigError, match=r"format=onnx is not one of \['pt2', 'aoti'\]"):
        radet.export.export(config("format=onnx", f"out={tmp_path / 'x.pt2'}"))
    assert not (tmp_path / "x.pt2").exists()
    overrides = ["model=spp_dpvcn", "model.backbone.block.max_neighbors=8", "paths.data_dir=/nonexistent"]
    capped = instantiate(compose("train", overrides).model).eval()
    with pytest.raises(ConfigError, match="cannot export spp_dpvcn: .* needs max_neighbors=null, got 8"):
        export_detector(Detector(capped, FrameSettings(("x", "y", "v_r", "rcs"))), tmp_path / "capped.pt2")
    assert not (tmp_path / "capped.pt2").exists()


@pytest.mark.slow
def test_a_mismatch_fails_the_export_and_leaves_no_file(smoke_run: dict, tmp_path: Path, monkeypatch) -> None:
    detector = Detector.from_checkpoint(smoke_run["checkpoint"])
    real = radet.export.eager_outputs

    def shifted(det, points):  # an eager model that disagrees with the traced one
        out = real(det, points)
        return [out[0], out[1], out[2], out[3], out[4] + 1e-3, *out[5:]]

    monkeypatch.setattr(radet.export, "eager_outputs", shifted)
    with pytest.raises(RuntimeError, match="does not match eager"):
        export_detector(detector, tmp_path / "m.pt2")
    assert list(tmp_path.iterdir()) == []
