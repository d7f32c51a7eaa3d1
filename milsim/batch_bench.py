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
- :func:`linear_plants`: vRTHS runs vectorised over perturbed plants (:func:`milsim.rths_batch.simulate_many`),
  each configuration in a fresh process: plant-seconds per wall second of the whole call, setup included, and
  of its tick loop; the sweep's path (the runs reduced to J1-J9) against the target of 5000.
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


_LINEAR_SCRIPT = r"""
import hashlib, importlib, json, math, sys, time
import numpy as np
from milsim import rths
from milsim.rths_batch import LAST_LOOP, simulate_many
args = json.loads(sys.argv[1])
module, name = args["controllers"].split(":")
make = getattr(importlib.import_module(module), name)
n, options = args["n"], args["options"]
config = rths.SimulationConfig(start=args["start"], duration=args["duration"])
record = rths.load_ground_motion(config.ground_motion, config.scale, config.start, config.duration)
reference = rths.reference_response(config, record.sampled(config.tick))
plants = rths.perturbed_plants(n, 2020)
if options.get("compiled", True):
    import milsim.plugin._rths  # its import is not the call's
calls = []
for _ in range(args["repeats"]):  # the same runs again, each on controllers of their own
    controllers = []
    while len(controllers) < n:
        controllers += make()
    controllers = controllers[:n]
    begin, cpu = time.perf_counter(), time.process_time()
    results = simulate_many(controllers, plants, config, list(range(n)), ground_motion=record, reference=reference,
                            **options)
    total, cpu = time.perf_counter() - begin, time.process_time() - cpu
    calls.append({"call_s": total, "process_cpu_s": cpu, "loop_s": LAST_LOOP["wall_s"],
                  "loop_thread_cpu_s": LAST_LOOP["thread_cpu_s"]})
out = dict(min(calls, key=lambda c: c["call_s"]))
out["calls_s"] = [c["call_s"] for c in calls]
if options.get("output", "traces") == "traces":
    out["ticks"] = sum(int(r.t.size) for r in results)
    digest = hashlib.sha256()
    for r in results:
        for k in ("x_t", "x_m", "r", "u", "f", "force"):
            digest.update(np.ascontiguousarray(getattr(r, k)).tobytes())
        digest.update(repr((r.completed, r.reason)).encode())
    out["traces_sha256"] = digest.hexdigest()
    # the criteria of the traces (what the reduced runs are checked against)
    out["criteria"] = [rths.criteria(r).as_dict() if r.completed else None for r in results]
else:
    out["ticks"] = sum(r.ticks for r in results)
    out["criteria"] = [r.criteria.as_dict() if r.criteria is not None else None for r in results]
out["simulated_plant_s"] = out["ticks"] * config.tick
print(json.dumps(out))
"""


def linear_plants(controllers, *, n: int = 256, duration: float = 10.0, start: float = 5.0,
                  threads: tuple[int, ...] = (1, 2), repeats: int = 5) -> dict:
    """``controllers()`` -> the controllers of one group (cycled over ``n`` runs; a module-level function, which
    each run imports): the vRTHS loop on ``n`` perturbed plants (the benchmark's trials of seed 2020) over
    ``duration`` s of El Centro from ``start``, each configuration in a fresh process (so that none starts on
    a heap an earlier one warmed; the inputs built before the clock): the numpy loop, the compiled loop with
    traces on each of ``threads``, and the sweep's path, the compiled loop reduced to J1-J9
    (``output="metrics"``, as :mod:`milsim.sweep.batch_runner` calls it) on each of ``threads``.

    ``plant_seconds_per_wall_s`` of each is the whole :func:`milsim.rths_batch.simulate_many` call, setup
    included; ``loop_plant_seconds_per_wall_s`` the tick loop alone. The sweep path's configurations make the
    call ``repeats`` times in their process (as a sweep's worker calls it chunk after chunk) and report the
    fastest (the figures above) beside the median (``median_plant_seconds_per_wall_s``; every call's wall time
    in ``calls_s``): on this shared 2-core VM one call of the sweep's path took 0.39 to 1.06 s within minutes.
    Checks: the compiled traces equal the numpy loop's (a digest of every trace), the reduced criteria those of
    the numpy loop's traces (J1 and the peaks equal, the NRMS errors within 1e-12 relative:
    ``max_nrms_rel_diff``). The figure against issue 13's target is the sweep path's best."""
    target = f"{controllers.__module__}:{controllers.__qualname__}"
    if "<locals>" in target:
        raise ValueError(f"controllers must be a module-level function (each run imports it), got {target}")
    out: dict = {"plants": n}
    configs = [("numpy", {"compiled": False})]
    configs += [(f"compiled_{t}_thread{'s' if t > 1 else ''}", {"compiled": True, "threads": t}) for t in threads]
    configs += [(f"sweep_path_{t}_thread{'s' if t > 1 else ''}", {"compiled": True, "threads": t, "output": "metrics"})
                for t in threads]
    runs = {}
    for label, options in configs:
        args = {"controllers": target, "n": n, "duration": duration, "start": start, "options": options,
                "repeats": repeats if options.get("output") == "metrics" else 1}
        done = subprocess.run([sys.executable, "-c", _LINEAR_SCRIPT, json.dumps(args)], capture_output=True,
                              text=True, check=True)
        figures = json.loads(done.stdout.strip().splitlines()[-1])
        runs[label] = figures
        sim_s = figures["simulated_plant_s"]
        out[label] = {"simulated_plant_s": sim_s, "call_s": figures["call_s"], "loop_s": figures["loop_s"],
                      "plant_seconds_per_wall_s": sim_s / figures["call_s"],
                      "loop_plant_seconds_per_wall_s": sim_s / figures["loop_s"],
                      "process_cpu_s": figures["process_cpu_s"], "calls_s": figures["calls_s"],
                      "median_plant_seconds_per_wall_s": sim_s / float(np.median(figures["calls_s"])),
                      "completed": sum(c is not None for c in figures["criteria"])}
        if options.get("threads", 1) == 1:  # the calling thread's CPU time is the whole loop's
            out[label]["loop_thread_cpu_s"] = figures["loop_thread_cpu_s"]
    want = runs["numpy"]["criteria"]
    for label, figures in runs.items():
        if label.startswith("compiled"):
            out[label]["equals_numpy"] = figures["traces_sha256"] == runs["numpy"]["traces_sha256"]
            out[label]["loop_speedup_over_numpy"] = out["numpy"]["loop_s"] / out[label]["loop_s"]
        elif label.startswith("sweep_path"):
            exact, worst = True, 0.0
            for a, b in zip(figures["criteria"], want):
                if (a is None) != (b is None):
                    exact = False
                    continue
                if a is None:
                    continue
                exact &= all(a[k] == b[k] for k in ("J1", "J3", "J5", "J8", "J9"))
                worst = max([worst] + [abs(a[k] - b[k]) / abs(b[k]) for k in ("J2", "J4", "J6", "J7") if b[k]])
            out[label]["criteria_equal_numpy"] = bool(exact and worst <= 1e-12)
            out[label]["max_nrms_rel_diff"] = worst
    best = max((v["plant_seconds_per_wall_s"] for k, v in out.items() if k.startswith("sweep_path")), default=0.0)
    out["plant_seconds_per_wall_s"] = best
    out["median_plant_seconds_per_wall_s"] = max(
        (v["median_plant_seconds_per_wall_s"] for k, v in out.items() if k.startswith("sweep_path")), default=0.0)
    out["target_plant_seconds_per_wall_s"] = 5000.0  # issue 13: the sweep, setup included
    return out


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
