"""Tests of the plan JSON contract: round trips, check_plan_json, no_path documents."""

from __future__ import annotations

import copy
import itertools
import json
import math
from collections.abc import Callable
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.curves import ArcSpec, CubicSpiral, LineSpec, Path, PieceSpec, SegmentSpec, SpiralSpec
from planner.geometry import Pose
from planner.limits import Limits
from planner.query import MAX_SAMPLE_STEP, Plan, PlanFormatError, check_plan_json
from tests.budget import examples

LIMITS = Limits(r0=0.25, kappa_max=2.0, kappa_dot_max=5.0)
TURN = CubicSpiral.from_radius(1.0, math.pi / 2)


START = Pose(1.0, 2.0, 0.3)


def good_path(start: Pose = START) -> Path:
    return Path.from_segments(
        start,
        PieceSpec(-1, (ArcSpec(0.8, 1.0),)),
        PieceSpec(
            1,
            (LineSpec(1.0), SpiralSpec(TURN), LineSpec(2.0),
             SpiralSpec(CubicSpiral(TURN.d, -TURN.alpha)), LineSpec(1.0)),
            smooth=True,
        ),
        PieceSpec(-1, (LineSpec(0.5),)),
    )


def ok_plan(path: Path | None = None) -> Plan:
    p = path if path is not None else good_path()
    smooth = next(pc for pc in p.pieces if pc.smooth)
    return Plan.ok(p.start, p.end, smooth.start, smooth.end, p, 12.5, LIMITS)


def round_trip(doc: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = json.loads(json.dumps(doc))
    return out


GOOD_DOC = round_trip(ok_plan().to_json())


def test_good_document_passes_and_has_the_contract_shape() -> None:
    doc = copy.deepcopy(GOOD_DOC)
    assert check_plan_json(doc) == []
    assert doc["status"] == "ok" and doc["reason"] is None
    assert doc["reversals"] == 2 and doc["non_cusp_stops"] == 0
    assert doc["limits"] == {"r0": 0.25, "kappa_max": 2.0, "kappa_dot_max": 5.0}
    assert [p["smooth"] for p in doc["pieces"]] == [False, True, False]
    assert [p["direction"] for p in doc["pieces"]] == [-1, 1, -1]
    assert [s["type"] for s in doc["pieces"][1]["segments"]] == [
        "line", "spiral", "line", "spiral", "line",
    ]
    spiral = doc["pieces"][1]["segments"][1]
    assert set(spiral) == {"type", "start", "d", "alpha", "length"}
    assert spiral["length"] == pytest.approx(TURN.length)
    assert doc["pieces"][0]["segments"][0]["kappa"] == 1.0
    rows = doc["samples"]
    assert all(len(r) == 7 for r in rows)
    assert rows[0][0] == 0.0 and rows[-1][0] == pytest.approx(doc["length"])
    assert max(b[0] - a[0] for a, b in itertools.pairwise(rows)) <= MAX_SAMPLE_STEP


def test_round_trip_gives_equal_segments_and_samples() -> None:
    plan = ok_plan()
    doc = round_trip(plan.to_json())
    again = Plan.from_json(doc)
    assert again == plan
    assert again.path is not None and plan.path is not None
    assert again.path.pieces == plan.path.pieces
    assert round_trip(again.to_json()) == doc


starts = st.builds(Pose, st.floats(-50, 50), st.floats(-50, 50), st.floats(-math.pi, math.pi))
shapes: st.SearchStrategy[SegmentSpec] = st.one_of(
    st.builds(LineSpec, st.floats(0.05, 2.0)),
    st.builds(ArcSpec, st.floats(0.05, 2.0), st.sampled_from([-1.5, -0.5, 0.7, 2.0])),
    st.builds(
        lambda d, a: SpiralSpec(CubicSpiral.from_size(d, a)),
        st.floats(0.2, 2.0), st.floats(-4.8, 4.8),
    ),
)


@settings(max_examples=examples(25))
@given(
    starts,
    st.lists(
        st.tuples(st.sampled_from([1, -1]), st.lists(shapes, min_size=1, max_size=3)),
        min_size=1, max_size=3,
    ),
    st.integers(0, 2),
)
def test_round_trip_of_random_plans(
    start: Pose, raw: list[tuple[int, list[SegmentSpec]]], smooth_at: int
) -> None:
    k = smooth_at % len(raw)
    pieces = [PieceSpec(d, tuple(s), smooth=(i == k)) for i, (d, s) in enumerate(raw)]
    plan = ok_plan(Path.from_segments(start, *pieces))
    doc = round_trip(plan.to_json())
    assert check_plan_json(doc) == []
    again = Plan.from_json(doc)
    assert again == plan
    assert round_trip(again.to_json())["samples"] == doc["samples"]


# --- check_plan_json flags every broken rule --------------------------------------------------

Mutation = Callable[[dict[str, Any]], None]


def _set(key: str, value: Any) -> Mutation:
    def f(doc: dict[str, Any]) -> None:
        doc[key] = value

    return f


def _del(key: str) -> Mutation:
    def f(doc: dict[str, Any]) -> None:
        del doc[key]

    return f


def _sample(i: int, col: int, delta: float) -> Mutation:
    def f(doc: dict[str, Any]) -> None:
        doc["samples"][i][col] += delta

    return f


def _drop_sample(i: int) -> Mutation:
    def f(doc: dict[str, Any]) -> None:
        del doc["samples"][i]

    return f


def _first_row_of_piece(p: int) -> int:
    return next(i for i, r in enumerate(GOOD_DOC["samples"]) if r[6] == p)


def _smooth(flags: list[bool]) -> Mutation:
    def f(doc: dict[str, Any]) -> None:
        for piece, flag in zip(doc["pieces"], flags, strict=True):
            piece["smooth"] = flag

    return f


def _segment(p: int, s: int, key: str, value: Any) -> Mutation:
    def f(doc: dict[str, Any]) -> None:
        doc["pieces"][p]["segments"][s][key] = value

    return f


MID = len(GOOD_DOC["samples"]) // 2
BROKEN: list[tuple[str, Mutation, str]] = [
    ("missing key", _del("cost"), "cost: missing"),
    ("unknown key", _set("speed", 1.0), "speed: unknown key"),
    ("bad status", _set("status", "maybe"), "status:"),
    ("reason type", _set("reason", 3), "reason:"),
    ("start form", _set("start", [0.0, 0.0]), "start:"),
    ("start not the path's", _set("start", [0.0, 0.0, 0.0]), "start:"),
    ("goal not the path's", _set("goal", [9.0, 9.0, 0.0]), "goal:"),
    ("s0 not the smooth start", _set("s0", [0.0, 0.0, 0.0]), "s0:"),
    ("g0 not the smooth end", _set("g0", [0.0, 0.0, 1.0]), "g0:"),
    ("limits key", _set("limits", {"r0": 0.25, "kappa_max": 2.0}), "limits.kappa_dot_max:"),
    ("limits value", _set("limits", {"r0": -1, "kappa_max": 2.0, "kappa_dot_max": 5}), "limits.r0"),
    ("length", _set("length", 3.0), "length:"),
    ("reversals", _set("reversals", 1), "reversals:"),
    ("reversals type", _set("reversals", 2.0), "reversals:"),
    ("non-cusp stops", _set("non_cusp_stops", 1), "non_cusp_stops:"),
    ("non-cusp stops type", _set("non_cusp_stops", -1), "non_cusp_stops:"),
    ("cost", _set("cost", "cheap"), "cost:"),
    ("no smooth piece", _smooth([False, False, False]), "pieces: at least one"),
    ("g0 of two smooth pieces", _smooth([False, True, True]), "g0:"),
    ("segment field", _segment(0, 0, "kappa", None), "pieces[0].segments[0].kappa:"),
    ("segment type", _segment(1, 2, "type", "bezier"), "pieces[1].segments[2].type:"),
    ("direction", lambda d: d["pieces"][2].__setitem__("direction", 0), "pieces[2].direction:"),
    ("sample spacing", _drop_sample(MID), f"samples[{MID}]:"),
    ("sample x", _sample(MID, 1, 1e-3), f"samples[{MID}]:"),
    ("sample theta", _sample(MID, 3, 1e-3), f"samples[{MID}]:"),
    ("sample kappa", _sample(_first_row_of_piece(0) + 3, 4, 0.1), "samples["),
    ("sample direction", _sample(MID, 5, -2.0), f"samples[{MID}]: direction"),
    ("sample piece index", _sample(MID, 6, 5.0), f"samples[{MID}]: piece_index"),
    ("sample row", lambda d: d["samples"][MID].pop(), f"samples[{MID}]: expected 7"),
    ("s decreasing", _sample(MID, 0, -0.02), "samples["),
    ("first s", _sample(0, 0, 0.001), "samples[0]:"),
    ("last sample missing", lambda d: d["samples"].pop(), "samples"),
    ("piece start missing", _drop_sample(_first_row_of_piece(1)), "samples: no sample at the st"),
    ("samples empty", _set("samples", []), "samples:"),
]


@pytest.mark.parametrize(("name", "mutate", "expect"), BROKEN, ids=[b[0] for b in BROKEN])
def test_check_plan_json_flags_each_broken_rule(name: str, mutate: Mutation, expect: str) -> None:
    doc = copy.deepcopy(GOOD_DOC)
    mutate(doc)
    errs = check_plan_json(doc)
    assert errs, name
    assert any(e.startswith(expect) for e in errs), errs


@settings(max_examples=examples(20))
@given(st.integers(0, len(GOOD_DOC["samples"]) - 1), st.sampled_from([1, 2, 3, 4]),
       st.floats(2e-6, 1.0), st.sampled_from([1.0, -1.0]))
def test_any_perturbed_sample_is_flagged(row: int, col: int, size: float, sign: float) -> None:
    doc = copy.deepcopy(GOOD_DOC)
    doc["samples"][row][col] += sign * size
    errs = check_plan_json(doc)
    assert any(e.startswith(f"samples[{row}]") for e in errs), errs


def test_non_cusp_stops_are_counted_and_old_documents_still_read() -> None:
    # A stop between two forward pieces: the robot halts after the arc and goes on.
    path = Path.from_segments(
        START,
        PieceSpec(1, (ArcSpec(0.8, 1.0),)),
        PieceSpec(1, (LineSpec(1.0), SpiralSpec(TURN), LineSpec(2.0)), smooth=True),
        PieceSpec(-1, (LineSpec(0.5),)),
    )
    doc = round_trip(ok_plan(path).to_json())
    assert (doc["reversals"], doc["non_cusp_stops"]) == (1, 1)
    assert check_plan_json(doc) == []
    # Written before the key was added to the contract: read and checked all the same.
    old = copy.deepcopy(doc)
    del old["non_cusp_stops"]
    assert check_plan_json(old) == []
    assert Plan.from_json(old) == Plan.from_json(doc)
    doc["non_cusp_stops"] = 0
    assert any(e.startswith("non_cusp_stops: 0 but") for e in check_plan_json(doc))


def test_a_path_bridged_over_a_cut_has_two_smooth_pieces() -> None:
    # Smooth up to a stop, a reversing maneuver, smooth again: every smooth piece is
    # flagged, s0 is the first one's start and g0 the last one's end.
    path = Path.from_segments(
        START,
        PieceSpec(1, (LineSpec(1.0), SpiralSpec(TURN), LineSpec(1.0)), smooth=True),
        PieceSpec(-1, (ArcSpec(0.8, 1.0),)),
        PieceSpec(1, (LineSpec(2.0),), smooth=True),
    )
    doc = round_trip(Plan.ok(path.start, path.end, path.start, path.end, path, 9.0,
                             LIMITS).to_json())
    assert [p["smooth"] for p in doc["pieces"]] == [True, False, True]
    assert check_plan_json(doc) == []
    assert doc["reversals"] == 2 and doc["non_cusp_stops"] == 0
    doc["g0"] = path.pieces[0].end.to_json()
    assert any(e.startswith("g0:") for e in check_plan_json(doc))


def test_check_plan_json_on_non_objects() -> None:
    assert check_plan_json([1, 2]) == ["document: expected an object, got list"]


# --- no_path ----------------------------------------------------------------------------------


def no_path_doc() -> dict[str, Any]:
    plan = Plan.no_path(Pose(0, 0, 0), Pose(5, 5, 1.0), "goal is inside an obstacle", LIMITS)
    return round_trip(plan.to_json())


def test_no_path_document() -> None:
    doc = no_path_doc()
    assert doc["status"] == "no_path" and doc["reason"] == "goal is inside an obstacle"
    assert (doc["s0"], doc["g0"], doc["cost"]) == (None, None, None)
    assert (doc["pieces"], doc["samples"], doc["length"], doc["reversals"]) == ([], [], 0.0, 0)
    assert check_plan_json(doc) == []
    again = Plan.from_json(doc)
    assert again.status == "no_path" and again.path is None
    assert round_trip(again.to_json()) == doc


@pytest.mark.parametrize(
    ("key", "value"),
    [("reason", None), ("s0", [0, 0, 0]), ("g0", [1, 1, 0]), ("cost", 3.0), ("length", 1.0),
     ("reversals", 1), ("non_cusp_stops", 2), ("samples", [[0, 0, 0, 0, 0, 1, 0]]),
     ("pieces", GOOD_DOC["pieces"])],
)
def test_broken_no_path_documents(key: str, value: Any) -> None:
    doc = no_path_doc()
    doc[key] = value
    errs = check_plan_json(doc)
    assert any(e.startswith(f"{key}:") for e in errs), errs


def test_plan_constructors_refuse_inconsistent_plans() -> None:
    with pytest.raises(ValueError):
        Plan.no_path(Pose(0, 0, 0), Pose(1, 1, 0), "", LIMITS)
    with pytest.raises(ValueError):
        Plan("ok", None, Pose(0, 0, 0), Pose(1, 1, 0), None, None, None, None, LIMITS)


# --- from_json errors -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (_del("pieces"), "pieces"),
        (_set("status", "done"), "status"),
        (_set("goal", [0, 0, "x"]), "goal"),
        (_set("cost", None), "cost"),
        (_set("pieces", []), "pieces"),
        (_segment(1, 1, "alpha", "wide"), "pieces[1].segments[1].alpha"),
        (_segment(1, 1, "length", 99.0), "pieces[1].segments[1].length"),
        (_segment(0, 0, "start", [0, 0]), "pieces[0].segments[0].start"),
        (lambda d: d["pieces"][1].__setitem__("smooth", "yes"), "pieces[1].smooth"),
        (_set("limits", {"r0": 0.2}), "limits.kappa_max"),
    ],
)
def test_from_json_names_the_bad_field(mutate: Mutation, field: str) -> None:
    doc = copy.deepcopy(GOOD_DOC)
    mutate(doc)
    with pytest.raises(PlanFormatError) as info:
        Plan.from_json(doc, source="plans/run1.json")
    assert info.value.field == field
    assert str(info.value).startswith(f"plans/run1.json: {field}: ")


def test_from_json_of_a_non_object() -> None:
    with pytest.raises(PlanFormatError) as info:
        Plan.from_json("plan")
    assert info.value.field == "document"
