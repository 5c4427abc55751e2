"""The in-process drive's health: its answer while all is well is the full one."""

from __future__ import annotations

import asyncio
import contextlib

from hypothesis import given, settings
from hypothesis import strategies as st

from hal import HalOperationError, WheelSetpoint
from sim_hal.faults import FaultSet
from tests.budget import examples
from tests.sim_hal.test_inproc import make_runner

_HEALTH_OPS = st.lists(st.one_of(
    st.tuples(st.just("advance"), st.floats(0.001, 0.15)),
    st.tuples(st.just("silence"), st.sampled_from(["left", "right"]), st.booleans()),
    st.tuples(st.just("stall"), st.sampled_from(["left", "right", None])),
    st.tuples(st.just("bus_off"), st.booleans()),
    st.tuples(st.just("estop")),
    st.tuples(st.just("clear")),
    st.tuples(st.just("send")),
), min_size=4, max_size=30)


@settings(max_examples=examples(30))
@given(ops=_HEALTH_OPS)
def test_health_while_all_is_well_is_the_full_answer(ops: list[tuple[object, ...]]) -> None:
    # health() answers from a cache while nothing is wrong; whatever happens, the answer
    # must be the one worked out from every controller's status.
    async def scenario() -> None:
        faults = FaultSet()
        r = make_runner(faults)
        async with r.drive() as d:
            for op in ops:
                match op:
                    case ("advance", dt):
                        await r.advance(float(dt))  # type: ignore[arg-type]
                    case ("silence", name, on):
                        d.silence(str(name), bool(on))
                    case ("stall", name):
                        faults.motor_stall = name  # type: ignore[assignment]
                    case ("bus_off", on):
                        faults.bus_off = bool(on)
                    case ("estop",):
                        await d.estop()
                    case ("clear",):
                        with contextlib.suppress(HalOperationError):
                            await d.clear_faults()
                    case ("send",):
                        with contextlib.suppress(HalOperationError):
                            await d.send(WheelSetpoint(0.1, 0.1))
                assert d.health() == d._health_of(r.now()), op

    asyncio.run(scenario())
