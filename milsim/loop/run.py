"""Running the loop: :func:`run_loop` and its :class:`LoopResult`."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Mapping

import numpy as np

from milsim.lti import Stepper
from milsim.physical import Monitor, PhysicalSubstructure

from .compiled import compile_plan
from .config import LoopConfig
from .interrupts import check_interrupt, note_interrupt
from .plan import INTERRUPTED, make_plan
from .reference import run_reference

__all__ = ["LoopResult", "run_loop", "SIGNAL_UNITS", "BlockCallback"]

#: ``on_block(signals, start, stop)`` of :func:`run_loop`: ticks ``start`` to ``stop`` (exclusive) are done;
#: ``signals`` maps every recorded column and the inputs (z0, n, n_z1) to its array over the whole run,
#: final up to ``stop`` (the same arrays each call; slice them, do not keep a reference past the run).
BlockCallback = Callable[[Mapping[str, np.ndarray], int, int], None]

#: Units of the loop's own signals (the table in :mod:`milsim.loop`).
SIGNAL_UNITS = {"z0": "m", "n": "N", "n_z1": "m", "f": "N", "z1": "m", "w": "N", "z1m": "m", "z1d": "m", "z1c": "m"}


@dataclass
class LoopResult:
    """Traces of a loop run (arrays of equal length ``ticks``) and how it ended.

    Attributes
    ----------
    t : numpy.ndarray
        Tick times t_k = k T [s].
    signals : dict of str to numpy.ndarray
        The loop's signals (``z0, n, f, z1, w, z1m, z1d, z1c``, and ``n_z1`` when given), the blocks'
        further outputs by their names, and the recorded observables by theirs.
    completed : bool
    reason : str or None
        Why the run stopped early (fault, divergence, monitor, or Ctrl-C inside an interrupt scope:
        :mod:`milsim.loop.interrupts`), None if it completed.
    ticks : int
    wall_time : float
        Wall time of the ticks alone [s].
    cpu_time : float
        CPU time of this thread over the ticks [s] (unlike the wall time, not lengthened by other
        processes sharing the machine's cores).
    poses : dict
        3D poses of the rig (``physical.poses_from``), if recorded.
    counters : dict
        The physical substructure's counters at the end (``physical.counters()``), e.g. the valve's
        steps, saturated steps and end-stop steps.
    units : dict of str to str
        Unit of every signal.
    """

    t: np.ndarray
    signals: dict[str, np.ndarray]
    completed: bool
    reason: str | None
    ticks: int
    wall_time: float
    poses: dict[str, np.ndarray] = field(default_factory=dict)
    counters: dict[str, float] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    cpu_time: float = float("nan")


def _series(values, name: str, size: int | None = None) -> np.ndarray:
    x = np.asarray(values, dtype=float)
    if x.ndim != 1 or (size is not None and x.size != size):
        raise ValueError(f"{name} must be a 1-D array of one value per tick ({size}), got shape {x.shape}")
    return x


def run_loop(physical: PhysicalSubstructure, numerical: Stepper, compensator: Stepper,
             z0: np.ndarray, n: np.ndarray, config: LoopConfig = LoopConfig(), *,
             n_z1: np.ndarray | None = None, monitors: Mapping[str, Monitor] | None = None,
             on_block: BlockCallback | None = None, block_ticks: int = 4096) -> LoopResult:
    """Run a MiL test over the ticks of ``z0`` (the schedule in :mod:`milsim.loop`).

    Parameters
    ----------
    physical : PhysicalSubstructure
        The rig (reset before the run).
    numerical : Stepper
        ``step(z0, w) -> z1d`` or ``-> (z1d, y2, ...)``; further outputs are recorded under the names
        the block declares (``outputs``, or those of the DiscreteSS it steps).
    compensator : Stepper
        ``step(z1d) -> z1c`` (or a tuple whose first item is z1c, named like the numerical part's); with
        ``needs_measurement = True`` it is called as ``step(z1d, z1m)``.
    z0, n : array_like
        Input [m] and force noise [N] at every tick.
    config : LoopConfig
        Delays, converters, observables, poses.
    n_z1 : array_like, optional
        Noise [m] added to the measured displacement at every tick.
    monitors : mapping of str to Monitor, optional
        Signal name -> an online check called with that signal every tick (after the physical
        substructure's own fault check); a reason it returns stops the run. The physical substructure's
        own ``interlocks()`` (a mapping of the same kind, e.g. the rig's actuator capacity on z1c) are
        added, a monitor given here for the same signal replacing the interlock.
    on_block : callable, optional
        ``on_block(signals, start, stop)`` (:data:`BlockCallback`), called while the loop runs after every
        ``block_ticks`` ticks, and once more after the last tick for the ticks not handed over yet (a run
        that stops early: up to its stop), so that the ticks ``0 .. ticks`` reach it once each, in order,
        before this returns (a recording streams the traces this way, :class:`milsim.arm_run.TraceStream`).
        The ticks are the same bits with it or without; without it the loop has no blocks at all. The
        reference interpreter (``LoopConfig(compiled=False)``) calls it once, after the run.
    block_ticks : int
        Ticks of a block (>= 1), with ``on_block``.

    Returns
    -------
    LoopResult
    """
    check_interrupt()  # an invocation interrupted in an earlier loop stops here (milsim.loop.interrupts)
    z0 = np.asarray(z0, dtype=float)
    n = np.asarray(n, dtype=float)
    if z0.shape != n.shape or z0.ndim != 1:
        raise ValueError(f"z0 and n must be 1-D arrays of equal length, got {z0.shape} and {n.shape}")
    ticks = z0.size
    noise_z1 = None if n_z1 is None else _series(n_z1, "n_z1", ticks)
    if on_block is not None and not (isinstance(block_ticks, (int, np.integer)) and block_ticks >= 1):
        raise ValueError(f"block_ticks must be an integer >= 1, got {block_ticks!r}")
    # the physical substructure's own interlocks (e.g. milsim.monitors.ActuatorCapacity) run in every loop
    interlocks = physical.interlocks() if hasattr(physical, "interlocks") else {}
    if interlocks:
        monitors = {**interlocks, **(monitors or {})}  # a monitor given for the same signal replaces it
    plan = make_plan(physical, numerical, compensator, config, displacement_noise=noise_z1 is not None,
                     monitors=monitors)
    physical.reset()
    numerical.reset()
    compensator.reset()
    for _, monitor in plan.monitors:
        monitor.reset()
    program = compile_plan(plan, streaming=on_block is not None) if config.compiled else None
    done = [0]  # ticks handed to on_block
    inputs = {"z0": z0, "n": n, **({"n_z1": noise_z1} if noise_z1 is not None else {})}

    def hand_over(columns: np.ndarray, stop: int) -> None:
        start, done[0] = done[0], stop  # counted first: a Ctrl-C inside on_block must not hand it over twice
        on_block({**inputs, **dict(zip(plan.columns, columns))}, start, stop)

    z0_in, n_in = z0.tolist(), n.tolist()
    nz1_in = noise_z1.tolist() if noise_z1 is not None else None
    if program is not None:
        lag = plan.delays.get("z0", 0)  # z0 is known in advance: the compiled tick takes it delayed
        if lag:
            z0_in = [0.0] * min(lag, ticks) + z0_in[:max(ticks - lag, 0)]
    start, start_cpu = time.perf_counter(), time.thread_time()
    if program is not None:
        columns, pose_t, pose_q, reason = program.run(z0_in, n_in, nz1_in, hand_over, int(block_ticks))
    else:
        rows, pose_t, pose_q, reason = run_reference(plan, z0_in, n_in, nz1_in)
    wall, cpu = time.perf_counter() - start, time.thread_time() - start_cpu
    if reason == INTERRUPTED:
        note_interrupt()
    if program is None:
        width = len(plan.columns)
        columns = np.fromiter(rows, float, count=len(rows)).reshape(-1, width).T
    k = columns.shape[1]
    if on_block is not None and k > done[0]:
        hand_over(columns, k)  # the ticks of the last, partial block (a stop) or of the reference's run
    signals = {"z0": z0[:k], "n": n[:k]}
    if noise_z1 is not None:
        signals["n_z1"] = noise_z1[:k]
    signals.update(zip(plan.columns, columns))
    if not plan.record_w:
        signals["w"] = signals["f"] + signals["n"]  # the same IEEE addition as the tick's
    if not plan.record_z1m:
        signals["z1m"] = signals["z1"]
    units = dict(SIGNAL_UNITS)
    units.update({o.name: o.unit for o in plan.sense_observables + plan.advance_observables})
    for name in plan.numerical_outputs[1:] + plan.compensator_outputs[1:]:
        units[name] = "m"
    counters = physical.counters() if hasattr(physical, "counters") else {}
    tick = physical.tick
    # a pose stored at tick j is the state after advance(), i.e. at t_{j+1}
    poses = physical.poses_from((np.asarray(pose_t) + 1) * tick, pose_q) if pose_t else {}
    return LoopResult(t=np.arange(k) * tick, signals=signals, completed=reason is None, reason=reason, ticks=k,
                      wall_time=wall, poses=poses, counters=counters, units=units, cpu_time=cpu)
