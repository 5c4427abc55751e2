"""Settings for the whole test suite: hypothesis profiles and the markers.

Two hypothesis profiles, chosen by ``YAMABICO_HYPOTHESIS`` (``default`` when unset):

- ``default``: every property test runs its own example budget
  (:func:`tests.budget.examples`), without a deadline (first calls compile numba
  kernels) and without the too-slow health check (generated worlds are costly to draw);
  this is what ``make test`` and CI run;
- ``thorough``: the same with ten times the examples, for a long run before a release
  (``YAMABICO_HYPOTHESIS=thorough make test``).

Markers: ``hil`` marks the hardware-in-the-loop missions (whole missions of the daemon on
the simulated HAL); ``pytest -m 'not hil'`` runs the rest alone. ``wallclock`` marks the
tests whose verdict depends on wall time: rates, latencies and reply timeouts of real
processes, ptys and sockets. ``make test`` runs the rest on several workers
(pytest-xdist) and then these alone, so that no worker's load is what they measure.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings

from tests.budget import BASE_EXAMPLES

settings.register_profile(
    "default", max_examples=BASE_EXAMPLES, deadline=None,
    suppress_health_check=[HealthCheck.too_slow])
settings.register_profile(
    "thorough", parent=settings.get_profile("default"), max_examples=10 * BASE_EXAMPLES)
settings.load_profile(os.environ.get("YAMABICO_HYPOTHESIS", "default"))


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "hil: a hardware-in-the-loop mission on the simulated HAL "
        "(deselect with -m 'not hil')")
    config.addinivalue_line(
        "markers", "wallclock: times real clocks, real links or real processes; "
        "`make test` runs these alone, after the rest has run on several workers")
