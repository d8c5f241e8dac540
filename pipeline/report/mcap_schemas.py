"""The JSON Schemas of events.mcap's three channels, so that a viewer (or a validator) knows each message's shape.

- ``/collide/residual``: ``collide.WrenchStamped``, the JSON form of ROS 2's
  ``geometry_msgs/msg/WrenchStamped`` (N, N·m, in the sensor frame S);
- ``/collide/events``: ``collide.Event``, one record per event, shaped as
  Foxglove's events are (a start, an end, string metadata);
- ``/tf``: ``foxglove.FrameTransforms``, every link of the model (and the
  sensor frame) in the base frame, from the logged joints, so that a 3D panel
  draws the robot (its URDF layer) where the markers are;
- ``/collide/markers``: ``foxglove.SceneUpdate``, with Foxglove's published
  schema text itself (``foxglove/SceneUpdate.json``; collide draws spheres and
  lines, the other primitive lists are present and empty).
"""

from __future__ import annotations

import json
from pathlib import Path

TIME = {"type": "object", "title": "time", "required": ["sec", "nsec"],
        "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0,
                                                                           "maximum": 999999999}}}

def _xyz(title: str, keys: str = "xyz") -> dict:
    return {"type": "object", "title": title, "required": list(keys),
            "properties": {k: {"type": "number"} for k in keys}}


WRENCH_STAMPED = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "collide.WrenchStamped",
    "description": "The residual wrench (the estimated external wrench) at one sample, in the sensor frame S",
    "type": "object", "required": ["header", "wrench"],
    "properties": {
        "header": {"type": "object", "required": ["stamp", "frame_id"],
                   "properties": {"stamp": TIME, "frame_id": {"type": "string"}}},
        "wrench": {"type": "object", "required": ["force", "torque"],
                   "properties": {"force": _xyz("force (N)"), "torque": _xyz("torque about S's origin (N·m)")}},
    },
}

EVENT = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "collide.Event",
    "description": "One detected collision event: its span and what events.json says of it, as strings",
    "type": "object", "required": ["start", "end", "metadata"],
    "properties": {
        "start": TIME, "end": TIME,
        "metadata": {"type": "object", "additionalProperties": {"type": "string"},
                     "properties": {k: {"type": "string"} for k in
                                    ("id", "link", "case", "peak_force", "truth_id", "distance_error")}},
    },
}

# Foxglove's own schema texts, as it publishes them (foxglove/NOTICE.md): a viewer parses the arrays' items
SCENE_UPDATE = json.loads((Path(__file__).parent / "foxglove" / "SceneUpdate.json").read_text(encoding="utf-8"))
FRAME_TRANSFORMS = json.loads((Path(__file__).parent / "foxglove" / "FrameTransforms.json").read_text(
    encoding="utf-8"))
