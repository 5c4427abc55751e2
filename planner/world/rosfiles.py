"""The files of a ROS ``map_server`` map: the YAML description and its image.

:func:`read_map_yaml` reads and checks the YAML (resolution, origin, thresholds, mode,
negate) and :func:`read_image` the image it names: PGM (P2 or P5, 8 or 16 bits) with our
own reader, which keeps every grey level exactly for any maxval and names the row and
column of a bad pixel, and every other format (PNG, BMP, TIFF, ...) with Pillow. Every
refusal names the file, the field and the reason.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray

from planner.errors import MapError
from planner.geometry import Pose
from planner.world.maps import MAX_COORDINATE

_MODES = ("trinary", "scale", "raw")


_DEFAULT_OCCUPIED_THRESH = 0.65


_DEFAULT_FREE_THRESH = 0.196


# Largest error of a yaw [rad] still read as a multiple of 90 degrees: YAML files in the
# wild hold values such as 1.5708; 1e-4 rad displaces a corner 50 m away by 5 mm, far
# below any resolution in use.
_YAW_TOLERANCE = 1e-4


@dataclass(frozen=True)
class RosMapYaml:
    """The content of a ``map_server`` YAML file, checked.

    Parameters
    ----------
    source
        The YAML file.
    image
        The image file actually used (after the fall-back described in
        :func:`read_map_yaml`).
    resolution
        Side of a cell [m].
    origin
        World pose of the lower-left corner of the lower-left cell ([m], [m], [rad]); its
        yaw is a multiple of pi/2, snapped exactly.
    quarter_turns
        ``round(yaw / (pi/2)) mod 4``: the grid's rotation in the world.
    negate
        Whether white means occupied.
    occupied_thresh, free_thresh
        Probability thresholds of ``map_server`` (no unit).
    mode
        ``"trinary"``, ``"scale"`` or ``"raw"``.
    notes
        What was assumed or repaired while reading, in words.
    """

    source: Path
    image: Path
    resolution: float
    origin: Pose
    quarter_turns: int
    negate: bool
    occupied_thresh: float
    free_thresh: float
    mode: str
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class PgmImage:
    """A grey-scale image, as a PGM file holds it.

    Parameters
    ----------
    pixels
        ``(H, W)`` array of grey levels, row 0 at the top, ``0 <= value <= maxval``.
    maxval
        The white level (255 for 8-bit files, up to 65535; a colour image read by
        :func:`read_image` holds the sum of its three colour channels, up to 765).
    notes
        Oddities of the file that did not stop the reading.
    """

    pixels: NDArray[np.uint16]
    maxval: int
    notes: tuple[str, ...] = ()


def _show(value: object) -> str:
    """``repr(value)`` cut to one short line (a file may hold anything)."""
    try:
        text = repr(value)
    except (ValueError, RecursionError):  # an integer of thousands of digits, deep lists
        return f"a {type(value).__name__} too large to show"
    return text if len(text) <= 40 else f"{text[:30]}... ({len(text)} characters)"


def _number(doc: dict[str, Any], key: str, source: Path) -> float:
    value = doc[key]
    # bool is an int to Python, but "resolution: true" is a mistake, not 1.0
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MapError(f"field '{key}' must be a number, got {_show(value)}",
                       source=str(source))
    try:
        x = float(value)
    except OverflowError:  # an integer of hundreds of digits
        x = math.inf
    if not math.isfinite(x):
        raise MapError(f"field '{key}' must be finite, got {_show(value)}", source=str(source))
    return x


def read_map_yaml(path: str | os.PathLike[str]) -> RosMapYaml:
    """Read and check a ``map_server`` YAML file.

    Parameters
    ----------
    path
        The YAML file.

    Returns
    -------
    RosMapYaml
        Its content. ``image`` is resolved against the YAML's folder; an absolute image
        path that does not exist (the author's machine) falls back to the file of the same
        name beside the YAML, which is recorded in ``notes``. Missing ``negate``,
        ``occupied_thresh`` or ``free_thresh`` take ``map_server``'s usual values (0, 0.65,
        0.196), also with a note.

    Raises
    ------
    MapError
        The file is missing or unreadable, is not YAML, lacks ``image``, ``resolution`` or
        ``origin``, has a field of the wrong type or range, or a yaw that is not a
        multiple of 90 degrees.
    """
    source = Path(path)
    src = str(source)
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapError("file not found", source=src) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"cannot read the file ({exc})", source=src) from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise MapError(f"not valid YAML{where}: {problem}", source=src) from None
    except RecursionError:
        raise MapError("not valid YAML: nested too deeply", source=src) from None
    if not isinstance(doc, dict):
        raise MapError("not a map_server YAML file (expected a mapping of fields)", source=src)
    notes: list[str] = []
    for key in ("image", "resolution", "origin"):
        if key not in doc:
            raise MapError(f"required field '{key}' is missing", source=src)

    resolution = _number(doc, "resolution", source)
    if not 0.0 < resolution <= MAX_RESOLUTION:
        raise MapError(f"field 'resolution' must be positive and at most "
                       f"{MAX_RESOLUTION:g} m, got {resolution}", source=src)

    origin = doc["origin"]
    if not isinstance(origin, list) or len(origin) not in (2, 3):
        raise MapError(f"field 'origin' must be a list [x, y, yaw], got {_show(origin)}",
                       source=src)
    coords = {f"origin[{k}]": v for k, v in enumerate(origin)}
    ox = _number(coords, "origin[0]", source)
    oy = _number(coords, "origin[1]", source)
    yaw = _number(coords, "origin[2]", source) if len(origin) == 3 else 0.0
    if max(abs(ox), abs(oy)) > MAX_COORDINATE:
        raise MapError(f"field 'origin' must lie within +-{MAX_COORDINATE:g} m, got "
                       f"[{ox:g}, {oy:g}]", source=src)
    if abs(yaw) > 1e3:
        raise MapError(f"origin yaw {yaw:g} rad is not an angle", source=src)
    if len(origin) == 2:
        notes.append("origin has no yaw: using 0")
    quarter = round(yaw / (math.pi / 2.0))
    if abs(yaw - quarter * math.pi / 2.0) > _YAW_TOLERANCE:
        raise MapError(
            f"origin yaw {yaw} rad ({math.degrees(yaw):.3f} deg) is not a multiple of 90 deg: "
            "the world would not be rectilinear",
            source=src,
        )
    quarter_turns = quarter % 4
    snapped = quarter_turns * math.pi / 2.0
    if snapped > math.pi:
        snapped -= 2.0 * math.pi
    if yaw != quarter * math.pi / 2.0:
        notes.append(f"origin yaw {yaw} rad read as exactly {quarter_turns * 90} deg")

    negate_raw = doc.get("negate", 0)
    if "negate" not in doc:
        notes.append("field 'negate' missing: using 0")
    if negate_raw not in (0, 1):
        raise MapError(f"field 'negate' must be 0 or 1, got {_show(negate_raw)}", source=src)
    negate = bool(negate_raw)

    thresholds: dict[str, float] = {}
    for key, default in (
        ("occupied_thresh", _DEFAULT_OCCUPIED_THRESH),
        ("free_thresh", _DEFAULT_FREE_THRESH),
    ):
        if key in doc:
            value = _number(doc, key, source)
            if not 0.0 <= value <= 1.0:
                raise MapError(f"field '{key}' must lie in [0, 1], got {value}", source=src)
        else:
            value = default
            notes.append(f"field '{key}' missing: using {default}")
        thresholds[key] = value
    if thresholds["free_thresh"] > thresholds["occupied_thresh"]:
        raise MapError(
            f"free_thresh {thresholds['free_thresh']} exceeds occupied_thresh "
            f"{thresholds['occupied_thresh']}",
            source=src,
        )

    mode = doc.get("mode", "trinary")
    if not isinstance(mode, str) or mode.lower() not in _MODES:
        raise MapError(f"field 'mode' must be one of {', '.join(_MODES)}, got {_show(mode)}",
                       source=src)
    mode = mode.lower()

    image_field = doc["image"]
    if not isinstance(image_field, str) or not image_field.strip():
        raise MapError(f"field 'image' must be a file name, got {_show(image_field)}",
                       source=src)
    image = _resolve_image(source, image_field.strip(), notes)

    return RosMapYaml(
        source=source,
        image=image,
        resolution=resolution,
        origin=Pose(ox, oy, snapped),
        quarter_turns=quarter_turns,
        negate=negate,
        occupied_thresh=thresholds["occupied_thresh"],
        free_thresh=thresholds["free_thresh"],
        mode=mode,
        notes=tuple(notes),
    )


def _resolve_image(source: Path, image_field: str, notes: list[str]) -> Path:
    folder = source.parent
    given = Path(image_field)
    if not given.is_absolute():
        image = folder / given
        if not image.is_file():
            raise MapError(f"image file {image} not found", source=str(source))
        return image
    if given.is_file():
        return given
    beside = folder / given.name
    if beside.is_file():
        notes.append(f"image {given} does not exist: using {beside} beside the YAML")
        return beside
    raise MapError(
        f"image file {given} not found, nor {given.name} beside the YAML", source=str(source)
    )


#: Largest cell of a map image [m]: scanned maps have cells of centimetres.
MAX_RESOLUTION = 10.0
#: Largest width or height of a map image [pixels]: 5 km at 5 cm a pixel.
MAX_PGM_SIDE = 100_000
_MAX_HEADER_DIGITS = len(str(MAX_PGM_SIDE))


def _pgm_header(data: bytes, source: str) -> tuple[str, list[int], int]:
    """Magic, the three header numbers and the offset just past the last one."""
    magic = data[:2]
    if magic not in (b"P2", b"P5"):
        kind = "PNG" if data[:4] == b"\x89PNG" else f"magic {magic!r}"
        raise MapError(f"not a PGM image ({kind}); only PGM P2 and P5 are supported", source=source)
    numbers: list[int] = []
    pos = 2
    n = len(data)
    while len(numbers) < 3:
        while pos < n and (data[pos : pos + 1].isspace() or data[pos] == ord("#")):
            if data[pos] == ord("#"):
                # a comment runs to the end of its line
                while pos < n and data[pos] not in (0x0A, 0x0D):
                    pos += 1
            else:
                pos += 1
        start = pos
        while pos < n and not data[pos : pos + 1].isspace() and data[pos] != ord("#"):
            pos += 1
        token = data[start:pos]
        what = ("width", "height", "maxval")[len(numbers)]
        if not token:
            raise MapError(f"PGM header ends before its {what}", source=source)
        if not token.isdigit():
            raise MapError(f"PGM {what} is not a number: {token[:20]!r}", source=source)
        if len(token) > _MAX_HEADER_DIGITS:
            raise MapError(f"PGM {what} has {len(token)} digits; a map image is at most "
                           f"{MAX_PGM_SIDE} pixels across", source=source)
        numbers.append(int(token))
    return magic.decode(), numbers, pos


def read_pgm(path: str | os.PathLike[str]) -> PgmImage:
    """Read a binary (P5, 8- or 16-bit) or ASCII (P2) PGM image.

    Parameters
    ----------
    path
        The image file. Header comments (``# ...``) are allowed anywhere in the header.

    Returns
    -------
    PgmImage
        The grey levels, row 0 at the top.

    Raises
    ------
    MapError
        Naming the file and what is wrong: not a PGM, a bad or truncated header, a size
        or maxval out of range, too little pixel data, a value above maxval.
    """
    src = str(path)
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise MapError("image file not found", source=src) from None
    except OSError as exc:
        raise MapError(f"cannot read the image ({exc})", source=src) from None
    magic, (width, height, maxval), pos = _pgm_header(data, src)
    if width <= 0 or height <= 0:
        raise MapError(f"PGM size {width} x {height} is empty", source=src)
    if width > MAX_PGM_SIDE or height > MAX_PGM_SIDE:
        raise MapError(f"PGM size {width} x {height} is larger than {MAX_PGM_SIDE} pixels "
                       "across", source=src)
    if not 0 < maxval < 65536:
        raise MapError(f"PGM maxval {maxval} is outside 1..65535", source=src)
    count = width * height
    notes: list[str] = []
    if magic == "P5":
        if pos >= len(data) or not data[pos : pos + 1].isspace():
            raise MapError("PGM header is not followed by pixel data", source=src)
        pos += 1  # exactly one whitespace byte separates the header from the raster
        depth = 1 if maxval < 256 else 2
        need = count * depth
        have = len(data) - pos
        if have < need:
            raise MapError(
                f"PGM pixel data is truncated: {width} x {height} x {depth} bytes expected, "
                f"{have} found",
                source=src,
            )
        if have > need:
            notes.append(f"{have - need} bytes after the pixel data ignored")
        dtype = np.dtype(np.uint8) if depth == 1 else np.dtype(">u2")
        values = np.frombuffer(data, dtype=dtype, count=count, offset=pos).astype(np.int64)
    else:
        body = data[pos:]
        lines = [line.split(b"#", 1)[0] for line in body.splitlines()]
        tokens = b" ".join(lines).split()
        if len(tokens) < count:
            raise MapError(
                f"PGM has {len(tokens)} pixel values, {width} x {height} = {count} expected",
                source=src,
            )
        if len(tokens) > count:
            notes.append(f"{len(tokens) - count} values after the pixel data ignored")
        values_tokens = tokens[:count]
        bad = next((t for t in values_tokens if not t.isdigit()), None)
        if bad is not None:
            raise MapError(f"PGM pixel value is not a number: {bad[:20]!r}", source=src)
        long = next((i for i, t in enumerate(values_tokens) if len(t) > 5), None)
        if long is not None:  # more digits than 65535 has: above any maxval
            row, col = divmod(long, width)
            raise MapError(f"PGM pixel (row {row}, column {col}) has "
                           f"{len(values_tokens[long])} digits, above maxval {maxval}",
                           source=src)
        values = np.array([int(t) for t in values_tokens], dtype=np.int64)
    # compared with maxval before narrowing to 16 bits, so no ASCII value can wrap around
    if int(values.max()) > maxval:
        flat = int(np.argmax(values > maxval))
        row, col = divmod(flat, width)
        raise MapError(
            f"PGM pixel (row {row}, column {col}) is {int(values[flat])}, above maxval {maxval}",
            source=src,
        )
    pixels = values.astype(np.uint16).reshape(height, width)
    return PgmImage(pixels=pixels, maxval=maxval, notes=tuple(notes))


def read_image(path: str | os.PathLike[str]) -> PgmImage:
    """Read a map image: PGM with :func:`read_pgm`, any other format with Pillow.

    As ``map_server`` documents, a colour pixel's grey level is the mean of its red, green
    and blue values (kept exactly: the image holds their sum, with ``maxval`` 765), and an
    alpha channel is not part of it. A cell between the thresholds is unknown whatever its
    alpha (see :func:`planner.world.classify_cells`), so transparency changes nothing.

    Raises
    ------
    MapError
        Naming the file: missing, unreadable, not an image Pillow knows, or truncated.
    """
    src = str(path)
    try:
        with open(path, "rb") as f:
            magic = f.read(2)
    except FileNotFoundError:
        raise MapError("image file not found", source=src) from None
    except OSError as exc:
        raise MapError(f"cannot read the image ({exc})", source=src) from None
    if magic in (b"P2", b"P5"):
        return read_pgm(path)
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as img:
            img.load()
            return _grey(img, src)
    except UnidentifiedImageError:
        raise MapError(
            "not an image format Pillow can read (PGM, PNG, BMP, TIFF, ... are)", source=src
        ) from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise MapError(f"cannot read the image ({exc})", source=src) from None


def _grey(img: Any, src: str) -> PgmImage:
    """The grey levels of a Pillow image (see :func:`read_image`)."""
    mode = img.mode
    notes: list[str] = []
    if mode in ("I;16", "I;16B", "I;16L", "I"):
        values = np.asarray(img, dtype=np.int64)
        if values.size and (int(values.min()) < 0 or int(values.max()) > 65535):
            raise MapError(f"{mode} image has grey levels outside 0..65535", source=src)
        return PgmImage(values.astype(np.uint16), 65535, tuple(notes))
    if mode in ("1", "L", "LA", "La"):
        grey = img.convert("L")
        return PgmImage(np.asarray(grey, dtype=np.uint16), 255, tuple(notes))
    if mode not in ("RGB", "RGBA", "RGBa", "RGBX"):
        notes.append(f"{mode} image converted to RGB")
    rgb = np.asarray(img.convert("RGB"), dtype=np.uint16)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise MapError(f"cannot read {mode} image as colour", source=src)
    if bool(np.all(rgb[..., 0] == rgb[..., 1])) and bool(np.all(rgb[..., 1] == rgb[..., 2])):
        return PgmImage(rgb[..., 0].copy(), 255, tuple(notes))
    return PgmImage(rgb.sum(axis=2, dtype=np.uint16), 765, tuple(notes))


__all__ = [
    "MAX_PGM_SIDE",
    "PgmImage",
    "RosMapYaml",
    "read_image",
    "read_map_yaml",
    "read_pgm",
]
