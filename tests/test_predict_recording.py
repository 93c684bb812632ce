"""A vehicle's recording in, detections out: the embedded set written as an MCAP, ``radet.predict`` on it
against ``radet.predict`` on the dataset's samples, the streaming detector against the batch frames, and the
bad recordings (one line each, or counted skips).

Oracles: the dataset's tables and PCD files (the recording holds every sweep, bit for bit, read back by the
mcap reader alone), and the batch path (``radet.predict input=<root> samples=...``): the same aggregation,
the same boxes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap_ros2")

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from mcap_ros2.writer import Writer  # noqa: E402

import radet.predict  # noqa: E402
from radet import Detector  # noqa: E402
from radet.cli import compose  # noqa: E402
from radet.data.ars408 import RADAR_DTYPE  # noqa: E402
from radet.data.geometry import pose_matrix  # noqa: E402
from radet.data.nuscenes.index import RADAR_CHANNELS, load_table  # noqa: E402
from radet.data.nuscenes.recording import radar_topic, write_recording  # noqa: E402
from radet.data.pcd import read_radar_pcd  # noqa: E402
from radet.data.ros.frames import frame_name  # noqa: E402
from radet.data.ros.messages import (  # noqa: E402
    DEFINITIONS,
    POINT_CLOUD2,
    TF_MESSAGE,
    point_cloud_message,
    time_message,  # noqa: E402
)
from radet.data.sweep_buffer import RadarSweep  # noqa: E402

VERSION, SCENE = "v1.0-mini", "scene-0103"  # the smoke set's mini_val scene


@pytest.fixture(scope="module")
def scene(smoke_run: dict) -> dict:
    """The scene's tables: its samples (time order) and every radar sample_data row by channel."""
    table = smoke_run["data_root"] / VERSION
    scene_token = next(r["token"] for r in load_table(table, "scene") if r["name"] == SCENE)
    samples = sorted(
        (r for r in load_table(table, "sample") if r["scene_token"] == scene_token),
        key=lambda r: r["timestamp"],
    )
    tokens = {r["token"] for r in samples}
    sensors = {r["token"]: r["channel"] for r in load_table(table, "sensor")}
    calibration = {r["token"]: r for r in load_table(table, "calibrated_sensor")}
    rows: dict[str, list[dict]] = {c: [] for c in RADAR_CHANNELS}
    for row in load_table(table, "sample_data"):
        channel = sensors[calibration[row["calibrated_sensor_token"]]["sensor_token"]]
        if row["sample_token"] in tokens and channel in rows:
            rows[channel].append(row)
    poses = {r["token"]: r for r in load_table(table, "ego_pose")}
    return {"samples": samples, "rows": rows, "calibration": calibration, "poses": poses}


@pytest.fixture(scope="module")
def recording(smoke_run: dict, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_recording(
        smoke_run["data_root"], VERSION, SCENE, tmp_path_factory.mktemp("rec") / "drive.mcap"
    )


def _predict(smoke_run: dict, output: Path, *overrides: str) -> dict:
    cfg = compose(
        "predict",
        [
            f"ckpt_path={smoke_run['checkpoint']}",
            "progress=false",
            f"paths.root_dir={smoke_run['root']}",
            f"paths.log_dir={smoke_run['root'] / 'logs'}",
            f"paths.output_dir={output}",
            *overrides,
        ],
    )
    return radet.predict.predict(cfg)


def _boxes(folder: Path, name: str) -> tuple[np.ndarray, dict]:
    record = json.loads((folder / "predictions" / f"{name}.json").read_text())
    rows = [
        [*b["center"], *b["size"], b["yaw"], *b["velocity"], b["score"], b["label"]] for b in record["boxes"]
    ]
    return np.asarray(rows, dtype=np.float64).reshape(-1, 11), record


def test_the_recording_holds_every_sweep_of_the_scene_bit_for_bit(
    smoke_run: dict, scene: dict, recording: Path
) -> None:
    by_topic: dict[str, list] = {}
    with open(recording, "rb") as stream:
        for item in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            by_topic.setdefault(item.channel.topic, []).append(item.decoded_message)
    for channel, rows in scene["rows"].items():
        messages = by_topic[radar_topic(channel)]
        rows = sorted(rows, key=lambda r: r["timestamp"])
        assert [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in messages] == [
            r["timestamp"] * 1000 for r in rows
        ]
        for message, row in zip(messages, rows, strict=True):
            expected = read_radar_pcd(smoke_run["data_root"] / row["filename"])
            assert message.header.frame_id == channel.lower() and message.width == len(expected)
            got = np.frombuffer(bytes(message.data), dtype=expected.dtype)  # the PCD's own layout, as written
            assert got.tobytes() == expected.tobytes()
    assert [m.stamp.sec * 10**9 + m.stamp.nanosec for m in by_topic["/keyframes"]] == [
        s["timestamp"] * 1000 for s in scene["samples"]
    ]
    (static,) = by_topic["/tf_static"]
    assert sorted(t.child_frame_id for t in static.transforms) == sorted(c.lower() for c in RADAR_CHANNELS)


def test_predict_on_the_recording_gives_the_boxes_of_predict_on_the_samples(
    smoke_run: dict, scene: dict, recording: Path, tmp_path: Path
) -> None:
    tokens = [s["token"] for s in scene["samples"]]
    batch = _predict(
        smoke_run, tmp_path / "root", f"input={smoke_run['data_root']}", f"samples=[{','.join(tokens)}]"
    )
    streamed = _predict(
        smoke_run, tmp_path / "mcap", f"input={recording}", "frame_times=/keyframes", "output=[mcap,rerun]"
    )
    assert streamed["frames"] == batch["frames"] == len(tokens) and streamed["skipped"] == {}
    assert streamed["boxes"] == batch["boxes"] > 0
    for sample in scene["samples"]:
        expected, record = _boxes(tmp_path / "root", sample["token"])
        got, streamed_record = _boxes(tmp_path / "mcap", frame_name(sample["timestamp"] * 1000))
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-6)  # the same frames: the same boxes
        np.testing.assert_array_equal(streamed_record["reference_to_global"], record["reference_to_global"])
        assert streamed_record["points"] == record["points"]
    _assert_viewer_recording(tmp_path / "mcap")
    _assert_rerun_recording(tmp_path / "mcap")


def _decoded(path: Path) -> dict[str, list]:
    """Every message of a Foxglove MCAP by topic, decoded with protobuf from the file's own schemas."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool, classes, found = descriptor_pool.DescriptorPool(), {}, {}
    with open(path, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
            if schema.name not in classes:
                for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                    try:
                        pool.Add(file)
                    except TypeError:  # a file an earlier schema brought
                        pass
                classes[schema.name] = message_factory.GetMessageClass(
                    pool.FindMessageTypeByName(schema.name)
                )
            found.setdefault(channel.topic, []).append(
                (message.log_time, classes[schema.name].FromString(message.data))
            )
    return found


def _assert_viewer_recording(run: Path) -> None:
    """output=mcap: per frame a SceneUpdate whose cubes, arrows and texts are the JSON's boxes, a PointCloud
    of the frame's points and its pose, at the frame's time."""
    topics = _decoded(run / "detections.mcap")
    predictions = sorted((run / "predictions").glob("*.json"))
    assert (
        len(topics["/radet/detections"])
        == len(topics["/radet/points"])
        == len(topics["/tf"])
        == len(predictions)
    )
    for (time_ns, update), (_, cloud), (_, pose), path in zip(
        topics["/radet/detections"], topics["/radet/points"], topics["/tf"], predictions, strict=True
    ):
        record = json.loads(path.read_text())
        assert time_ns == int(path.stem.replace(".", "")) and update.entities[0].frame_id == "base_link"
        assert len(update.entities) == len(record["boxes"]) and update.deletions[0].type == 1  # ALL
        for entity, box in zip(update.entities, record["boxes"], strict=True):
            (cube,) = entity.cubes
            position, orientation = cube.pose.position, cube.pose.orientation
            np.testing.assert_allclose([position.x, position.y, position.z], box["center"], atol=1e-6)
            np.testing.assert_allclose([cube.size.y, cube.size.x, cube.size.z], box["size"], atol=1e-6)
            yaw = 2 * np.arctan2(orientation.z, orientation.w)
            assert abs(np.remainder(yaw - box["yaw"] + np.pi, 2 * np.pi) - np.pi) < 1e-6
            speed = float(np.hypot(*box["velocity"]))
            assert [a.shaft_length for a in entity.arrows] == (
                [pytest.approx(speed, abs=1e-6)] if speed > 0 else []
            )
            assert entity.texts[0].text == f"{box['class_name']} {box['score']:.2f}"
        assert cloud.point_stride * record["points"] == len(cloud.data)
        assert [f.name for f in cloud.fields][:2] == ["x", "y"]
        matrix = np.asarray(record["reference_to_global"])
        np.testing.assert_allclose([pose.translation.x, pose.translation.y], matrix[:2, 3], atol=1e-9)


def test_the_streaming_detector_adds_one_sweep_at_a_time_and_detects_the_batch_frames(
    smoke_run: dict, scene: dict
) -> None:
    """``det.stream()`` fed the scene's sweeps from its tables, one at a time in time order, against the
    detector on each sample's batch frame."""
    det = Detector.from_checkpoint(smoke_run["checkpoint"])
    stream = det.stream(max_wait=0.04, sensors=list(RADAR_CHANNELS))
    sweeps = []
    for channel, rows in scene["rows"].items():
        for row in rows:
            calibration = scene["calibration"][row["calibrated_sensor_token"]]
            pose = scene["poses"][row["ego_pose_token"]]
            sweeps.append(
                RadarSweep(
                    channel,
                    row["timestamp"] * 1000,
                    read_radar_pcd(smoke_run["data_root"] / row["filename"]),
                    pose_matrix(calibration["translation"], calibration["rotation"]),
                    pose_matrix(pose["translation"], pose["rotation"]),
                )
            )
    sweeps.sort(key=lambda s: s.time_ns)
    added = 0
    for sample in scene["samples"][1:4]:
        t = sample["timestamp"] * 1000
        while added < len(sweeps) and sweeps[added].time_ns <= t + stream.max_wait_ns:
            stream.add(sweeps[added])
            added += 1
        batch_frame = det.sample_frame(smoke_run["data_root"], sample["token"], version=VERSION)
        frame = stream.frame(t, batch_frame.reference_to_global)
        np.testing.assert_allclose(frame.points, batch_frame.points, rtol=0, atol=1e-9)
        ours, theirs = stream.detect(t, batch_frame.reference_to_global), det(batch_frame)
        np.testing.assert_allclose(ours.boxes, theirs.boxes, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(ours.labels, theirs.labels)


def _write(
    path: Path,
    radar_frame: str = "radar",
    stamps: tuple[int, ...] = (1, 2, 3),
    tf_until: int = 4,
    fields=None,
) -> Path:
    """A small recording: one radar topic /radar/points of 20 returns a sweep at ``stamps`` (s), /tf_static
    base_link -> radar, /tf odom -> base_link every 0.5 s from 0 to ``tf_until`` s, and a /status topic."""
    rng = np.random.default_rng(0)
    with open(path, "wb") as stream:
        writer = Writer(stream)
        cloud, tf = (writer.register_msgdef(n, DEFINITIONS[n]) for n in (POINT_CLOUD2, TF_MESSAGE))

        def transform(parent: str, child: str, time_ns: int, x: float) -> dict:
            return {
                "header": {"stamp": time_message(time_ns), "frame_id": parent},
                "child_frame_id": child,
                "transform": {
                    "translation": {"x": x, "y": 0.0, "z": 0.0},
                    "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                },
            }

        writer.write_message(
            "/tf_static", tf, {"transforms": [transform("base_link", "radar", 0, 3.5)]}, log_time=0
        )
        for k in range(2 * tf_until + 1):
            writer.write_message(
                "/tf",
                tf,
                {"transforms": [transform("odom", "base_link", k * 500_000_000, 5.0 * k)]},
                log_time=k * 500_000_000,
            )
        for k, seconds in enumerate(stamps):
            records = np.zeros(20, dtype=RADAR_DTYPE)
            records["x"], records["y"] = rng.uniform(5, 40, 20), rng.uniform(-10, 10, 20)
            records["dyn_prop"], records["ambig_state"] = 1, 3
            time_ns = int(seconds * 1e9)
            writer.write_message(
                "/radar/points",
                cloud,
                point_cloud_message(records, radar_frame, time_ns, fields),
                log_time=int(sorted(stamps)[k] * 1e9),  # logged in order; a stamp may still go backwards
            )
        writer.write_message("/status", tf, {"transforms": []}, log_time=0)
        writer.finish()
    return path


def _one_line(smoke_run: dict, output: Path, *overrides: str) -> str:
    cfg = compose(
        "predict",
        [f"ckpt_path={smoke_run['checkpoint']}", "progress=false", f"paths.output_dir={output}", *overrides],
    )
    with pytest.raises(SystemExit) as exit_info:
        radet.predict.run(cfg)
    message = str(exit_info.value.code)
    assert message.startswith("error: ") and "\n" not in message
    assert not (output / "predictions").exists()  # nothing half-written
    return message


def test_bad_recordings_get_one_line_or_a_counted_skip(
    smoke_run: dict, recording: Path, tmp_path: Path
) -> None:
    good = _write(tmp_path / "good.mcap")
    summary = _predict(smoke_run, tmp_path / "good", f"input={good}")  # every sweep of the one radar
    assert summary["frames"] == 3 and summary["skipped"] == {}
    rated = _predict(smoke_run, tmp_path / "rated", f"input={good}", "rate_hz=4")  # 1 s .. 3 s at 4 Hz
    assert rated["frames"] == 9
    line = _one_line(smoke_run, tmp_path / "o1", f"input={good}", "radar_topics=[/status]")
    assert "topic /status is tf2_msgs/msg/TFMessage, not sensor_msgs/msg/PointCloud2" in line
    line = _one_line(smoke_run, tmp_path / "o2", f"input={good}", "fields={x: x, y: y, v_r: vrad, rcs: rcs}")
    assert "/radar/points at 1.000000 s: no field 'vrad'" in line
    unknown = _write(tmp_path / "unknown.mcap", radar_frame="radar_rear")
    line = _one_line(smoke_run, tmp_path / "o3", f"input={unknown}")
    assert "/radar/points at 1.000000 s" in line and "no transform reaches frame 'radar_rear'" in line
    late = _write(tmp_path / "late.mcap", stamps=(1, 2, 3, 5))  # /tf ends at 4 s
    line = _one_line(smoke_run, tmp_path / "o4", f"input={late}")
    assert "/radar/points at 5.000000 s" in line and "no transform odom -> base_link at 5.000000 s" in line
    backwards = _write(tmp_path / "backwards.mcap", stamps=(1, 3, 2))
    line = _one_line(smoke_run, tmp_path / "o5", f"input={backwards}", "frame_times=/keyframes_none")
    assert "frame_times=/keyframes_none: no such topic" in line
    line = _one_line(smoke_run, tmp_path / "o6", f"input={backwards}", "rate_hz=1")
    assert "/radar/points at 2.000000 s: the stamp goes backwards" in line
    skipped = _predict(smoke_run, tmp_path / "s6", f"input={backwards}", "rate_hz=1", "on_bad_file=skip")
    assert skipped["skipped"] == {"bad_sweep": 1} and skipped["frames"] == 3
    chunked = write_recording(
        smoke_run["data_root"], VERSION, SCENE, tmp_path / "chunked.mcap", chunk_size=1 << 14
    )
    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(chunked.read_bytes()[: chunked.stat().st_size * 2 // 3])
    line = _one_line(smoke_run, tmp_path / "o7", f"input={truncated}", "frame_times=/keyframes")
    assert f"{truncated}: truncated or corrupt MCAP after" in line
    kept = _predict(
        smoke_run, tmp_path / "s7", f"input={truncated}", "frame_times=/keyframes", "on_bad_file=skip"
    )
    assert kept["skipped"].get("truncated", 0) >= 1 and 0 < kept["frames"] < 8  # the frames before the damage


def _assert_rerun_recording(run: Path) -> None:
    """output=rerun: per frame the boxes (centres, half sizes, yaw, labels) of the JSON, read back with
    rerun's own RRD reader, at the frame's time; the points and the ego path beside them."""
    rrd = pytest.importorskip("rerun.chunk")
    rows: dict[str, list[dict]] = {}
    for chunk in rrd.RrdReader(run / "detections.rrd").stream():
        batch = chunk.to_record_batch()
        if "time" not in batch.schema.names:
            continue  # the recording's properties
        columns = {
            name: batch.column(name).cast("int64") if name == "time" else batch.column(name)
            for name in batch.schema.names
            if name == "time" or ":" in name
        }
        values = {name: column.to_pylist() for name, column in columns.items()}
        rows.setdefault(chunk.entity_path, []).extend(
            dict(zip(values, row, strict=True)) for row in zip(*values.values(), strict=True)
        )
    predictions = sorted((run / "predictions").glob("*.json"))
    boxes = sorted(rows["/world/ego/boxes"], key=lambda r: r["time"])
    assert len(boxes) == len(predictions) == len(rows["/world/ego/points"]) == len(rows["/world/ego_path"])
    for row, path in zip(boxes, predictions, strict=True):
        record = json.loads(path.read_text())
        assert row["time"] == int(path.stem.replace(".", ""))  # ns on the timeline
        assert len(row["Boxes3D:centers"]) == len(record["boxes"])
        for k, box in enumerate(record["boxes"]):
            np.testing.assert_allclose(row["Boxes3D:centers"][k], box["center"], atol=1e-5)
            width, length, height = box["size"]
            np.testing.assert_allclose(
                row["Boxes3D:half_sizes"][k], [length / 2, width / 2, height / 2], atol=1e-5
            )
            qx, qy, qz, qw = row["Boxes3D:quaternions"][k]
            assert abs(np.remainder(2 * np.arctan2(qz, qw) - box["yaw"] + np.pi, 2 * np.pi) - np.pi) < 1e-5
            assert row["Boxes3D:labels"][k] == f"{box['class_name']} {box['score']:.2f}"
