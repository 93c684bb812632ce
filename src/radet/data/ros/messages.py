"""The ROS 2 messages radet reads and writes, and ``sensor_msgs/msg/PointCloud2`` <-> numpy records.

The definitions are ROS 2's interface files (``sensor_msgs``, ``std_msgs``, ``builtin_interfaces``,
``geometry_msgs``, ``tf2_msgs``, ``nav_msgs``) in the ``ros2msg`` schema encoding MCAP uses: the message's
fields, then each dependency after a ``MSG: <package>/<Type>`` separator. Only field lists are given (the
constants and comments of the originals change nothing on the wire).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
ODOMETRY = "nav_msgs/msg/Odometry"
HEADER = "std_msgs/msg/Header"

_SEPARATOR = "=" * 80
_TIME = "int32 sec\nuint32 nanosec"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id"
_POINT_FIELD = "string name\nuint32 offset\nuint8 datatype\nuint32 count"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z"
_QUATERNION = "float64 x\nfloat64 y\nfloat64 z\nfloat64 w"
_TRANSFORM = "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation"
_POSE = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation"


def _definition(body: str, *dependencies: tuple[str, str]) -> str:
    parts = [body]
    for name, text in dependencies:
        parts += [_SEPARATOR, f"MSG: {name}", text]
    return "\n".join(parts) + "\n"


#: ros2msg schema texts by type name.
DEFINITIONS: dict[str, str] = {
    POINT_CLOUD2: _definition(
        "std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\n"
        "bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        ("sensor_msgs/PointField", _POINT_FIELD),
    ),
    TF_MESSAGE: _definition(
        "geometry_msgs/TransformStamped[] transforms",
        ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\n"
         "geometry_msgs/Transform transform"),
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/Transform", _TRANSFORM),
        ("geometry_msgs/Vector3", _VECTOR3),
        ("geometry_msgs/Quaternion", _QUATERNION),
    ),
    ODOMETRY: _definition(
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\n"
        "geometry_msgs/TwistWithCovariance twist",
        ("std_msgs/Header", _HEADER),
        ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose pose\nfloat64[36] covariance"),
        ("geometry_msgs/Pose", _POSE),
        ("geometry_msgs/Point", _VECTOR3),
        ("geometry_msgs/Quaternion", _QUATERNION),
        ("geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist twist\nfloat64[36] covariance"),
        ("geometry_msgs/Twist", "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular"),
        ("geometry_msgs/Vector3", _VECTOR3),
    ),
    HEADER: _definition(_HEADER, ("builtin_interfaces/Time", _TIME)),
}  # fmt: skip

#: PointField datatypes (sensor_msgs/PointField constants) -> numpy scalar types.
POINT_FIELD_TYPES: dict[int, str] = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
_DATATYPE_OF = {np.dtype(v).str[1:]: k for k, v in POINT_FIELD_TYPES.items()}


class PointCloudError(ValueError):
    """A PointCloud2 message that cannot be read as records (one line)."""


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` (``sec``, ``nanosec``) as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def time_message(time_ns: int) -> dict[str, int]:
    """Integer nanoseconds as a ``builtin_interfaces/Time`` dict."""
    return {"sec": int(time_ns // 1_000_000_000), "nanosec": int(time_ns % 1_000_000_000)}


def point_cloud_records(message: Any) -> np.ndarray:
    """The points of a decoded PointCloud2 as a structured array ``[height * width]`` (its fields by name).

    Raises:
        PointCloudError: an unknown datatype, a field count other than 1, data shorter than the points.
    """
    names, formats, offsets = [], [], []
    for item in message.fields:
        if int(item.datatype) not in POINT_FIELD_TYPES:
            raise PointCloudError(f"field {item.name!r} has unknown PointField datatype {item.datatype}")
        if int(item.count) != 1:
            raise PointCloudError(f"field {item.name!r} has count {item.count}; radet reads scalar fields")
        names.append(str(item.name))
        order = ">" if message.is_bigendian else "<"
        formats.append(order + POINT_FIELD_TYPES[int(item.datatype)])
        offsets.append(int(item.offset))
    if len(set(names)) != len(names):
        raise PointCloudError(f"fields {names} name one field twice")
    step = int(message.point_step)
    count = int(message.height) * int(message.width)
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    data = bytes(message.data)
    rows, row_step = int(message.height), int(message.row_step)
    if rows > 1 and row_step != step * int(message.width):  # padded rows: drop each row's padding
        if len(data) < rows * row_step:
            raise PointCloudError(f"data has {len(data)} bytes, {rows} rows of {row_step} expected")
        data = b"".join(data[r * row_step : r * row_step + step * int(message.width)] for r in range(rows))
    if len(data) < count * step:
        raise PointCloudError(f"data has {len(data)} bytes, {count} points of {step} bytes expected")
    return np.frombuffer(data, dtype=dtype, count=count).copy()


def point_cloud_message(
    records: np.ndarray, frame_id: str, time_ns: int, fields: Mapping[str, str] | None = None
) -> dict[str, Any]:
    """A PointCloud2 dict (for :mod:`mcap_ros2.writer`) of a structured array: one unorganised row, the
    records' own field layout. ``fields``: record field -> message field name (default: the same names)."""
    dtype = records.dtype
    items = []
    for name in dtype.names or ():
        base, offset = dtype.fields[name][0], dtype.fields[name][1]
        code = base.str[1:]
        if code not in _DATATYPE_OF:
            raise PointCloudError(f"record field {name!r} of type {base} has no PointField datatype")
        items.append(
            {
                "name": (fields or {}).get(name, name),
                "offset": int(offset),
                "datatype": _DATATYPE_OF[code],
                "count": 1,
            }
        )
    little = np.ascontiguousarray(records.astype(dtype.newbyteorder("<")))
    return {
        "header": {"stamp": time_message(time_ns), "frame_id": frame_id},
        "height": 1,
        "width": len(records),
        "fields": items,
        "is_bigendian": False,
        "point_step": dtype.itemsize,
        "row_step": dtype.itemsize * len(records),
        "data": little.tobytes(),
        "is_dense": True,
    }
