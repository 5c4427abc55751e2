"""The world layer: maps, the world's exact wall queries, ROS import, synthetic offices.

A world (thesis I.B) is one rectilinear boundary with rectilinear obstacles inside it;
free space is inside the boundary and outside every obstacle, walls included.
:func:`load_map` reads a map file, :class:`World` answers the exact distance, clearance,
crossing and ray questions of every upper layer, :func:`import_ros_map` turns a ROS
``map_server`` occupancy grid into a map, and :func:`synthetic_office` makes seeded
offices for tests and benchmarks. The derivations are in ``docs/world.md``.
"""

from planner.world.grid import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    Ring,
    classify_cells,
    close_pinches,
    close_slits,
    coarsen_grid,
    label_components,
    trace_rings,
)
from planner.world.maps import (
    AXIS_TOL,
    Bounds,
    MapData,
    MapWarning,
    Obstacle,
    PolygonLike,
    bundled_maps,
    check_robot_fits,
    load_map,
    map_from_polygons,
    parse_map,
    ring_area,
    save_map,
)
from planner.world.model import (
    NearestWall,
    RayHits,
    Walls,
    World,
)
from planner.world.office import (
    office_layout,
    office_map,
)
from planner.world.ros_import import (
    GridVectorization,
    RosImport,
    cell_factor,
    closing_width,
    import_ros_map,
    import_ros_map_report,
    vectorize_grid,
)
from planner.world.rosfiles import (
    PgmImage,
    RosMapYaml,
    read_map_yaml,
    read_pgm,
)
from planner.world.synthetic import (
    AISLE,
    CABINET,
    DESK,
    DOOR_MARGIN,
    FRONT_CLEAR,
    FURNITURE_GAP,
    GRID,
    Door,
    OfficeLayout,
    Rect,
    Room,
    synthetic_office,
    synthetic_office_layout,
)

__all__ = [
    "AISLE",
    "AXIS_TOL",
    "CABINET",
    "DESK",
    "DOOR_MARGIN",
    "FREE",
    "FRONT_CLEAR",
    "FURNITURE_GAP",
    "GRID",
    "OCCUPIED",
    "UNKNOWN",
    "Bounds",
    "Door",
    "GridVectorization",
    "MapData",
    "MapWarning",
    "NearestWall",
    "Obstacle",
    "OfficeLayout",
    "PgmImage",
    "PolygonLike",
    "RayHits",
    "Rect",
    "Ring",
    "Room",
    "RosImport",
    "RosMapYaml",
    "Walls",
    "World",
    "bundled_maps",
    "cell_factor",
    "check_robot_fits",
    "classify_cells",
    "close_pinches",
    "close_slits",
    "closing_width",
    "coarsen_grid",
    "import_ros_map",
    "import_ros_map_report",
    "label_components",
    "load_map",
    "map_from_polygons",
    "office_layout",
    "office_map",
    "parse_map",
    "read_map_yaml",
    "read_pgm",
    "ring_area",
    "save_map",
    "synthetic_office",
    "synthetic_office_layout",
    "trace_rings",
    "vectorize_grid",
]
