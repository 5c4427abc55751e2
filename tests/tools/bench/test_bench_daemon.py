"""The daemon bench's pairing of the flood writer's ESTOPs with the drive's e-stops."""

from __future__ import annotations

import math

from tools.bench.daemon import EstopWrite, pair_estops


def test_an_estop_that_stops_the_drive_before_its_write_returns_is_its_own() -> None:
    writes = [EstopWrite(1.000, 1.004), EstopWrite(2.000, 2.001), EstopWrite(3.000, 3.001)]
    # The first stopped the drive before the writer took its stamp; the second never did.
    stops = [1.002, 3.003]
    lat = pair_estops(writes, stops)
    assert math.isclose(lat[0], 0.002)
    assert math.isinf(lat[1])  # not paired with the third's e-stop
    assert math.isclose(lat[2], 0.003)
