"""Benchmarks printed by ``milsim bench`` as JSON (speed targets are checked here, never in unit tests).

Every ratio is measured within one run, because these machines are noisy:

- ``rig_frequency_response``: the frequency-response experiment's dwells (open-loop demand, 1 kHz ticks):
  real-time factor, and its wall time over the same number of bare ``mj_step`` calls at the same timestep.
- ``chirp``: the 30 s chirp MiL test with recording: wall time, real-time factor, the shares spent in
  physics, in the loop's Python and in recording, and the ratios to bare physics stepping of the whole
  run and of the loop alone (``loop_ratio_to_bare_mj_step``; target <= 1.3), the latter also in CPU time
  (``loop_cpu_ratio_to_bare_mj_step``: on a machine whose cores other processes share, the wall-time ratio
  grows with their load, the CPU-time ratio does not). The recording's figures are what it adds to the
  experiment's run, ``milsim run chirp``'s, against the same run without a recording
  (``recording_over_loop``: added wall time over the loop's; target < 0.10; ``recording_cpu_s``: the added
  CPU time of the process, every thread; :func:`bench_chirp`).
- ``hinf_1dof``: the Appendix 4.1.1 H-infinity design with 20 starts.
- ``hinf_multi``: the robust rig design (:mod:`milsim.compensators.hinf_robust`): 20 starts over its 20 plants.
- ``engine_mount``: the 2-DOF engine-mount MiL loop (real-time factor, ratio to bare stepping).
- ``rths_benchmark``: ticks per second of the vRTHS benchmark loop at 4096 Hz (sample controller and ATS).
- ``batch``: the lockstep runs (:mod:`milsim.batch_bench`): arm rigs on one mujoco.batch against bare
  ``Batch.step``, vRTHS plants vectorised (the compiled loop against the numpy loop), and a chunked sweep's
  peak memory; ``linear_plants`` (``--only linear-plants``) the vRTHS plants alone.

Targets (issues): real-time factor >= 50 on one core and ratio <= 1.5 for the rig and the chirp; the 1-DOF
H-infinity design under 5 s; 20 starts over 20 plants under 30 s.
"""

from __future__ import annotations

import contextlib
import functools
import json
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

__all__ = ["bare_physics", "bench_rig", "bench_chirp", "bench_hinf_multi", "bench_rths", "bench_batch", "run_all"]


def bare_physics(model: mujoco.MjModel, ticks: int, substeps: int, repeats: int = 3,
                 clock=time.perf_counter) -> float:
    """Best time [s] of ``ticks`` calls of ``mj_step(m, d, substeps)`` from the model's keyframe 0, by
    ``clock`` (wall time by default; ``time.thread_time`` for the CPU time)."""
    best = float("inf")
    for _ in range(repeats):
        data = mujoco.MjData(model)
        if model.nkey:
            mujoco.mj_resetDataKeyframe(model, data, 0)
        step = mujoco.mj_step
        start = clock()
        for _ in range(ticks):
            step(model, data, substeps)
        best = min(best, clock() - start)
    return best


def _best(fn, repeats: int) -> tuple[float, object]:
    best, out = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def bench_rig(repeats: int = 3) -> dict:
    """The frequency-response experiment's rig driving, against bare stepping."""
    from milsim.experiments import frequency_response as fr
    from milsim import arm
    from milsim.arm_rig import rig_config
    from milsim.rig import Rig

    config = fr.default_config()
    rig = Rig(rig_config())
    amplitude = arm.thesis_l1() * np.radians(config["amplitude_deg"])
    demands = [fr.dwell_demand(f, amplitude, config, rig.tick)[0]
               for f in np.geomspace(config["f_min"], config["f_max"], int(config["points"]))]
    ticks = sum(d.size for d in demands)

    def drive_all():
        for d in demands:
            rig.drive(d)

    wall, _ = _best(drive_all, repeats)
    bare = bare_physics(rig.model, ticks, rig.substeps, repeats)
    sim = ticks * rig.tick
    return {"simulated_s": sim, "wall_s": wall, "real_time_factor": sim / wall,
            "bare_mj_step_s": bare, "ratio_to_bare_mj_step": wall / bare,
            "timestep_s": rig.model.opt.timestep, "substeps_per_tick": rig.substeps,
            "us_per_mj_step": 1e6 * bare / (ticks * rig.substeps)}


#: Interleaved pairs (recorded, not recorded) the chirp's recording figure takes the best of, at least, and its
#: pair median is taken over: on this VM a single pair swings by tens of per cent when the host's speed changes
#: between its two runs (30 pairs of half-second runs here spread from -37 % to +82 % around a median of 6 %),
#: so the bench takes 20 pairs, where it took 10.
RECORDING_REPEATS = 20


@functools.cache
def _timed_recording_class():
    """A :class:`milsim.recording.Recording` that adds up the wall time the caller spends inside its methods
    (``busy_s``: opening, every send, the layout, closing and waiting for the file's flush), the part of a
    recording's cost that is measured directly rather than as the difference of two runs."""
    from milsim.recording import Recording

    def timed(method):
        @functools.wraps(method)
        def wrapper(self, *args, **kwargs):
            if getattr(self, "_in_call", False):  # a method calling another: counted once, outermost
                return method(self, *args, **kwargs)
            self._in_call = True
            start = time.perf_counter()
            try:
                return method(self, *args, **kwargs)
            finally:
                self.busy_s = getattr(self, "busy_s", 0.0) + time.perf_counter() - start
                self._in_call = False
        return wrapper

    names = [n for n, v in vars(Recording).items() if callable(v) and not n.startswith("_")] + ["__init__"]
    return type("TimedRecording", (Recording,), {n: timed(getattr(Recording, n)) for n in names})


class _OtherCoreBusy:
    """A process that spins on the machine's other core during :meth:`spell` (it is stopped with SIGSTOP
    otherwise, and killed when the ``with`` block of this object ends), for :func:`bench_chirp`'s
    ``other_core_busy_slowdown``: on a VM, work on one vCPU can slow the other (here by 0-30 %, as the host's
    load changes), and then the writer process's work costs the loop's core time although it runs on the
    other core."""

    def __enter__(self) -> "_OtherCoreBusy":
        import os
        import signal
        import subprocess
        import sys

        self.process = subprocess.Popen([sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.kill(self.process.pid, signal.SIGSTOP)
        return self

    def __exit__(self, *exc) -> None:
        self.process.kill()
        self.process.wait()

    @contextlib.contextmanager
    def spell(self):
        import os
        import signal

        os.kill(self.process.pid, signal.SIGCONT)
        try:
            yield
        finally:
            os.kill(self.process.pid, signal.SIGSTOP)


def bench_chirp(compensator: str = "hinf-rig", repeats: int = 3) -> dict:
    """The 30 s chirp with rig noise: the loop against bare physics, and what the recording adds.

    The loop's figures are :func:`milsim.experiments.chirp.run_one` (the loop, its reference and metrics;
    best of ``repeats``). The recording's are what a user of ``milsim run chirp`` pays: the experiment's whole
    run (``chirp.run``: the rig's cached characterisation, the run, its delay margin, its table and summary)
    with a real :class:`milsim.recording.Recording` (its file, its layout, the traces streamed while the loop
    runs, closed and flushed; ``recording_busy_s`` the time spent inside its calls, its open and close
    included, ``recording_busy_over_loop`` that over the paired loop's time, both within one run and so stable
    on a machine whose speed drifts) against the same run with the
    :class:`milsim.sweep.cases.NullRecording` a sweep's case runs with, interleaved, best of ``repeats`` (at
    least :data:`RECORDING_REPEATS`) each:
    ``recording_wall_s`` their difference in wall time, ``recording_over_loop`` that over the loop's wall
    time in the same pairs (target < 0.10; ``paired_loop_wall_s``, the best loop of the runs without a
    recording, measured over the same minutes as the difference: on this VM the machine's speed drifts by
    more than the recording costs between the loop figures measured first, ``loop_wall_s``, and the pairs;
    ``recording_over_first_loop`` the difference over those; ``recording_over_loop_pair_median`` the median over
    the pairs of each pair's own difference over its own loop, ``recording_over_loop_pairs`` all of them, sorted:
    a pair's two runs are adjacent in time, so the machine's drift between pairs cancels, where the difference of
    two bests can take them from different minutes), ``recording_cpu_s`` the CPU time the recording
    costs: ``recording_process_cpu_s``, the difference in the experiment's process's CPU time (every thread),
    plus ``recording_writer_cpu_s``, the writer server's (:mod:`milsim.rerun_writer`: the recording is written
    from a process of its own, so that its work runs on the other core while the loop runs, rather than
    being removed), and ``recording_main_thread_cpu_s`` the part on the thread that runs the experiment (what
    the wall time cannot go below while another core is free).

    What the other core's work costs the loop's core: after each pair, the run without a recording once more
    while a process spins on the other core (:class:`_OtherCoreBusy`); ``other_core_busy_slowdown`` the median
    over the pairs of that run's wall time over its pair's run without a recording, less 1 (0 where the cores
    do not slow each other). ``main_thread_preemptions`` and
    ``main_thread_preemptions_recorded``: the median number of times the experiment's thread lost its core
    to another thread in a run without and with a recording (involuntary context switches, Linux): the
    recording's sender thread wakes beside the loop (a writer server in SCHED_IDLE, which cannot preempt it,
    left the count as it was), and each preemption costs the loop the time it waits for its core back."""
    import sys

    from milsim.experiments import chirp
    from milsim.arm_rig import rig_config
    from milsim.characterisation import characterise
    from milsim.recording import application_id
    from milsim.rig import Rig
    from milsim.sweep.cases import NullRecording

    config = chirp.default_config().replace(compensator=compensator)
    base = rig_config(tick=config["tick"])
    char = characterise(base)
    rig = Rig(base.with_(calibration=char.calibration))
    runs = []
    run_wall, result = _best(lambda: runs.append(chirp.run_one(compensator, config, rig, char.equivalent_mass))
                             or runs[-1], repeats)
    loop_wall = min(r.loop.wall_time for r in runs)
    loop_cpu = min(r.loop.cpu_time for r in runs)
    ticks = result.loop.ticks
    bare = bare_physics(rig.model, ticks, rig.substeps, repeats)
    bare_cpu = bare_physics(rig.model, ticks, rig.substeps, repeats, clock=time.thread_time)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        characterise(base, cache_dir=out / "characterisation")  # the experiment's cache, as a second run finds it
        rrd = out / "chirp" / "chirp.rrd"

        busy: list[float] = []
        writer_cpu: list[float] = []  # the writer server's CPU time for each recording (milsim.rerun_writer)
        # the loop's own wall time within the runs without a recording (their run_one's loop: no stream), so
        # that the recording's figure and the loop it is set against are measured over the same minutes
        null_loops: list[float] = []
        run_one = chirp.run_one

        def timed_run_one(*args, **kwargs):
            run = run_one(*args, **kwargs)
            if kwargs.get("stream") is None and run.loop is not None:
                null_loops.append(run.loop.wall_time)
            return run

        def preemptions() -> int:  # the times this thread lost its core to another (Linux; 0 elsewhere)
            try:
                import resource

                return resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw
            except (ImportError, AttributeError):
                return 0

        def experiment(recorded: bool) -> tuple[float, float, float]:
            wall, cpu, main = time.perf_counter(), time.process_time(), time.thread_time()
            lost = preemptions()
            if recorded:
                recording = _timed_recording_class()(rrd, application_id=application_id("chirp"),
                                                     blueprint=chirp.blueprint(config))
            else:
                recording = NullRecording(rrd)
            with contextlib.redirect_stdout(sys.stderr):  # the monitors' warnings stay off the JSON
                chirp.run(config, recording)
            recording.close()
            if recorded:
                busy.append(recording.busy_s)
                writer_cpu.append(recording.writer_cpu_s or 0.0)
            switches[recorded].append(preemptions() - lost)
            return time.perf_counter() - wall, time.process_time() - cpu, time.thread_time() - main

        switches: dict[bool, list[int]] = {True: [], False: []}  # the main thread's preemptions, each run
        experiment(True), experiment(False)  # warm: the first recording of a process opens Rerun's machinery
        timings = {True: [], False: []}
        for counts in switches.values():
            counts.clear()
        other_core_busy: list[float] = []  # the run without a recording, the other core kept busy
        null_loops.clear()
        # the recording's figure is a difference of two runs of half a second, each varying by tens of ms on
        # a shared machine: the best of at least RECORDING_REPEATS pairs
        chirp.run_one = timed_run_one  # chirp.run calls the module's run_one
        try:
            with _OtherCoreBusy() as busy_core:
                for _ in range(max(repeats, RECORDING_REPEATS)):
                    for recorded in (False, True):
                        timings[recorded].append(experiment(recorded))
                    # the same run while a process spins on the other core (what the writer's work is, seen
                    # from the loop's core), after its pair: its loop is not one of the paired loops
                    with busy_core.spell():
                        other_core_busy.append(experiment(False)[0])
                    null_loops.pop()
                    switches[False].pop()
        finally:
            chirp.run_one = run_one
    (null_wall, null_cpu, null_main), (real_wall, real_cpu, real_main) = (
        [min(x[i] for x in timings[k]) for i in range(3)] for k in (False, True))
    record_wall, record_process_cpu, record_main = real_wall - null_wall, real_cpu - null_cpu, real_main - null_main
    record_writer_cpu = min(writer_cpu)
    # each pair's own difference over its own loop (the runs of a pair are adjacent in time, so a drift of the
    # machine's speed between pairs cancels), and their median, which a single disturbed run cannot move
    if len(null_loops) != len(timings[False]):
        raise RuntimeError(f"the chirp bench expected one loop a run, got {len(null_loops)} in {len(timings[False])}")
    pair_ratios = sorted((timings[True][i][0] - timings[False][i][0]) / null_loops[i] for i in range(len(null_loops)))
    other_core_slowdown = float(np.median([other_core_busy[i] / timings[False][i][0] - 1.0
                                           for i in range(len(other_core_busy))]))
    record_cpu = record_process_cpu + record_writer_cpu
    paired_loop = min(null_loops)
    total = run_wall + record_wall
    sim = ticks * rig.tick
    return {"compensator": compensator, "simulated_s": sim, "wall_s": total, "real_time_factor": sim / total,
            "loop_wall_s": loop_wall, "reference_and_metrics_wall_s": run_wall - loop_wall,
            "experiment_wall_s": null_wall, "experiment_recorded_wall_s": real_wall,
            "recording_wall_s": record_wall, "recording_cpu_s": record_cpu,
            "recording_process_cpu_s": record_process_cpu, "recording_writer_cpu_s": record_writer_cpu,
            "recording_repeats": max(repeats, RECORDING_REPEATS),
            "recording_busy_s": min(busy), "recording_busy_over_loop": min(busy) / paired_loop,
            "recording_main_thread_cpu_s": record_main, "bare_mj_step_s": bare,
            "share_physics": bare / total, "share_loop_python": (total - bare - record_wall) / total,
            "share_recording": record_wall / total, "paired_loop_wall_s": paired_loop,
            "recording_over_loop": record_wall / paired_loop,
            "recording_over_first_loop": record_wall / loop_wall,
            "recording_over_loop_pair_median": float(np.median(pair_ratios)),
            "recording_over_loop_pairs": pair_ratios,
            "recording_cpu_over_loop": record_cpu / loop_cpu,
            "other_core_busy_slowdown": other_core_slowdown,
            "main_thread_preemptions": float(np.median(switches[False])),
            "main_thread_preemptions_recorded": float(np.median(switches[True])),
            "ratio_to_bare_mj_step": total / bare, "loop_ratio_to_bare_mj_step": loop_wall / bare,
            "loop_cpu_ratio_to_bare_mj_step": loop_cpu / bare_cpu,
            "loop_us_per_tick": 1e6 * (loop_wall - bare) / ticks}


def run_all(repeats: int = 3) -> dict:
    out = {"rig_frequency_response": bench_rig(repeats), "chirp": bench_chirp(repeats=repeats)}
    try:
        from milsim import hinf
    except ImportError:  # pragma: no cover - the tuner is part of the package
        hinf = None
    if hinf is not None and hasattr(hinf, "bench"):
        out["hinf_1dof"] = hinf.bench()
        out["hinf_multi"] = bench_hinf_multi()
    from milsim.experiments import engine_mount

    out["engine_mount"] = engine_mount.bench(repeats)
    out["rths_benchmark"] = bench_rths()
    out["sweep"] = bench_sweep()
    out["batch"] = bench_batch()
    return out


def bench_hinf_multi() -> dict:
    """Wall time of the robust rig design (issue 14): 20 starts, seed 0, over the 20 plants its committed JSON
    records (each plant's identified A(s) and measured Meq, so no rig is characterised); target 30 s."""
    from milsim.compensators.hinf_robust import bench

    return bench()


def bench_rths(duration: float = 5.0) -> dict[str, float]:
    """Speed of the vRTHS loop (:func:`milsim.rths.simulate` on the one scheduler): the sample controller
    and the PI with the ATS (the costliest compensator) over ``duration`` s of El Centro's strong motion
    (from 5 s), nominal plant, noise and converters on. Ticks per second of wall time and the real-time
    factor at 4096 Hz."""
    from milsim import compensators, rths
    from milsim.compensators.rths import compensated_controller

    config = rths.SimulationConfig(start=5.0, duration=duration)
    out: dict[str, float] = {}
    for label, make in (("sample", rths.sample_controller),
                        ("ats", lambda: compensated_controller(compensators.get("ats", initial=(1.0, 0.0, 0.0))))):
        res = rths.simulate(make(), config=config)
        rate = res.t.size / res.wall_time
        out[f"rths_{label}_ticks_per_s"] = rate
        out[f"rths_{label}_realtime_factor"] = rate / rths.SAMPLE_RATE
    return out


def bench_batch(repeats: int = 2) -> dict:
    """The lockstep runs of issue 13 (:mod:`milsim.batch_bench`): 64 and 256 arm rigs on one mujoco.batch
    against bare ``Batch.step`` (target: >= 80 % of its throughput), vRTHS runs vectorised over 256 plants
    (target: 5000 plant-seconds per wall second), and the peak memory of a chunked sweep of 1000 and of
    10,000 cases (one chunk's traces at a time)."""
    from milsim import batch_bench, compensators, rths
    from milsim.arm_rig import rig_config
    from milsim.characterisation import characterise
    from milsim.compensators.rths import compensated_controller

    names = ("none", "lowpass-inverse", "hinf-c3", "hinf-rig", "extrapolation-1")
    blocks = {name: compensators.get(name).stepper(1e-3).block for name in names}
    char = characterise(rig_config())
    # the arm tests' monitors on every rig, as a sweep runs them
    out = {f"chirp_lockstep_{n}": batch_bench.chirp_lockstep(blocks, n=n, repeats=repeats, calibration=char.calibration,
                                                             reference_mass=char.equivalent_mass)
           for n in (64, 256)}

    out["linear_plants"] = batch_bench.linear_plants(linear_plant_controllers)
    out["sweep_memory"] = batch_bench.sweep_memory()
    return out


def linear_plant_controllers() -> list:
    """The controllers cycled over the linear-plants bench's runs: the sample controller, the sample PI, and the
    PI with third-order polynomial extrapolation (4 ms)."""
    from milsim import compensators, rths
    from milsim.compensators.rths import compensated_controller

    return [rths.sample_controller(), rths.pi_controller(),
            compensated_controller(compensators.get("extrapolation-3", delay=0.004))]


def bench_linear_plants() -> dict:
    """vRTHS runs vectorised over 256 perturbed plants (:func:`milsim.batch_bench.linear_plants`), each
    configuration in a fresh process: the sweep's path (the compiled loop reduced to J1-J9, setup included) on
    one and two threads against the target of 5000 plant-seconds per wall second, beside the compiled loop with
    traces and the numpy loop."""
    from milsim import batch_bench

    return batch_bench.linear_plants(linear_plant_controllers)


def bench_sweep() -> dict:
    """Speed-up of a sweep on two local Dask workers over one (:func:`milsim.sweep.bench.speedup`)."""
    from milsim import experiments
    from milsim.sweep.bench import speedup

    return speedup(experiments.get)


def main(repeats: int = 3) -> str:
    return json.dumps(run_all(repeats), indent=2)
