"""From a PointCloud2's fields to the records a streaming detector takes: ``fields=`` and its presets.

A field mapping names, for each of radet's record fields, the message field that holds it::

    fields={x: x, y: y, z: z, vx_comp: vx_comp, vy_comp: vy_comp, rcs: rcs}     # a velocity vector
    fields={x: x, y: y, z: z, v_r: vrad, rcs: rcs}                            # a radial velocity
    fields={x: x, y: y, z: z, v_r_rel: v, rcs: RCS}                           # a range rate (fields=ars548)

Positions in the sensor frame (m), ``rcs`` (dBsm), and the ego-motion compensated velocity as the vector
``vx_comp, vy_comp`` (m/s, sensor frame, as nuScenes' ARS 408 clusters) or as the radial velocity ``v_r``
(m/s, positive away from the sensor); a radial velocity becomes the vector along the line of sight in the
sensor's xy plane, whose radial component the aggregation takes again. A radar that reports the range rate
relative to itself (``v_r_rel``, what the ARS 548 measures) is compensated here with the sensor's own
velocity over ground (from the ego poses): ``v_r = v_r_rel + v_sensor . u``, ``u`` the unit line of sight.
``z`` may be left out (0). The state fields ``invalid_state``, ``dyn_prop``, ``ambig_state`` feed the
devkit's state filters when mapped; without them the checkpoint's state filters cannot apply, and predict
says so once.

Presets: a dataset's radar layout under the dataset's name (its :class:`~radet.data.contract.DatasetInfo`
``recording_fields``, e.g. ``fields=nuscenes``), and the drivers' layouts in :data:`DRIVER_PRESETS`.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from importlib import import_module

import numpy as np

from radet.data.registry import dataset_infos
from radet.data.sweep_buffer import STATE_FIELDS, SWEEP_FIELDS
from radet.errors import ConfigError

__all__ = ["FieldError", "field_mapping", "sweep_records"]

_VELOCITY_FIELDS = ("vx_comp", "vy_comp")
_ALLOWED = (*SWEEP_FIELDS, "v_r", "v_r_rel", *STATE_FIELDS)
_RADIAL = ("v_r", "v_r_rel")

#: Radar drivers' PointCloud2 layouts (radet record field -> message field):
#:
#: - ``ars548``: the ``PointCloudDetection`` topic of the Continental ARS 548 RDI ROS 2 driver of the
#:   Service Robotics Lab, Universidad Pablo de Olavide (github.com/robotics-upo/ars548_ros,
#:   ars548_driver/src/ars548_driver.cpp and include/ars548_driver/ars548_data/detection_list.h, commit
#:   1e70b83 of 2026-01-08): float32 ``x y z`` from range, azimuth and elevation, ``v`` the detection's
#:   ``f_RangeRate`` (relative to the sensor), int8 ``RCS`` (dBsm), ``r``, ``azimuth``, ``elevation``. No
#:   state fields: the nuScenes state filters do not apply.
DRIVER_PRESETS: dict[str, dict[str, str]] = {
    "ars548": {"x": "x", "y": "y", "z": "z", "v_r_rel": "v", "rcs": "RCS"},
}


class FieldError(ValueError):
    """A message without a mapped field (one line naming it and the message's fields)."""


def presets() -> dict[str, Mapping[str, str]]:
    """Every named field layout: the registered datasets' radars and the drivers' layouts."""
    found: dict[str, Mapping[str, str]] = dict(DRIVER_PRESETS)
    for info in dataset_infos():
        if info.recording_fields:
            module, _, attribute = info.recording_fields.partition(":")
            found[info.name] = getattr(import_module(module), attribute)
    return found


def field_mapping(value: str | Mapping[str, str]) -> dict[str, str]:
    """The mapping radet record field -> message field of ``fields=`` (a preset name or a mapping).

    Raises:
        ConfigError: an unknown preset, an unknown record field, no position or no velocity.
    """
    if isinstance(value, str):
        known = presets()
        if value not in known:
            raise ConfigError(f"fields={value}: no such preset; presets: {sorted(known)} (or a mapping)")
        mapping = dict(known[value])
    else:
        mapping = {str(k): str(v) for k, v in value.items()}
    unknown = [k for k in mapping if k not in _ALLOWED]
    if unknown:
        raise ConfigError(f"fields: {unknown[0]!r} is not one of radet's record fields {list(_ALLOWED)}")
    needed = [k for k in ("x", "y", "rcs") if k not in mapping]
    has_vector = all(k in mapping for k in _VELOCITY_FIELDS)
    radial = [k for k in _RADIAL if k in mapping]
    if needed or not (has_vector or radial):
        missing = needed[0] if needed else "vx_comp, vy_comp, v_r or v_r_rel"
        raise ConfigError(f"fields={mapping} maps no {missing}")
    if has_vector + len(radial) > 1:
        raise ConfigError("fields: map one velocity: vx_comp and vy_comp, v_r, or v_r_rel")
    return mapping


def needs_sensor_velocity(mapping: Mapping[str, str]) -> bool:
    """Whether the layout's velocity is relative to the sensor (its own velocity must be added)."""
    return "v_r_rel" in mapping


def has_state_fields(mapping: Mapping[str, str]) -> bool:
    return all(k in mapping for k in STATE_FIELDS)


@lru_cache(maxsize=16)
def _record_dtype(states: tuple[tuple[str, str], ...]) -> np.dtype:
    """radet's record layout (one object per layout: the buffer checks a layout once, by identity)."""
    return np.dtype([(f, "<f8") for f in SWEEP_FIELDS] + list(states))


def sweep_records(
    records: np.ndarray, mapping: Mapping[str, str], sensor_velocity: np.ndarray | None = None
) -> np.ndarray:
    """A message's records as radet's: fields :data:`SWEEP_FIELDS` (float64) and the mapped state fields.

    Args:
        records: the message's points (its own fields).
        mapping: radet record field -> message field (:func:`field_mapping`).
        sensor_velocity: ``[3]`` the sensor's velocity over ground in its own frame (m/s), for ``v_r_rel``.

    Raises:
        FieldError: a mapped field the message does not have.
    """
    names = records.dtype.names or ()
    missing = [source for source in mapping.values() if source not in names]
    if missing:
        raise FieldError(f"no field {missing[0]!r} (the message's fields: {', '.join(names)}; check fields=)")
    states = [k for k in STATE_FIELDS if k in mapping]
    layout = _record_dtype(tuple((f, records.dtype[mapping[f]].str) for f in states))
    out = np.zeros(len(records), dtype=layout)
    for target in ("x", "y", "z", "rcs", *_VELOCITY_FIELDS):
        if target in mapping:
            out[target] = records[mapping[target]]
    radial_field = next((k for k in _RADIAL if k in mapping), None)
    if radial_field is not None:  # the vector along the line of sight whose radial component is v_r
        radius = np.maximum(np.hypot(out["x"], out["y"]), 1e-6)
        radial = records[mapping[radial_field]].astype(np.float64)
        if radial_field == "v_r_rel":  # what the sensor's own motion takes off the range rate, put back
            if sensor_velocity is None:
                raise ValueError("v_r_rel needs the sensor's velocity")
            position = np.stack([out["x"], out["y"], out["z"]], axis=1)
            line = position / np.maximum(np.linalg.norm(position, axis=1, keepdims=True), 1e-6)
            radial = radial + line @ np.asarray(sensor_velocity, dtype=np.float64)
        out["vx_comp"], out["vy_comp"] = radial * out["x"] / radius, radial * out["y"] / radius
    for name in states:
        out[name] = records[mapping[name]]
    return out
