"""A transform tree from ``/tf_static`` and ``/tf`` (or an odometry topic), looked up as tf2 does.

Each frame has one parent. A static edge holds one transform; a dynamic edge a time series, looked up at a
time by interpolating between the two stamps around it (translation linearly, rotation by slerp, as tf2),
exactly at a stamp without arithmetic. Times outside a dynamic edge's stamps are not extrapolated: the lookup
fails naming the frames, the time and the covered span (tf2's ``ExtrapolationException``).

Transforms map child-frame points into the parent frame (4x4, metres): ``p_parent = T p_child``; quaternions
are stored (w, x, y, z), the ROS messages' (x, y, z, w) reordered.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field

import numpy as np

from radet.data.geometry import pose_matrix


class TransformError(LookupError):
    """No transform between two frames at a time (one line naming them)."""


@dataclass
class _Dynamic:
    times: list[int] = field(default_factory=list)  # ns, increasing
    translations: list[tuple[float, float, float]] = field(default_factory=list)
    rotations: list[tuple[float, float, float, float]] = field(default_factory=list)  # w, x, y, z


def _slerp(a: np.ndarray, b: np.ndarray, weight: float) -> np.ndarray:
    dot = float(np.dot(a, b))
    if dot < 0:  # the shorter way round
        b, dot = -b, -dot
    if dot > 0.9995:
        q = a + weight * (b - a)
        return q / np.linalg.norm(q)
    angle = np.arccos(dot)
    return (np.sin((1 - weight) * angle) * a + np.sin(weight * angle) * b) / np.sin(angle)


class TransformTree:
    """Frames and their parents (see the module docstring)."""

    def __init__(self) -> None:
        self._parent: dict[str, str] = {}
        self._static: dict[str, np.ndarray] = {}
        self._dynamic: dict[str, _Dynamic] = {}

    def _set_parent(self, parent: str, child: str, where: str) -> None:
        known = self._parent.get(child)
        if known is not None and known != parent:
            raise TransformError(f"{where}: frame {child!r} has two parents, {known!r} and {parent!r}")
        self._parent[child] = parent

    def add_static(
        self, parent: str, child: str, translation: tuple, rotation_wxyz: tuple, where: str = "/tf_static"
    ) -> None:
        """A fixed transform child -> parent (the last one given wins, as in tf2)."""
        self._set_parent(parent, child, where)
        if child in self._dynamic:
            raise TransformError(f"{where}: frame {child!r} is both static and dynamic")
        self._static[child] = pose_matrix(translation, rotation_wxyz)

    def add_dynamic(
        self,
        parent: str,
        child: str,
        time_ns: int,
        translation: tuple,
        rotation_wxyz: tuple,
        where: str = "/tf",
    ) -> None:
        """One stamped transform child -> parent; stamps of one edge must increase.

        Raises:
            TransformError: the edge's stamp goes backwards or repeats, or the frame is also static.
        """
        self._set_parent(parent, child, where)
        if child in self._static:
            raise TransformError(f"{where}: frame {child!r} is both static and dynamic")
        series = self._dynamic.setdefault(child, _Dynamic())
        if series.times and time_ns <= series.times[-1]:
            raise TransformError(
                f"{where} at {time_ns * 1e-9:.6f} s: the stamp of {parent} -> {child} goes backwards or "
                f"repeats (previous {series.times[-1] * 1e-9:.6f} s)"
            )
        series.times.append(int(time_ns))
        series.translations.append(tuple(float(v) for v in translation))
        series.rotations.append(tuple(float(v) for v in rotation_wxyz))

    def frames(self) -> set[str]:
        return set(self._parent) | set(self._parent.values())

    def _edge(self, child: str, time_ns: int) -> np.ndarray:
        if child in self._static:
            return self._static[child]
        series = self._dynamic[child]
        k = bisect.bisect_left(series.times, time_ns)
        if k < len(series.times) and series.times[k] == time_ns:
            return pose_matrix(series.translations[k], series.rotations[k])
        if k == 0 or k == len(series.times):
            raise TransformError(
                f"no transform {self._parent[child]} -> {child} at {time_ns * 1e-9:.6f} s: the stamped "
                f"transforms cover {series.times[0] * 1e-9:.6f} .. {series.times[-1] * 1e-9:.6f} s"
            )
        t0, t1 = series.times[k - 1], series.times[k]
        weight = (time_ns - t0) / (t1 - t0)
        a, b = np.asarray(series.translations[k - 1]), np.asarray(series.translations[k])
        rotation = _slerp(np.asarray(series.rotations[k - 1]), np.asarray(series.rotations[k]), weight)
        return pose_matrix(a + weight * (b - a), rotation)

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._parent:
            chain.append(self._parent[chain[-1]])
            if len(chain) > len(self._parent) + 1:
                raise TransformError(f"the transforms of {frame!r} form a loop: {chain}")
        return chain

    def lookup(self, target: str, source: str, time_ns: int) -> np.ndarray:
        """The transform [4, 4] that maps points of frame ``source`` into frame ``target`` at ``time_ns``.

        Raises:
            TransformError: a frame without transforms, frames in two unconnected trees, a time outside a
            dynamic edge's stamps.
        """
        if source == target:
            return np.eye(4)
        for frame in (source, target):
            if frame not in self.frames():
                known = ", ".join(sorted(self.frames())) or "none"
                raise TransformError(
                    f"no transform reaches frame {frame!r} (at {time_ns * 1e-9:.6f} s; frames: {known})"
                )
        up, down = self._chain(source), self._chain(target)
        common = next((f for f in up if f in down), None)
        if common is None:
            raise TransformError(
                f"frames {source!r} and {target!r} are not connected (roots {up[-1]!r} and {down[-1]!r})"
            )
        source_to_common = np.eye(4)
        for child in up[: up.index(common)]:
            source_to_common = self._edge(child, time_ns) @ source_to_common
        target_to_common = np.eye(4)
        for child in down[: down.index(common)]:
            target_to_common = self._edge(child, time_ns) @ target_to_common
        if target == common:
            return source_to_common
        return np.linalg.inv(target_to_common) @ source_to_common
