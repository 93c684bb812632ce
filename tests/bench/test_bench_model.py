"""``python -m radet.bench model`` on a tiny generated set: a full table and finite ratios."""

from __future__ import annotations

import math
import re
import tempfile
from pathlib import Path

import pytest

from radet.bench.model import PAPER_FPS, RATIOS, main
from radet.data.nuscenes.generator import generate
from radet.data.sampling import evenly_spaced

NUMBER = r"[-+]?(?:\d[\d,]*\.?\d*(?:e[-+]?\d+)?|inf|nan)"


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return generate(tmp_path_factory.mktemp("bench_model") / "nuscenes", seed=0, scenes=2, duration=2.0)


def _numbers(text: str) -> list[float]:
    return [float(v.replace(",", "")) for v in re.findall(NUMBER, text)]


def test_report_rows_and_ratio(tiny_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--root", str(tiny_root), "--samples", "1", "--repeats", "1", "--warmup", "1"]
    argv += ["--threads", "1", "--variants", "spp_sscn", "skpp_sscn", "--profile", "all"]
    # A higher score threshold leaves random weights fewer NMS candidates: a faster test.
    assert main([*argv, "--overrides", "model.head.score_threshold=0.3"]) == 0
    report = capsys.readouterr().out
    assert re.search(r"^device: CPU; host CPU .+ torch threads 1; torch ", report, re.MULTILINE), report
    for variant in ("spp_sscn", "skpp_sscn"):
        row = re.search(rf"^{variant}\s+(.+)$", report, re.MULTILINE)
        assert row, f"no row for {variant} in:\n{report}"
        values = _numbers(row.group(1))
        # params, wMiB, points, cells, latency, best, FPS, paper, fwd, render, backb, head, decode, dets,
        # cand, peak MiB
        assert len(values) == 16, row.group(0)
        assert all(math.isfinite(v) for v in values), row.group(0)
        params, weight_mib, points, cells, latency, _, fps, paper, fwd = values[:9]
        assert params > 1e6 and weight_mib == pytest.approx(params * 4 / 2**20, abs=0.06)
        assert points > 0 and 0 < cells <= points and latency > 0
        assert fps == pytest.approx(1e3 / latency, rel=0.01) and paper == PAPER_FPS[variant]
        # one frame, one repeat: latency = fwd + decode, fwd = render + backbone + head (up to rounding)
        render, backbone, head, decode = values[9:13]
        assert latency == pytest.approx(fwd + decode, abs=0.02)
        assert fwd == pytest.approx(render + backbone + head, abs=0.03)
        assert values[15] > 0  # peak memory
    ratio = re.search(
        rf"^ratio SKPP/SPP \(SSCN\) = skpp_sscn / spp_sscn: ({NUMBER}) \(fwd ({NUMBER})\); "
        rf"paper ({NUMBER}); target <= 1\.10: (MET|NOT MET)$",
        report,
        re.MULTILINE,
    )
    assert ratio, report
    value, forward, paper = (float(ratio.group(i)) for i in (1, 2, 3))
    assert math.isfinite(value) and value > 0 and math.isfinite(forward) and forward > 0
    assert paper == pytest.approx(61.92 / 57.97, abs=1e-3)
    assert (ratio.group(4) == "MET") == (value <= 1.10)
    assert "ratio DPVCN/SSCN (SPP): n/a" in report
    assert re.search(rf"^module profile of skpp_sscn .*\n  renderer\s+({NUMBER}) ms", report, re.MULTILINE)
    assert "WARNING" not in report
    assert re.search(rf"^  total\s+({NUMBER}) ms", report, re.MULTILINE)


def test_generated_dataset_is_removed(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    argv = [
        "--samples",
        "1",
        "--repeats",
        "1",
        "--warmup",
        "0",
        "--variants",
        "spp_sscn",
        "--profile",
        "none",
    ]
    assert main([*argv, "--generate-duration", "2"]) == 0
    report = capsys.readouterr().out
    assert "generated a synthetic dataset (2 scenes x 2 s)" in report and re.search(
        r"^spp_sscn ", report, re.M
    )
    assert list(tmp_path.iterdir()) == []


def test_paper_ratios_and_sample_choice() -> None:
    papers = {spec.label: spec.paper() for spec in RATIOS}
    assert papers["SKPP/SPP (SSCN)"] == pytest.approx(1.068, abs=1e-3)
    assert papers["DPVCN/SSCN (SPP)"] == pytest.approx(61.92 / 31.98, abs=1e-3)
    assert evenly_spaced(40, 1) == [0] and evenly_spaced(40, 3) == [0, 20, 39]
    assert evenly_spaced(5, 0) == list(range(5)) and evenly_spaced(5, 9) == list(range(5))


def test_neighbour_tables_and_baseline_rows(tiny_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Every DPVC KPConv uses its whole radius by default (brute-force count on the frame); a capped
    baseline, timed in the same run, truncates and says so."""
    import torch

    from radet.bench._frames import load_frames
    from radet.modules.sparse import BEVGrid, SparseGrid, voxel_padding

    tiny = [
        "model.backbone.channels=[8,8,8]",
        "model.backbone.fpn_channels=8",
        "model.head.hidden_channels=8",
    ]
    argv = ["--root", str(tiny_root), "--samples", "1", "--repeats", "1", "--warmup", "0", "--threads", "1"]
    argv += ["--variants", "skpbev_dpvcn", "--profile", "none", "--memory-frames", "0"]
    argv += ["--overrides", *tiny, "model.head.score_threshold=0.3"]
    argv += [
        "--baseline-overrides",
        "model.backbone.block.max_neighbors=4",
        "--baseline-label",
        "cap4",
    ]
    assert main(argv) == 0
    report = capsys.readouterr().out
    assert re.search(r"^skpbev_dpvcn \[cap4\]\s+\d", report, re.MULTILINE), report
    assert re.search(
        rf"^ratio skpbev_dpvcn / skpbev_dpvcn \[cap4\]: latency {NUMBER}, fwd {NUMBER}$", report, re.M
    )

    def layer_row(variant: str, layer: str) -> list[str]:
        section = report[report.index(f"neighbourhoods of {variant}'s KPConvs") :]
        row = re.search(rf"^  {re.escape(layer)}\s+(.+)$", section, re.MULTILINE)
        assert row, section
        return row.group(1).split()

    # radius, cell, disc, cap, mean, max, within r, truncated
    full = layer_row("skpbev_dpvcn", "block 0 KPConv 2")
    assert full[:4] == ["3.75", "0.50", "177", "none"] and full[7] == "0.0%"
    frame = load_frames(tiny_root, "v1.0-mini", "mini_val", 1, torch.device("cpu"), tiny_root / "cache")[0]
    geometry = BEVGrid()
    padded = voxel_padding(SparseGrid.from_points(frame.points[:, :2], frame.batch_index, geometry, 1).grid)
    centres = geometry.cell_centres(padded.coords[:, 1:], dtype=torch.float64)
    within = ((centres[:, None] - centres[None]).square().sum(-1) <= 3.75**2).sum(1).double()
    assert float(full[4]) == pytest.approx(float(within.mean()), abs=0.05)
    assert int(full[5]) == int(within.max()) and float(full[6]) == float(full[4])
    capped = layer_row("skpbev_dpvcn [cap4]", "block 0 KPConv 2")
    assert capped[3] == "4" and int(capped[5]) <= 4 and float(capped[7].rstrip("%")) > 50
    assert float(capped[6]) == pytest.approx(float(full[6]), abs=0.05)  # same neighbourhoods, cut
    renderer = layer_row("skpbev_dpvcn", "renderer KPConv")  # SKPBEV: every point within 1.5 m
    assert renderer[0] == "1.50" and renderer[3] == "none" and renderer[7] == "0.0%"


def test_any_backbone_is_one_profile_row(tiny_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A backbone that is no SparseEncoderFPN (here one wrapping it) is one profile row; its KPConvs are
    found by module path, without a stride, with the neighbour counts of the encoder's own rows."""
    import torch
    from torch import nn

    from radet.bench._build import build_model
    from radet.bench._frames import load_frames
    from radet.bench._neighbors import kpconv_layers, neighborhood_stats, print_neighborhoods
    from radet.bench._profile import module_profile
    from radet.modules.sparse import BEVGrid

    class Wrapped(nn.Module):
        def __init__(self, inner: nn.Module) -> None:
            super().__init__()
            self.inner, self.out_channels, self.out_strides = inner, inner.out_channels, inner.out_strides

        def forward(self, grid):
            return self.inner(grid)

    cpu = torch.device("cpu")
    tiny = [
        "model.backbone.channels=[8,8,8]",
        "model.backbone.fpn_channels=8",
        "model.head.hidden_channels=8",
    ]
    model = build_model("spp_dpvcn", [*tiny, "model.head.score_threshold=0.3"], cpu)
    frames = load_frames(tiny_root, "v1.0-mini", "mini_val", 1, cpu, tiny_root / "cache")
    encoder = neighborhood_stats(model, frames)
    assert list(encoder) == [f"block {k} KPConv {j}" for k in range(3) for j in (1, 2)]
    model.backbone = Wrapped(model.backbone)
    labels = [row[0] for row in module_profile(model, frames, cpu)]
    assert labels == ["renderer", "backbone (Wrapped)", "head (2 branches)", "decode (top-K, NMS)", "total"]
    layers = kpconv_layers(model)
    assert list(layers) == [
        f"backbone.inner.blocks.{k}.point_branch.convs.{j}" for k in range(3) for j in (0, 1)
    ]
    assert all(stride is None for _, stride in layers.values())
    wrapped = neighborhood_stats(model, frames)
    assert [vars(s) for s in wrapped.values()] == [vars(s) for s in encoder.values()]
    print_neighborhoods("wrapped", model, wrapped, BEVGrid())
    row = re.search(
        r"^  backbone\.inner\.blocks\.0\.point_branch\.convs\.1\s+(.+)$", capsys.readouterr().out, re.M
    )
    assert row and row.group(1).split()[:4] == ["3.75", "nan", "nan", "none"], row


def test_roofline_columns_count_the_layers_macs(tiny_root: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The per-variant roofline line sums the per-layer MACs; the first SubMConv of the backbone does
    pairs x C_in x C_out multiply-adds (pairs brute-forced on the frame's occupied cells)."""
    import torch

    from radet.bench._frames import load_frames
    from radet.modules.sparse import BEVGrid, SparseGrid

    tiny = [
        "model.backbone.channels=[8,8,8]",
        "model.backbone.fpn_channels=8",
        "model.head.hidden_channels=8",
    ]
    argv = ["--root", str(tiny_root), "--samples", "1", "--repeats", "1", "--warmup", "0", "--threads", "1"]
    argv += ["--variants", "spp_sscn", "--profile", "none", "--memory-frames", "0", "--no-neighbors"]
    argv += ["--roofline-layers", "spp_sscn", "--overrides", *tiny]
    assert main(argv) == 0
    report = capsys.readouterr().out
    summary = re.search(rf"^  spp_sscn\s+({NUMBER})\s+{NUMBER}", report, re.MULTILINE)
    assert summary, report
    section = report[report.index("roofline of spp_sscn") :]
    layers = re.findall(rf"^  (\S+)\s+(\w+)\s+({NUMBER})\s+{NUMBER}", section, re.MULTILINE)
    assert layers and float(summary.group(1)) == pytest.approx(
        sum(float(m) for *_, m in layers) / 1e3, abs=2e-3
    )
    frame = load_frames(tiny_root, "v1.0-mini", "mini_val", 1, torch.device("cpu"), tiny_root / "cache")[0]
    cells = SparseGrid.from_points(frame.points[:, :2], frame.batch_index, BEVGrid(), 1).grid.coords[:, 1:]
    pairs = int(((cells[:, None] - cells[None]).abs().amax(-1) <= 1).sum())  # 3x3 neighbours, self included
    first = dict((name, float(macs)) for name, kind, macs in layers)["backbone.blocks.0.layers.0"]
    assert first == pytest.approx(pairs * 32 * 8 / 1e6, abs=0.05)
    assert re.search(
        r"^target spp_sscn: sparse conv \+ KPConv layers >= 50% of GEMM: \d+% (MET|NOT MET)", report, re.M
    )


def test_baseline_form_times_both_forms_of_the_pairs_convolution(
    tiny_root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--baseline-form torch`` alone gives each variant a baseline row in the torch form, same run."""
    from radet.modules import native

    if not native.enabled():
        pytest.skip("the native ops did not build here: both rows would be the torch form")
    argv = ["--root", str(tiny_root), "--samples", "1", "--repeats", "1", "--warmup", "0", "--threads", "1"]
    argv += ["--variants", "spp_sscn", "--profile", "none", "--memory-frames", "0", "--no-roofline"]
    argv += ["--no-neighbors", "--baseline-form", "torch", "--baseline-label", "torch"]
    argv += ["--overrides", "model.backbone.channels=[8,8,8]", "model.backbone.fpn_channels=8"]
    assert main(argv) == 0
    report = capsys.readouterr().out
    assert "pairs convolution in its native form ([torch]: torch form)" in report
    assert re.search(r"^spp_sscn \[torch\]\s+\d", report, re.MULTILINE), report
    assert re.search(rf"^ratio spp_sscn / spp_sscn \[torch\]: latency {NUMBER}, fwd {NUMBER}$", report, re.M)
    assert native.enabled()  # the pinned rows left the global choice as it was


def test_a_checkpoint_is_timed_with_its_trained_weights(
    smoke_run: dict, tiny_root: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from radet.inference import Detector

    ckpt = smoke_run["checkpoint"]
    argv = ["--root", str(tiny_root), "--samples", "1", "--repeats", "1", "--warmup", "0", "--threads", "1"]
    argv += ["--no-roofline", "--no-neighbors", "--profile", "none", "--memory-frames", "0"]
    assert main([*argv, "--ckpt", str(ckpt)]) == 0
    report = capsys.readouterr().out
    assert f"the weights of ['{ckpt}']" in report and "random weights" not in report
    net = Detector.from_checkpoint(ckpt).net
    row = re.search(rf"^{net.name}\s+(.+)$", report, re.MULTILINE)
    assert row, report
    assert int(_numbers(row.group(1))[0]) == sum(p.numel() for p in net.parameters())  # its parameters
    with pytest.raises(SystemExit):
        main([*argv, "--ckpt", str(ckpt), "--overrides", "model.head.top_k=10"])
    assert "--ckpt times the checkpoints as trained" in capsys.readouterr().err
