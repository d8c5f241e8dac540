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
    sensor_range: Sequence[float] | None = None,
) -> RobotModel:
    """Load a URDF or a model file, with the sensor mount options every command takes.

    Args:
        path: ``.urdf`` or ``.toml`` / ``.json`` model file.
        sensor_pose: ``X Y Z ROLL PITCH YAW`` of the sensor in the base frame.
        sensor_mount: JSON side file with the same (see `load_sensor_mount`).
        sensor_sign: override the sign the sensor reports with (+1 or -1).
        sensor_range: the sensor's range per axis, ``FX FY FZ MX MY MZ`` (N, N·m), or one force and one
            moment limit ``F M`` for all three of each: a reading there is saturated.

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
        sensor = dataclasses.replace(model.sensor, T_B_S=SensorMount.from_pose(vals[:3], vals[3:]).T_B_S,
                                     stated=True)  # the pose alone moves
    elif sensor_mount is not None:  # its pose and sign; what else it does not state (its range...): the model's
        given = load_sensor_mount(sensor_mount)
        kept = ("range", "resolution", "counts", "mode")
        sensor = dataclasses.replace(given, **{k: getattr(model.sensor, k) for k in kept if getattr(given, k) is None})
    if sensor is not None:
        model = model.with_sensor(sensor)
    if sensor_sign is not None:
        if sensor_sign not in (1, -1):
            raise OptionError("sensor_sign", "+1 or -1")
        model = model.with_sensor(dataclasses.replace(model.sensor, sign=sensor_sign))
    if sensor_range is not None:
        model = model.with_sensor(dataclasses.replace(model.sensor, range=_range(sensor_range)))
    return model


def _range(values: Sequence[float]) -> tuple[float, ...]:
    """Six positive limits from six (fx..mz) or two (one force, one moment) numbers.

    Raises:
        OptionError: another count, or a limit that is not a positive finite number.
    """
    try:
        vals = [float(v) for v in values]
    except (TypeError, ValueError):
        raise OptionError("sensor_range", f"FX FY FZ MX MY MZ or F M (N, N·m), got {values!r}") from None
    if len(vals) == 2:
        vals = [vals[0]] * 3 + [vals[1]] * 3
    if len(vals) != 6 or not all(math.isfinite(v) and v > 0 for v in vals):
        raise OptionError("sensor_range", "six positive limits FX FY FZ MX MY MZ, or one force and one moment limit "
                          f"F M (N, N·m), got {' '.join(f'{v:g}' for v in vals)}")
    return tuple(vals)
