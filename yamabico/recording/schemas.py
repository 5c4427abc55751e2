"""The JSON schemas of the recorded messages: Foxglove's well-known ones and ours.

Foxglove's schemas (``foxglove.PoseInFrame``, ``foxglove.SceneUpdate``, ...) are written
here from their published definitions, with the fields and names those give, as JSON
Schema documents (``jsonschema`` schema encoding, ``json`` message encoding): Foxglove
recognises a channel by its schema's name and draws it in its 3D, log and plot panels.
Where no well-known schema fits (wheel speeds, the daemon's mode, operator events, the
plan's own document) the schema is ours, named ``yamabico.*``.

:data:`SCHEMAS` maps every schema name to its document; :func:`schema_bytes` gives the
bytes a recording or a live channel carries.
"""

from __future__ import annotations

import json
from typing import Any

__all__ = ["SCHEMAS", "schema_bytes"]

Schema = dict[str, Any]


def _obj(title: str, description: str, props: dict[str, Schema],
         required: list[str] | None = None) -> Schema:
    return {"title": title, "description": description, "type": "object",
            "properties": props, "required": list(props) if required is None else required}


def _num(description: str) -> Schema:
    return {"type": "number", "description": description}


def _int(description: str, minimum: int | None = 0) -> Schema:
    out: Schema = {"type": "integer", "description": description}
    if minimum is not None:
        out["minimum"] = minimum
    return out


def _str(description: str) -> Schema:
    return {"type": "string", "description": description}


def _bool(description: str) -> Schema:
    return {"type": "boolean", "description": description}


def _arr(items: Schema, description: str) -> Schema:
    return {"type": "array", "items": items, "description": description}


def _enum(title: str, description: str, values: list[tuple[str, int, str]]) -> Schema:
    return {"title": title, "description": description,
            "oneOf": [{"title": n, "const": v, "description": d} for n, v, d in values]}


def _time(description: str) -> Schema:
    return {"type": "object", "title": "time", "description": description, "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}


def _vector3(description: str) -> Schema:
    return _obj("foxglove.Vector3", description, {
        "x": _num("x coordinate length"), "y": _num("y coordinate length"),
        "z": _num("z coordinate length")})


def _point3(description: str) -> Schema:
    return _obj("foxglove.Point3", description, {
        "x": _num("x coordinate position"), "y": _num("y coordinate position"),
        "z": _num("z coordinate position")})


def _quaternion(description: str) -> Schema:
    return _obj("foxglove.Quaternion", description, {
        "x": _num("x value"), "y": _num("y value"), "z": _num("z value"),
        "w": _num("w value")})


def _pose(description: str) -> Schema:
    return _obj("foxglove.Pose", description, {
        "position": _vector3("Point denoting position in 3D space"),
        "orientation": _quaternion("Quaternion denoting orientation in 3D space")})


def _color(description: str) -> Schema:
    return _obj("foxglove.Color", description, {
        "r": _num("Red value between 0 and 1"), "g": _num("Green value between 0 and 1"),
        "b": _num("Blue value between 0 and 1"), "a": _num("Alpha value between 0 and 1")})


def _frame_transform() -> Schema:
    return _obj("foxglove.FrameTransform",
                "A transform between two reference frames in 3D space", {
                    "timestamp": _time("Timestamp of transform"),
                    "parent_frame_id": _str("Name of the parent frame"),
                    "child_frame_id": _str("Name of the child frame"),
                    "translation": _vector3("Translation component of the transform"),
                    "rotation": _quaternion("Rotation component of the transform")})


def _line_primitive() -> Schema:
    return _obj("foxglove.LinePrimitive",
                "A primitive representing a series of points connected by lines", {
                    "type": _enum("foxglove.LineType", "Drawing primitive to use for lines", [
                        ("LINE_STRIP", 0, "Connected line segments: 0-1, 1-2, ..., (n-1)-n"),
                        ("LINE_LOOP", 1, "Closed polygon: 0-1, 1-2, ..., (n-1)-n, n-0"),
                        ("LINE_LIST", 2, "Individual line segments: 0-1, 2-3, 4-5, ...")]),
                    "pose": _pose("Origin of lines relative to reference frame"),
                    "thickness": _num("Line thickness"),
                    "scale_invariant": _bool("Whether thickness is in screen pixels (true) "
                                             "or in world coordinates (false)"),
                    "points": _arr(_point3("A point representing a position in 3D space"),
                                   "Points along the line"),
                    "color": _color("Solid color to use for the whole line"),
                    "colors": _arr(_color("A color in RGBA format"), "Per-point colors"),
                    "indices": _arr({"type": "integer", "minimum": 0},
                                    "Indices into the points and colors attribute arrays")})


def _sphere_primitive() -> Schema:
    return _obj("foxglove.SpherePrimitive", "A primitive representing a sphere or ellipsoid", {
        "pose": _pose("Position of the center of the sphere and orientation of the sphere"),
        "size": _vector3("Size (diameter) of the sphere along each axis"),
        "color": _color("Color of the sphere")})


def _arrow_primitive() -> Schema:
    return _obj("foxglove.ArrowPrimitive", "A primitive representing an arrow", {
        "pose": _pose("Position of the arrow's tail and orientation of the arrow"),
        "shaft_length": _num("Length of the arrow shaft"),
        "shaft_diameter": _num("Diameter of the arrow shaft"),
        "head_length": _num("Length of the arrow head"),
        "head_diameter": _num("Diameter of the arrow head"),
        "color": _color("Color of the arrow")})


def _text_primitive() -> Schema:
    return _obj("foxglove.TextPrimitive", "A primitive representing a text label", {
        "pose": _pose("Position of the center of the text box and orientation of the text"),
        "billboard": _bool("Whether the text always faces the camera"),
        "font_size": _num("Font size (height of one line of text)"),
        "scale_invariant": _bool("Whether font_size is in screen pixels"),
        "color": _color("Color of the text"),
        "text": _str("Text")})


def _scene_entity() -> Schema:
    kv = _obj("foxglove.KeyValuePair", "A key with its associated value",
              {"key": _str("Key"), "value": _str("Value")})
    return _obj("foxglove.SceneEntity", "A visual element in a 3D scene", {
        "timestamp": _time("Timestamp of the entity"),
        "frame_id": _str("Frame of reference"),
        "id": _str("Identifier for the entity; replaces any prior entity with the same id"),
        "lifetime": {"type": "object", "title": "duration",
                     "description": "Length of time after which the entity is removed "
                                    "(zero: until replaced or deleted)",
                     "properties": {"sec": {"type": "integer"},
                                    "nsec": {"type": "integer", "minimum": 0,
                                             "maximum": 999_999_999}}},
        "frame_locked": _bool("Whether the entity follows its frame as it moves"),
        "metadata": _arr(kv, "Additional user-provided metadata associated with the entity"),
        "arrows": _arr(_arrow_primitive(), "Arrow primitives"),
        "cubes": _arr({"type": "object"}, "Cube primitives"),
        "spheres": _arr(_sphere_primitive(), "Sphere primitives"),
        "cylinders": _arr({"type": "object"}, "Cylinder primitives"),
        "lines": _arr(_line_primitive(), "Line primitives"),
        "triangles": _arr({"type": "object"}, "Triangle list primitives"),
        "texts": _arr(_text_primitive(), "Text primitives"),
        "models": _arr({"type": "object"}, "Model primitives"),
    })


def _scene_update() -> Schema:
    deletion = _obj("foxglove.SceneEntityDeletion",
                    "Command to remove previously published entities", {
                        "timestamp": _time("Only matching entities earlier than this "
                                           "timestamp are deleted"),
                        "type": _enum("foxglove.SceneEntityDeletionType",
                                      "Type of deletion action to perform", [
                                          ("MATCHING_ID", 0, "Delete the entity with `id`"),
                                          ("ALL", 1, "Delete all entities on the topic")]),
                        "id": _str("Identifier which must match if type is MATCHING_ID")})
    return _obj("foxglove.SceneUpdate", "An update to the entities displayed in a 3D scene", {
        "deletions": _arr(deletion, "Scene entities to delete"),
        "entities": _arr(_scene_entity(), "Scene entities to add or replace")})


def _pose_in_frame() -> Schema:
    return _obj("foxglove.PoseInFrame", "A timestamped pose for an object or reference frame "
                "in 3D space", {
                    "timestamp": _time("Timestamp of pose"),
                    "frame_id": _str("Frame of reference for pose position and orientation"),
                    "pose": _pose("Pose in 3D space")})


def _poses_in_frame() -> Schema:
    return _obj("foxglove.PosesInFrame", "An array of timestamped poses for an object or "
                "reference frame in 3D space", {
                    "timestamp": _time("Timestamp of pose"),
                    "frame_id": _str("Frame of reference for pose position and orientation"),
                    "poses": _arr(_pose("A position and orientation for an object or "
                                        "reference frame in 3D space"), "Poses in 3D space")})


def _laser_scan() -> Schema:
    return _obj("foxglove.LaserScan", "A single scan from a planar laser range-finder", {
        "timestamp": _time("Timestamp of scan"),
        "frame_id": _str("Frame of reference"),
        "pose": _pose("Origin of scan relative to frame of reference"),
        "start_angle": _num("Bearing of first point, in radians"),
        "end_angle": _num("Bearing of last point, in radians"),
        "ranges": _arr({"type": "number"}, "Distance of detections from origin"),
        "intensities": _arr({"type": "number"}, "Intensity of detections")})


def _log() -> Schema:
    return _obj("foxglove.Log", "A log message", {
        "timestamp": _time("Timestamp of log message"),
        "level": _enum("foxglove.LogLevel", "Log level", [
            ("UNKNOWN", 0, "Unknown log level"), ("DEBUG", 1, "Debug log level"),
            ("INFO", 2, "Info log level"), ("WARNING", 3, "Warning log level"),
            ("ERROR", 4, "Error log level"), ("FATAL", 5, "Fatal log level")]),
        "message": _str("Log message"),
        "name": _str("Process or node name"),
        "file": _str("Filename"),
        "line": _int("Line number in the file")})


def _frame_transforms() -> Schema:
    return _obj("foxglove.FrameTransforms", "An array of FrameTransform messages",
                {"transforms": _arr(_frame_transform(), "Array of transforms")})


_MONO = _num("The daemon's clock (monotonic on a robot, virtual in a simulation) [s]")


def _ours() -> dict[str, Schema]:
    wheel = _obj("yamabico.WheelPair", "Tread speeds of both wheels [m/s]", {
        "left": _num("Left wheel [m/s]"), "right": _num("Right wheel [m/s]")})
    nullable = {"type": ["number", "null"]}
    return {
        "yamabico.Cycle": _obj("yamabico.Cycle", "One cycle of the control loop", {
            "cycle": _int("Index of the cycle since the loop started"),
            "monotonic": _MONO,
            "mode": _str("The daemon's mode")}),
        "yamabico.Wheels": _obj(
            "yamabico.Wheels", "Wheel commands and feedback of one cycle, and the motion "
            "they make (8.1, 8.2)", {
                "monotonic": _MONO,
                "command": wheel, "feedback": wheel,
                "v_command": _num("Commanded speed (v_l + v_r) / 2 [m/s]"),
                "v_feedback": _num("Measured speed [m/s]"),
                "kappa_command": {**nullable, "description": "Commanded curvature "
                                  "(v_r - v_l) / (2 W v) [1/m]; null below 1 cm/s"},
                "kappa_feedback": {**nullable, "description": "Measured curvature [1/m]; "
                                   "null below 1 cm/s"}}),
        "yamabico.Mode": _obj("yamabico.Mode", "The daemon's mode and why it entered it", {
            "monotonic": _MONO, "mode": _str("Mode"), "reason": _str("Why")}),
        "yamabico.Correction": _obj("yamabico.Correction", "A sonar correction of the "
                                    "estimate", {
                                        "monotonic": _MONO, "dx": _num("[m]"),
                                        "dy": _num("[m]"), "dtheta": _num("[rad]")}),
        "yamabico.OperatorEvent": _obj(
            "yamabico.OperatorEvent", "A request over the operator link and its answer", {
                "monotonic": _MONO, "request": _str("Request type"),
                "detail": _str("Its arguments"), "accepted": _bool("ACKed"),
                "answer": _str("The NACK's reason, empty for an ACK"),
                "authenticated": _bool("The frame's MAC was valid")}),
        "yamabico.PlanDocument": {
            "title": "yamabico.PlanDocument", "type": "object",
            "description": "The plan followed, as planner.query.plan_json documents it "
                           "(without its samples), with the daemon's clock when adopted",
            "properties": {"monotonic": _MONO, "plan": {"type": "object"}},
            "required": ["monotonic", "plan"]},
    }


SCHEMAS: dict[str, Schema] = {
    s["title"]: s for s in (
        _scene_update(), _pose_in_frame(), _poses_in_frame(), _frame_transforms(),
        _laser_scan(), _log(),
    )
} | _ours()


def schema_bytes(name: str) -> bytes:
    """The schema ``name`` as the UTF-8 JSON a channel carries.

    Raises
    ------
    KeyError
        For a name not in :data:`SCHEMAS`.
    """
    return json.dumps(SCHEMAS[name], separators=(",", ":")).encode()
