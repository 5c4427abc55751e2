"""Where a disc sliding along a ray first touches a wall (exact, numpy).

The disc of radius ``r0`` at ``origin + t u`` touches wall ``a-b`` where the ray enters
the wall's capsule: the two lines parallel to the wall at ``r0`` over its extent and the
two circles of radius ``r0`` at its ends. The first such ``t`` over every wall is the
distance the disc slides; callers confirm it with :meth:`World.segment_is_clear`, which
decides where rounding makes the two disagree.

Lengths in [m].
"""

from __future__ import annotations

import numpy as np

from planner.geometry import FloatArray
from planner.world.model import World

__all__ = ["first_contact"]


def first_contact(
    world: World, origin: FloatArray, u: FloatArray, r0: float
) -> FloatArray:
    """Distance [m] a disc of radius ``r0`` slides from each origin along ``u`` to a wall.

    Exact: the first ``t >= 0`` where ``origin + t u`` comes within ``r0`` of a wall, i.e.
    enters the wall's capsule (two lines parallel to the wall at ``r0`` over its extent, and
    two circles of radius ``r0`` at its ends). 0 where the disc already touches a wall, inf
    where it never does. ``origin`` and ``u`` are ``(M, 2)``.
    """
    wa, wb = world.walls.a, world.walls.b
    e = wb - wa
    length = np.hypot(e[:, 0], e[:, 1])
    e = e / length[:, None]
    n = np.stack([-e[:, 1], e[:, 0]], axis=1)
    out = np.full(origin.shape[0], np.inf)
    for lo in range(0, origin.shape[0], 128):
        o = origin[lo:lo + 128, None, :]
        d = u[lo:lo + 128, None, :]
        rel = o - wa[None, :, :]
        along = np.einsum("mwk,wk->mw", rel, e)
        across = np.einsum("mwk,wk->mw", rel, n)
        d_along = np.einsum("mwk,wk->mw", d, e)
        d_across = np.einsum("mwk,wk->mw", d, n)
        best = np.full(along.shape, np.inf)
        # A motion (nearly) parallel to a wall divides by (nearly) 0: t is then inf or
        # nan, which the test below refuses.
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            for side in (-r0, r0):
                t = (side - across) / d_across
                s_ = along + t * d_along
                ok = (t >= 0.0) & (s_ >= 0.0) & (s_ <= length[None, :]) & np.isfinite(t)
                best = np.where(ok, np.minimum(best, t), best)
        for end in (wa, wb):
            c = o - end[None, :, :]
            bb = np.einsum("mwk,mwk->mw", c, np.broadcast_to(d, c.shape))
            cc = np.einsum("mwk,mwk->mw", c, c) - r0 * r0
            disc = bb * bb - cc
            t = -bb - np.sqrt(np.maximum(disc, 0.0))
            ok = (disc >= 0.0) & (t >= 0.0)
            best = np.where(ok, np.minimum(best, t), best)
        # Already within r0 of a wall: no room at all.
        seg_t = np.clip(along, 0.0, length[None, :])
        near = np.hypot(along - seg_t, across) < r0
        best = np.where(near, 0.0, best)
        out[lo:lo + 128] = best.min(axis=1)
    return out
