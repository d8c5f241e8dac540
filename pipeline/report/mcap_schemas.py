"""The JSON Schemas of events.mcap's three channels, so that a viewer (or a validator) knows each message's shape.

- ``/collide/residual``: ``collide.WrenchStamped``, the JSON form of ROS 2's
  ``geometry_msgs/msg/WrenchStamped`` (N, N·m, in the sensor frame S);
- ``/collide/events``: ``collide.Event``, one record per event: its start, end
  and figures (numbers as numbers);
- ``/tf``, ``/collide/robot``, ``/collide/markers``, ``/collide/log``:
  ``foxglove.FrameTransforms``, ``foxglove.SceneUpdate`` and ``foxglove.Log``
  with Foxglove's published schema texts themselves (``foxglove/*.json``).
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
    "description": "One detected collision event: its span and what events.json says of it (absent values left "
                   "out)",
    "type": "object", "required": ["start", "end", "metadata"],
    "properties": {
        "start": TIME, "end": TIME,
        "metadata": {"type": "object", "required": ["id"], "additionalProperties": False,
                     "properties": {
                         **{k: {"type": "string"} for k in ("id", "link", "case", "truth_id")},
                         "peak_force": {"type": "number", "description": "N"},
                         "distance_error": {"type": "number", "description": "m, against the truth"},
                         "uncertainty_m": {"type": "number", "description": "1σ position spread, m"},
                         "saturated": {"type": "boolean"}}},
    },
}

# Foxglove's own schema texts, as it publishes them (foxglove/NOTICE.md): a viewer parses the arrays' items
def _published(name: str) -> dict:
    return json.loads((Path(__file__).parent / "foxglove" / f"{name}.json").read_text(encoding="utf-8"))


SCENE_UPDATE = _published("SceneUpdate")
FRAME_TRANSFORMS = _published("FrameTransforms")
LOG = _published("Log")
