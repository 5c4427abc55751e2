"""The validator's compiled clearance proofs against the world's exact tests."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.curves import CubicSpiral, br2
from planner.curves import kernels as curve_kernels
from planner.geometry import (
    Arc,
    Pose,
)
from planner.world import World, synthetic_office_layout
from tests.budget import examples


def _office(seed: int) -> World:
    return World(synthetic_office_layout(3, seed).to_map())


@settings(max_examples=examples(60))
@given(st.integers(0, 50), st.integers(0, 2**32 - 1), st.floats(0.05, 1.0))
def test_clearance_proofs_are_the_exact_tests(seed: int, draw: int, clearance: float) -> None:
    """A line or an arc is proven clear exactly when its exact clearance is at least the
    bound, a spiral exactly when its BR2 is clear (the world's own exact tests)."""
    world = _office(seed)
    rng = np.random.default_rng(draw)
    lo, hi = world.walls.a.min(axis=0), world.walls.a.max(axis=0)
    kinds, rows, want = [], [], []
    for _ in range(30):
        p0 = lo + rng.random(2) * (hi - lo)
        kind = int(rng.integers(3))
        if kind == curve_kernels.PROOF_LINE:
            p1 = p0 + rng.normal(0.0, 2.0, 2)
            row = [p0[0], p0[1], p1[0], p1[1], 0.0]
            exact = world.segment_clearance(p0, p1)
            if abs(exact - clearance) < 1e-9:
                continue
            ok = exact >= clearance
        elif kind == curve_kernels.PROOF_ARC:
            arc = Arc(p0[0], p0[1], float(rng.uniform(0.2, 2.0)), float(rng.uniform(-7, 7)),
                      float(rng.uniform(-7, 7)))
            row = [arc.cx, arc.cy, arc.radius, arc.start, arc.sweep]
            exact = world.arc_clearance(arc)
            if abs(exact - clearance) < 1e-9:
                continue
            ok = exact >= clearance
        else:
            sp = CubicSpiral(float(rng.uniform(0.1, 3.0)), float(rng.uniform(-3.0, 3.0)))
            start = Pose(p0[0], p0[1], float(rng.uniform(-7, 7)))
            row = [start.x, start.y, start.theta, sp.d, sp.alpha]
            ok = world.region_is_clear(br2(sp, start), clearance)
        kinds.append(kind)
        rows.append(row)
        want.append(ok)
    got = world.clearance_proofs(np.array(kinds, dtype=np.int64), np.array(rows), clearance)
    assert got.tolist() == want
    # A spiral so straight that its half-sine rounds to 0 is left to the exact route.
    flat = np.array([[lo[0], lo[1], 0.0, 1.0, 5e-324]])
    spiral = np.array([curve_kernels.PROOF_SPIRAL])
    assert world.clearance_proofs(spiral, flat, clearance).tolist() == [False]
