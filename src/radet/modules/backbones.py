"""Sparse backbones: SSCN and DPVCN encoders with an FPN neck.

Encoder (both): blocks with ``channels`` (the paper: 72, 96, 128, 146, 160) at strides
``first_block_stride * 2**k`` (default 1, 2, 4, 8, 16), a size-2 sparse max-pool between blocks.

- SSCN block: 2 x (SubMConv 3x3, BN, ReLU).
- DPVC block (paper Fig. 4): voxel padding (the 8-connected empty neighbours join the structure
  with zero features), then branch A = 2 x (SubMConv 3x3, BN, ReLU), BN and branch B =
  2 x (KPConv, BN, ReLU), BN, on the padded structure; output A + B. The KPConv of branch B works
  on the cell centres in metres over every cell within ``kpconv_radius`` (the paper: 3.75 m; a
  disc of 177 cells at stride 1). The paper gives one radius; by default it is the same in metres
  at every stride (so at strides >= 8, where cells are 4 m apart, the KPConv only sees the cell
  itself and acts as a linear layer); ``kpconv_radius_per_stride=True`` scales it with the stride.
  The first SubMConv and the first KPConv of a block read only the sites active before padding
  (the padded ones hold zeros): the same result as reading the padded grid, for less work
  (``skip_padding_zeros=False`` reads the padded grid, for tests and benchmarks). ``kpconv_form`` takes
  "disc" only, the order of KPConv's sums there is (:class:`~radet.modules.kpconv.SparseKPConv`): it stays
  a parameter so that the configs of checkpoints written before 2026-12-22 still build.

FPN neck (paper: "DPVC blocks only in the encoder"; "the FPN blocks upsample the feature map and
apply a SSC block"): top-down from the deepest level, each level = lateral Linear(encoder
features) + unpooled coarser FPN features, then ``fpn_layers`` x (SubMConv 3x3, BN, ReLU) (2: the
paper's SSC block, as in the encoder); the grids at ``out_strides`` are returned as
``{stride: SparseGrid}``, all with ``fpn_channels`` channels.

Every choice the paper leaves open is a constructor argument, listed with its default and the
reason in ``docs/paper.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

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
    """SSCN encoder block: 2 x (SubMConv 3x3, BN, ReLU) on the input structure.

    ``stride`` (the grid's, passed by the encoder to every block) does not change an SSC block.
    """

    def __init__(self, in_channels: int, out_channels: int, stride: int = 1) -> None:
        super().__init__()
        self.layers = ssc_layers(in_channels, out_channels)

    def forward(self, grid: SparseGrid) -> SparseGrid:
        return self.layers(grid)


class VoxelBranch(nn.Sequential):
    """2 x (SubMConv 3x3, BN, ReLU), BN: branch A of the DPVC block (``self[0]``: the layers,
    ``self[1]``: the final BN; the layout of ``Sequential(ssc_layers(...), BN)``)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(ssc_layers(in_channels, out_channels), SparseBatchNorm(out_channels))

    def forward(self, grid: SparseGrid, into: SparseGrid | None = None) -> SparseGrid:  # type: ignore[override]
        """``grid`` -> ``into``'s structure (default ``grid``'s): the first SubMConv reads ``grid``'s
        sites and writes ``into``'s (:class:`~radet.modules.sparse_conv.SubMConv2d`)."""
        layers = self[0]
        for k, layer in enumerate(layers):
            grid = layer(grid, into=into) if k == 0 else layer(grid)
        return self[1](grid)


class KPConvBranch(nn.Module):
    """2 x (SparseKPConv, BN, ReLU), BN: branch B of the DPVC block."""

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        geometry: BEVGrid,
        radius: float,
        num_kernel_points: int,
        max_neighbors: int | None = None,
        sigma: float | None = None,
    ) -> None:
        super().__init__()
        self.geometry = geometry
        self.convs = nn.ModuleList(
            SparseKPConv(c, out_channels, radius, num_kernel_points, sigma, max_neighbors)
            for c in (in_channels, out_channels)
        )
        self.norms = nn.ModuleList(SparseBatchNorm(out_channels) for _ in range(2))
        self.relu = SparseReLU()
        self.final_norm = SparseBatchNorm(out_channels)

    def forward(self, grid: SparseGrid, into: SparseGrid | None = None) -> SparseGrid:
        """``grid`` [M, C_in] -> [M', C_out] on ``into``'s structure (default ``grid``'s): the first
        KPConv reads ``grid``'s sites and writes ``into``'s (:class:`SparseKPConv`)."""
        for k, (conv, norm) in enumerate(zip(self.convs, self.norms, strict=True)):
            grid = self.relu(norm(conv(grid, self.geometry, into if k == 0 else None)))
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
        max_neighbors: int | None = None,
        kpconv_sigma: float | None = None,
        skip_padding_zeros: bool = True,
        kpconv_form: str = "disc",
    ) -> None:
        super().__init__()
        if kpconv_form != "disc":
            raise ValueError(
                f"kpconv_form={kpconv_form!r}: the KPConv kernel-point form was removed on 2026-12-22 "
                "(slower at every layer measured, docs/benchmarks.md); 'disc' is the only form"
            )
        radius = kpconv_radius * (stride if kpconv_radius_per_stride else 1)
        sigma = None if kpconv_sigma is None else kpconv_sigma * (stride if kpconv_radius_per_stride else 1)
        self.skip_padding_zeros = skip_padding_zeros
        self.voxel_branch = VoxelBranch(in_channels, out_channels)
        self.point_branch = KPConvBranch(
            in_channels, out_channels, geometry, radius, num_kernel_points, max_neighbors, sigma
        )

    def forward(self, grid: SparseGrid) -> SparseGrid:
        padded = voxel_padding(grid)
        if not self.skip_padding_zeros:
            voxel = self.voxel_branch(padded)
            point = self.point_branch(padded)
        else:  # the first layer of each branch reads the unpadded sites and writes the padded ones
            voxel = self.voxel_branch(grid, into=padded)
            point = self.point_branch(grid, into=padded)
        return padded.replace_features(voxel.features + point.features)


#: ``block(in_channels, out_channels, stride=s) -> nn.Module``, a ``SparseGrid -> SparseGrid`` block at
#: grid stride ``s`` (a block class, or one partially applied to its options: Hydra ``_partial_: true``).
BlockFactory = Callable[..., nn.Module]


class SparseEncoderFPN(nn.Module):
    """Encoder of ``block`` s with max-pooling between them, and an FPN neck (module docstring).

    Fits :class:`~radet.modules.contracts.Backbone`: ``out_channels`` (= ``fpn_channels``) and
    ``out_strides`` are attributes.

    Args:
        in_channels: renderer channels (the paper: 32); the detector passes its renderer's.
        channels: encoder block channels; block k works at stride ``first_block_stride * 2**k``.
        block: the block factory, called as ``block(c_in, c_out, stride=s)``: :class:`SSCBlock`
            (SSCN) or a partial of :class:`DPVCBlock` with its options (DPVCN).
        fpn_channels: channels of every FPN output.
        out_strides: strides returned (each a power of two covered by the encoder).
        fpn_layers: SubMConv layers of each FPN level's SSC block (the paper's SSC block: 2).
        first_block_stride: stride of the first encoder block, 1 (full resolution) or a power of
            two (max-pooled to it first: Fig. 5's "each DPVC block downsamples" read literally).
    """

    def __init__(
        self,
        in_channels: int,
        channels: Sequence[int] = (72, 96, 128, 146, 160),
        block: BlockFactory = SSCBlock,
        fpn_channels: int = 128,
        out_strides: Sequence[int] = (2, 4),
        fpn_layers: int = 2,
        first_block_stride: int = 1,
    ) -> None:
        super().__init__()
        if not callable(block):
            raise TypeError(f"block must be a block class or factory (Hydra: _partial_: true), got {block!r}")
        if first_block_stride < 1 or first_block_stride & (first_block_stride - 1):
            raise ValueError(f"first_block_stride must be a power of two >= 1, got {first_block_stride}")
        if fpn_layers < 1:
            raise ValueError(f"fpn_layers must be >= 1, got {fpn_layers}")
        strides = [first_block_stride * 2**k for k in range(len(channels))]
        if not set(out_strides) <= set(strides):
            raise ValueError(f"out_strides {list(out_strides)} must be among the encoder strides {strides}")
        self.strides = strides
        self.out_strides = tuple(sorted(out_strides))
        self.out_channels = fpn_channels
        self.blocks = nn.ModuleList(
            block(c_in, c_out, stride=s)
            for c_in, c_out, s in zip([in_channels, *channels[:-1]], channels, strides, strict=True)
        )
        self.pool = SparseMaxPool2d(2)
        self.first_pool = SparseMaxPool2d(first_block_stride) if first_block_stride > 1 else None
        self.unpool = SparseUnpool()
        finest = strides.index(self.out_strides[0])
        self.fpn_levels = list(range(finest, len(channels)))
        self.laterals = nn.ModuleDict(
            {str(k): SparseFeatureMap(nn.Linear(channels[k], fpn_channels)) for k in self.fpn_levels}
        )
        self.smooth = nn.ModuleDict(
            {str(k): ssc_layers(fpn_channels, fpn_channels, fpn_layers) for k in self.fpn_levels}
        )

    def forward(self, grid: SparseGrid) -> dict[int, SparseGrid]:
        """grid: renderer output at stride 1 -> {stride: SparseGrid [M_s, fpn_channels]}."""
        encoded = []
        if self.first_pool is not None:
            grid = self.first_pool(grid)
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
