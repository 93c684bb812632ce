"""Sparse backbones: SSCN and DPVCN encoders with an FPN neck.

Encoder (both): blocks with ``channels`` (the paper: 72, 96, 128, 146, 160) at strides 1, 2, 4, ...,
a size-2 sparse max-pool between blocks.

- SSCN block: 2 x (SubMConv 3x3, BN, ReLU).
- DPVC block (paper Fig. 4): voxel padding (the 8-connected empty neighbours join the structure
  with zero features), then branch A = 2 x (SubMConv 3x3, BN, ReLU), BN and branch B =
  2 x (KPConv, BN, ReLU), BN, on the padded structure; output A + B. The KPConv of branch B works
  on the cell centres in metres with radius ``kpconv_radius`` (the paper: 3.75 m). The paper
  gives one radius; by default it is the same in metres at every stride (so at strides >= 8,
  where cells are 4 m apart, the KPConv only sees the cell itself and acts as a linear layer);
  ``kpconv_radius_per_stride=True`` scales it with the stride instead.

FPN neck (paper: "DPVC blocks only in the encoder"): top-down from the deepest level, each level
= lateral Linear(encoder features) + unpooled coarser FPN features, then an SSCN block; the grids
at ``out_strides`` are returned as ``{stride: SparseGrid}``, all with ``fpn_channels`` channels.
"""

from __future__ import annotations

from collections.abc import Sequence

from torch import nn

from radet.modules.kpconv import SparseKPConv
from radet.modules.sparse import (
    BEVGrid,
    SparseBatchNorm,
    SparseFeatureMap,
    SparseGrid,
    SparseMaxPool2d,
    SparseReLU,
    SparseUnpool,
    SubMConv2d,
    voxel_padding,
)


def ssc_layers(in_channels: int, out_channels: int, layers: int = 2) -> nn.Sequential:
    """``layers`` x (SubMConv 3x3 without bias, BN, ReLU)."""
    modules: list[nn.Module] = []
    for k in range(layers):
        modules += [
            SubMConv2d(in_channels if k == 0 else out_channels, out_channels, 3, bias=False),
            SparseBatchNorm(out_channels),
            SparseReLU(),
        ]
    return nn.Sequential(*modules)


class SSCBlock(nn.Module):
    """SSCN encoder block: 2 x (SubMConv 3x3, BN, ReLU) on the input structure."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        geometry: BEVGrid | None = None,
        stride: int = 1,
        **_: object,
    ) -> None:
        super().__init__()
        self.layers = ssc_layers(in_channels, out_channels)

    def forward(self, grid: SparseGrid) -> SparseGrid:
        return self.layers(grid)


class KPConvBranch(nn.Module):
    """2 x (SparseKPConv, BN, ReLU), BN: branch B of the DPVC block."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        geometry: BEVGrid,
        radius: float,
        num_kernel_points: int,
        max_neighbors: int,
    ) -> None:
        super().__init__()
        self.geometry = geometry
        self.convs = nn.ModuleList(
            SparseKPConv(c, out_channels, radius, num_kernel_points, max_neighbors=max_neighbors)
            for c in (in_channels, out_channels)
        )
        self.norms = nn.ModuleList(SparseBatchNorm(out_channels) for _ in range(2))
        self.relu = SparseReLU()
        self.final_norm = SparseBatchNorm(out_channels)

    def forward(self, grid: SparseGrid) -> SparseGrid:
        for conv, norm in zip(self.convs, self.norms, strict=True):
            grid = self.relu(norm(conv(grid, self.geometry)))
        return self.final_norm(grid)


class DPVCBlock(nn.Module):
    """Dual point-voxel convolution block: padding, then SSC branch + KPConv branch (module docstring)."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        geometry: BEVGrid,
        stride: int = 1,
        kpconv_radius: float = 3.75,
        kpconv_radius_per_stride: bool = False,
        num_kernel_points: int = 15,
        max_neighbors: int = 16,
    ) -> None:
        super().__init__()
        radius = kpconv_radius * (stride if kpconv_radius_per_stride else 1)
        self.voxel_branch = nn.Sequential(
            ssc_layers(in_channels, out_channels), SparseBatchNorm(out_channels)
        )
        self.point_branch = KPConvBranch(
            in_channels, out_channels, geometry, radius, num_kernel_points, max_neighbors
        )

    def forward(self, grid: SparseGrid) -> SparseGrid:
        padded = voxel_padding(grid)
        voxel = self.voxel_branch(padded)
        point = self.point_branch(padded)
        return padded.replace_features(voxel.features + point.features)


class SparseEncoderFPN(nn.Module):
    """Encoder of ``block`` s with max-pooling between them, and an FPN neck (module docstring).

    Args:
        in_channels: renderer channels (the paper: 32).
        geometry: base grid geometry (KPConv needs metres).
        channels: encoder block channels; block k works at stride 2**k.
        block: "ssc" (SSCN) or "dpvc" (DPVCN).
        fpn_channels: channels of every FPN output.
        out_strides: strides returned (each a power of two covered by the encoder).
        block_options: extra keyword arguments of the block (e.g. kpconv_radius, max_neighbors).
    """

    BLOCKS = {"ssc": SSCBlock, "dpvc": DPVCBlock}

    def __init__(
        self,
        in_channels: int,
        geometry: BEVGrid,
        channels: Sequence[int] = (72, 96, 128, 146, 160),
        block: str = "ssc",
        fpn_channels: int = 128,
        out_strides: Sequence[int] = (2, 4),
        block_options: dict | None = None,
    ) -> None:
        super().__init__()
        if block not in self.BLOCKS:
            raise ValueError(f"unknown backbone block '{block}'; choose from {sorted(self.BLOCKS)}")
        strides = [2**k for k in range(len(channels))]
        if not set(out_strides) <= set(strides):
            raise ValueError(f"out_strides {list(out_strides)} must be among the encoder strides {strides}")
        self.strides = strides
        self.out_strides = tuple(sorted(out_strides))
        self.out_channels = fpn_channels
        options = dict(block_options or {})
        self.blocks = nn.ModuleList(
            self.BLOCKS[block](c_in, c_out, geometry=geometry, stride=s, **options)
            for c_in, c_out, s in zip([in_channels, *channels[:-1]], channels, strides, strict=True)
        )
        self.pool = SparseMaxPool2d(2)
        self.unpool = SparseUnpool()
        finest = strides.index(self.out_strides[0])
        self.fpn_levels = list(range(finest, len(channels)))
        self.laterals = nn.ModuleDict(
            {str(k): SparseFeatureMap(nn.Linear(channels[k], fpn_channels)) for k in self.fpn_levels}
        )
        self.smooth = nn.ModuleDict(
            {str(k): ssc_layers(fpn_channels, fpn_channels, 1) for k in self.fpn_levels}
        )

    def forward(self, grid: SparseGrid) -> dict[int, SparseGrid]:
        """grid: renderer output at stride 1 -> {stride: SparseGrid [M_s, fpn_channels]}."""
        encoded = []
        for k, block in enumerate(self.blocks):
            if k > 0:
                grid = self.pool(grid)
            grid = block(grid)
            encoded.append(grid)
        outputs: dict[int, SparseGrid] = {}
        top: SparseGrid | None = None
        for k in reversed(self.fpn_levels):
            level = self.laterals[str(k)](encoded[k])
            if top is not None:
                level = level.replace_features(level.features + self.unpool(top, level).features)
            top = self.smooth[str(k)](level)
            if self.strides[k] in self.out_strides:
                outputs[self.strides[k]] = top
        return outputs
