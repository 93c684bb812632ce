"""The roofline accounting counts the multiply-adds a hand count gives, on small structures."""

from __future__ import annotations

import itertools
import math

import torch
from torch import nn

from radet.bench._roofline import WorkCounter, measure_roofline
from radet.modules.kpconv import KPConv, SparseKPConv
from radet.modules.sparse import BEVGrid, SparseGrid, SubMConv2d

GEOMETRY = BEVGrid(0.0, 4.0, 0.0, 3.0, 0.5)  # 8 x 6 cells
SITES = [(0, 0, 0), (0, 0, 1), (0, 1, 1), (0, 3, 3), (0, 7, 5), (1, 2, 2), (1, 2, 3)]


def grid(channels: int) -> SparseGrid:
    coords = torch.tensor(SITES, dtype=torch.int64)
    return SparseGrid(torch.randn(len(SITES), channels), coords, GEOMETRY.shape(), 1, 2)


def neighbours_within(offset_ok) -> int:
    """Hand count: ordered (input, output) site pairs of one sample whose offset passes ``offset_ok``."""
    return sum(
        1 for (b, i, j), (c, k, m) in itertools.product(SITES, SITES) if b == c and offset_ok(k - i, m - j)
    )


class Two(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.conv = SubMConv2d(3, 5, 3, bias=False)
        self.kpconv = SparseKPConv(5, 4, radius=1.1)  # cells 0.5 m apart: |d| <= 1.1 m
        self.linear = nn.Linear(4, 2)

    def forward(self, g: SparseGrid) -> torch.Tensor:
        out = self.kpconv(self.conv(g), GEOMETRY)
        return self.linear(out.features)


def test_macs_of_sparse_conv_kpconv_and_linear_equal_a_hand_count() -> None:
    model = Two().eval()
    counter = WorkCounter(model, lambda: None)
    with torch.no_grad():
        model(grid(3))
    counter.remove()
    subm_pairs = neighbours_within(lambda di, dj: abs(di) <= 1 and abs(dj) <= 1)
    assert counter.layers["conv"].macs == subm_pairs * 3 * 5
    disc_pairs = neighbours_within(lambda di, dj: math.hypot(di * 0.5, dj * 0.5) <= 1.1)
    rulebook, _ = model.kpconv.rulebook(model.conv(grid(3)), GEOMETRY)
    # every disc offset has influence here, so the pairs are the disc's; plus W'_d = sum_k h_dk W_k
    assert rulebook.num_pairs == disc_pairs
    weights = rulebook.kernel_volume * model.kpconv.num_kernel_points * 5 * 4
    assert counter.layers["kpconv"].macs == disc_pairs * 5 * 4 + weights
    assert counter.layers["kpconv"].kind == "SparseKPConv"
    assert counter.layers["linear"].macs == len(SITES) * 4 * 2
    assert all(t.calls == 1 and t.seconds > 0 for t in counter.layers.values())


def test_point_kpconv_and_dense_conv_and_the_forward_fraction() -> None:
    torch.manual_seed(0)
    kp = KPConv(2, 3, radius=1.0, num_kernel_points=5)
    queries, supports = torch.rand(6, 2) * 3, torch.rand(20, 2) * 3
    pairs = int((torch.cdist(queries, supports) <= 1.0).sum())  # brute force
    conv = nn.Conv2d(3, 4, 3, padding=1)

    class Model(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.kp, self.conv = kp, conv

        def forward(self, _: object) -> None:
            self.kp(queries, torch.zeros(6, dtype=torch.long), supports, torch.zeros(20, dtype=torch.long),
                    torch.randn(20, 2))  # fmt: skip
            self.conv(torch.randn(1, 3, 5, 7))

    roofline = measure_roofline(Model(), [None, None], torch.device("cpu"), lambda m, f: m(f))
    assert roofline.layers["kp"].macs == 2 * (pairs * 5 * 2 + 6 * 5 * 2 * 3)
    assert roofline.layers["conv"].macs == 2 * (5 * 7 * 4 * 3 * 9)
    assert roofline.frames == 2 and roofline.macs == roofline.layers["kp"].macs + roofline.layers["conv"].macs
    assert 0 < roofline.fraction() and roofline.gemm["conv"] > 0
