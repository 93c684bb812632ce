"""Backbones: the DPVC block against a hand composition with dense convolution, encoder/FPN structure."""

from __future__ import annotations

import itertools
from functools import partial

import pytest
import torch
import torch.nn.functional as F

from radet.modules.backbones import DPVCBlock, SparseEncoderFPN, SSCBlock
from radet.modules.kpconv import KPConv
from radet.modules.sparse import BEVGrid, SparseGrid, voxel_padding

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


def _bn(x: torch.Tensor, norm: torch.nn.Module) -> torch.Tensor:
    norm = getattr(norm, "norm", norm)  # SparseBatchNorm wraps a BatchNorm1d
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


def test_dpvc_block_equals_the_hand_composed_branches(device) -> None:
    """The block on ``device``; the hand composition (dense conv, point KPConv) on the CPU."""
    grid = _grid()
    block = DPVCBlock(4, 6, GEOMETRY, kpconv_radius=1.2, max_neighbors=8)
    _randomise(block)
    with torch.no_grad():
        on_device = block.to(device)(
            SparseGrid(grid.features.to(device), grid.coords.to(device), (32, 32), 1, 2)
        )
        block.cpu()
        out = SparseGrid(on_device.features.cpu(), on_device.coords.cpu(), (32, 32), 1, 2)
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
    factories = {"ssc": SSCBlock, "dpvc": partial(DPVCBlock, geometry=GEOMETRY, max_neighbors=4)}
    for block, factory in factories.items():
        backbone = SparseEncoderFPN(8, (8, 12, 16), block=factory, fpn_channels=10, out_strides=(2, 4))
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


def test_zero_skipping_dpvc_block_equals_the_plain_padded_block(device) -> None:
    """The first SubMConv and KPConv read only the unpadded sites: same outputs and gradients."""
    grid = _grid(channels=4, sites=120, seed=4)
    grid = SparseGrid(grid.features.double().to(device), grid.coords.to(device), (32, 32), 1, 2)
    for max_neighbors in (None, 9):
        torch.manual_seed(0)
        skipping = (
            DPVCBlock(4, 6, GEOMETRY, kpconv_radius=2.0, max_neighbors=max_neighbors).double().to(device)
        )
        plain = DPVCBlock(4, 6, GEOMETRY, kpconv_radius=2.0, max_neighbors=max_neighbors).double().to(device)
        plain.skip_padding_zeros = False
        _randomise(skipping)
        plain.load_state_dict(skipping.state_dict())
        for mode in ("eval", "train"):
            for block in (skipping, plain):
                block.train(mode == "train")
            feats = [grid.features.clone().requires_grad_() for _ in range(2)]
            outs = [b(grid.replace_features(f)) for b, f in zip((skipping, plain), feats, strict=True)]
            assert outs[0].coords is outs[1].coords
            torch.testing.assert_close(outs[0].features, outs[1].features, rtol=1e-10, atol=1e-10)
            probe = torch.randn(outs[0].features.shape, dtype=torch.float64).to(device)
            for out in outs:
                (out.features * probe).sum().backward()
            torch.testing.assert_close(feats[0].grad, feats[1].grad, rtol=1e-10, atol=1e-10)
            for (name, p), q in zip(skipping.named_parameters(), plain.parameters(), strict=True):
                torch.testing.assert_close(p.grad, q.grad, rtol=1e-10, atol=1e-10, msg=name)
                p.grad = q.grad = None
        # the skipping block really gathers less: its first layers read the unpadded sites only
        padded = voxel_padding(grid)
        first_kp = skipping.point_branch.convs[0]
        skip_rb, _ = first_kp.rulebook(grid, GEOMETRY, into=padded)
        assert skip_rb.num_inputs == grid.num_sites
        assert skip_rb.num_pairs < first_kp.rulebook(padded, GEOMETRY)[0].num_pairs
        first_ssc = skipping.voxel_branch[0][0]
        assert first_ssc.rulebook(grid, padded).num_pairs < first_ssc.rulebook(padded).num_pairs


def test_dpvc_block_uses_every_cell_within_the_radius_by_default() -> None:
    grid = _grid(channels=4, sites=200, seed=7)
    block = DPVCBlock(4, 6, GEOMETRY)  # the paper's 3.75 m
    block.eval()
    with torch.no_grad():
        out = block(grid)
    conv = block.point_branch.convs[1]  # reads the padded grid
    centres = GEOMETRY.cell_centres(out.coords[:, 1:], dtype=torch.float64)
    d2 = (centres[:, None] - centres[None]).square().sum(-1)
    within = ((d2 <= 3.75**2) & (out.coords[:, None, 0] == out.coords[None, :, 0])).sum(1)
    assert conv.last_neighborhood.used.tolist() == within.tolist()
    assert conv.last_neighborhood.summary()["truncated"] == 0.0
    assert int(within.max()) > 16  # more than the old 16-nearest cap would have kept


def test_a_config_naming_the_removed_kpconv_form_fails_in_one_line() -> None:
    geometry = BEVGrid(x_min=-4, x_max=4, y_min=-4, y_max=4, cell_size=0.5)
    DPVCBlock(4, 4, geometry, kpconv_form="disc")  # what checkpoints before 2026-12-22 recorded
    with pytest.raises(ValueError, match="kpconv_form='kernel': the KPConv kernel-point form was removed"):
        DPVCBlock(4, 4, geometry, kpconv_form="kernel")
