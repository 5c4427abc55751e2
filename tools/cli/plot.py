"""Pictures of maps, paths and curvature profiles (matplotlib, the ``plot`` extra).

Plotting lives here, never in the libraries. Every function draws on axes it is given, so
callers compose figures; :func:`save_path_figure` and :func:`save_map_figure` are the
ready-made figures the CLI writes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any

import numpy as np
from shapely.geometry import MultiPolygon, Polygon
from shapely.ops import unary_union

if TYPE_CHECKING:
    from planner.curves import Path
    from planner.limits import Limits
    from planner.roadmaps import SmoothNet
    from planner.world import MapData

PIECE_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")
SMOOTH_COLOUR = "#1f77b4"


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def free_space(map_data: MapData) -> Polygon | MultiPolygon:
    """free(W) as a shapely geometry: inside the boundary, outside every obstacle."""
    obstacles = [Polygon(o.exterior, [h for h in o.holes]) for o in map_data.obstacles]
    free = Polygon(map_data.boundary)
    if obstacles:
        free = free.difference(unary_union(obstacles))
    return free


def _polygons(geom: Any) -> Sequence[Polygon]:
    if geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    return [g for g in getattr(geom, "geoms", []) if isinstance(g, Polygon)]


def _fill(ax: Any, geom: Any, **style: Any) -> None:
    from matplotlib.patches import PathPatch
    from matplotlib.path import Path as MplPath

    for poly in _polygons(geom):
        rings = [np.asarray(poly.exterior.coords)] + [np.asarray(r.coords) for r in poly.interiors]
        verts = np.concatenate(rings)
        codes = np.concatenate(
            [
                [MplPath.MOVETO] + [MplPath.LINETO] * (len(r) - 2) + [MplPath.CLOSEPOLY]
                for r in rings
            ]
        )
        ax.add_patch(PathPatch(MplPath(verts, codes), **style))


def draw_map(ax: Any, map_data: MapData, r0: float | None = None) -> None:
    """Walls in black, obstacles grey and, with ``r0``, the C-space margin shaded.

    The margin is the band of free space closer than ``r0`` to a wall: the robot's centre
    may not enter it (the convolution diagram of thesis I.D).
    """
    free = free_space(map_data)
    xmin, ymin, xmax, ymax = Polygon(map_data.boundary).bounds
    ax.set_facecolor("#9a9a9a")
    _fill(ax, free, facecolor="white", edgecolor="black", linewidth=0.8, zorder=1)
    if r0 is not None and r0 > 0:
        margin = free.difference(free.buffer(-r0, join_style="mitre"))
        _fill(
            ax,
            margin,
            facecolor="#f4c7a1",
            edgecolor="none",
            alpha=0.8,
            zorder=2,
            label=f"C-space margin r0 = {r0:g} m",
        )
    pad = 0.02 * max(xmax - xmin, ymax - ymin)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def draw_path(ax: Any, path: Path, *, max_step: float = 0.01) -> None:
    """The path coloured by piece (the smooth piece in blue), cusps and stops marked."""
    smp = path.sample(max_step)
    n_pieces = len(path.pieces)
    for k in range(n_pieces):
        sel = smp.piece_index == k
        piece = path.pieces[k]
        colour = SMOOTH_COLOUR if piece.smooth else PIECE_COLOURS[1 + k % (len(PIECE_COLOURS) - 1)]
        style = "-" if piece.direction > 0 else "--"
        kind = "smooth" if piece.smooth else ("forward" if piece.direction > 0 else "backward")
        ax.plot(
            smp.x[sel],
            smp.y[sel],
            style,
            color=colour,
            linewidth=1.8,
            zorder=5,
            label=f"piece {k} ({kind})",
        )
    for stop in path.stops():
        p = path.pieces[stop.piece].segments[0].start
        ax.plot(
            p.x,
            p.y,
            marker="x" if stop.cusp else "o",
            color="black" if stop.cusp else "red",
            markersize=8,
            zorder=6,
            linestyle="none",
            label="cusp" if stop.cusp else "stop, not a cusp",
        )
    for pose, name in ((path.start, "start"), (path.end, "goal")):
        ax.annotate(
            "",
            xy=(pose.x + 0.9 * np.cos(pose.theta), pose.y + 0.9 * np.sin(pose.theta)),
            xytext=(pose.x, pose.y),
            arrowprops={"arrowstyle": "-|>", "lw": 1.8, "color": "black"},
            zorder=7,
        )
        ax.plot(pose.x, pose.y, "ko", markersize=4, zorder=7)
        ax.text(pose.x, pose.y, f" {name}", fontsize=8, zorder=7)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(unique.values(), unique.keys(), loc="upper right", fontsize=7)


def draw_curvature(ax: Any, path: Path, limits: Limits, *, max_step: float = 0.01) -> None:
    """kappa(s) by piece with the bounds +-kappa_max; cusps as dashed vertical lines, the
    other stops as dotted red ones."""
    smp = path.sample(max_step)
    for k, piece in enumerate(path.pieces):
        sel = smp.piece_index == k
        colour = SMOOTH_COLOUR if piece.smooth else PIECE_COLOURS[1 + k % (len(PIECE_COLOURS) - 1)]
        ax.plot(smp.s[sel], smp.kappa[sel], color=colour, linewidth=1.5)
    for bound in (limits.kappa_max, -limits.kappa_max):
        ax.axhline(bound, color="grey", linestyle=":", linewidth=1)
    for stop in path.stops():
        if stop.cusp:
            ax.axvline(stop.s, color="black", linestyle="--", linewidth=0.8)
        else:
            ax.axvline(stop.s, color="red", linestyle=":", linewidth=1.0)
    ax.set_xlabel("s [m]")
    ax.set_ylabel("kappa [1/m]")
    ax.set_title(
        f"curvature (bounds +-{limits.kappa_max:g} 1/m;"
        f" kappa_dot_max {limits.kappa_dot_max:g} 1/m^2 in the smooth piece)",
        fontsize=9,
    )
    ax.grid(True, alpha=0.3)


def save_map_figure(map_data: MapData, out: FsPath, *, r0: float | None = None) -> FsPath:
    """Write a picture of the map (with the C-space margin for ``r0``) to ``out``."""
    plt = _pyplot()
    xmin, ymin, xmax, ymax = Polygon(map_data.boundary).bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    fig, ax = plt.subplots(figsize=(12, max(3.0, 12 * aspect)))
    draw_map(ax, map_data, r0)
    ax.set_title(f"{map_data.name}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


def save_path_figure(
    map_data: MapData, path: Path, limits: Limits, out: FsPath, *, title: str = ""
) -> FsPath:
    """Write the map with the path on top and its curvature profile below to ``out``."""
    plt = _pyplot()
    xmin, ymin, xmax, ymax = Polygon(map_data.boundary).bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    fig, (ax_map, ax_k) = plt.subplots(
        2,
        1,
        figsize=(12, max(3.0, 12 * aspect) + 3.0),
        gridspec_kw={"height_ratios": [max(1.0, 4 * aspect), 1.0]},
    )
    draw_map(ax_map, map_data, limits.r0)
    draw_path(ax_map, path)
    ax_map.set_title(title or map_data.name)
    draw_curvature(ax_k, path, limits)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


# --- smooth nets -------------------------------------------------------------------------


def draw_net(
    ax: Any,
    net: SmoothNet,
    *,
    spirals: bool = True,
    removed: bool = True,
    max_step: float | None = None,
) -> None:
    """Spines (grey, sonar-covered parts green), smoothed turns' spirals, removed turns.

    A junction where turns were removed gets a marker: a red cross when every turn there
    was removed, an orange dot when some were. Twin turns share one drawn curve. Spirals
    are sampled every ``max_step`` [m] (default: 2 cm, coarser on large maps).
    """
    from matplotlib.collections import LineCollection

    sn = net.spine_net
    if max_step is None:
        ends = np.array([[s.a.x, s.a.y, s.b.x, s.b.y] for s in sn.spines]).reshape(-1, 2)
        extent = float(np.ptp(ends, axis=0).max()) if ends.size else 1.0
        max_step = max(0.02, extent / 2000.0)
    segs = [[(s.a.x, s.a.y), (s.b.x, s.b.y)] for s in sn.spines]
    ax.add_collection(
        LineCollection(segs, colors="#7f7f7f", linewidths=0.8, zorder=3, label="spines")
    )
    covered = []
    for spine, iv in zip(sn.spines, net.sonar, strict=True):
        for t0, t1 in iv:
            p, q = spine.point_at(float(t0)), spine.point_at(float(t1))
            covered.append([(p.x, p.y), (q.x, q.y)])
    if covered:
        ax.add_collection(
            LineCollection(
                covered, colors="#2ca02c", linewidths=1.6, alpha=0.5, zorder=3,
                label="within sonar range",
            )
        )
    if spirals and net.vertices:
        from planner.curves import SpiralSegment, chain_starts, sample_positions

        curves = []
        drawn: set[int] = set()
        for rec in net.vertices:
            twin = sn.turns[rec.turn].twin
            if twin in drawn:
                continue
            drawn.add(rec.turn)
            for start, sp in zip(chain_starts(rec.spirals, rec.start), rec.spirals, strict=True):
                seg = SpiralSegment(start, sp)
                xy = seg.poses(sample_positions(seg.length, max_step))[:, :2]
                curves.append(xy)
        ax.add_collection(
            LineCollection(
                curves, colors=SMOOTH_COLOUR, linewidths=1.0, zorder=4, label="smoothed turns"
            )
        )
    if removed and net.removed:
        per_junction: dict[int, int] = {}
        for r in net.removed:
            j = sn.turns[r.turn].junction
            per_junction[j] = per_junction.get(j, 0) + 1
        total: dict[int, int] = {}
        for t in sn.turns:
            total[t.junction] = total.get(t.junction, 0) + 1
        full = [j for j, n in per_junction.items() if n == total[j]]
        part = [j for j, n in per_junction.items() if n < total[j]]
        for group, style, label in (
            (full, {"marker": "x", "color": "#d62728", "markersize": 5},
             "junction: every turn removed"),
            (part, {"marker": "o", "color": "#ff7f0e", "markersize": 3,
                    "markerfacecolor": "none"},
             "junction: some turns removed"),
        ):
            if group:
                xy = np.array([[sn.junctions[j].point.x, sn.junctions[j].point.y]
                               for j in group])
                ax.plot(xy[:, 0], xy[:, 1], linestyle="none", zorder=5, label=label, **style)
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(
        unique.values(), unique.keys(), loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7
    )


def save_net_figure(
    map_data: MapData, net: SmoothNet, out: FsPath, *, r0: float | None = None, title: str = ""
) -> FsPath:
    """Write the map with the smooth net on top to ``out``."""
    plt = _pyplot()
    xmin, ymin, xmax, ymax = Polygon(map_data.boundary).bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    size = 12 if max(xmax - xmin, ymax - ymin) < 60 else 24
    fig, ax = plt.subplots(figsize=(size, max(3.0, size * aspect)))
    draw_map(ax, map_data, r0)
    draw_net(ax, net)
    st = net.stats()
    ax.set_title(
        title
        or f"{map_data.name}: {net.method} net, {st.spines} spines, {st.junctions} junctions, "
        f"{st.turns_smoothed}/{st.turns} turns smoothed"
    )
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


# --- query plans -------------------------------------------------------------------------

if TYPE_CHECKING:
    from planner.geometry import Pose
    from planner.query import Plan

NET_FAINT_COLOUR = "#c7c7c7"
S0_G0_COLOUR = "#17becf"
#: Maps wider or taller than this [m] are drawn cropped to the plan.
CROP_EXTENT = 60.0
#: Margin around the plan when a large map is cropped [m].
CROP_MARGIN = 4.0


def draw_net_faint(ax: Any, net: SmoothNet | Sequence[Any], *, max_step: float = 0.05) -> None:
    """The smooth net in light grey under a plan: spines and the spirals of smoothed turns.

    ``net`` is a smooth net (its spirals sampled every ``max_step`` [m], twin turns drawn
    once) or its polylines ``(n, 2)`` [m] as a recording keeps them.
    """
    from matplotlib.collections import LineCollection

    from yamabico.recording.model import FAINT, net_polylines

    curves = list(net) if isinstance(net, (list, tuple)) else net_polylines(net, max_step)
    ax.add_collection(
        LineCollection(
            [np.asarray(c)[:, :2] for c in curves], colors=FAINT, linewidths=0.7, alpha=0.8,
            zorder=3, label="net",
        )
    )


def _arrow(ax: Any, pose: Pose, name: str, length: float = 0.9) -> None:
    ax.annotate(
        "",
        xy=(pose.x + length * np.cos(pose.theta), pose.y + length * np.sin(pose.theta)),
        xytext=(pose.x, pose.y),
        arrowprops={"arrowstyle": "-|>", "lw": 1.8, "color": "black"},
        zorder=7,
    )
    ax.plot(pose.x, pose.y, "ko", markersize=4, zorder=7)
    ax.text(pose.x, pose.y, f" {name}", fontsize=8, zorder=7)


def draw_s0_g0(ax: Any, s0: Pose, g0: Pose) -> None:
    """S0 and G0, the ends of the smooth piece, as labelled diamonds."""
    for pose, name in ((s0, "S0"), (g0, "G0")):
        ax.plot(
            pose.x, pose.y, marker="D", color=S0_G0_COLOUR, markeredgecolor="black",
            markersize=7, linestyle="none", zorder=8, label="S0, G0 (smooth piece ends)",
        )
        ax.annotate(
            name, (pose.x, pose.y), xytext=(6, -10), textcoords="offset points", fontsize=8,
            color="black", zorder=8,
        )


def _crop(ax: Any, xy: Any, margin: float) -> None:
    pts = np.asarray(xy, dtype=float).reshape(-1, 2)
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


def _legend(ax: Any) -> None:
    handles, labels = ax.get_legend_handles_labels()
    unique = dict(zip(labels, handles, strict=True))
    ax.legend(
        unique.values(), unique.keys(), loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7
    )


def _plan_title(plan: Plan) -> str:
    if plan.path is None:
        return f"no path: {plan.reason}"
    cost = "-" if plan.cost is None else f"{plan.cost:.2f}"
    return (
        f"plan: {plan.path.length:.2f} m, cost {cost}, {plan.path.reversals} reversal(s), "
        f"{plan.path.non_cusp_stops} other stop(s), {len(plan.path.pieces)} piece(s)"
    )


def save_plan_figure(
    map_data: MapData,
    net: SmoothNet,
    plan: Plan,
    out: FsPath,
    *,
    title: str = "",
    max_step: float = 0.01,
) -> FsPath:
    """Write a query plan to ``out``: map, faint net, path, S0/G0 and curvature profile.

    The top panel shows the map with its C-space margin, the smooth net in light grey, the
    path coloured by piece (the smooth piece S0 -> G0 in blue, backward pieces dashed,
    cusps as crosses), S, G, S0 and G0. The bottom panel is kappa(s) with the bounds
    +-kappa_max, the cusps and the span of the smooth piece. A ``no_path`` plan gets the
    top panel only, with S, G and the reason. Maps larger than :data:`CROP_EXTENT` are
    cropped to the plan with :data:`CROP_MARGIN` around it.

    Parameters
    ----------
    map_data
        The map.
    net
        The smooth net the plan was searched on.
    plan
        The plan (``ok`` or ``no_path``).
    out
        The picture file (PNG by its suffix); parent folders are created.
    title
        Title of the top panel (default: length, cost, reversals and pieces, or the
        reason of a ``no_path`` plan).
    max_step
        Sampling step of the path [m].
    """
    plt = _pyplot()
    xmin, ymin, xmax, ymax = Polygon(map_data.boundary).bounds
    extent = max(xmax - xmin, ymax - ymin)
    path = plan.path
    ends = [(plan.start.x, plan.start.y), (plan.goal.x, plan.goal.y)]
    crop = extent > CROP_EXTENT
    if path is not None:
        smp = path.sample(max_step)
        xy = np.concatenate([smp.points(), np.asarray(ends)])
    else:
        xy = np.asarray(ends)
    if crop:
        lo, hi = xy.min(axis=0) - CROP_MARGIN, xy.max(axis=0) + CROP_MARGIN
        w, h = float(hi[0] - lo[0]), float(hi[1] - lo[1])
    else:
        w, h = xmax - xmin, ymax - ymin
    aspect = h / max(w, 1e-9)
    map_h = max(3.0, 12 * aspect)
    if path is not None:
        fig, (ax_map, ax_k) = plt.subplots(
            2,
            1,
            figsize=(12, map_h + 3.0),
            gridspec_kw={"height_ratios": [max(1.0, map_h / 3.0), 1.0]},
        )
    else:
        fig, ax_map = plt.subplots(figsize=(12, map_h))
    draw_map(ax_map, map_data, plan.limits.r0)
    draw_net_faint(ax_map, net)
    if path is not None:
        draw_path(ax_map, path, max_step=max_step)
        assert plan.s0 is not None and plan.g0 is not None  # an ok plan has both
        draw_s0_g0(ax_map, plan.s0, plan.g0)
    else:
        _arrow(ax_map, plan.start, "start")
        _arrow(ax_map, plan.goal, "goal")
        ax_map.plot(
            [plan.start.x, plan.goal.x], [plan.start.y, plan.goal.y], ":", color="#d62728",
            linewidth=1.0, zorder=5, label="no path",
        )
    if crop:
        _crop(ax_map, xy, CROP_MARGIN)
    _legend(ax_map)
    ax_map.set_title(title or f"{map_data.name}: {_plan_title(plan)}", fontsize=10)
    if path is not None:
        draw_curvature(ax_k, path, plan.limits, max_step=max_step)
        starts = path.piece_starts()
        smooth = [k for k, piece in enumerate(path.pieces) if piece.smooth]
        top = 1.1 * plan.limits.kappa_max
        for k in smooth:
            # Every smooth piece shaded; S0 and G0 are the first one's start and the
            # last one's end (more than one where maneuvers bridge a cut in the net).
            a, b = float(starts[k]), float(starts[k]) + path.pieces[k].length
            ax_k.axvspan(a, b, color=SMOOTH_COLOUR, alpha=0.08, zorder=0)
            if k == smooth[0]:
                ax_k.text(a, top, "S0", fontsize=8, ha="center", va="bottom")
            if k == smooth[-1]:
                ax_k.text(b, top, "G0", fontsize=8, ha="center", va="bottom")
        ax_k.set_ylim(-1.3 * plan.limits.kappa_max, 1.3 * plan.limits.kappa_max)
        ax_k.set_xlim(0.0, max(path.length, 1e-9))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out


# --- simulated missions -------------------------------------------------------------------

if TYPE_CHECKING:
    from hal.types import SonarMount

TRUE_COLOUR = "#2ca02c"
EST_COLOUR = "#d62728"
SONAR_HIT_COLOUR = "#ff7f0e"


def mission_series(records: Sequence[dict[str, Any]], half_tread: float) -> dict[str, Any]:
    """Time series of a mission's telemetry records (the JSON form, one dict per cycle).

    Returns a dict of numpy arrays: ``t`` [s], ``true`` and ``est`` poses ``(n, 3)`` (NaN
    where absent), ``v_cmd`` and ``v_meas`` the robot speeds ``(vl + vr) / 2`` [m/s], and
    ``kappa_cmd`` / ``kappa_meas`` the curvatures ``(vr - vl) / (2 W v)`` [1/m] by 8.1 and
    8.2 (NaN where the robot is almost still, ``|v| < 1 cm/s``, and curvature means
    nothing).
    """
    n = len(records)
    t = np.array([float(r["t"]) for r in records]) if n else np.zeros(0)

    def poses(key: str) -> Any:
        out = np.full((n, 3), np.nan)
        for i, r in enumerate(records):
            if r.get(key) is not None:
                out[i] = r[key]
        return out

    def speeds(key: str) -> tuple[Any, Any]:
        w = np.array([r[key] for r in records], dtype=float).reshape(n, 2)
        v = 0.5 * (w[:, 0] + w[:, 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(np.abs(v) >= 0.01, (w[:, 1] - w[:, 0]) / (2.0 * half_tread * v), np.nan)
        return v, k

    v_cmd, k_cmd = speeds("v_cmd")
    v_meas, k_meas = speeds("v_meas")
    return {
        "t": t, "true": poses("true"), "est": poses("est"), "v_cmd": v_cmd,
        "v_meas": v_meas, "kappa_cmd": k_cmd, "kappa_meas": k_meas,
    }


def sonar_hits(
    records: Sequence[dict[str, Any]], mounts: Sequence[SonarMount], *, every: int = 10,
    pose_key: str = "true",
) -> Any:
    """Points ``(m, 2)`` [m] where the sonar ranges of every ``every``-th record ended.

    Each range is placed along its transducer's axis from the pose ``pose_key`` (the true
    pose when the records have one, else the estimate).
    """
    pts: list[tuple[float, float]] = []
    for r in records[::max(1, every)]:
        pose = r.get(pose_key) or r.get("est")
        if pose is None:
            continue
        x, y, th = pose
        c, s = np.cos(th), np.sin(th)
        for mount, rng in zip(mounts, r.get("sonar") or (), strict=False):
            if rng is None:
                continue
            mx, my = x + c * mount.x - s * mount.y, y + s * mount.x + c * mount.y
            a = th + mount.theta
            pts.append((mx + rng * np.cos(a), my + rng * np.sin(a)))
    return np.asarray(pts, dtype=float).reshape(-1, 2)


def save_mission_figure(
    map_data: MapData,
    net: SmoothNet | Sequence[Any],
    plan: Plan | None,
    records: Sequence[dict[str, Any]],
    out: FsPath,
    *,
    half_tread: float,
    mounts: Sequence[SonarMount] = (),
    r0: float | None = None,
    v_limits: tuple[float, float] | None = None,
    kappa_max: float | None = None,
    title: str = "",
) -> FsPath:
    """Write a simulated mission to ``out``: the map above, speed and curvature below.

    The top panel shows the map (with the C-space margin for ``r0``), the smooth net in
    light grey, the planned path by piece, the true (green) and estimated (red, dashed)
    trajectories and the sonar hits (orange dots, every tenth cycle). Below, the robot's
    speed and curvature over time, commanded and measured, with the speed limits
    ``v_limits = (v_reverse, v_cruise)`` and ``+-kappa_max`` as dotted lines. Maps larger
    than :data:`CROP_EXTENT` are cropped to the mission.

    Parameters
    ----------
    map_data, net, plan
        The map, its smooth net (or the net's polylines, as a recording keeps them) and
        the plan followed (``None``: none was adopted).
    records
        The mission's telemetry records (JSON form).
    out
        The picture file; parent folders are created.
    half_tread
        W of the robot [m], for the curvature of the wheel speeds.
    mounts
        The sonar transducers, in reading order (no hits drawn when empty).
    r0
        Disc radius for the C-space margin [m].
    v_limits
        ``(v_reverse, v_cruise)`` [m/s] to mark on the speed panel.
    kappa_max
        Curvature bound [1/m] to mark on the curvature panel.
    title
        Title of the top panel.
    """
    plt = _pyplot()
    ser = mission_series(records, half_tread)
    xmin, ymin, xmax, ymax = Polygon(map_data.boundary).bounds
    pts = [ser["true"][:, :2], ser["est"][:, :2]]
    if plan is not None and plan.path is not None:
        pts.append(plan.path.sample(0.05).points())
    xy = np.concatenate([p[np.all(np.isfinite(p), axis=1)] for p in pts])
    crop = max(xmax - xmin, ymax - ymin) > CROP_EXTENT and xy.size > 0
    if crop:
        lo, hi = xy.min(axis=0) - CROP_MARGIN, xy.max(axis=0) + CROP_MARGIN
        w, h = float(hi[0] - lo[0]), float(hi[1] - lo[1])
    else:
        w, h = xmax - xmin, ymax - ymin
    map_h = max(3.0, 12 * h / max(w, 1e-9))
    fig, (ax_map, ax_v, ax_k) = plt.subplots(
        3, 1, figsize=(12, map_h + 5.0),
        gridspec_kw={"height_ratios": [max(1.0, map_h / 2.5), 1.0, 1.0]},
    )
    draw_map(ax_map, map_data, r0)
    draw_net_faint(ax_map, net)
    if plan is not None and plan.path is not None:
        draw_path(ax_map, plan.path)
    hits = sonar_hits(records, mounts) if mounts else np.zeros((0, 2))
    if hits.size:
        ax_map.plot(hits[:, 0], hits[:, 1], ".", color=SONAR_HIT_COLOUR, markersize=2,
                    alpha=0.6, zorder=4, label="sonar hits")
    for key, colour, style, label in (("true", TRUE_COLOUR, "-", "true trajectory"),
                                      ("est", EST_COLOUR, "--", "estimated trajectory")):
        p = ser[key]
        if np.isfinite(p).any():
            ax_map.plot(p[:, 0], p[:, 1], style, color=colour, linewidth=1.2, zorder=6,
                        label=label)
    if crop:
        _crop(ax_map, xy, CROP_MARGIN)
    _legend(ax_map)
    ax_map.set_title(title or map_data.name, fontsize=10)
    t = ser["t"]
    ax_v.plot(t, ser["v_cmd"], color="#1f77b4", linewidth=1.0, label="commanded")
    ax_v.plot(t, ser["v_meas"], color="#ff7f0e", linewidth=0.8, alpha=0.8, label="measured")
    if v_limits is not None:
        for v in (-v_limits[0], v_limits[1]):
            ax_v.axhline(v, color="grey", linestyle=":", linewidth=1)
    ax_v.set_ylabel("v [m/s]")
    ax_v.set_title("speed (v_l + v_r) / 2", fontsize=9)
    ax_v.legend(loc="upper right", fontsize=7)
    ax_v.grid(True, alpha=0.3)
    ax_k.plot(t, ser["kappa_cmd"], color="#1f77b4", linewidth=1.0, label="commanded")
    ax_k.plot(t, ser["kappa_meas"], color="#ff7f0e", linewidth=0.8, alpha=0.8,
              label="measured")
    if kappa_max is not None:
        for k in (kappa_max, -kappa_max):
            ax_k.axhline(k, color="grey", linestyle=":", linewidth=1)
        ax_k.set_ylim(-1.5 * kappa_max, 1.5 * kappa_max)
    ax_k.set_xlabel("t [s]")
    ax_k.set_ylabel("kappa [1/m]")
    ax_k.set_title("curvature (v_r - v_l) / (2 W v), where |v| >= 1 cm/s", fontsize=9)
    ax_k.legend(loc="upper right", fontsize=7)
    ax_k.grid(True, alpha=0.3)
    if t.size:
        for ax in (ax_v, ax_k):
            ax.set_xlim(float(t[0]), float(t[-1]))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out
