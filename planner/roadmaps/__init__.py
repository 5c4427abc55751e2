"""The roadmaps layer: the global layer and local smoothing (thesis III and V).

A spine net (III.D) is made by the sensor-oriented (:mod:`.sensor`) or the freeway
(:mod:`.freeway`) method; its junctions and directed turns (:mod:`.junctions`) are
smoothed by cubic spirals or sub-spiral sequences (:mod:`.smoothing`, V.D) or removed
with a reason; the survivors make the :class:`SmoothNet` every smooth path is a walk
through, with its sonar coverage for the cost 8.6. The visibility net (III.B, V.B) and the
nominal configuration net (III.C, V.C) are alternatives expressed in the same types.
:func:`build_smooth_net` dispatches on the method table :data:`NET_METHODS`;
:func:`save_net` / :func:`load_net` keep a net on disk. Derivations: ``docs/roadmaps.md``.
"""

from planner.roadmaps.coverage import (
    sonar_coverage,
)
from planner.roadmaps.freeway import (
    DEFAULT_MAX_GAP,
    Candidates,
    Facing,
    FreewayPiece,
    freeway_pieces,
    freeway_spines,
    merge_pieces,
)
from planner.roadmaps.junctions import (
    METHODS,
    build_spine_net,
)
from planner.roadmaps.methods import (
    NET_METHODS,
    NetMethod,
    build_smooth_net,
)
from planner.roadmaps.netfile import (
    NET_VERSION,
    NetFileError,
    NetMismatchError,
    load_net,
    net_to_json,
    save_net,
)
from planner.roadmaps.nominal import (
    MIN_REACH,
    DroppedGate,
    EdgeSpirals,
    GateKind,
    GateLink,
    MinimumGate,
    NominalConfig,
    NominalGraph,
    NominalRemoval,
    NominalSpineNet,
    build_nominal_spine_net,
    edge_spirals,
    nominal_configurations,
    nominal_graph,
    nominal_net,
    nominal_spine_net,
    smooth_nominal,
    split_general,
)
from planner.roadmaps.sensor import (
    Span,
    sensor_oriented_spines,
)
from planner.roadmaps.smoothing import (
    RemovalReason,
    RemovedTurn,
    SmoothingMethod,
    SmoothingResult,
    SmoothTurn,
    smooth_net,
    smooth_turn,
)
from planner.roadmaps.smoothnet import (
    EdgeKind,
    NetStats,
    Removal,
    SmoothedTurn,
    SmoothNet,
    finish_net,
    map_digest,
)
from planner.roadmaps.spinenet import (
    DirectedSpine,
    Junction,
    Spine,
    SpineKind,
    SpineNet,
    Turn,
    directed_heading,
    directed_param,
    directed_pose,
)
from planner.roadmaps.turnshapes import (
    ScaledShape,
    TurnFrame,
    br1_shape,
    br2_shape,
    radius_bounds,
    subspiral_shape,
    turn_frame,
)
from planner.roadmaps.visibility import (
    CircularVertex,
    TangentEdge,
    VisibilityGeometry,
    VisibilityNet,
    VisibilityRemovalReason,
    circular_vertices,
    visibility_geometry,
    visibility_graph,
    visibility_spine_net,
)
from planner.roadmaps.visibility_smoothing import (
    smooth_visibility,
    visibility_net,
)
from planner.roadmaps.voronoi import (
    ArcKind,
    VoronoiArc,
    VoronoiGraph,
    voronoi_graph,
)

__all__ = [
    "DEFAULT_MAX_GAP",
    "METHODS",
    "MIN_REACH",
    "NET_METHODS",
    "NET_VERSION",
    "ArcKind",
    "Candidates",
    "CircularVertex",
    "DirectedSpine",
    "DroppedGate",
    "EdgeKind",
    "EdgeSpirals",
    "Facing",
    "FreewayPiece",
    "GateKind",
    "GateLink",
    "Junction",
    "MinimumGate",
    "NetFileError",
    "NetMethod",
    "NetMismatchError",
    "NetStats",
    "NominalConfig",
    "NominalGraph",
    "NominalRemoval",
    "NominalSpineNet",
    "Removal",
    "RemovalReason",
    "RemovedTurn",
    "ScaledShape",
    "SmoothNet",
    "SmoothTurn",
    "SmoothedTurn",
    "SmoothingMethod",
    "SmoothingResult",
    "Span",
    "Spine",
    "SpineKind",
    "SpineNet",
    "TangentEdge",
    "Turn",
    "TurnFrame",
    "VisibilityGeometry",
    "VisibilityNet",
    "VisibilityRemovalReason",
    "VoronoiArc",
    "VoronoiGraph",
    "br1_shape",
    "br2_shape",
    "build_nominal_spine_net",
    "build_smooth_net",
    "build_spine_net",
    "circular_vertices",
    "directed_heading",
    "directed_param",
    "directed_pose",
    "edge_spirals",
    "finish_net",
    "freeway_pieces",
    "freeway_spines",
    "load_net",
    "map_digest",
    "merge_pieces",
    "net_to_json",
    "nominal_configurations",
    "nominal_graph",
    "nominal_net",
    "nominal_spine_net",
    "radius_bounds",
    "save_net",
    "sensor_oriented_spines",
    "smooth_net",
    "smooth_nominal",
    "smooth_turn",
    "smooth_visibility",
    "sonar_coverage",
    "split_general",
    "subspiral_shape",
    "turn_frame",
    "visibility_geometry",
    "visibility_graph",
    "visibility_net",
    "visibility_spine_net",
    "voronoi_graph",
]
