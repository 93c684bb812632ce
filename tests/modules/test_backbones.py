"""Backbones: the DPVC block against a hand composition with dense convolution, encoder/FPN structure."""

from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F

from radet.modules.backbones import DPVCBlock, SparseEncoderFPN
from radet.modules.kpconv import KPConv
from radet.modules.sparse import BEVGrid, SparseGrid

GEOMETRY = BEVGrid(-8, 8, -8, 8, 0.5)  # 32 x 32 cells


def _grid(channels: int = 4, sites: int = 40, batch: int = 2, seed: int = 0) -> SparseGrid:
    g = torch.Generator().manual_seed(seed)
    cells = torch.randperm(batch * 32 * 32, generator=g)[:sites]
    coords = torch.stack([cells // 1024, (cells % 1024) // 32, cells % 32], 1)
    return SparseGrid.from_coords(torch.randn((sites, channels), generator=g), coords, (32, 32), 1, batch)


def _randomise(module: torch.nn.Module) -> None:
    """Eval-mode batch norms with random statistics, so the composition is a fixed function."""
    for m in module.modules():
        if isinstance(m, torch.nn.BatchNorm1d):
            torch.nn.init.uniform_(m.running_var, 0.5, 2.0)
            torch.nn.init.normal_(m.running_mean)
            torch.nn.init.normal_(m.weight)
            torch.nn.init.normal_(m.bias)
    module.eval()


def _bn(x: torch.Tensor, norm: torch.nn.BatchNorm1d) -> torch.Tensor:
    return (x - norm.running_mean) / torch.sqrt(norm.running_var + norm.eps) * norm.weight + norm.bias


def _dense_conv(
    features: torch.Tensor, coords: torch.Tensor, weight: torch.Tensor, batch: int
) -> torch.Tensor:
    dense = torch.zeros((batch, features.shape[1], 32, 32))
    dense[coords[:, 0], :, coords[:, 1], coords[:, 2]] = features
    out = F.conv2d(dense, weight, padding=1)
    return out[coords[:, 0], :, coords[:, 1], coords[:, 2]]


def test_voxel_padding_of_the_block_adds_exactly_the_8_neighbours() -> None:
    grid = _grid()
    block = DPVCBlock(4, 6, GEOMETRY)
    out = block(grid)
    expected = set()
    for b, i, j in grid.coords.tolist():
        for di, dj in itertools.product((-1, 0, 1), repeat=2):
            if 0 <= i + di < 32 and 0 <= j + dj < 32:
                expected.add((b, i + di, j + dj))
    assert {tuple(c) for c in out.coords.tolist()} == expected
    assert out.features.shape == (len(expected), 6)


def test_dpvc_block_equals_the_hand_composed_branches() -> None:
    grid = _grid()
    block = DPVCBlock(4, 6, GEOMETRY, kpconv_radius=1.2, max_neighbors=8)
    _randomise(block)
    with torch.no_grad():
        out = block(grid)
        coords = out.coords
        padded = torch.zeros((len(coords), 4))
        lookup = {tuple(c): r for r, c in enumerate(coords.tolist())}
        for r, c in enumerate(grid.coords.tolist()):
            padded[lookup[tuple(c)]] = grid.features[r]
        conv1, bn1, _, conv2, bn2, _ = block.voxel_branch[0]
        voxel = torch.relu(_bn(_dense_conv(padded, coords, conv1.weight, 2), bn1))
        voxel = torch.relu(_bn(_dense_conv(voxel, coords, conv2.weight, 2), bn2))
        voxel = _bn(voxel, block.voxel_branch[1])
        centres, batch = GEOMETRY.cell_centres(coords[:, 1:]), coords[:, 0]
        point = padded
        branch = block.point_branch
        for conv, norm in zip(branch.convs, branch.norms, strict=True):
            plain = KPConv(conv.in_channels, conv.out_channels, conv.radius, max_neighbors=8)
            plain.weight.copy_(conv.weight)
            point = torch.relu(_bn(plain(centres, batch, centres, batch, point), norm))
        point = _bn(point, branch.final_norm)
    torch.testing.assert_close(out.features, voxel + point, atol=1e-4, rtol=1e-4)


def test_encoder_fpn_outputs_the_requested_strides() -> None:
    grid = _grid(channels=8, sites=60)
    for block in ("ssc", "dpvc"):
        backbone = SparseEncoderFPN(
            8,
            GEOMETRY,
            channels=(8, 12, 16),
            block=block,
            fpn_channels=10,
            out_strides=(2, 4),
            block_options={"max_neighbors": 4} if block == "dpvc" else {},
        )
        outputs = backbone(grid)
        assert sorted(outputs) == [2, 4]
        for stride, level in outputs.items():
            assert level.stride == stride and level.num_channels == 10
            assert level.spatial_shape == GEOMETRY.shape(stride)
            parents = {(b, i // stride, j // stride) for b, i, j in grid.coords.tolist()}
            sites = {tuple(c) for c in level.coords.tolist()}
            assert parents <= sites  # every input cell is represented at every stride
            if block == "ssc":
                assert sites == parents  # submanifold: no new sites without padding
