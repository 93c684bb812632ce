"""One frame through a detector's stages with wall clocks, and what ``python -m radet.bench model`` keeps
of the runs of a variant."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import nn

from radet.bench._frames import Frame


def synchronizer(device: torch.device) -> Callable[[], None]:
    """A function that waits for the device's queued work (a no-op on CPU)."""
    if device.type == "cuda":
        return lambda: torch.cuda.synchronize(device)
    return lambda: None


@dataclass
class FrameResult:
    """Seconds per stage of one frame and what the frame held (cells: renderer output sites; of the
    finest grid for a multi-scale renderer's ``{stride: SparseGrid}``)."""

    renderer: float
    backbone: float
    head: float
    decode: float
    cells: int
    detections: int
    candidates: int

    @property
    def total(self) -> float:
        return self.renderer + self.backbone + self.head + self.decode


def rendered_sites(rendered: Any) -> int:
    """Sites of a renderer's output: a ``SparseGrid``'s, or the finest grid's of a ``{stride: grid}``."""
    if isinstance(rendered, Mapping):
        return int(rendered[min(rendered)].num_sites)
    return int(rendered.num_sites)


def nms_candidates(model: nn.Module, outputs: dict) -> int:
    """Boxes that enter NMS in a batch-1 frame: per branch min(top_k, cells x classes >= threshold)."""
    head = model.head
    return sum(
        min(head.top_k, int((torch.sigmoid(out.heatmap.float()) >= head.score_threshold).sum()))
        for out in outputs.values()
    )


@torch.no_grad()
def run_frame(model: nn.Module, frame: Frame, sync: Callable[[], None]) -> FrameResult:
    """One frame through renderer, backbone, head and decode, timing each stage (what ``forward``
    followed by ``decode`` does)."""
    sync()
    t0 = time.perf_counter()
    grid = model.renderer(frame.points, frame.batch_index, 1)
    sync()
    t1 = time.perf_counter()
    features = model.backbone(grid)
    sync()
    t2 = time.perf_counter()
    outputs = model.head(features)
    sync()
    t3 = time.perf_counter()
    detections = model.decode(outputs, 1)
    sync()
    t4 = time.perf_counter()
    return FrameResult(
        t1 - t0,
        t2 - t1,
        t3 - t2,
        t4 - t3,
        rendered_sites(grid),
        len(detections[0].scores),
        nms_candidates(model, outputs),
    )


def check_stages(model: nn.Module, frame: Frame) -> bool:
    """Whether :func:`run_frame`'s stages give ``model.forward``'s outputs (they time its parts)."""
    with torch.no_grad():
        whole = model(frame.points, frame.batch_index, 1)
        staged = model.head(model.backbone(model.renderer(frame.points, frame.batch_index, 1)))
    return whole.keys() == staged.keys() and all(
        torch.allclose(whole[k].heatmap, staged[k].heatmap, rtol=1e-4, atol=1e-5)
        and torch.allclose(whole[k].regression, staged[k].regression, rtol=1e-4, atol=1e-5)
        for k in whole
    )


@dataclass
class VariantStats:
    """Everything measured for one variant (times in seconds, memory in MiB)."""

    name: str
    parameters: int
    parameter_mib: float
    results: list[FrameResult] = field(default_factory=list)
    peak_mib: float = float("nan")

    def median(self, attribute: str) -> float:
        return statistics.median(getattr(r, attribute) for r in self.results)

    def mean(self, attribute: str) -> float:
        return statistics.fmean(getattr(r, attribute) for r in self.results)

    @classmethod
    def of_model(cls, name: str, model: nn.Module) -> VariantStats:
        """Empty statistics of ``model`` (its parameter count and their MiB)."""
        parameters = list(model.parameters())
        size = sum(p.numel() * p.element_size() for p in parameters)
        return cls(name, sum(p.numel() for p in parameters), size / 2**20)

    @property
    def latency(self) -> float:
        """Median seconds per frame, forward + decode."""
        return self.median("total")

    @property
    def forward(self) -> float:
        """Median seconds per frame without decode."""
        return statistics.median(r.total - r.decode for r in self.results)


def time_interleaved(
    runs: Sequence[tuple[nn.Module, Sequence[Frame], VariantStats]],
    device: torch.device,
    warmup: int,
    repeats: int,
    memory_frames: int,
) -> None:
    """Time every (model, frames) into its stats: ``warmup`` frames each, then ``repeats`` passes in which
    every model runs all its frames in turn (a change of load on a shared machine hits them alike), then
    the peak memory over the ``memory_frames`` largest frames (none when 0)."""
    sync = synchronizer(device)
    for model, frames, _ in runs:
        for i in range(warmup):
            run_frame(model, frames[i % len(frames)], sync)
    for _ in range(repeats):
        for model, frames, stats in runs:
            stats.results += [run_frame(model, frame, sync) for frame in frames]
    if memory_frames > 0:
        for model, frames, stats in runs:
            stats.peak_mib = peak_frame_memory_mib(model, frames, device, memory_frames)


def stand_in_training_step(
    model: nn.Module, points: torch.Tensor, batch_index: torch.Tensor, batch_size: int
) -> None:
    """Forward and backward of ``model`` on one batch with a stand-in loss, the sum of every head output
    that requires grad: the backward pass runs through every layer as a training step's does (for timing
    steps without targets; scripts/vod_cell_cost.py, scripts/native_step_cost.py)."""
    outputs = model(points, batch_index, batch_size)
    loss = sum(
        value.float().sum()
        for output in outputs.values()
        for value in vars(output).values()
        if torch.is_tensor(value) and value.is_floating_point() and value.requires_grad
    )
    loss.backward()


def peak_frame_memory_mib(
    model: nn.Module, frames: Sequence[Frame], device: torch.device, count: int
) -> float:
    """Max over the ``count`` frames with the most points of the peak tensor memory of one frame (MiB)."""
    from radet.bench.sparse import peak_memory_mib

    sync = synchronizer(device)
    largest = sorted(frames, key=lambda f: f.num_points, reverse=True)[: max(count, 1)]
    return max(peak_memory_mib(lambda f=f: run_frame(model, f, sync), device) for f in largest)
