"""The net file: a smooth net on disk, tied to its map and its parameters.

:func:`save_net` writes a versioned JSON document (gzip-compressed unless the name ends in
``.json``) with the digests of the map's normalised geometry and of the planning
parameters; :func:`load_net` refuses a file made for another map or other limits with
:class:`NetMismatchError`, whose message gives the ``build-net`` line that rebuilds it.

Integrity: the document carries the sha256 of its own content (canonical JSON, every key
but ``content_digest``), so a file changed after it was written is refused; and whatever
the digest says, every index is checked against what it indexes (spines, junctions, turns,
the map's walls), every number for being finite (radii for being lengths, spirals' sizes
for being positive), and the method against the known ones, before anything is built from
it. A file that fails is refused with :class:`NetFileError` naming the element, with the
``build-net`` line that rebuilds it; so is JSON nested too deeply or holding numbers too
large for a float.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import math
import os
from pathlib import Path as FsPath
from typing import Any

import numpy as np

from planner.config import METHODS, NET_OPTIONAL, RobotConfig, load_config
from planner.curves.spiral import CubicSpiral
from planner.errors import InvariantError, PlannerError
from planner.geometry import Point, Pose
from planner.roadmaps.smoothnet import Removal, SmoothedTurn, SmoothNet, map_digest
from planner.roadmaps.spinenet import (
    DirectedSpine,
    Junction,
    Spine,
    SpineKind,
    SpineNet,
    Turn,
)
from planner.world.maps import MapData

#: Version of the net file format; files of another version must be rebuilt.
NET_FORMAT = "yamabico-net"


NET_VERSION = 2


class NetMismatchError(PlannerError):
    """A net file does not belong to the map or the parameters it is loaded with."""


class NetFileError(PlannerError):
    """A net file cannot be read or is malformed."""


def net_to_json(net: SmoothNet) -> dict[str, Any]:
    """The net file's document (see :func:`save_net`)."""
    sn = net.spine_net
    return {
        "format": NET_FORMAT,
        "version": NET_VERSION,
        "map": {"name": net.map_name, "digest": net.map_digest},
        "parameters": {"digest": net.params_digest, "values": net.params},
        "method": sn.method,
        "seconds": net.seconds,
        "stats": net.stats().as_dict(),
        "spines": [
            [s.a.x, s.a.y, s.b.x, s.b.y, s.kind.value, list(s.walls)] for s in sn.spines
        ],
        "junctions": [[j.spine_i, j.spine_j, j.point.x, j.point.y, j.t_i, j.t_j]
                      for j in sn.junctions],
        "turns": [
            [t.junction, t.incoming.spine, t.incoming.forward, t.outgoing.spine,
             t.outgoing.forward, t.alpha, t.lg_in, t.lg_out, t.twin]
            for t in sn.turns
        ],
        "smoothed": [
            {
                "turn": v.turn,
                "spirals": [[sp.d, sp.alpha] for sp in v.spirals],
                "radius": v.radius,
                "exit_t": v.exit_t,
                "entry_t": v.entry_t,
                "start": v.start.to_json(),
                "end": v.end.to_json(),
                "method": v.method,
            }
            for v in net.vertices
        ],
        "removed": [{"turn": r.turn, "reason": r.reason, "detail": r.detail}
                    for r in net.removals()],
        "sonar": [iv.tolist() for iv in net.sonar],
    }


def content_digest(doc: dict[str, Any]) -> str:
    """sha256 (hex) of a net document's canonical JSON, its ``content_digest`` left out."""
    body = {k: v for k, v in doc.items() if k != "content_digest"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def save_net(net: SmoothNet, path: str | os.PathLike[str]) -> None:
    """Write the net file: JSON, gzip-compressed unless ``path`` ends in ``.json``."""
    doc = net_to_json(net)
    doc["content_digest"] = content_digest(doc)
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    p = FsPath(path)
    data = text.encode("utf-8")
    p.write_bytes(data if p.suffix == ".json" else gzip.compress(data, compresslevel=6))


def _read_doc(path: str | os.PathLike[str]) -> dict[str, Any]:
    p = FsPath(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError as exc:
        raise NetFileError(f"{p}: no such net file; build it with yamabico build-net") from exc
    except OSError as exc:
        raise NetFileError(f"{p}: cannot read the net file ({exc})") from exc
    try:
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        doc = json.loads(raw.decode("utf-8"))
    except (OSError, EOFError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise NetFileError(f"{p}: not a net file (cannot decode it: {exc})") from exc
    except RecursionError:
        raise NetFileError(f"{p}: not a net file (its JSON is nested too deeply)") from None
    except ValueError as exc:  # an integer of thousands of digits
        raise NetFileError(f"{p}: not a net file ({str(exc).split('; use sys.')[0]})") \
            from None
    if not isinstance(doc, dict) or doc.get("format") != NET_FORMAT:
        raise NetFileError(f"{p}: not a net file (no 'format': {NET_FORMAT!r})")
    return doc


def _rebuild_hint(path: str | os.PathLike[str], map_data: MapData, cfg: RobotConfig) -> str:
    source = map_data.source
    if source is None:
        m = "MAP.json"
    elif source.startswith("bundled map"):
        m = map_data.name
    else:
        m = source
    c = f" --config {cfg.source}" if cfg.source else ""
    return f"rebuild it with: yamabico build-net --map {m}{c} --out {path}"


def load_net(
    path: str | os.PathLike[str], map_data: MapData, config: RobotConfig | None = None
) -> SmoothNet:
    """Read a net file written by :func:`save_net` for ``map_data`` and ``config``.

    Raises
    ------
    NetMismatchError
        If the file is of another format version, or was built for another map or other
        parameters; the message says which and how to rebuild.
    NetFileError
        If the file cannot be read, is malformed or inconsistent.

    Notes
    -----
    The method (sensor, freeway, visibility, nominal) is a choice made when building and
    is not checked against ``config.planner.method``; :attr:`SmoothNet.method` says which
    it is.
    """
    cfg = config if config is not None else load_config(None)
    doc = _read_doc(path)
    hint = _rebuild_hint(path, map_data, cfg)
    if doc.get("version") != NET_VERSION:
        raise NetMismatchError(
            f"{path}: net file version {doc.get('version')!r}, this program reads version "
            f"{NET_VERSION}; {hint}"
        )
    try:
        digest = doc.get("content_digest")
        try:
            actual = content_digest(doc)
        except ValueError:  # NaN or infinity, which no net file holds
            raise NetFileError(f"{path}: corrupt net file: it holds a number that is not "
                               f"finite (NaN or infinity); {hint}") from None
        if not isinstance(digest, str) or digest != actual:
            raise NetFileError(
                f"{path}: corrupt net file: its content does not match its digest (changed "
                f"after it was written); {hint}")
        built_map = doc["map"]
        built_params = doc["parameters"]
        if built_map["digest"] != map_digest(map_data):
            raise NetMismatchError(
                f"{path}: the net was built for another map ({built_map['name']!r}, digest "
                f"{str(built_map['digest'])[:12]}), not for {map_data.name!r} (digest "
                f"{map_digest(map_data)[:12]}); {hint}"
            )
        if built_params["digest"] != cfg.digest():
            old = {**NET_OPTIONAL, **built_params.get("values", {})}
            new = {**NET_OPTIONAL, **cfg.net_parameters()}
            diff = ", ".join(
                f"{k} {old.get(k)!r} -> {v!r}" for k, v in new.items() if old.get(k) != v
            )
            raise NetMismatchError(
                f"{path}: the net was built with other parameters ({diff or 'digest differs'});"
                f" {hint}"
            )
        problem = _check_doc(doc, sum(len(r) for r in map_data.free_rings()))
        if problem is not None:
            raise NetFileError(f"{path}: corrupt net file: {problem}; {hint}")
        return _net_from_doc(doc)
    except (KeyError, TypeError, ValueError, IndexError, OverflowError, AttributeError) as exc:
        raise NetFileError(f"{path}: malformed net file ({type(exc).__name__}: {exc}); "
                           f"{hint}") from exc
    except InvariantError as exc:
        raise NetFileError(f"{path}: inconsistent net file ({exc}); {hint}") from exc


def _finite(values: Any) -> bool:
    """Whether ``values`` (a number or nested lists of them) holds only finite numbers."""
    try:
        arr = np.asarray(values, dtype=float)
    except OverflowError:  # an integer of hundreds of digits
        return False
    return bool(np.all(np.isfinite(arr)))


def _index(value: Any, size: int, *, none: int | None = None) -> bool:
    """Whether ``value`` is a whole number indexing a list of ``size`` (or is ``none``)."""
    if isinstance(value, bool) or not isinstance(value, int):
        return False
    return 0 <= value < size or (none is not None and value == none)


def _check_doc(doc: dict[str, Any], n_walls: int) -> str | None:
    """What is wrong with a net document's content, in words; ``None`` when nothing is.

    Checks the method, every index against what it indexes, and every number for being
    finite; the layout of each record (how many fields) is left to the decoding, which
    raises on a wrong one.
    """
    if doc.get("method") not in METHODS:
        return (f"unknown method {str(doc.get('method'))[:40]!r} (known: "
                f"{', '.join(METHODS)})")
    spines, junctions, turns = doc["spines"], doc["junctions"], doc["turns"]
    n_sp, n_j, n_t = len(spines), len(junctions), len(turns)
    for i, (ax, ay, bx, by, _kind, walls) in enumerate(spines):
        if not _finite([ax, ay, bx, by]):
            return f"spine {i} has a coordinate that is not a finite number"
        bad = next((w for w in walls if not _index(w, n_walls)), None)
        if bad is not None:
            return f"spine {i} names wall {str(bad)[:20]} of the map's {n_walls}"
    for i, (si, sj, x, y, ti, tj) in enumerate(junctions):
        for s in (si, sj):
            if not _index(s, n_sp):
                return f"junction {i} names spine {str(s)[:20]} of {n_sp}"
        if not _finite([x, y, ti, tj]):
            return f"junction {i} has a value that is not a finite number"
    for i, (j, a, _af, b, _bf, al, li, lo, tw) in enumerate(turns):
        if not _index(j, n_j):
            return f"turn {i} names junction {str(j)[:20]} of {n_j}"
        for s in (a, b):
            if not _index(s, n_sp):
                return f"turn {i} names spine {str(s)[:20]} of {n_sp}"
        if not _index(tw, n_t, none=-1):
            return f"turn {i} names twin turn {str(tw)[:20]} of {n_t}"
        if not _finite([al, li, lo]):
            return f"turn {i} has a value that is not a finite number"
    for v in doc["smoothed"]:
        k = v["turn"]
        if not _index(k, n_t):
            return f"a smoothed turn names turn {str(k)[:20]} of {n_t}"
        numbers = [v["radius"], v["exit_t"], v["entry_t"], *(x for sp in v["spirals"]
                                                            for x in sp)]
        if not _finite(numbers):
            return f"smoothed turn {k} has a value that is not a finite number"
        if v["radius"] < 0.0:
            return f"smoothed turn {k} has radius {v['radius']!r}, not a length"
        if not v["spirals"] or any(not d > 0.0 for d, _ in v["spirals"]):
            return f"smoothed turn {k} has a spiral whose size is not positive"
        for end in ("start", "end"):
            pose = v[end]
            values = list(pose.values()) if isinstance(pose, dict) else pose
            if not _finite(values):
                return f"smoothed turn {k}'s {end} pose is not finite"
    for r in doc["removed"]:
        if not _index(r["turn"], n_t):
            return f"a removed turn names turn {str(r['turn'])[:20]} of {n_t}"
    sonar = doc["sonar"]
    if len(sonar) != n_sp:
        return f"sonar coverage lists {len(sonar)} spines of {n_sp}"
    for i, iv in enumerate(sonar):
        if iv and not _finite(iv):
            return f"the sonar coverage of spine {i} is not finite"
    seconds = doc.get("seconds", 0.0)
    if not (isinstance(seconds, int | float) and math.isfinite(seconds)):
        return "its build time is not a finite number"
    return None


def _net_from_doc(doc: dict[str, Any]) -> SmoothNet:
    spines = tuple(
        Spine(i, Point(float(ax), float(ay)), Point(float(bx), float(by)), SpineKind(kind),
              tuple(int(w) for w in walls))
        for i, (ax, ay, bx, by, kind, walls) in enumerate(doc["spines"])
    )
    junctions = tuple(
        Junction(i, int(si), int(sj), Point(float(x), float(y)), float(ti), float(tj))
        for i, (si, sj, x, y, ti, tj) in enumerate(doc["junctions"])
    )
    turns = tuple(
        Turn(i, int(j), DirectedSpine(int(a), bool(af)), DirectedSpine(int(b), bool(bf)),
             float(al), float(li), float(lo), int(tw))
        for i, (j, a, af, b, bf, al, li, lo, tw) in enumerate(doc["turns"])
    )
    net = SpineNet(spines, junctions, turns, str(doc["method"]))
    smoothed = [
        SmoothedTurn(
            turn=int(v["turn"]),
            spirals=tuple(CubicSpiral(float(d), float(a)) for d, a in v["spirals"]),
            radius=float(v["radius"]),
            exit_t=float(v["exit_t"]),
            entry_t=float(v["entry_t"]),
            start=Pose.from_json(v["start"]),
            end=Pose.from_json(v["end"]),
            method=str(v["method"]),
        )
        for v in doc["smoothed"]
    ]
    removed = [Removal(int(r["turn"]), str(r["reason"]), str(r["detail"])) for r in doc["removed"]]
    sonar = [np.asarray(iv, dtype=float).reshape(-1, 2) for iv in doc["sonar"]]
    return SmoothNet.assemble(
        net,
        smoothed,
        removed,
        sonar=sonar,
        map_name=str(doc["map"]["name"]),
        map_digest=str(doc["map"]["digest"]),
        params={str(k): float(v) for k, v in doc["parameters"].get("values", {}).items()},
        params_digest=str(doc["parameters"]["digest"]),
        seconds=float(doc.get("seconds", 0.0)),
    )


__all__ = [
    "NET_VERSION",
    "NetFileError",
    "NetMismatchError",
    "content_digest",
    "load_net",
    "net_to_json",
    "save_net",
]
