"""The JSON Schemas of events.mcap's three channels, so that a viewer (or a validator) knows each message's shape.

- ``/collide/residual``: ``collide.WrenchStamped``, the JSON form of ROS 2's
  ``geometry_msgs/msg/WrenchStamped`` (N, N·m, in the sensor frame S);
- ``/collide/events``: ``collide.Event``, one record per event, shaped as
  Foxglove's events are (a start, an end, string metadata);
- ``/collide/markers``: ``foxglove.SceneUpdate``, following Foxglove's
  published schema (the primitives collide draws: spheres and lines; the
  other primitive lists are present and empty).
"""

from __future__ import annotations

TIME = {"type": "object", "title": "time", "required": ["sec", "nsec"],
        "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0,
                                                                           "maximum": 999999999}}}
DURATION = {"type": "object", "title": "duration", "required": ["sec", "nsec"],
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0,
                                                                 "maximum": 999999999}}}


def _xyz(title: str, keys: str = "xyz") -> dict:
    return {"type": "object", "title": title, "required": list(keys),
            "properties": {k: {"type": "number"} for k in keys}}


VECTOR3 = _xyz("foxglove.Vector3")
POINT3 = _xyz("foxglove.Point3")
QUATERNION = _xyz("foxglove.Quaternion", "xyzw")
POSE = {"type": "object", "title": "foxglove.Pose", "required": ["position", "orientation"],
        "properties": {"position": VECTOR3, "orientation": QUATERNION}}
COLOR = {"type": "object", "title": "foxglove.Color", "required": ["r", "g", "b", "a"],
         "properties": {c: {"type": "number", "minimum": 0, "maximum": 1} for c in "rgba"}}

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

SPHERE = {"type": "object", "title": "foxglove.SpherePrimitive", "required": ["pose", "size", "color"],
          "properties": {"pose": POSE, "size": VECTOR3, "color": COLOR}}
LINE = {"type": "object", "title": "foxglove.LinePrimitive",
        "required": ["type", "pose", "thickness", "scale_invariant", "points", "color", "colors", "indices"],
        "properties": {"type": {"type": "integer", "enum": [0, 1, 2],
                                "description": "0 line strip, 1 line loop, 2 line list"},
                       "pose": POSE, "thickness": {"type": "number"}, "scale_invariant": {"type": "boolean"},
                       "points": {"type": "array", "items": POINT3}, "color": COLOR,
                       "colors": {"type": "array", "items": COLOR},
                       "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}}}}
ENTITY = {
    "type": "object", "title": "foxglove.SceneEntity",
    "required": ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows", "cubes",
                 "spheres", "cylinders", "lines", "triangles", "texts", "models"],
    "properties": {
        "timestamp": TIME, "frame_id": {"type": "string"}, "id": {"type": "string"}, "lifetime": DURATION,
        "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array", "items": {"type": "object", "required": ["key", "value"],
                                                "properties": {"key": {"type": "string"},
                                                               "value": {"type": "string"}}}},
        "spheres": {"type": "array", "items": SPHERE}, "lines": {"type": "array", "items": LINE},
        **{k: {"type": "array"} for k in ("arrows", "cubes", "cylinders", "triangles", "texts", "models")},
    },
}
SCENE_UPDATE = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "foxglove.SceneUpdate",
    "description": "An update to the entities of a 3D scene (Foxglove's published schema; the parts collide uses)",
    "type": "object", "required": ["deletions", "entities"],
    "properties": {
        "deletions": {"type": "array", "items": {"type": "object", "required": ["timestamp", "type", "id"],
                                                 "properties": {"timestamp": TIME,
                                                                "type": {"type": "integer", "enum": [0, 1]},
                                                                "id": {"type": "string"}}}},
        "entities": {"type": "array", "items": ENTITY},
    },
}
