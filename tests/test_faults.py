"""A training run killed with SIGKILL after its first checkpoint, resumed from ``last.ckpt``, ends
with the metrics of an uninterrupted run (CPU, smoke size, same seed, the same command)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


def command(tmp: Path, run: str, *extra: str) -> list[str]:
    return [
        sys.executable,
        "-m",
        "radet.train",
        "experiment=smoke",
        "model=spp_sscn",
        "test=false",
        "fps_frames=0",
        "trainer.max_epochs=6",
        "trainer.limit_val_batches=1",
        "logger=csv",
        f"paths.data_dir={tmp / 'data'}",
        f"hydra.run.dir={tmp / run}",
        *extra,
    ]


def test_killed_run_resumes_to_the_uninterrupted_metrics(tmp_path: Path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    whole = subprocess.run(command(tmp_path, "whole"), env=env, capture_output=True, text=True, timeout=600)
    assert whole.returncode == 0, whole.stderr[-3000:]

    victim = subprocess.Popen(
        command(tmp_path, "killed"), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    last = tmp_path / "killed" / "checkpoints" / "last.ckpt"
    deadline, size, stable_since = time.monotonic() + 300, -1, None
    while victim.poll() is None and time.monotonic() < deadline:
        current = last.stat().st_size if last.is_file() else -1
        if current > 0 and current == size:
            if time.monotonic() - stable_since > 0.1:  # written, and the next epoch is under way
                break
        else:
            size, stable_since = current, time.monotonic()
        time.sleep(0.01)
    assert victim.poll() is None, "the run ended before it could be killed"
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    assert not (tmp_path / "killed" / "metrics.json").exists()  # it really died mid-run

    resumed = subprocess.run(
        command(tmp_path, "resumed", f"ckpt_path={last}"),
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    a = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    b = json.loads((tmp_path / "resumed" / "metrics.json").read_text())
    assert a["global_step"] == b["global_step"] and a["epochs"] == b["epochs"] == 6
    for name, value in a["val"].items():
        other = b["val"][name]
        if value is None or other is None:
            assert value is None and other is None, name
        else:
            assert math.isclose(value, other, rel_tol=1e-6, abs_tol=1e-6), (name, value, other)
