"""Benchmarks of the lockstep runs (``milsim bench --only batch``; issue 13's targets), each a ratio or a rate
measured within one run, because the machines are shared:

- :func:`chirp_lockstep`: N arm rigs in lockstep (:func:`milsim.batch_loop.run_lockstep`) against bare
  ``Batch.step`` of the same models, N and threads, from the same settled states and with the same demands
  (replayed), as many ticks with the same substeps and stage.
  ``loop_throughput_ratio`` (rig-ticks a second of the lockstep loop over bare stepping's; target >= 0.8
  at N >= 64; a rig that stops early counts only its ticks) compares the ticks alone;
  ``run_throughput_ratio`` adds the settling (10 s a rig, all distinct here), the set-up and the results to
  the time but counts only the test's ticks; ``run_throughput_ratio_settling_counted`` counts the settling's
  physics steps too (as ticks of ``substeps`` steps), which a sweep must run on every distinct rig: that is
  the whole run's physics over the whole run's time, against bare stepping's.
  The two are timed alternately, best of ``repeats``, so that a change of the machine's load hits both.
- :func:`linear_plants`: vRTHS runs vectorised over perturbed plants (:func:`milsim.rths_batch.simulate_many`):
  plant-seconds per wall second (target 5000), the ticks alone and with the per-run setup.
- :func:`sweep_memory`: peak resident memory of a chunked chirp sweep of ``small`` and of ``large`` cases, each
  in a fresh process (its ``VmHWM``, Linux): the traces of one chunk at a time, so the two peaks are equal
  whatever the number of cases.

The caller hands in the compensators' blocks (the core does not import :mod:`milsim.compensators`).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Mapping

import mujoco
import mujoco.batch
import numpy as np

from milsim.lti import DiscreteSS

__all__ = ["chirp_lockstep", "linear_plants", "sweep_memory"]


class _Bare:
    """Bare ``Batch.step`` of the lockstep run's models: settled once as the rigs settle (untimed), then each
    timed run restores that state and replays the rigs' recorded demands, one ``ctrl`` write and one
    ``Batch.step(nstep=substeps, stage=mjSTAGE_VEL)`` a tick: the same physics of the same motion, without
    the loop."""

    def __init__(self, models: list, keyframe: int, actuator: int, settle_steps: int, nthread: int):
        self.batch = mujoco.batch.Batch(models[0], len(models), nthread, persistent=True)
        self.batch.set_models(models)
        self.batch.reset(keyframe=keyframe)
        self.ctrl = self.batch.bind("ctrl")[:, actuator]
        self.ctrl[:] = 0.0
        self.batch.step(None, settle_steps, 0)
        self.batch.forward()
        self.settled = self.batch.state.copy()

    def run(self, demands: np.ndarray, substeps: int) -> float:
        batch, ctrl = self.batch, self.ctrl
        batch.state[:] = self.settled
        batch.forward()
        stage = int(mujoco.mjtStage.mjSTAGE_VEL)
        start = time.perf_counter()
        for row in demands:
            np.copyto(ctrl, row)
            batch.step(None, substeps, stage)
        return time.perf_counter() - start


def chirp_lockstep(blocks: Mapping[str, DiscreteSS], *, n: int = 64, nthread: int = 2, duration: float = 10.0,
                   repeats: int = 2, calibration=None, reference_mass: float | None = None) -> dict:
    """``n`` perturbed arm rigs (bulk modulus, supply pressure, spool bandwidth, friction within +-20 %, a
    noise seed each) under the given compensators in turn, on the chirp test of ``duration`` s (the ratio
    does not depend on it), against bare stepping. With ``reference_mass`` [kg] each case runs the arm
    tests' monitors as a sweep does (:func:`milsim.arm_run.default_monitors`), else the rigs' interlocks."""
    import functools

    from milsim.arm_run import ChirpTest, default_monitors
    from milsim.arm_rig import rig_config
    from milsim.batch_loop import LockstepCase, run_lockstep
    from milsim.noise import RigNoise
    from milsim.rig import Rig
    from milsim.signals import Chirp

    rng = np.random.default_rng(13)
    names = list(blocks)
    cases = []
    for i in range(n):
        f = rng.uniform(0.8, 1.2, 4)
        plugin = {"beta": 1e9 * f[0], "ps": 3.8e6 * f[1], "spoolfreq": 16.0 * f[2], "cfext": 2800.0 * f[3],
                  "cfret": 2400.0 * f[3]}
        config = rig_config(plugin=plugin, calibration=calibration)
        test = ChirpTest(chirp=Chirp(duration=duration), noise=RigNoise(seed=i))
        _, z0, noise = test.inputs(config.tick)
        watch = (None if reference_mass is None else
                 functools.partial(default_monitors, numerical=test.numerical, reference_mass=reference_mass))
        cases.append(LockstepCase(config, test.numerical.discretise(config.tick), blocks[names[i % len(names)]],
                                  z0, noise, test.loop, watch))
    templates = [Rig(c.rig.with_(settle_time=0.0)) for c in cases]
    lead = templates[0]
    models, substeps = [r.model for r in templates], lead.substeps
    ticks = int(cases[0].z0.size)
    bare = _Bare(models, lead.keyframe_id, lead.actuator_id,
                 int(round(cases[0].rig.settle_time / lead.model.opt.timestep)), nthread)
    best_run = best_loop = best_bare = float("inf")
    demands = None
    for _ in range(repeats):
        start = time.perf_counter()
        results = run_lockstep(cases, nthread=nthread, record=("z1", "z1c", "u", "u_raw"))
        best_run = min(best_run, time.perf_counter() - start)
        best_loop = min(best_loop, results[0].wall_time)
        completed = sum(r.completed for r in results)
        run_ticks = sum(r.ticks for r in results)  # a rig that stops early steps no more
        if demands is None:  # each rig's demand, held after it stopped
            demands = np.zeros((ticks, n))
            for i, r in enumerate(results):
                z1c = r.signals["z1c"]
                demands[:z1c.size, i] = z1c
                demands[z1c.size:, i] = z1c[-1] if z1c.size else 0.0
        best_bare = min(best_bare, bare.run(demands, substeps))
    tick = templates[0].tick
    bare_rate = n * ticks / best_bare  # rig-ticks per second
    settle_ticks = n * int(round(cases[0].rig.settle_time / lead.model.opt.timestep)) / substeps
    return {"rigs": n, "threads": nthread, "ticks": ticks, "completed": completed, "compensators": names,
            "monitors": "default_monitors" if reference_mass is not None else "interlocks",
            "rig_ticks_run": run_ticks, "bare_batch_step_s": best_bare, "lockstep_loop_s": best_loop,
            "lockstep_run_s": best_run, "bare_us_per_simulation_step": 1e6 * best_bare / (n * ticks * substeps),
            "loop_throughput_ratio": run_ticks / best_loop / bare_rate,
            "run_throughput_ratio": run_ticks / best_run / bare_rate,
            "run_throughput_ratio_settling_counted": (run_ticks + settle_ticks) / best_run / bare_rate,
            "rig_seconds_per_wall_s": run_ticks * tick / best_loop,
            "rig_seconds_per_wall_s_with_settling": run_ticks * tick / best_run,
            "bare_rig_seconds_per_wall_s": bare_rate * tick}


def linear_plants(controllers, *, n: int = 256, duration: float = 10.0, start: float = 5.0,
                  threads: tuple[int, ...] = (1, 2)) -> dict:
    """``controllers()`` -> the controllers of one group (cycled over ``n`` runs): the vRTHS loop on ``n``
    perturbed plants (the benchmark's trials of seed 2020) over ``duration`` s of El Centro from ``start``, in
    the compiled kernel (:mod:`milsim.rths_batch`) on each of ``threads`` and in the numpy loop it replaces,
    in the same run: plant-seconds per wall second of the loop (and of the loop's CPU time, which the
    machine's other load does not inflate), and whether every run's traces equal the numpy loop's."""
    import numpy as np

    from milsim import rths
    from milsim.rths_batch import LAST_LOOP, simulate_many

    config = rths.SimulationConfig(start=start, duration=duration)
    record = rths.load_ground_motion(config.ground_motion, config.scale, config.start, config.duration)
    reference = rths.reference_response(config, record.sampled(config.tick))
    plants = rths.perturbed_plants(n, 2020)
    out: dict = {"plants": n}
    runs = {}
    for label, options in [("numpy", {"compiled": False}),
                           *((f"compiled_{t}_thread{'s' if t > 1 else ''}", {"compiled": True, "threads": t})
                             for t in threads)]:
        begin, cpu = time.perf_counter(), time.process_time()
        results = simulate_many(_fresh(controllers, n), plants, config, list(range(n)), ground_motion=record,
                                reference=reference, **options)
        total, cpu = time.perf_counter() - begin, time.process_time() - cpu
        loop = results[0].wall_time
        loop_cpu = LAST_LOOP["thread_cpu_s"]
        sim = sum(r.t.size for r in results) * config.tick
        runs[label] = results
        out[label] = {"simulated_plant_s": sim, "loop_s": loop, "with_setup_s": total,
                      "plant_seconds_per_wall_s": sim / loop, "plant_seconds_per_wall_s_with_setup": sim / total,
                      "process_cpu_s_with_setup": cpu, "completed": sum(r.completed for r in results)}
        if options.get("threads", 1) == 1:  # the calling thread's CPU time is the whole loop's
            out[label].update(loop_thread_cpu_s=loop_cpu, plant_seconds_per_loop_cpu_s=sim / loop_cpu)
    fields = ("x_t", "x_m", "r", "u", "f", "force")
    for label, results in runs.items():
        if label != "numpy":
            out[label]["equals_numpy"] = all(np.array_equal(getattr(a, k), getattr(b, k))
                                             for a, b in zip(results, runs["numpy"]) for k in fields)
            out[label]["speedup_over_numpy"] = out["numpy"]["loop_s"] / out[label]["loop_s"]
    best = max((v["plant_seconds_per_wall_s"] for k, v in out.items() if k.startswith("compiled")), default=0.0)
    out["plant_seconds_per_wall_s"] = best
    out["target_plant_seconds_per_wall_s"] = 5000.0  # issue 13
    return out


def _fresh(controllers, n: int) -> list:
    out: list = []
    while len(out) < n:
        out += controllers()
    return out[:n]


_MEMORY_SCRIPT = r"""
import json, sys
from milsim import experiments, sweep
from milsim.sweep.batch_runner import LockstepRunner
from milsim.sweep.spec import parse_spec
data, folder = json.loads(sys.argv[1]), sys.argv[2]
spec = parse_spec(data, lambda name: sweep.override_keys(name, experiments.get), sweep.EXPERIMENTS)
run = sweep.run_sweep(spec, folder + "/out", LockstepRunner(experiments.get, folder + "/cache", 0))
# the high-water mark of this process's own memory (getrusage's ru_maxrss would keep the parent's, forked)
hwm = [line for line in open("/proc/self/status") if line.startswith("VmHWM:")][0].split()
print(json.dumps({"cases": len(run.rows), "peak_rss_bytes": int(hwm[1]) * 1024}))
"""


def sweep_memory(*, small: int = 1000, large: int = 10000, chunk: int = 100, duration: float = 0.2) -> dict:
    """Peak resident memory of two chunked chirp sweeps (``small`` and ``large`` cases of ``duration`` s on
    the nominal rig, five compensators, a noise seed each), each in a fresh process."""
    from milsim.arm_rig import rig_config
    from milsim.characterisation import characterise

    out: dict = {"chunk": chunk, "duration_s": duration}
    with tempfile.TemporaryDirectory(prefix="milsim-batch-memory-") as tmp:
        root = Path(tmp)
        characterise(rig_config(), cache_dir=root / "characterisation")  # each sweep reads it from its cache
        for label, cases in (("small", small), ("large", large)):
            folder = root / label
            shutil.copytree(root / "characterisation", folder / "cache" / "characterisation")
            data = {"experiment": "chirp", "samples": cases // 5, "seed": 3, "chunk": chunk,
                    "fixed": {"duration": duration, "tail": 0.0},
                    "axes": {"seed": {"seed": True},
                             "compensator": ["none", "lowpass-inverse", "hinf-c3", "hinf-rig", "extrapolation-1"]}}
            begin = time.perf_counter()
            done = subprocess.run([sys.executable, "-c", _MEMORY_SCRIPT, json.dumps(data), str(folder)],
                                  capture_output=True, text=True, check=True)
            figures = json.loads(done.stdout.strip().splitlines()[-1])
            out[f"{label}_cases"] = figures["cases"]
            out[f"{label}_peak_rss_mb"] = figures["peak_rss_bytes"] / 2 ** 20
            out[f"{label}_wall_s"] = time.perf_counter() - begin
    ticks = int(round(duration / 1e-3))
    out["chunk_traces_mb"] = chunk * ticks * 4 * 8 / 2 ** 20
    out["peak_ratio_large_over_small"] = out["large_peak_rss_mb"] / out["small_peak_rss_mb"]
    return out
