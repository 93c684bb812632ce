"""examples/cpp's ``radet_detect``: an AOTInductor package run with no Python, against eager radet.

The oracle is the eager detector in this process on the same frames, under the export's parity check (its
forms are tested against dense convolutions, brute-force KPConv and shapely elsewhere): the embedded set's
val frames, an empty frame and a one-point frame. The program is built with CMake against the torch wheel's
libtorch; an AOTInductor compile takes minutes, so this is slow (``make test-all``), and
``python -m radet.bench export`` covers the other variants."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from radet.bench.export import random_detector
from radet.cpp_program import build_program, run_program
from radet.data.nuscenes.dataset import NuScenesRadarDataset
from radet.export import compare_outputs, eager_outputs, export_detector, read_meta
from radet.modules import native

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("cmake") is None, reason="needs CMake"),
]


@pytest.fixture(scope="module")
def program(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_program(tmp_path_factory.mktemp("cpp-build"))


@pytest.fixture(scope="module")
def packages(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """variant -> (detector, package path, export report), each exported once (a compile takes minutes)."""
    made: dict = {}
    folder = tmp_path_factory.mktemp("packages")

    def package(variant: str):
        if variant not in made:
            detector = random_detector(variant)  # heat-maps spread: NMS has boxes to keep and suppress
            path = folder / f"{variant}.pt2"
            made[variant] = (detector, path, export_detector(detector, path, "aoti", check=False))
        return made[variant]

    return package


@pytest.mark.parametrize("variant", ["spp_sscn", "pointpillars"])
def test_the_cpp_program_runs_an_aoti_package_as_eager_radet(
    variant: str, program: Path, packages, synthetic_root: Path
) -> None:
    detector, package, report = packages(variant)  # exported unchecked: this test checks it
    meta = read_meta(package)
    assert meta["format"] == "aoti" and meta["point_features"] == list(detector.point_features)
    assert package.with_name(f"{variant}.radet_ops.so").is_file() == native.available()
    assert ("radet::nms_rotated" in report["native_ops"]) == native.available()
    dataset = NuScenesRadarDataset(synthetic_root, "v1.0-mini", "mini_val")
    real = [np.asarray(dataset[k]["points"], dtype=np.float32) for k in range(2)]
    threads = torch.get_num_threads()  # the same sums as eager: near-tied scores depend on the thread count
    detections = []
    for frame in [*real, np.zeros((0, 4), np.float32), real[0][:1]]:
        produced = run_program(program, package, frame, repeat=2, threads=threads)
        eager = eager_outputs(detector, frame)[:3]
        got = [produced["boxes"], produced["scores"], produced["labels"]]
        # the export's parity check: AOTInductor's fused kernels sum in another order, so near-tied scores may
        # swap places or cross the threshold (radet.export.unexplained_detections)
        problems = compare_outputs(
            got, eager, ["boxes", "scores", "labels"], detector.net.head.score_threshold
        )
        assert problems == [], f"frame of {len(frame)} points"
        assert len(produced["latency_ms"]) == 2 and min(produced["latency_ms"]) > 0
        detections.append(len(eager[0]))
    assert min(detections[:2]) >= 5
    if variant == "spp_sscn":
        assert detections[2] == 0  # no points, no sites, no boxes (a dense head scores every cell)


def test_the_cpp_program_names_bad_input_in_one_line(program: Path, packages, tmp_path: Path) -> None:
    _, package, _ = packages("spp_sscn")
    frame = tmp_path / "frame.bin"
    frame.write_bytes(b"\0" * 10)  # not a whole number of 4-column float32 rows
    done = subprocess.run([str(program), str(package), str(frame)], capture_output=True, text=True)
    assert done.returncode == 1 and done.stderr.count("\n") == 1
    assert f"{frame}: 10 bytes is not a whole number of rows of 4 float32 columns" in done.stderr
    done = subprocess.run(
        [str(program), str(tmp_path / "none.pt2"), str(frame)], capture_output=True, text=True
    )
    assert done.returncode == 1 and "none.pt2: no such package" in done.stderr
    done = subprocess.run(
        [str(program), str(package), str(frame), "--repeat", "x"], capture_output=True, text=True
    )
    assert done.returncode == 1 and "--repeat x: expected an integer >= 1" in done.stderr
