"""Any map a user names: a map file, a bundled map, or a ROS ``map_server`` YAML.

:func:`open_map` is what every command's ``--map`` reads: a ``.yaml``/``.yml`` file is a
ROS map imported on the spot with :class:`ImportSettings` (the options of ``yamabico map
import``), anything else a Yamabico map file (JSON) or a bundled map's name. The same
source with the same settings always gives the same map, so a net built from it matches
it again.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

from planner.errors import MapError
from planner.world.maps import MapData, load_map
from planner.world.ros_import import RosImport, import_ros_map_report

#: Suffixes read as ROS ``map_server`` YAML files.
ROS_SUFFIXES = (".yaml", ".yml")
#: Suffixes of images, which need their YAML (resolution, origin) to be a map.
_IMAGE_SUFFIXES = (".pgm", ".png", ".bmp", ".tif", ".tiff", ".jpg", ".jpeg", ".gif")


@dataclass(frozen=True)
class ImportSettings:
    """How a ROS map is turned into a map (:func:`planner.world.import_ros_map_report`).

    Parameters
    ----------
    unknown_is_free
        Count unknown cells as free (default: occupied, the safe reading).
    min_speck_area
        Occupied specks and free pockets below this area are dropped [m^2].
    cell_size
        Vectorise square cells of this side [m] (a multiple of the map's resolution);
        ``None``: the map's own cells.
    close_gaps
        Fill free slits narrower than this [m]; 0 closes nothing.
    """

    unknown_is_free: bool = False
    min_speck_area: float = 0.05
    cell_size: float | None = None
    close_gaps: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.min_speck_area) and self.min_speck_area >= 0.0):
            raise ValueError(f"min_speck_area must be >= 0, got {self.min_speck_area}")
        if self.cell_size is not None and not (
            math.isfinite(self.cell_size) and self.cell_size > 0.0
        ):
            raise ValueError(f"cell_size must be positive, got {self.cell_size}")
        if not (math.isfinite(self.close_gaps) and self.close_gaps >= 0.0):
            raise ValueError(f"close_gaps must be >= 0, got {self.close_gaps}")


def is_ros_map(source: str | os.PathLike[str]) -> bool:
    """Whether ``source`` names a ROS ``map_server`` YAML file (by its suffix)."""
    return Path(source).suffix.lower() in ROS_SUFFIXES


def import_ros(
    source: str | os.PathLike[str], settings: ImportSettings | None = None
) -> RosImport:
    """Import the ROS map ``source`` with ``settings`` (default :class:`ImportSettings`)."""
    s = settings if settings is not None else ImportSettings()
    return import_ros_map_report(
        source,
        unknown_is_free=s.unknown_is_free,
        min_speck_area=s.min_speck_area,
        cell_size=s.cell_size,
        close_gaps=s.close_gaps,
    )


def open_map(
    source: str | os.PathLike[str], settings: ImportSettings | None = None
) -> MapData:
    """The map ``source`` names: a ROS YAML (imported), a map file or a bundled map.

    Parameters
    ----------
    source
        ``willow.yaml`` (a ROS ``map_server`` map, its largest free region), ``lab.json``
        (a map file) or ``office`` (a bundled map's name).
    settings
        How a ROS map is imported; ignored for map files.

    Raises
    ------
    MapError
        Naming the file and the reason (for an image: that its YAML is the map).
    """
    if is_ros_map(source):
        return import_ros(source, settings).map_data
    if Path(source).suffix.lower() in _IMAGE_SUFFIXES:
        raise MapError(
            "an image is not a map by itself: give the map_server YAML that names it "
            "(it holds the resolution and the origin)",
            source=str(source),
        )
    return load_map(source)


__all__ = ["ROS_SUFFIXES", "ImportSettings", "import_ros", "is_ros_map", "open_map"]
