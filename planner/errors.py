"""Errors of the planning library.

One root, :class:`PlannerError`, so that a caller can catch everything the planner raises
on purpose; bad arguments to a function remain plain :class:`ValueError`.
"""

from __future__ import annotations


class PlannerError(Exception):
    """Root of every error raised on purpose by :mod:`planner`."""


class MapError(PlannerError):
    """A map file or map data is invalid.

    Parameters
    ----------
    reason
        What is wrong, in words a user can act on.
    source
        File (or other source) the map came from, ``None`` for in-memory data.
    polygon
        ``"boundary"``, ``"obstacle 3"`` and so on, or ``None``.
    vertex
        Index of the offending vertex inside ``polygon``, or ``None``.
    """

    def __init__(
        self,
        reason: str,
        *,
        source: str | None = None,
        polygon: str | None = None,
        vertex: int | None = None,
    ) -> None:
        self.reason = reason
        self.source = source
        self.polygon = polygon
        self.vertex = vertex
        where = []
        if source is not None:
            where.append(str(source))
        if polygon is not None:
            where.append(polygon)
        if vertex is not None:
            where.append(f"vertex {vertex}")
        prefix = ": ".join([", ".join(where)]) if where else ""
        super().__init__(f"{prefix}: {reason}" if prefix else reason)


class InvariantError(PlannerError):
    """A result the planner built breaks one of its own invariants (a bug, never input)."""


class PlannerWarning(UserWarning):
    """Something went wrong that the planner worked around (it still returns only
    validated paths); worth a bug report."""
