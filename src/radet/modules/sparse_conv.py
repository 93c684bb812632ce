"""Sparse 2D convolutions as gather-GEMM-scatter over a rule book (exact, differentiable, CPU/CUDA).

Weights are stored exactly like ``torch.nn.Conv2d``'s, [out, in, k, k] (row u of the kernel along
the grid's i axis), and initialised the same way, so a layer's weight can be handed to
``F.conv2d`` unchanged.

Mixed precision (``torch.autocast``, Lightning's ``bf16-mixed`` / ``16-mixed``): like ``nn.Conv2d``,
the products run in autocast's dtype and the output has that dtype (bias included, cast to it);
every sum over the kernel accumulates in float32: the "pairs" path adds each offset's GEMM into a
float32 buffer (:class:`_PairsConv`), the "table" path is one GEMM over all offsets and the
full-grid path of :class:`SubMConv2d` one ``F.conv2d``, both accumulating in float32 inside the
GEMM / convolution kernel (CPU oneDNN, cuBLAS / cuDNN; cuBLAS may reduce split-K partial sums in
the low precision unless ``torch.backends.cuda.matmul.allow_bf16_reduced_precision_reduction`` /
``allow_fp16_reduced_precision_reduction`` are set to False). Gradients of float32 parameters and
features are float32.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from radet.modules import native
from radet.modules.graph_mode import in_graph_mode
from radet.modules.rulebook import (
    RuleBook,
    RuleBookCache,
    TableRuleBook,
    kernel_offset_list,
    neighbor_table,
    offset_rulebook,
    strided_output_shape,
    strided_rulebook,
    strided_table,
    submanifold_rulebook,
)
from radet.modules.sparse_grid import SparseGrid

# Above this fraction of filled (output, offset) slots one dense [M, K*C_in] GEMM beats K scattered
# ones; below it the per-offset pairs win by skipping the empty slots (CPU, 32 -> 64 channels:
# pairs 1.5x faster at fill 0.4 (raw radar cells), table 1.35x faster at 0.87 (after voxel padding)).
_TABLE_DENSITY = 0.55
# ... but only for small kernels: the table of a many-offset kernel (a KPConv disc of 45 or 177
# offsets) is a [M_out, K * C_in] gather of tens of MB, slower than the pairs at any fill
# (CPU, stride-2 DPVC KPConv, 45 offsets at fill 0.62: table 46 ms, pairs 25 ms).
_TABLE_MAX_VOLUME = 27


def rulebook_conv(
    features: Tensor,
    weight: Tensor,
    rulebook: RuleBook | TableRuleBook,
    bias: Tensor | None = None,
    algorithm: str = "auto",
) -> Tensor:
    """out[o] = bias + sum_k W_k^T f[neighbors[o, k]] over the rule book's pairs.

    Args:
        features: [M_in, C_in].
        weight: [K, C_in, C_out], offset order of the rule book.
        rulebook: pairs for M_in inputs and M_out outputs.
        bias: [C_out] or None.
        algorithm: "table" (gather the [M_out, K] neighbour table, shadow rows included, then one
            [M_out, K*C_in] x [K*C_in, C_out] GEMM), "pairs" (per offset: gather its pairs, GEMM,
            ``index_add_`` into the outputs; its backward saves only the features and the weight,
            and gathers again: :class:`_PairsConv`), or "auto" (the pairs when their native form runs,
            :mod:`radet.modules.native`; else by the rule book's fill ratio). A
            :class:`~radet.modules.rulebook.TableRuleBook` (graph mode) always takes "table".

    Returns:
        [M_out, C_out].
    """
    k, c_in, c_out = weight.shape
    m_out = rulebook.num_outputs
    if isinstance(rulebook, TableRuleBook):
        algorithm = "table"
    elif algorithm == "auto":
        algorithm = auto_algorithm(features, weight, rulebook)
    elif algorithm not in ("table", "pairs"):
        raise ValueError(f"rulebook_conv: unknown algorithm {algorithm!r}")
    if algorithm == "table":
        padded = torch.cat([features, features.new_zeros((1, c_in))])  # shadow row
        gathered = padded.index_select(0, rulebook.neighbors.reshape(-1)).view(m_out, k * c_in)
        out = gathered @ weight.reshape(k * c_in, c_out)
        if bias is not None:
            out = out + bias.to(out.dtype)  # as F.conv2d under autocast: the output keeps the product's dtype
    else:
        out = _PairsConv.apply(features, weight, rulebook, bias)
    return out


def auto_algorithm(features: Tensor, weight: Tensor, rulebook: RuleBook) -> str:
    """What :func:`rulebook_conv`'s "auto" runs: "pairs" when their native form takes the operands
    (:mod:`radet.modules.native`), else "table" for a small kernel whose (output, offset) slots are
    filled above ``_TABLE_DENSITY``, else "pairs"."""
    if native.pairs_conv_native(features, weight):
        # The native pairs beat the table at every fill measured (CPU, one thread, 64 -> 64 and 128 -> 128
        # on voxel-padded structures, fill 0.8: forward 1.2-1.4x, forward + backward 1.2-1.6x faster).
        return "pairs"
    k, m_out = weight.shape[0], rulebook.num_outputs
    dense = m_out and rulebook.num_pairs >= _TABLE_DENSITY * m_out * k
    return "table" if dense and k <= _TABLE_MAX_VOLUME else "pairs"


class _PairsConv(torch.autograd.Function):
    """out[o] = sum_k W_k^T f[i] over the pairs (i, o) of each offset k: gather, GEMM, scatter.

    Autograd would keep every offset's gathered inputs [P_k, C_in] for the backward pass (for a
    177-offset KPConv disc, several times the features); this function keeps only ``features`` and
    ``weight`` and gathers again in the backward pass:
    grad_f[i] += W_k grad_out[o], grad_W_k = sum f[i]^T grad_out[o] over the pairs of k.
    Products run in the dtype autocast gives a matrix product (bf16 / fp16 under mixed precision);
    the sums over offsets accumulate in at least float32, and the output has the product's dtype.
    The bias enters the centre offset's GEMM (``addmm``: no extra pass over the outputs). In float32
    without autocast, each offset's gather and product go into two buffers allocated once per call
    (``out=``), as spconv does, instead of two fresh tensors per offset. On the CPU in float32 / float64
    without autocast, forward and backward each run as one C++ call of the same loop
    (:mod:`radet.modules.native`; ``RADET_NATIVE=0`` keeps this torch loop). No double backward.
    """

    @staticmethod
    def forward(  # type: ignore[override]
        ctx, features: Tensor, weight: Tensor, rulebook: RuleBook, bias: Tensor | None = None
    ) -> Tensor:
        ctx.rulebook = rulebook
        ctx.has_bias = bias is not None
        ctx.save_for_backward(features, weight)
        centre = rulebook.identity_offset
        k, c_in, c_out = weight.shape
        dtype = (features[:0] @ weight[0]).dtype  # the product's dtype (autocast's if enabled)
        ctx.product_dtype = dtype
        accumulate = torch.promote_types(dtype, torch.float32)
        plain = dtype == accumulate == features.dtype == weight.dtype and not torch.is_autocast_enabled()
        ctx.native = plain and native.pairs_conv_native(features, weight)
        if ctx.native:  # the same loop in one C++ call (radet.modules.native)
            return torch.ops.radet.pairs_conv_forward(
                features,
                weight,
                rulebook.in_index,
                rulebook.out_index,
                rulebook.count_tensor(),
                rulebook.num_outputs,
                -1 if centre is None else centre,
                None if bias is None else bias.to(dtype),
            )
        if centre is not None:
            if bias is not None:
                out = torch.addmm(bias.to(dtype), features, weight[centre]).to(accumulate)
            else:
                out = (features @ weight[centre]).to(accumulate)
        else:
            out = features.new_zeros((rulebook.num_outputs, c_out), dtype=accumulate)
            if bias is not None:
                out += bias.to(accumulate)
        counts = rulebook.host_counts()
        largest = max((n for kk, n in enumerate(counts) if kk != centre), default=0)
        if plain and largest:
            gathered = features.new_empty((largest, c_in))
            products = features.new_empty((largest, c_out))
        start = 0
        for kk, n in enumerate(counts):
            if n and kk != centre:
                in_idx = rulebook.in_index[start : start + n]
                out_idx = rulebook.out_index[start : start + n]
                if plain:
                    torch.index_select(features, 0, in_idx, out=gathered[:n])
                    out.index_add_(0, out_idx, torch.mm(gathered[:n], weight[kk], out=products[:n]))
                else:
                    out.index_add_(0, out_idx, (features.index_select(0, in_idx) @ weight[kk]).to(accumulate))
            start += n
        return out.to(dtype)

    @staticmethod
    def backward(  # type: ignore[override]
        ctx, grad_out: Tensor
    ) -> tuple[Tensor | None, Tensor | None, None, Tensor | None]:
        features_in, weight_in = ctx.saved_tensors
        rulebook: RuleBook = ctx.rulebook
        need_features, need_weight = ctx.needs_input_grad[0], ctx.needs_input_grad[1]
        # the products in the forward pass's dtype (the backward pass runs outside autocast)
        features, weight = features_in.to(ctx.product_dtype), weight_in.to(ctx.product_dtype)
        grad_out = grad_out.to(ctx.product_dtype).contiguous()
        centre = rulebook.identity_offset
        grad_bias = grad_out.sum(0) if ctx.has_bias and ctx.needs_input_grad[3] else None
        if ctx.native:  # float32 / float64 throughout: no dtype to restore
            grad_features, grad_weight = torch.ops.radet.pairs_conv_backward(
                grad_out,
                features,
                weight,
                rulebook.in_index,
                rulebook.out_index,
                rulebook.count_tensor(),
                -1 if centre is None else centre,
                need_features,
                need_weight,
            )
            # (the op returns empty tensors for the gradients not asked for)
            return (
                (grad_features if need_features else None),
                (grad_weight if need_weight else None),
                None,
                grad_bias,
            )
        accumulate = torch.promote_types(features_in.dtype, torch.float32)
        grad_features = features.new_zeros(features.shape, dtype=accumulate) if need_features else None
        grad_weight = torch.zeros_like(weight_in) if need_weight else None
        k, c_in, c_out = weight.shape
        plain = features.dtype == accumulate == weight_in.dtype == features_in.dtype
        counts = rulebook.host_counts()
        largest = max((n for kk, n in enumerate(counts) if kk != centre), default=0)
        if plain and largest:  # buffers for every offset's gathers and products (see the class docstring)
            grads, inputs, products = (features.new_empty((largest, c)) for c in (c_out, c_in, c_in))
        start = 0
        for kk, n in enumerate(counts):
            if n == 0:
                continue
            if kk == centre:
                g, f = grad_out, features
                if grad_features is not None:
                    grad_features += (g @ weight[kk].t()).to(accumulate)
            elif plain:
                in_idx = rulebook.in_index[start : start + n]
                g = torch.index_select(grad_out, 0, rulebook.out_index[start : start + n], out=grads[:n])
                f = (
                    torch.index_select(features, 0, in_idx, out=inputs[:n])
                    if grad_weight is not None
                    else None
                )
                if grad_features is not None:
                    grad_features.index_add_(0, in_idx, torch.mm(g, weight[kk].t(), out=products[:n]))
            else:
                in_idx = rulebook.in_index[start : start + n]
                g = grad_out.index_select(0, rulebook.out_index[start : start + n])
                f = features.index_select(0, in_idx) if grad_weight is not None else None
                if grad_features is not None:
                    grad_features.index_add_(0, in_idx, (g @ weight[kk].t()).to(accumulate))
            if grad_weight is not None:
                if plain:
                    torch.mm(f.t(), g, out=grad_weight[kk])
                else:
                    grad_weight[kk] = (f.t() @ g).to(weight_in.dtype)
            start += n
        if grad_features is not None:
            grad_features = grad_features.to(features_in.dtype)
        if grad_bias is not None:
            grad_bias = grad_bias.to(accumulate)
        return grad_features, grad_weight, None, grad_bias


def rulebook_into(
    source: SparseGrid, target: SparseGrid, key: tuple, build: Callable[[], RuleBook]
) -> RuleBook:
    """A rule book from ``source``'s sites to ``target``'s (same grid), memoised on ``target``.

    For layers that read a sub-structure of their output structure, e.g. the sites active before
    voxel padding (every padded site holds zeros, so reading only the others gives the same result
    for less). ``build()`` makes the rule book; the entry also holds ``source.coords`` so that its
    ``id`` cannot be reused by another tensor while the entry lives.
    """
    if (
        source.spatial_shape != target.spatial_shape
        or source.stride != target.stride
        or source.batch_size != target.batch_size
    ):
        raise ValueError(
            f"rule book from grid {source.spatial_shape} (stride {source.stride}, batch {source.batch_size}) "
            f"into grid {target.spatial_shape} (stride {target.stride}, batch {target.batch_size}): "
            "they must share shape, stride and batch size"
        )
    if source.coords is target.coords:
        return target.cache.get(target.coords, key, build)
    _, rulebook = target.cache.get(
        target.coords, (*key, "from", id(source.coords)), lambda: (source.coords, build())
    )
    return rulebook


class _ConvBase(nn.Module):
    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, bias: bool) -> None:
        super().__init__()
        self.in_channels, self.out_channels, self.kernel_size = in_channels, out_channels, kernel_size
        self.weight = nn.Parameter(torch.empty(out_channels, in_channels, kernel_size, kernel_size))
        self.bias = nn.Parameter(torch.empty(out_channels)) if bias else None
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """As ``nn.Conv2d``: kaiming_uniform(a=sqrt(5)) weight, bias ~ U(+-1/sqrt(fan_in))."""
        nn.init.kaiming_uniform_(self.weight, a=math.sqrt(5))
        if self.bias is not None:
            bound = 1.0 / math.sqrt(self.in_channels * self.kernel_size**2)
            nn.init.uniform_(self.bias, -bound, bound)

    def gemm_weight(self) -> Tensor:
        """The weight as [K, C_in, C_out], offset k = u * kernel_size + v (a differentiable view)."""
        return self.weight.permute(2, 3, 1, 0).reshape(-1, self.in_channels, self.out_channels)

    def _check(self, grid: SparseGrid) -> None:
        if grid.num_channels != self.in_channels:
            raise ValueError(
                f"{type(self).__name__}: expected {self.in_channels} input channels, got {grid.num_channels}"
            )

    def extra_repr(self) -> str:
        bias = self.bias is not None
        return f"{self.in_channels}, {self.out_channels}, kernel_size={self.kernel_size}, bias={bias}"


class SubMConv2d(_ConvBase):
    """Submanifold sparse convolution: the output sites are the input sites.

    Equals ``F.conv2d(grid.dense(), weight, bias, padding=dilation * (k // 2), dilation=dilation)``
    read at the active sites. The rule book is built once per structure and shared by all layers
    with the same kernel size and dilation.

    ``forward(grid, into=padded)`` computes the same convolution on the structure of ``padded`` (a
    superset of ``grid``'s sites, same grid) with the features of ``grid`` and zeros at the other
    sites, gathering only from ``grid``'s sites: equal to ``forward(padded)`` when ``padded`` holds
    zeros at its new sites (as after :func:`~radet.modules.sparse_ops.voxel_padding`), and cheaper.

    On a full grid (every cell a site, :attr:`SparseGrid.is_full`: a dense backbone's output) it is
    that dense convolution, computed by ``F.conv2d``: the same numbers, no rule book.
    """

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size: int = 3, bias: bool = True, dilation: int = 1
    ) -> None:
        if kernel_size % 2 != 1:
            raise ValueError(f"SubMConv2d needs an odd kernel_size, got {kernel_size}")
        self.dilation = dilation
        super().__init__(in_channels, out_channels, kernel_size, bias)

    def rulebook(self, grid: SparseGrid, into: SparseGrid | None = None) -> RuleBook | TableRuleBook:
        """The rule book from ``grid``'s sites to ``into``'s (default: ``grid``'s own); in graph mode
        (:mod:`radet.modules.graph_mode`) the native op's pairs where it runs, else its neighbour table."""
        if in_graph_mode() and not native.rulebook_native(grid.coords):
            offsets = kernel_offset_list(self.kernel_size, self.dilation)
            target = grid if into is None else into
            same = target.coords is grid.coords
            return rulebook_into(
                grid,
                target,
                ("subm-table", self.kernel_size, self.dilation),
                lambda: neighbor_table(
                    grid.coords, target.coords, grid.spatial_shape, offsets, identity=same
                ),
            )
        key = ("subm", self.kernel_size, self.dilation)
        if into is None or into.coords is grid.coords:
            return grid.cache.get(
                grid.coords,
                key,
                lambda: submanifold_rulebook(
                    grid.coords, grid.spatial_shape, self.kernel_size, self.dilation, grid.batch_size
                ),
            )
        offsets = kernel_offset_list(self.kernel_size, self.dilation)
        return rulebook_into(
            grid, into, key, lambda: offset_rulebook(grid.coords, into.coords, grid.spatial_shape, offsets)
        )

    def forward(self, grid: SparseGrid, into: SparseGrid | None = None) -> SparseGrid:
        """grid: features [M, C_in] -> features [M, C_out] on the same structure, or [M', C_out] on
        ``into``'s structure (see the class docstring)."""
        self._check(grid)
        if into is None and grid.is_full:
            dense = F.conv2d(
                grid.dense(), self.weight, self.bias, padding=self.dilation * (self.kernel_size // 2),
                dilation=self.dilation,
            )  # fmt: skip
            return grid.replace_features(dense.permute(0, 2, 3, 1).reshape(grid.num_sites, -1))
        target = grid if into is None else into
        out = rulebook_conv(grid.features, self.gemm_weight(), self.rulebook(grid, into), self.bias)
        return target.replace_features(out)


class SparseConv2d(_ConvBase):
    """Regular (not submanifold) strided sparse convolution, for downsampling.

    Output site (I, J) reads input (I * stride + u - p, J * stride + v - p), p = (k - 1) // 2; the
    output sites are those whose receptive field holds an active input; the output grid has shape
    (ceil(H / stride), ceil(W / stride)) and stride ``grid.stride * stride``. Dense equivalent:
    ``F.conv2d(x, weight, bias, stride=stride, padding=p)`` with ``x`` zero-padded at the bottom/right
    to the size that gives that shape (only matters for k = 2 and odd H or W).
    """

    def __init__(
        self, in_channels: int, out_channels: int, kernel_size: int = 3, stride: int = 2, bias: bool = True
    ) -> None:
        if kernel_size not in (2, 3) or stride < 1:
            raise ValueError(
                f"SparseConv2d supports kernel_size 2 or 3 and stride >= 1, got {kernel_size}, {stride}"
            )
        self.stride = stride
        super().__init__(in_channels, out_channels, kernel_size, bias)

    def structure(self, grid: SparseGrid) -> tuple[Tensor, RuleBook | TableRuleBook, RuleBookCache]:
        """(output coords, rule book, output cache), memoised on the input structure."""

        graph = in_graph_mode()
        pairs = native.rulebook_native(grid.coords)

        def build() -> tuple[Tensor, RuleBook | TableRuleBook, RuleBookCache]:
            if graph:
                coords, rb = strided_table(
                    grid.coords, grid.spatial_shape, self.kernel_size, self.stride, grid.batch_size
                )
                if pairs:  # the native convolution skips the table's empty slots
                    rb = RuleBook.from_neighbors(rb.neighbors, rb.num_inputs)
            else:
                coords, rb = strided_rulebook(grid.coords, grid.spatial_shape, self.kernel_size, self.stride)
            return coords, rb, RuleBookCache()

        return grid.cache.get(grid.coords, ("strided", self.kernel_size, self.stride, graph, pairs), build)

    def forward(self, grid: SparseGrid) -> SparseGrid:
        """grid: [M, C_in] on (H, W) -> new structure [M_out, C_out] on (ceil(H/s), ceil(W/s))."""
        self._check(grid)
        coords, rb, cache = self.structure(grid)
        out = rulebook_conv(grid.features, self.gemm_weight(), rb, self.bias)
        shape = strided_output_shape(grid.spatial_shape, self.stride)
        return SparseGrid(out, coords, shape, grid.stride * self.stride, grid.batch_size, cache)

    def extra_repr(self) -> str:
        return super().extra_repr() + f", stride={self.stride}"
