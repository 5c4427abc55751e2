"""Dubins' shortest forward paths: every word closes, and the shortest is a lower bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from planner.curves.dubins import WORDS, dubins_lengths, dubins_words
from planner.curves.path import ArcSegment, Line
from planner.geometry import Pose, wrap_angle
from tests.budget import examples

RADIUS = 0.5

poses = st.builds(Pose, st.floats(-3.0, 3.0), st.floats(-3.0, 3.0),
                  st.floats(-math.pi, math.pi))


def _drive(start: Pose, word: tuple[int, int, int], lengths: np.ndarray) -> Pose:
    """The end of ``word`` (+1 a left arc of RADIUS, -1 a right one, 0 a line) of the
    segment ``lengths`` [m] driven forward from ``start``."""
    pose = start
    for kind, length in zip(word, lengths.tolist(), strict=True):
        if length > 0.0:
            seg = (Line(pose, length) if kind == 0 else
                   ArcSegment(pose, length, kind / RADIUS))
            pose = seg.end(1)
    return pose


def _row(p: Pose) -> np.ndarray:
    return np.array([p.x, p.y, p.theta])


@settings(max_examples=examples(80))
@given(poses, poses)
def test_every_word_it_solves_ends_at_the_goal(p: Pose, q: Pose) -> None:
    """Each word with a solution, built from its arcs and line, ends at ``q`` with its
    heading: every length the bound takes the least of is a path's."""
    words = dubins_words(_row(p), _row(q), RADIUS)
    assert np.isfinite(words).all(axis=1).any()  # LSL or RSR always has one
    for word, lengths in zip(WORDS, words, strict=True):
        if not np.isfinite(lengths).all():
            continue
        assert (lengths >= 0.0).all()
        end = _drive(p, word, lengths)
        assert end.distance_to(q) <= 1e-7 and abs(wrap_angle(end.theta - q.theta)) <= 1e-7
    assert dubins_lengths(_row(p)[None], _row(q)[None], RADIUS)[0] == pytest.approx(
        float(np.nanmin(words.sum(axis=1))), rel=1e-12)


@settings(max_examples=examples(80))
@given(poses, st.sampled_from(WORDS),
       st.lists(st.floats(0.0, 2.0 * math.pi * RADIUS), min_size=3, max_size=3))
def test_no_word_driven_from_a_pose_is_shorter_than_the_bound(
        p: Pose, word: tuple[int, int, int], lengths: list[float]) -> None:
    """Any path of three arcs and lines driven forward from ``p`` is at least as long as
    the bound to where it ends (a solution it misses would show here)."""
    q = _drive(p, word, np.array(lengths))
    bound = dubins_lengths(_row(p)[None], _row(q)[None], RADIUS)[0]
    assert bound <= sum(lengths) + 1e-9


def test_known_lengths() -> None:
    """Straight ahead is the distance; a half circle to the left is ``pi r``; the same
    pose is 0; a goal just behind the start, facing the same way, needs a loop."""
    p = np.array([[0.0, 0.0, 0.0]] * 4)
    q = np.array([[2.0, 0.0, 0.0], [0.0, 2.0 * RADIUS, math.pi], [0.0, 0.0, 0.0],
                  [-0.01, 0.0, 0.0]])
    got = dubins_lengths(p, q, RADIUS)
    assert got[:3] == pytest.approx([2.0, math.pi * RADIUS, 0.0], abs=1e-12)
    assert got[3] > 2.0 * math.pi * RADIUS


def test_a_radius_must_be_positive() -> None:
    with pytest.raises(ValueError, match="radius"):
        dubins_lengths(np.zeros((1, 3)), np.ones((1, 3)), 0.0)


@settings(max_examples=examples(40))
@given(poses, poses)
def test_the_bound_is_ompls_dubins_distance(p: Pose, q: Pose) -> None:
    """Where OMPL is installed (the ``bench`` extra), the bound equals its Dubins
    state space's distance (away from the start itself, where OMPL rounds a turn on the
    spot, which needs a loop, to 0)."""
    assume(p.distance_to(q) > 1e-3)
    ob = pytest.importorskip("ompl.base", reason="OMPL (the bench extra) is not installed")
    space = ob.DubinsStateSpace(RADIUS)
    a, b = space.allocState(), space.allocState()
    for state, pose in ((a, p), (b, q)):
        state.setX(pose.x)
        state.setY(pose.y)
        state.setYaw(pose.theta)
    assert dubins_lengths(_row(p)[None], _row(q)[None], RADIUS)[0] == pytest.approx(
        space.distance(a, b), rel=1e-9, abs=1e-9)
