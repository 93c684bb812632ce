"""PointCloud2 <-> records, written with radet's writer helpers and read back by the mcap reader alone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mcap_ros2")

from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402
from mcap_ros2.writer import Writer  # noqa: E402

from radet.data.ars408 import RADAR_DTYPE  # noqa: E402
from radet.data.ros.messages import (  # noqa: E402
    DEFINITIONS,
    POINT_CLOUD2,
    TF_MESSAGE,
    PointCloudError,
    point_cloud_message,
    point_cloud_records,
)


def test_records_round_trip_through_an_mcap_file(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    records = np.zeros(57, dtype=RADAR_DTYPE)
    for name in records.dtype.names:
        records[name] = rng.integers(-100, 100, len(records))
    records["x"] = rng.normal(0, 30, len(records))
    path = tmp_path / "a.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        schema = writer.register_msgdef(POINT_CLOUD2, DEFINITIONS[POINT_CLOUD2])
        writer.register_msgdef(TF_MESSAGE, DEFINITIONS[TF_MESSAGE])  # every definition parses
        writer.write_message("/r", schema, point_cloud_message(records, "radar", 1_234_567_891), log_time=5)
        writer.finish()
    with open(path, "rb") as stream:
        (item,) = list(make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    message = item.decoded_message
    assert (message.header.stamp.sec, message.header.stamp.nanosec, message.header.frame_id) == (
        1,
        234_567_891,
        "radar",
    )
    back = point_cloud_records(message)
    assert back.dtype.names == records.dtype.names
    for name in records.dtype.names:
        np.testing.assert_array_equal(back[name], records[name])


class _Field:
    def __init__(self, name: str, offset: int, datatype: int, count: int = 1) -> None:
        self.name, self.offset, self.datatype, self.count = name, offset, datatype, count


class _Cloud:
    def __init__(
        self,
        fields: list,
        data: bytes,
        width: int,
        height: int = 1,
        step: int = 8,
        row_step: int | None = None,
        big: bool = False,
    ) -> None:
        self.fields, self.data, self.width, self.height = fields, data, width, height
        self.point_step, self.row_step = step, row_step if row_step is not None else step * width
        self.is_bigendian = big


def test_padded_rows_big_endian_and_bad_layouts() -> None:
    values = np.arange(6, dtype=">f4").reshape(3, 2)  # 3 points of (x, y), big-endian
    row = values.tobytes()
    padded = row[:16] + b"\0" * 4 + row[16:] + b"\0" * 12  # 2 rows of 2 points (the last half-empty), padded
    cloud = _Cloud([_Field("x", 0, 7), _Field("y", 4, 7)], row, width=3, big=True)
    np.testing.assert_array_equal(point_cloud_records(cloud)["y"], [1, 3, 5])
    two_rows = _Cloud(
        [_Field("x", 0, 7), _Field("y", 4, 7)], padded + b"\0" * 8, width=2, height=2, row_step=20, big=True
    )
    np.testing.assert_array_equal(point_cloud_records(two_rows)["x"], [0, 2, 4, 0])
    with pytest.raises(PointCloudError, match="unknown PointField datatype 9"):
        point_cloud_records(_Cloud([_Field("x", 0, 9)], row, width=3))
    with pytest.raises(PointCloudError, match="count 3"):
        point_cloud_records(_Cloud([_Field("x", 0, 7, 3)], row, width=3))
    with pytest.raises(PointCloudError, match="data has 24 bytes, 4 points"):
        point_cloud_records(_Cloud([_Field("x", 0, 7)], row, width=4))
