"""``yamabico warmup``: compile the numba kernels now, so that no later run waits.

The planner's innermost loops and the sonar models of the simulator and of the
estimator are numba kernels compiled on their first use and cached
on disk next to their modules. The first run after an install would spend a while on
that in silence; the commands that plan say so on stderr once (:func:`note_if_compiling`),
and ``yamabico warmup`` does the compiling ahead of time, e.g. in a container image or a
robot's start-up script. It prints one line (``--json``: ``{"kernels": n, "compiled": n,
"seconds": t}``: the cached kernels, how many were compiled now rather than loaded from
the cache, and the time taken [s]).
"""

from __future__ import annotations

import argparse
import importlib
import time
from typing import Any

from .common import add_json_option, json_line, note

#: The modules whose numba kernels a query or a mission uses.
KERNEL_MODULES = (
    "planner.curves.kernels",
    "planner.endportions.kernels",
    "planner.query.geodesic",
    "planner.query.search",
    "planner.world.kernels",
    "sim_hal.kernels",
    "yamabico.kernels",
)

_noted = False


def _dispatchers() -> list[Any]:
    from numba.core.dispatcher import Dispatcher

    found: dict[int, Any] = {}
    for name in KERNEL_MODULES:
        module = importlib.import_module(name)
        for obj in vars(module).values():
            if isinstance(obj, Dispatcher):
                found[id(obj)] = obj
    return list(found.values())


def _cached(dispatcher: Any) -> bool | None:
    """Whether the on-disk cache holds a compiled copy of this kernel's source.

    ``None`` when the kernel is not cached at all or numba's cache cannot be read (its
    index is numba's own business, so any surprise there means "cannot tell").
    """
    try:
        cache_file = dispatcher._cache._cache_file
    except AttributeError:
        return None
    try:
        return bool(cache_file._load_index())
    except Exception:
        return None


def uncached_kernels() -> int:
    """How many of the planner's cached kernels have no compiled copy on disk yet."""
    return sum(1 for d in _dispatchers() if _cached(d) is False)


def note_if_compiling() -> None:
    """Say once on stderr that the kernels will be compiled now, if they will be."""
    global _noted
    if _noted:
        return
    _noted = True
    if uncached_kernels():
        note("compiling the numba kernels for their first use: this takes a while, "
             "once per install ('yamabico warmup' does it ahead of time)")


def warm_up_all() -> tuple[int, int]:
    """Compile (or load) every kernel; the number of kernels and of those compiled now."""
    from planner.query import warm_up
    from sim_hal.kernels import warm_up as warm_up_sim
    from yamabico.kernels import warm_up as warm_up_daemon

    before = uncached_kernels()
    warm_up()
    warm_up_sim()
    warm_up_daemon()
    return len(_dispatchers()), before - uncached_kernels()


def _cmd_warmup(args: argparse.Namespace) -> int:
    t0 = time.perf_counter()
    kernels, compiled = warm_up_all()
    seconds = time.perf_counter() - t0
    if args.json:
        print(json_line({"kernels": kernels, "compiled": compiled,
                         "seconds": round(seconds, 3)}))
    else:
        print(f"kernels ready: {kernels} cached kernels, {compiled} compiled now, "
              f"{seconds:.1f} s")
    return 0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``warmup`` command."""
    p = subparsers.add_parser(
        "warmup",
        help="compile the numba kernels now (for images and start-up scripts)",
        description=__doc__.splitlines()[0],
    )
    add_json_option(p, "the counts")
    p.set_defaults(func=_cmd_warmup)
