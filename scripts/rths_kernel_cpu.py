"""CPU time of the compiled vRTHS loop alone (milsim/plugin/rths_kernel.cc), per run and tick, on one thread.

``milsim bench --only linear-plants`` times whole :func:`milsim.rths_batch.simulate_many` calls, each in a
fresh process. This script separates the loop's own CPU time (``LAST_LOOP["thread_cpu_s"]``, the calling
thread's, which the machine's other load does not inflate) from the rest: it prepares 256 perturbed plants
(1 s of El Centro by default) as the bench does and runs the loop twice in this process with traces (the second
on a heap the first touched) and twice reduced to J1-J9 (``output="metrics"``, the sweep's path, whose noise
draws are inside the loop), and reports the CPU nanoseconds a run and tick of each second run.

    python scripts/rths_kernel_cpu.py [DURATION_S]
"""

from __future__ import annotations

import sys

from milsim import compensators, rths
from milsim.compensators.rths import compensated_controller
from milsim.rths_batch import LAST_LOOP, simulate_many


def main(duration: float = 1.0, n: int = 256) -> dict:
    config = rths.SimulationConfig(start=5.0, duration=duration)
    plants = rths.perturbed_plants(n, 2020)
    pick = (rths.sample_controller, rths.pi_controller,
            lambda: compensated_controller(compensators.get("extrapolation-3", delay=0.004)))
    out: dict = {"plants": n}
    for output in ("traces", "metrics"):
        for _ in range(2):
            runs = simulate_many([pick[i % 3]() for i in range(n)], plants, config, list(range(n)), compiled=True,
                                 output=output)
        ticks = sum(r.t.size if output == "traces" else r.ticks for r in runs)
        ns = 1e9 * LAST_LOOP["thread_cpu_s"] / ticks
        out[output] = {"cpu_ns_per_plant_tick": ns, "plant_seconds_per_cpu_s": 1e9 / ns * config.tick}
    return out


if __name__ == "__main__":
    print(main(float(sys.argv[1]) if len(sys.argv) > 1 else 1.0))
