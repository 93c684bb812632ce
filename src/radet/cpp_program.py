"""The C++ program of ``examples/cpp`` (``radet_detect``): an AOTInductor package run with no Python.

:func:`build_program` configures and builds it with CMake against the libtorch of the installed torch wheel
(the one the package's compiled code was made for), once per torch version and source, into ``cpp/``
beside radet's native build (:func:`radet.modules.native.cache_root`: ``~/.cache/radet/cpp``);
:func:`run_program` writes a frame as the program reads it (float32 rows, the package's point columns) and
parses the JSON it prints. The tests and ``python -m radet.bench export`` use them; a user calls the program
itself (docs/export.md).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.utils

from radet.errors import ConfigError
from radet.modules import native

__all__ = ["build_program", "run_program", "source_dir"]


def source_dir() -> Path:
    """``examples/cpp`` of the source checkout this radet runs from (a wheel does not ship it)."""
    folder = Path(__file__).resolve().parents[2] / "examples" / "cpp"
    if not (folder / "CMakeLists.txt").is_file():
        raise ConfigError(f"{folder}: no CMakeLists.txt (the C++ program is in a source checkout of radet)")
    return folder


def build_program(build_dir: Path | None = None) -> Path:
    """The built ``radet_detect`` (building it when its sources changed); ConfigError naming a missing
    tool, RuntimeError with CMake's last lines when the build fails."""
    source = source_dir()
    for tool in ("cmake", os.environ.get("CXX") or "c++"):
        if shutil.which(tool) is None:
            raise ConfigError(
                f"{tool} is not installed: the C++ program builds with CMake and a C++ compiler"
            )
    digest = hashlib.sha256(
        b"".join(p.read_bytes() for p in sorted(source.iterdir()) if p.is_file())
    ).hexdigest()[:16]
    folder = build_dir or native.cache_root().parent / "cpp" / f"torch{torch.__version__}-{digest}"
    program = folder / "radet_detect"
    if program.is_file():
        return program
    prefix = f"-DCMAKE_PREFIX_PATH={torch.utils.cmake_prefix_path}"
    commands = [
        ["cmake", "-S", str(source), "-B", str(folder), prefix, "-DCMAKE_BUILD_TYPE=Release"],
        ["cmake", "--build", str(folder)],
    ]
    for command in commands:
        done = subprocess.run(command, capture_output=True, text=True)
        if done.returncode:
            tail = " | ".join((done.stdout + done.stderr).strip().splitlines()[-5:])
            raise RuntimeError(f"building {source} failed ({' '.join(command[:2])}): {tail}")
    return program


def run_program(
    program: Path,
    package: Path,
    points: np.ndarray,
    repeat: int = 0,
    threads: int | None = None,
) -> dict[str, Any]:
    """``radet_detect <package> <frame.bin>`` on one frame ``points`` [N, F] (the package's columns).

    Returns:
        {"boxes": [K, 9] float32 tensor, "scores": [K], "labels": [K] int64, "latency_ms": [repeat] floats}.
        RuntimeError with the program's one-line error when it fails.
    """
    with tempfile.TemporaryDirectory(prefix="radet-cpp-") as work:
        frame = Path(work) / "frame.bin"
        np.ascontiguousarray(points, dtype=np.float32).tofile(frame)
        command = [str(program), str(package), str(frame)]
        if repeat:
            command += ["--repeat", str(repeat)]
        if threads:
            command += ["--threads", str(threads)]
        done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode:
        raise RuntimeError(
            done.stderr.strip().splitlines()[-1] if done.stderr.strip() else f"status {done.returncode}"
        )
    result = json.loads(done.stdout)
    boxes = torch.tensor(result["boxes"], dtype=torch.float32).reshape(-1, 9)
    return {
        "boxes": boxes,
        "scores": torch.tensor(result["scores"], dtype=torch.float32),
        "labels": torch.tensor(result["labels"], dtype=torch.int64),
        "latency_ms": result.get("latency_ms", []),
    }
