"""Example budgets of the property tests, scaled by the loaded hypothesis profile."""

from __future__ import annotations

from hypothesis import settings

#: ``max_examples`` of the default profile: a test's budget ``n`` is meant for it.
BASE_EXAMPLES = 100


def examples(n: int) -> int:
    """The examples of a property whose budget under the default profile is ``n``.

    The loaded profile's ``max_examples`` over :data:`BASE_EXAMPLES` scales every
    budget alike (ten times under ``thorough``); the costly properties keep small
    budgets of their own in CI.
    """
    return max(1, n * settings.default.max_examples // BASE_EXAMPLES)
