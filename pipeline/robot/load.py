"""`load_model`: a URDF or a model file by its extension, with the sensor options every command takes."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path

from ..base.errors import ModelError, OptionError
from .model import RobotModel, SensorMount
from .modelfile import load_model_file, load_sensor_mount
from .urdf import load_urdf


def load_model(
    path: str | Path,
    sensor_pose: Sequence[float] | None = None,
    sensor_mount: str | Path | None = None,
    sensor_sign: int | None = None,
) -> RobotModel:
    """Load a URDF or a model file, with the sensor mount options every command takes.

    Args:
        path: ``.urdf`` or ``.toml`` / ``.json`` model file.
        sensor_pose: ``X Y Z ROLL PITCH YAW`` of the sensor in the base frame.
        sensor_mount: JSON side file with the same (see `load_sensor_mount`).
        sensor_sign: override the sign the sensor reports with (+1 or -1).

    Raises:
        ModelError: the file or the options are unusable.
    """
    path = Path(path)
    if not path.is_file():
        raise ModelError(path, "", "a URDF (.urdf) or model file (.toml, .json); there is none by that name "
                         "(not found)")
    if sensor_pose is not None and sensor_mount is not None:
        raise OptionError("sensor_pose", "either `sensor_pose` or `sensor_mount`, not both")
    suffix = path.suffix.lower()
    if suffix in (".urdf", ".xml"):
        model = load_urdf(path)
    elif suffix in (".toml", ".json"):
        model = load_model_file(path)
    elif suffix == ".xacro":
        raise ModelError(path, "", "plain URDF: expand the xacro first (xacro robot.urdf.xacro > robot.urdf)")
    else:
        raise ModelError(path, "", "a model ending in .urdf, .toml or .json")
    sensor = None
    if sensor_pose is not None:
        vals = list(sensor_pose)
        if len(vals) != 6 or not all(math.isfinite(v) for v in vals) or max(map(abs, vals[:3])) > 100.0 \
                or max(map(abs, vals[3:])) > 100.0:
            raise OptionError("sensor_pose", "six numbers x y z roll pitch yaw: a position within 100 m of "
                              "the base, angles in rad (at most 100 in size)")
        sensor = dataclasses.replace(SensorMount.from_pose(vals[:3], vals[3:], model.sensor.sign, model.sensor.range),
                                     mode=model.sensor.mode)  # the pose alone moves
    elif sensor_mount is not None:
        sensor = load_sensor_mount(sensor_mount)
    if sensor is not None:
        model = model.with_sensor(sensor)
    if sensor_sign is not None:
        if sensor_sign not in (1, -1):
            raise OptionError("sensor_sign", "+1 or -1")
        model = model.with_sensor(dataclasses.replace(model.sensor, sign=sensor_sign))
    return model
