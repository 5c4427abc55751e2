"""``make bench``: the benchmarks behind the project's speed goals.

Each benchmark is a function returning a :class:`~tools.bench.result.BenchResult`;
:func:`main` runs the ones asked for (all by default) and prints one table per
benchmark. Figures depend on the machine: the goals are stated for the project's 2-core
reference machine. Each table ends with the host's reference time before and after it
(:mod:`tools.bench.host`), which tells a slow host from slow code.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence

from tools.bench.distance import bench_distance
from tools.bench.host import reference_ms
from tools.bench.result import BenchResult


def _hal_frames() -> BenchResult:
    from tools.bench.hal import bench_hal_frames

    return bench_hal_frames()


def _sim_speed() -> BenchResult:
    from tools.bench.hal import bench_sim_speed

    return bench_sim_speed()


def _sim_mission() -> BenchResult:
    from tools.bench.sim import bench_sim

    return bench_sim()


def _net() -> BenchResult:
    from tools.bench.net import bench_net

    return bench_net()


def _plan() -> BenchResult:
    from tools.bench.plan import bench_plan

    return bench_plan()


def _world_small() -> BenchResult:
    from tools.bench.world import bench_world_small

    return bench_world_small()


def _daemon() -> BenchResult:
    from tools.bench.daemon import bench_daemon

    return bench_daemon()


def _methods() -> BenchResult:
    from tools.bench.methods import bench_methods

    return bench_methods()


def _realmaps() -> BenchResult:
    from tools.bench.realmaps import bench_realmaps

    return bench_realmaps()


def _endportions() -> BenchResult:
    from tools.bench.endportions import bench_endportions

    return bench_endportions()


BENCHMARKS: dict[str, Callable[[], BenchResult]] = {
    "distance": bench_distance,
    "world": _world_small,
    "net": _net,
    "endportions": _endportions,
    "plan": _plan,
    "methods": _methods,
    "realmaps": _realmaps,
    "daemon": _daemon,
    "hal": _hal_frames,
    "simulator": _sim_speed,
    "sim": _sim_mission,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmarks named in ``argv`` (all when none) and print their tables."""
    parser = argparse.ArgumentParser(prog="python -m tools.bench", description=__doc__)
    parser.add_argument("names", nargs="*", help=f"benchmarks to run: {', '.join(BENCHMARKS)}")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in BENCHMARKS]
    if unknown:
        parser.error(f"unknown benchmark(s) {', '.join(unknown)}; known: {', '.join(BENCHMARKS)}")
    for name in args.names or list(BENCHMARKS):
        before = reference_ms()
        res = BENCHMARKS[name]()
        res.notes.append(f"host ref (tools.bench.host): {before:.1f} ms before, "
                         f"{reference_ms():.1f} ms after; larger is a slower host")
        print(res.render(), flush=True)
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
