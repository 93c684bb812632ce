"""Frames per second of a detector at batch 1: forward + decoding, after a warm-up.

One function serves ``metrics.json`` (after training) and ``python -m radet.bench fps``.
Latency excludes data loading (samples are read and collated first) and includes moving the
frame to the device; on CUDA the clock waits for the GPU (``torch.cuda.synchronize``).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import asdict, dataclass

import torch
from torch.utils.data import Dataset

from radet.data.collate import collate_samples
from radet.modules.detector import SparseRadarDetector


@dataclass
class FPSResult:
    """Median latency (s) and FPS over ``frames`` frames after ``warmup`` ones, on ``device``."""

    fps: float
    latency_s: float
    frames: int
    warmup: int
    device: str
    threads: int

    def as_dict(self) -> dict:
        return asdict(self)


def device_name(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    return f"cpu ({torch.get_num_threads()} threads)"


@torch.no_grad()
def measure_fps(
    net: SparseRadarDetector,
    dataset: Dataset,
    device: str | torch.device = "cpu",
    frames: int = 50,
    warmup: int = 5,
) -> FPSResult:
    """FPS of ``net`` (eval mode, batch 1) on the first ``warmup + frames`` samples of ``dataset``."""
    device = torch.device(device)
    count = min(len(dataset), warmup + frames)
    if count == 0:
        raise ValueError("measure_fps: the dataset is empty")
    batches = [collate_samples([dataset[i]]) for i in range(count)]
    batches = [b for b in batches if b.batch_size]
    was_training = net.training
    net.eval().to(device)
    latencies = []
    try:
        for k, batch in enumerate(batches):
            start = time.perf_counter()
            batch = batch.to(device)
            net.decode(net(batch.points, batch.batch_index, 1), 1)
            if device.type == "cuda":
                torch.cuda.synchronize(device)
            if k >= min(warmup, len(batches) - 1):
                latencies.append(time.perf_counter() - start)
    finally:
        net.train(was_training)
    latency = statistics.median(latencies)
    return FPSResult(
        1.0 / latency,
        latency,
        len(latencies),
        min(warmup, len(batches) - 1),
        device_name(device),
        torch.get_num_threads(),
    )
