"""``python -m radet.bench export``: eager against its artifact on a tiny generated set (slow: one export)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from radet.bench.export import main
from radet.modules import native


@pytest.mark.slow
def test_bench_export_times_eager_in_both_forms_and_the_artifact_on_the_same_frames(
    tmp_path: Path, capsys
) -> None:
    out = tmp_path / "export.json"
    argv = ["--variants", "spp_sscn", "--samples", "2", "--repeats", "1", "--warmup", "0", "--threads", "1"]
    status = main([*argv, "--generate-scenes", "2", "--generate-duration", "2", "--json", str(out)])
    assert status == 0  # no frame whose artifact outputs disagree with eager
    (result,) = json.loads(out.read_text())
    eager = {"eager torch", "eager native"} if native.available() else {"eager torch"}
    assert set(result["latency_s"]) == {*eager, "artifact .pt2"}
    assert all(v > 0 for v in result["latency_s"].values()) and result["mismatched_frames"] == {
        "artifact .pt2": 0
    }
    assert "artifact .pt2" in capsys.readouterr().out
