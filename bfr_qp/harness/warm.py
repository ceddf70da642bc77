"""Compile the numba kernels once, before parallel work: ``python -m bfr_qp.harness.warm``.

The compiled path (:mod:`bfr_qp.compiled`) compiles each kernel on its first call and
caches it on disk. On a fresh install that first call takes most of a minute for all
kernels together, and the parallel workers of ``bfr-qp compare`` would each compile the
same kernels at once. ``make setup`` runs this module instead: a few steps of every
method on every shipped scenario, in one process, compile every kernel a run reaches
(kernels met only on rare branches, such as the fallback chain's relaxed stage, compile
when first met). Without numba (or with ``BFR_QP_COMPILED=0``) it does nothing.
"""

from __future__ import annotations

import sys
import time

from bfr_qp import compiled

from .methods import available_methods, build_method
from .runner import simulate_interleaved
from .scenarios import available_scenarios, load_scenario

__all__ = ["warm_kernels"]


def warm_kernels(duration: float = 0.02, scenarios: list[str] | None = None) -> dict[str, int]:
    """Run every method for ``duration`` seconds of each scenario; compiled signatures per kernel.

    Args:
        duration: Seconds of each scenario's run (kinematic, the scenario's dt).
        scenarios: Scenario names (default: every shipped scenario).

    Returns:
        ``{kernel name: number of signatures in its dispatcher}`` (``{}`` without numba);
        a kernel called only from other kernels shows 0 when its callers came from
        the disk cache (it is compiled into them).
    """
    if not compiled.enabled():
        return {}
    for name in scenarios or available_scenarios():
        scenario = load_scenario(name)
        robot, path, region = scenario.build()
        methods = {
            m: build_method(m, robot, path, region, scenario.gains, "daqp")
            for m in available_methods()
        }
        simulate_interleaved(methods, scenario.start, scenario.dt, min(duration, scenario.duration))
    return {
        name: len(getattr(used, "signatures", ())) for name, (_, used) in compiled.KERNELS.items()
    }


def main() -> int:
    """Warm the kernels and say how many compiled (exit status 0)."""
    start = time.perf_counter()
    counts = warm_kernels()
    if not counts:
        print(f"kernels: {compiled.backend()} (nothing to compile)")
        return 0
    print(
        f"kernels: {compiled.backend()}, {len(counts)} compiled or loaded from the cache "
        f"in {time.perf_counter() - start:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
