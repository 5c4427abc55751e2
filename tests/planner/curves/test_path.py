"""Tests of the path model: segments, chains, pieces, paths and sampling."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import ArrayLike

from planner.curves import (
    ALPHA_MAX,
    ArcSegment,
    ArcSpec,
    CubicSpiral,
    HalfSpiralSegment,
    HalfSpiralSpec,
    Line,
    LineSpec,
    Path,
    Piece,
    PieceSpec,
    Segment,
    SegmentFormatError,
    SegmentSpec,
    SpiralSegment,
    SpiralSpec,
    Stop,
    chain,
    place,
    sample_positions,
    segment_from_json,
)
from planner.geometry import Pose, wrap_angles
from tests.budget import examples

# --- strategies ------------------------------------------------------------------------------

poses = st.builds(
    Pose,
    st.floats(-20.0, 20.0),
    st.floats(-20.0, 20.0),
    st.floats(-math.pi, math.pi),
)
directions = st.sampled_from([1, -1])
kappas = st.floats(0.05, 3.0).flatmap(lambda k: st.sampled_from([k, -k]))
line_specs = st.builds(LineSpec, st.floats(0.02, 3.0))
arc_specs = st.builds(ArcSpec, st.floats(0.02, 3.0), kappas)
spiral_specs = st.builds(
    lambda d, a: SpiralSpec(CubicSpiral.from_size(d, a)),
    st.floats(0.1, 3.0),
    st.floats(-ALPHA_MAX, ALPHA_MAX),
)
half_specs = st.builds(
    lambda d, a, first: HalfSpiralSpec(CubicSpiral.from_size(d, a), first),
    st.floats(0.1, 3.0),
    st.floats(0.01, ALPHA_MAX).flatmap(lambda a: st.sampled_from([a, -a])),
    st.booleans(),
)
specs: st.SearchStrategy[SegmentSpec] = st.one_of(line_specs, arc_specs, spiral_specs,
                                                   half_specs)


def _reversed(spec: SegmentSpec) -> SegmentSpec:
    """The shape that retraces ``spec`` driven the other way (a half-spiral's other half;
    lines, arcs and cubic spirals are their own)."""
    if isinstance(spec, HalfSpiralSpec):
        return HalfSpiralSpec(spec.spiral, not spec.first)
    return spec


def _angle_err(a: ArrayLike, b: ArrayLike) -> float:
    return float(np.max(np.abs(wrap_angles(np.asarray(a) - np.asarray(b)))))


def _max_abs_kappa(seg: Segment) -> float:
    return seg.max_abs_kappa


# --- explicit cases (independent of the implementation) -------------------------------------


def test_forward_and_backward_quarter_arc_end_where_geometry_says() -> None:
    arc = ArcSegment(Pose(0.0, 0.0, 0.0), math.pi / 2, 1.0)
    fwd = arc.end(1)
    assert (fwd.x, fwd.y, fwd.theta) == pytest.approx((1.0, 1.0, math.pi / 2), abs=1e-12)
    # Backing up with kappa = +1: the rear swings to the right of travel, towards +y, and the
    # heading turns clockwise (d theta/ds = -kappa).
    back = arc.end(-1)
    assert (back.x, back.y, back.theta) == pytest.approx((-1.0, 1.0, -math.pi / 2), abs=1e-12)
    geo = arc.arc(-1)
    assert (geo.cx, geo.cy, geo.radius) == pytest.approx((0.0, 1.0, 1.0), abs=1e-12)
    assert geo.sweep == pytest.approx(-math.pi / 2)


def test_backward_line_moves_against_the_heading() -> None:
    line = Line(Pose(1.0, 2.0, math.pi / 2), 3.0)
    end = line.end(-1)
    assert (end.x, end.y, end.theta) == pytest.approx((1.0, -1.0, math.pi / 2), abs=1e-12)


def test_spiral_segment_ends_on_its_chord() -> None:
    sp = CubicSpiral.from_size(2.0, math.pi / 2)
    seg = SpiralSegment(Pose(0.0, 0.0, 0.0), sp)
    end = seg.end(1)
    # Chord d along alpha/2 (Kanayama 4.2), heading turned by alpha.
    assert (end.x, end.y, end.theta) == pytest.approx(
        (2.0 * math.cos(math.pi / 4), 2.0 * math.sin(math.pi / 4), math.pi / 2), abs=1e-9
    )
    assert seg.kappa(sp.length / 2)[0] == pytest.approx(sp.kappa_peak)
    assert seg.max_abs_kappa_dot == pytest.approx(6 * (math.pi / 2) / sp.length**2)


def test_arc_segment_takes_kappa_by_keyword() -> None:
    seg = ArcSegment(start=Pose(0, 0, 0), length=1.0, kappa=-0.5)
    assert seg.curvature == -0.5
    assert seg.kappa([0.0, 0.5]).tolist() == [-0.5, -0.5]


# --- segment properties ----------------------------------------------------------------------


@settings(max_examples=examples(60))
@given(poses, directions, specs)
def test_end_equals_poses_at_length(start: Pose, direction: int, spec: SegmentSpec) -> None:
    seg = place(spec, start)
    last = seg.poses(seg.length, direction)[0]
    end = seg.end(direction)
    assert math.hypot(last[0] - end.x, last[1] - end.y) <= 1e-9 * max(1.0, seg.length)
    assert _angle_err(last[2], end.theta) <= 1e-9
    first = seg.poses(0.0, direction)[0]
    assert math.hypot(first[0] - start.x, first[1] - start.y) <= 1e-12 * 100
    assert _angle_err(first[2], start.theta) <= 1e-12


@settings(max_examples=examples(60))
@given(poses, directions, specs)
def test_heading_and_position_derivatives_follow_the_convention(
    start: Pose, direction: int, spec: SegmentSpec
) -> None:
    seg = place(spec, start)
    h = 1e-5 * seg.length
    s = np.linspace(h, seg.length - h, 41)
    plus = seg.poses(s + h, direction)
    minus = seg.poses(s - h, direction)
    here = seg.poses(s, direction)
    dtheta = wrap_angles(plus[:, 2] - minus[:, 2]) / (2 * h)
    # d theta/ds = direction * kappa
    np.testing.assert_allclose(dtheta, direction * seg.kappa(s), atol=1e-5)
    # the position moves along direction * (cos theta, sin theta)
    dpos = (plus[:, :2] - minus[:, :2]) / (2 * h)
    heading = np.stack([np.cos(here[:, 2]), np.sin(here[:, 2])], axis=-1)
    np.testing.assert_allclose(dpos, direction * heading, atol=1e-5)
    # kappa_dot is the derivative of kappa
    dk = (seg.kappa(s + h) - seg.kappa(s - h)) / (2 * h)
    np.testing.assert_allclose(dk, seg.kappa_dot(s), atol=1e-5 * max(1.0, seg.max_abs_kappa_dot))


@settings(max_examples=examples(60))
@given(poses, directions, specs)
def test_driving_back_over_a_segment_retraces_it(
    start: Pose, direction: int, spec: SegmentSpec
) -> None:
    there = place(spec, start)
    end = there.end(direction)
    # The same shape from the end pose in the other direction retraces the curve
    # (line, arc and cubic-spiral curvature profiles are symmetric in s; a half-spiral's
    # reverse is the other half).
    back = place(_reversed(spec), end)
    home = back.end(-direction)
    assert math.hypot(home.x - start.x, home.y - start.y) <= 1e-9 * max(1.0, there.length)
    assert _angle_err(home.theta, start.theta) <= 1e-9
    s = np.linspace(0.0, there.length, 17)
    np.testing.assert_allclose(
        back.poses(s, -direction)[:, :2], there.poses(there.length - s, direction)[:, :2],
        atol=1e-9 * max(1.0, there.length),
    )


@settings(max_examples=examples(40))
@given(poses, st.one_of(arc_specs, spiral_specs, half_specs))
def test_backward_is_forward_geometry_of_flipped_heading_with_negated_curvature(
    start: Pose, spec: SegmentSpec
) -> None:
    seg = place(spec, start)
    mirrored: Segment
    if isinstance(seg, ArcSegment):
        mirrored = ArcSegment(start.flipped(), seg.length, -seg.curvature)
    elif isinstance(seg, HalfSpiralSegment):
        mirrored = HalfSpiralSegment(start.flipped(),
                                     CubicSpiral(seg.spiral.d, -seg.spiral.alpha), seg.first)
    else:
        assert isinstance(seg, SpiralSegment)
        mirrored = SpiralSegment(start.flipped(), CubicSpiral(seg.spiral.d, -seg.spiral.alpha))
    s = np.linspace(0.0, seg.length, 23)
    back = seg.poses(s, -1)
    fwd = mirrored.poses(s, 1)
    np.testing.assert_allclose(back[:, :2], fwd[:, :2], atol=1e-9)
    assert _angle_err(back[:, 2] + math.pi, fwd[:, 2]) <= 1e-9


@settings(max_examples=examples(40))
@given(poses, directions, arc_specs)
def test_geometric_arc_matches_the_poses(start: Pose, direction: int, spec: ArcSpec) -> None:
    seg = ArcSegment(start, spec.length, spec.kappa)
    arc = seg.arc(direction)
    s = np.linspace(0.0, seg.length, 13)
    pts = seg.poses(s, direction)[:, :2]
    np.testing.assert_allclose(arc.point_at(arc.start + arc.sweep * s / seg.length), pts, atol=1e-9)
    assert arc.radius == pytest.approx(1.0 / abs(spec.kappa))


# --- chains, pieces and paths ----------------------------------------------------------------


def _two_end_pieces(start: Pose, middle: tuple[SegmentSpec, ...]) -> Path:
    return Path.from_segments(
        start,
        PieceSpec(-1, (ArcSpec(0.7, 0.9),)),
        PieceSpec(1, middle, smooth=True),
        PieceSpec(-1, (LineSpec(0.4),)),
    )


@settings(max_examples=examples(40))
@given(poses, directions, st.lists(specs, min_size=1, max_size=6))
def test_chained_samples_are_continuous(
    start: Pose, direction: int, shapes: list[SegmentSpec]
) -> None:
    segs = chain(start, direction, *shapes)
    for a, b in itertools.pairwise(segs):
        assert b.start == a.end(direction)
    path = Path((Piece(direction, segs, smooth=True),))
    smp = path.sample(0.01)
    ds = np.diff(smp.s)
    assert np.all(ds >= 0.0) and np.all(ds <= 0.01)
    step = np.hypot(np.diff(smp.x), np.diff(smp.y))
    # chord never longer than the arc length travelled
    assert np.all(step <= ds + 1e-9)
    kmax = max(seg.max_abs_kappa for seg in segs)
    assert np.all(np.abs(wrap_angles(np.diff(smp.theta))) <= kmax * ds + 1e-9)
    assert smp.s[0] == 0.0
    assert smp.s[-1] == pytest.approx(path.length, abs=1e-9)


@settings(max_examples=examples(30))
@given(poses, st.lists(specs, min_size=1, max_size=4), st.floats(0.003, 0.05))
def test_sampling_includes_every_end_point_and_respects_the_step(
    start: Pose, shapes: list[SegmentSpec], step: float
) -> None:
    path = _two_end_pieces(start, tuple(shapes))
    smp = path.sample(step)
    assert np.all(np.diff(smp.s) <= step)
    s = 0.0
    for i, piece in enumerate(path.pieces):
        mine = smp.piece_index == i
        assert np.all(smp.direction[mine] == piece.direction)
        for j, seg in enumerate(piece.segments):
            for at, want in ((s, seg.start), (s + seg.length, seg.end(piece.direction))):
                hit = np.flatnonzero(mine & (np.abs(smp.s - at) <= 1e-9))
                assert hit.size, f"no sample at s={at} (piece {i}, segment {j})"
                k = hit[0] if at == s else hit[-1]
                assert math.hypot(smp.x[k] - want.x, smp.y[k] - want.y) <= 1e-9
            s += seg.length
    # each piece boundary is sampled once for each of the two pieces
    boundary = 0.0
    for i in range(len(path.pieces) - 1):
        boundary += path.pieces[i].length
        near = np.abs(smp.s - boundary) <= 1e-9
        assert set(smp.piece_index[near].tolist()) == {i, i + 1}


@settings(max_examples=examples(30))
@given(poses, st.lists(specs, min_size=1, max_size=4), st.floats(0.0, 1.0))
def test_pose_at_and_segment_at_agree_with_the_segments(
    start: Pose, shapes: list[SegmentSpec], frac: float
) -> None:
    path = _two_end_pieces(start, tuple(shapes))
    s = frac * path.length
    loc = path.segment_at(s)
    assert loc.s_start <= s <= loc.s_start + loc.item.length + 1e-12
    assert loc.direction == path.pieces[loc.piece].direction
    assert path.pieces[loc.piece].segments[loc.segment] is loc.item
    p = path.pose_at(s)
    q = loc.item.poses(s - loc.s_start, loc.direction)[0]
    assert (p.x, p.y) == pytest.approx((q[0], q[1]), abs=1e-12)


def test_path_summary_properties() -> None:
    sp = CubicSpiral.from_radius(1.0, math.pi / 2)
    path = _two_end_pieces(Pose(0.0, 0.0, 0.0), (LineSpec(1.0), SpiralSpec(sp), LineSpec(2.0)))
    lengths = [0.7, 3.0 + sp.length, 0.4]
    assert path.length == pytest.approx(sum(lengths))
    assert path.reversals == 2
    assert path.cusps() == pytest.approx([0.7, 0.7 + lengths[1]])
    assert path.start == Pose(0.0, 0.0, 0.0)
    assert path.end == path.pieces[2].segments[0].end(-1)
    # a stop without a change of direction is not a cusp
    same = Path((path.pieces[1], Piece(1, (Line(path.pieces[1].end, 1.0),))))
    assert same.reversals == 0 and same.cusps() == []
    assert path.non_cusp_stops == 0 and same.non_cusp_stops == 1
    assert [(x.piece, x.cusp) for x in path.stops()] == [(1, True), (2, True)]
    assert [x.s for x in path.stops()] == pytest.approx(path.cusps())
    (stop,) = same.stops()
    assert (stop.piece, stop.cusp) == (1, False)
    assert stop.s == pytest.approx(path.pieces[1].length)
    assert path.segment_at(0.7).piece == 1  # a boundary belongs to the later segment
    assert path.segment_at(path.length).piece == 2
    with pytest.raises(ValueError):
        path.segment_at(path.length + 1.0)


@settings(max_examples=examples(30))
@given(st.lists(st.sampled_from([1, -1]), min_size=1, max_size=6))
def test_stops_are_the_piece_boundaries_cusps_where_the_direction_changes(
    directions: list[int],
) -> None:
    path = Path.from_segments(Pose(0.0, 0.0, 0.0),
                              *(PieceSpec(d, (LineSpec(0.5),)) for d in directions))
    changes = sum(a != b for a, b in itertools.pairwise(directions))
    stops = path.stops()
    assert len(stops) == len(directions) - 1
    assert [x.piece for x in stops] == list(range(1, len(directions)))
    assert sum(x.cusp for x in stops) == changes == path.reversals == len(path.cusps())
    assert path.non_cusp_stops == len(directions) - 1 - changes


def test_stops_of_a_one_piece_path_and_of_a_forward_halt() -> None:
    line = Piece(1, (Line(Pose(0.0, 0.0, 0.0), 1.0),))
    assert Path((line,)).stops() == ()
    # forward, halt, forward: one stop that is not a cusp
    halted = Path((line, Piece(1, (Line(line.end, 1.0),))))
    assert halted.stops() == (Stop(1.0, 1, False),)
    assert halted.non_cusp_stops == 1


def test_sample_positions_bounds() -> None:
    s = sample_positions(1.0, 0.01)
    assert s[0] == 0.0 and s[-1] == 1.0 and np.diff(s).max() <= 0.01
    # as few samples as the bound allows, give or take the rounding margin
    assert 101 <= len(s) <= 102
    with pytest.raises(ValueError):
        sample_positions(1.0, 0.0)


# --- JSON of segments and pieces -------------------------------------------------------------


@settings(max_examples=examples(40))
@given(poses, directions, st.lists(specs, min_size=1, max_size=4), st.booleans())
def test_piece_json_round_trip_is_exact(
    start: Pose, direction: int, shapes: list[SegmentSpec], smooth: bool
) -> None:
    piece = Piece.chain(start, direction, shapes, smooth)
    again = Piece.from_json(json.loads(json.dumps(piece.to_json())))
    assert again == piece


@pytest.mark.parametrize(
    ("doc", "field"),
    [
        ({"type": "circle", "start": [0, 0, 0], "length": 1}, "type"),
        ({"type": "line", "start": [0, 0], "length": 1}, "start"),
        ({"type": "line", "start": [0, 0, "a"], "length": 1}, "start[2]"),
        ({"type": "line", "start": [0, 0, 0]}, "length"),
        ({"type": "line", "start": [0, 0, 0], "length": 1, "kappa": 1}, "kappa"),
        ({"type": "arc", "start": [0, 0, 0], "length": 1}, "kappa"),
        ({"type": "arc", "start": [0, 0, 0], "length": 1, "kappa": float("nan")}, "kappa"),
        ({"type": "spiral", "start": [0, 0, 0], "d": 1.0, "alpha": 0.5, "length": 2.0}, "length"),
        ({"type": "spiral", "start": [0, 0, 0], "d": -1.0, "alpha": 0.5, "length": 2.0}, "d"),
        ({"type": "spiral", "start": [0, 0, 0], "d": 1.0, "alpha": 6.0, "length": 2.0}, "alpha"),
    ],
)
def test_malformed_segment_json_names_the_field(doc: dict[str, object], field: str) -> None:
    with pytest.raises(SegmentFormatError) as info:
        segment_from_json(doc)
    assert info.value.field == field


def test_issues_report_bad_numbers() -> None:
    assert Line(Pose(0, 0, 0), 1.0).issues() == []
    assert Line(Pose(0, 0, 0), 0.0).issues()
    assert Line(Pose(0, 0, float("nan")), 1.0).issues()
    assert ArcSegment(Pose(0, 0, 0), 1.0, 0.0).issues()
    assert ArcSegment(Pose(0, 0, 0), -1.0, 1.0).issues()


# --- half-spirals ---------------------------------------------------------------------------


@settings(max_examples=examples(40))
@given(poses, directions, st.floats(0.1, 3.0),
       st.floats(0.01, ALPHA_MAX).flatmap(lambda a: st.sampled_from([a, -a])))
def test_two_halves_are_the_spiral(start: Pose, direction: int, d: float, a: float) -> None:
    """The first half then the second half is the whole cubic spiral: same end, same
    curvature along s; curvature peaks at the halves' shared end with curvature rate 0,
    and is 0 at the outer ends."""
    sp = CubicSpiral.from_size(d, a)
    whole = SpiralSegment(start, sp)
    first = HalfSpiralSegment(start, sp, True)
    second = HalfSpiralSegment(first.end(direction), sp, False)
    e, w = second.end(direction), whole.end(direction)
    assert math.hypot(e.x - w.x, e.y - w.y) <= 1e-9 * max(1.0, sp.length)
    assert _angle_err(e.theta, w.theta) <= 1e-9
    s = np.linspace(0.0, first.length, 11)
    np.testing.assert_allclose(first.kappa(s), whole.kappa(s), atol=1e-12)
    np.testing.assert_allclose(second.kappa(s), whole.kappa(s + first.length), atol=1e-12)
    np.testing.assert_allclose(second.poses(s, direction)[:, :2],
                               whole.poses(s + first.length, direction)[:, :2],
                               atol=1e-9 * max(1.0, sp.length))
    assert float(first.kappa(first.length)[0]) == pytest.approx(sp.kappa_peak, rel=1e-12)
    assert abs(float(second.kappa_dot(0.0)[0])) <= 1e-9 * sp.kappa_dot_peak
    assert float(second.kappa(second.length)[0]) == pytest.approx(0.0, abs=1e-12)
    assert first.max_abs_kappa == second.max_abs_kappa == abs(sp.kappa_peak)
    assert second.max_abs_kappa_dot == pytest.approx(sp.kappa_dot_peak, rel=1e-12)
    assert (first.peak_at, second.peak_at) == (first.length, 0.0)


def test_half_spiral_json_round_trip_and_errors() -> None:
    seg = HalfSpiralSegment(Pose(1.0, 2.0, 0.3), CubicSpiral.from_size(0.7, -1.1), False)
    doc = json.loads(json.dumps(seg.to_json()))
    assert doc["type"] == "half_spiral" and doc["half"] == "second"
    back = segment_from_json(doc)
    assert isinstance(back, HalfSpiralSegment) and back.first is False
    assert back.end(1).distance_to(seg.end(1)) <= 1e-12
    for key, value, field in (("half", "middle", "half"), ("length", 9.0, "length"),
                              ("alpha", 0.0, "alpha"), ("d", -1.0, "d")):
        bad = dict(doc, **{key: value})
        with pytest.raises(SegmentFormatError) as err:
            segment_from_json(bad)
        assert err.value.field == field
    assert HalfSpiralSegment(Pose(0, 0, 0), CubicSpiral(1.0, 0.0), True).issues()
