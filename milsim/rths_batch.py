"""Many vRTHS benchmark runs at once: the loop of :func:`milsim.rths.simulate` vectorised with numpy over N
plants (issue 13, "the linear benchmark plant vectorised").

Each run is a plant (:class:`milsim.rths.PlantParameters`: transfer system and specimen, e.g. a perturbed
trial), a tracking controller and a noise seed; all share one :class:`milsim.rths.SimulationConfig` apart
from the seed (record, case, timing, rate, converters). Every tick is the one the single run's loop
computes (:mod:`milsim.rths.timing`), as arrays over the runs:

- the plant is :class:`milsim.rths.ControlPlant` with its exact solver and the capacity checked (its linear
  update-then-output block of (x, F_act), and the load cell's force from the Derivative blocks or the
  actuator's exact force); its faults (divergence, capacity) stop a run with the plant's own message;
- the numerical substructure, the controller's prefilter and PI are each rig's
  :class:`milsim.lti.DiscreteSS`, stepped by :class:`milsim.bank.LinearBank` (the scalar steppers'
  sums, in their order); the converters clip and round half to even as :class:`milsim.loop.Converter`;
- delays, noises (drawn per run exactly as ``simulate`` draws them) and the demand's divergence check are
  the loop's.

So each run's :class:`milsim.rths.RTHSResult` equals ``simulate`` of that run alone, bit for bit
(``tests/test_rths_batch.py``). Not vectorised (:func:`refusal` says why; a sweep runs such cases one at a
time): adaptive prefilters, the ode4 solver, the saturating capacity, the ideal transfer.

The loop runs in the compiled kernel ``milsim.plugin._rths`` (``milsim/plugin/rths_kernel.cc``) where it is
built, the numpy loop kept as the reference (``compiled=False``): the kernel does the same operations in the
same order (each block's row sums term by term in ascending column order, a product then a sum, no fused
multiply-add; the converters' rounding half to even; the delays as ring buffers), so its results equal the
numpy loop's bit for bit (``tests/test_rths_batch.py``, also through its 16-run vector path, on two threads,
and with runs stopping on the capacity). It stops after a tick whose checks flag a run; the runs that fault
stop here (the plant's own messages) and it goes on. Runs are independent, so tiles of them may run on
``threads`` threads (the kernel releases the GIL).

Two outputs: ``output="traces"`` (every run's :class:`milsim.rths.RTHSResult`), and ``output="metrics"``,
the sweep's path (:mod:`milsim.sweep.batch_runner`): the kernel reduces each run to what J1-J9 need as it goes
(sums, peaks and J1's cross sums a block of ticks at a time; :func:`_reduced_criteria`), so no trace is
kept, and the kernel draws each run's sensor noise a tick at a time in its tile's thread, with numpy's own
normal generator on the run's Generators (the same streams as :func:`milsim.rths.simulate.sensor_noises`, bit
for bit). Its J1, J3, J5, J8 and J9 equal those of the traces;
J2, J4, J6 and J7 come from one pass of sums instead of numpy's two-pass standard deviation, within 1e-12
relative (measured: 4e-15; ``tests/test_rths_batch.py`` checks them against ``rths.criteria`` of
``rths.simulate`` of each run alone). The setup discretises each distinct plant once (a sweep runs each
plant under several controllers) and builds no :class:`milsim.rths.ControlPlant` (its scalar stepper compiles
code) unless a run faults and its message is wanted.

Speed (issue 13's target: 5000 plant-seconds per wall second for the sweep, setup included; ``milsim bench
--only linear-plants``, 256 perturbed plants, 10 s of El Centro, each configuration in a fresh process, the
sweep's path the fastest of 5 calls): 3330-6832 on two threads in seven runs (5000 in four), the host varying
the machine's speed by up to 1.7x within seconds. Where one thread's time goes: the kernel's tick loop with its
noise draws about 0.58 s (the draws, numpy's own normals at 12-15 ns each, about 0.25 s), J1's correlation
0.07 s, the setup 30-38 ms: every distinct plant is sampled at once
(:func:`milsim.rths.control_plant.exact_blocks`, :func:`milsim.rths.frame.numerical_substructures`, the same
bits as one by one; 56-84 ms one at a time). The setup's matrix exponentials (three a plant, 6x6 to 8x8)
run with scipy's OpenBLAS on one thread (:class:`_OneBlasThread`).

Length: over 600 lines, because the numpy loop (the reference) and the compiled kernel's set-up are kept
side by side, with the reduced mode's sums (J1-J9 without traces) that the sweep's path uses beside the
criteria they must equal.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np

from milsim.bank import LinearBank
from milsim.loop import Converter
from milsim.loop.plan import DEMAND_LIMIT, DIVERGENCE
from milsim.lti import DiscreteSS

__all__ = ["OUTPUTS", "RunMetrics", "refusal", "simulate_many"]


def refusal(controller, config) -> str | None:
    """Why a run of ``controller`` under ``config`` cannot be vectorised, or None."""
    from milsim.rths import timing as timings

    if config.solver != "exact" or config.capacity_mode != "check":
        return "only the exact solver with the capacity checked is vectorised"
    pre = controller.prefilter
    if pre is not None and (getattr(pre, "needs_measurement", False)
                            or not isinstance(getattr(pre, "block", None), DiscreteSS)):
        return "the prefilter is not a linear time-invariant block"
    if controller.pi is None:
        return "a controller without its PI is not vectorised"
    loop = timings.loop_config(config.timing, config.converter if config.converters else None)
    if set(loop.delays) - {"z0", "f"} or set(loop.converters) - {"z1", "z1d", "z1c"}:
        return "the timing's delays or converters are not vectorised"
    return None


class _Convert:
    """:class:`milsim.loop.Converter` over arrays: clip to +-limit, then quantum * round-half-even(x / quantum);
    NaN passes."""

    def __init__(self, converter: Converter):
        self.limit, self.quantum = float(converter.limit), float(converter.quantum)

    def __call__(self, x: np.ndarray, out: np.ndarray) -> np.ndarray:
        np.clip(x, -self.limit, self.limit, out=out)
        if self.quantum:
            np.divide(out, self.quantum, out=out)
            np.round(out, out=out)
            np.multiply(out, self.quantum, out=out)
        return out


#: Most runs the compiled loop steps together: 256 runs' block coefficients (about 160 numbers a run) are
#: 330 kB, in the second-level cache; smaller tiles pay the tick's fixed costs more often (measured here:
#: 135 ns of CPU a run and tick in tiles of 16, 60 ns in tiles of 256).
TILE = 256


#: The last loop of :func:`simulate_many` (for ``milsim bench``): its wall time, the CPU time of the calling
#: thread (all of the loop's with one thread; the machine's other load does not inflate it), the path taken.
LAST_LOOP: dict = {}


#: What :func:`simulate_many` returns: every run's traces (:class:`milsim.rths.RTHSResult`), or only its
#: criteria (:class:`RunMetrics`; the compiled loop reduces each run as it goes, no trace is kept).
OUTPUTS = ("traces", "metrics")
#: Ticks of the reduced loop's blocks: J1's cross sums are formed a block of ticks at a time from the block's
#: x_m and x_t1 (two rows a tick), 2 x 512 ticks of 256 runs being 2 MB, within this machine's second-level
#: caches (1 MB a core).
J1_BLOCK = 512


@dataclass(frozen=True)
class RunMetrics:
    """One run of :func:`simulate_many` with ``output="metrics"``: its outcome and its J1-J9, no traces.

    Attributes
    ----------
    controller : str
    plant : PlantParameters
    config : SimulationConfig
        The run's (its noise seed).
    completed : bool
    reason : str or None
        Why the run stopped (the plant's own message, as :func:`milsim.rths.simulate` gives it).
    ticks : int
        Ticks run.
    criteria : Criteria or None
        J1-J9 of a completed run (:func:`milsim.rths.criteria`; ``J1_subsample`` is NaN: the reduced loop does
        not search negative lags), None when the run stopped or its criteria are undefined (``error``).
    error : str or None
        Why a completed run has no criteria (the ValueError :func:`milsim.metrics.rths_criteria` raises).
    counters : dict
        ``saturated_ticks`` and ``peak_force`` [N], as the run's.
    wall_time : float
        The loop's wall time [s] (all runs' together).
    """

    controller: str
    plant: object
    config: object
    completed: bool
    reason: str | None
    ticks: int
    criteria: object | None
    error: str | None
    counters: dict
    wall_time: float


class _Faults:
    """The plant's own fault message of run ``i`` at its (x, F_act): a :class:`milsim.rths.ControlPlant` is built
    only for a run that is flagged (most never are)."""

    def __init__(self, plants, tick, force, config):
        self.plants, self.tick, self.force, self.config = plants, tick, force, config

    def __call__(self, i: int, x: float, f_act: float) -> str | None:
        from milsim import rths

        c = self.config
        p = rths.ControlPlant(self.plants[i], self.tick, force=self.force, solver=c.solver, capacity=c.capacity,
                              capacity_mode=c.capacity_mode)
        p._x, p._f_act = float(x), float(f_act)
        return p.fault()


def _stop_runs(k: int, z1c, x, f_act, limit, capacity, faults, active, reasons, ends,
               runs: slice = slice(None)) -> bool:
    """After a tick ``k`` whose checks flagged a run: stop each run that faulted (the demand's divergence, or
    the plant's own fault message), in place; whether any run is still active. ``runs``: the runs whose
    values are at tick ``k`` (the others are not looked at)."""
    scope = np.zeros(active.size, dtype=bool)
    scope[runs] = True
    suspects = np.flatnonzero(scope & active & (~(np.abs(z1c) < DEMAND_LIMIT) | ~(np.abs(x) < limit)
                                                | ~(np.abs(f_act) <= capacity)))
    for i in suspects.tolist():
        if not -DEMAND_LIMIT < z1c[i] < DEMAND_LIMIT:
            reason = DIVERGENCE
        else:
            reason = faults(i, x[i], f_act[i])
        if reason is not None:
            reasons[i], active[i], ends[i] = reason, False, k + 1
    return bool(active[runs].any())


def _kernel_bank(blocks: Sequence[DiscreteSS]) -> tuple:
    """Blocks as the compiled loop takes them: ``[A B; C D]`` of every run as (rows, columns, n) and ``[x0; u]``
    as (columns, n), the layout of :class:`milsim.bank.LinearBank` (smaller blocks padded with zero states),
    with each row's columns whose coefficient is nonzero in some run."""
    n = len(blocks)
    nx = max(b.nstates for b in blocks)
    nu, ny = blocks[0].ninputs, blocks[0].noutputs
    r, m = nx + ny, nx + nu
    c, v = np.zeros((r, m, n)), _zeros(m, n)
    distinct: dict[int, np.ndarray] = {}
    for i, b in enumerate(blocks):
        if id(b) not in distinct:  # runs that share a block share its padded matrix
            k = b.nstates
            full = np.zeros((r, m))
            full[:k, :k], full[:k, nx:] = b.A, b.B
            full[nx:, :k], full[nx:, nx:] = b.C, b.D
            distinct[id(b)] = full
        c[:, :, i] = distinct[id(b)]
        v[:b.nstates, i] = b.x0
    nonzero = np.any(c != 0.0, axis=2)
    cols = np.zeros((r, m), dtype=np.int32)
    for row in range(r):
        js = np.flatnonzero(nonzero[row])
        cols[row, :js.size] = js
    return c, v, _zeros(r, n), cols, nonzero.sum(axis=1).astype(np.int32), nx, nu, ny


@dataclass
class _Runs:
    """What the loops of :func:`simulate_many` share: the runs' blocks, inputs, limits and state."""

    ticks: int
    n: int
    tick: float
    z0: np.ndarray
    blocks: tuple          # (numerical, prefilter, pi, plant): a list of DiscreteSS each
    conv: dict
    inner_da: object
    inner_ad: object
    lag_f: int
    specimen: tuple        # (ke, ce, me)
    limit: np.ndarray
    capacity: np.ndarray
    faults: _Faults
    derivative: bool
    extras: int
    names: list
    active: np.ndarray
    ends: np.ndarray
    reasons: list
    peak: np.ndarray


def _zeros(*shape: int) -> np.ndarray:
    """Zeros, C-contiguous, starting on a 64-byte cache line. The compiled loop's tiles share every (rows, n)
    array that it writes a tick at a time, each tile its own columns; numpy starts such arrays 32 bytes into
    a line here, so the line holding a tile boundary's columns was written by both threads in every row
    (false sharing). On a line of its own, a tile of a multiple of 8 runs starts a line. (Measured: within
    this machine's noise, 0.763 against 0.799 s of CPU, best of 6 calls of the bench's 256 plants on 2
    threads.)"""
    count = int(np.prod(shape))
    raw = np.zeros(count + 8)
    start = (-raw.ctypes.data % 64) // 8
    return raw[start:start + count].reshape(shape)


def _converters(r: _Runs) -> tuple:
    conv = r.conv
    out = tuple((name in conv, conv[name].limit if name in conv else 0.0, conv[name].quantum if name in conv else 0.0)
                for name in ("f", "z1", "z1d", "z1c"))
    return out + tuple((c is not None, c.limit if c else 0.0, c.quantum if c else 0.0) for c in (r.inner_da, r.inner_ad))


def _tiles(n: int, threads: int, run_tile) -> None:
    """``run_tile(lo, hi)`` over tiles of at most :data:`TILE` runs, on ``threads`` threads."""
    share = -(-n // threads)  # runs a thread, rounded up
    size = min(TILE, -(-share // 8) * 8)  # a multiple of 8 runs: each tile starts a cache line (_zeros)
    tiles = [(lo, min(lo + size, n)) for lo in range(0, n, size)]
    if threads == 1 or len(tiles) == 1:
        for lo, hi in tiles:
            run_tile(lo, hi)
    else:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=threads) as pool:
            for future in [pool.submit(run_tile, lo, hi) for lo, hi in tiles]:
                future.result()


def _run_compiled(kernel, r: _Runs, noise, threads: int, reduce=None) -> dict | None:
    """The loop of :func:`simulate_many` in the compiled kernel (``milsim/plugin/rths_kernel.cc``): the same
    operations in the same order over the runs; after a tick whose checks flag a run, the runs that fault stop
    here (:func:`_stop_runs`) and the kernel goes on from the next tick; tiles of runs on ``threads`` threads.

    ``noise``: ``(noise_x, noise_f)`` as (ticks, n) arrays, or (reduced only) :class:`_Draws`, each run's
    noise generators, from which the kernel draws a tick at a time in its tile's thread. ``reduce``: None (the
    traces, returned by name) or ``(reference (ticks, 3), max_lag, xt1_extra)``: the runs reduced to what
    J1-J9 need, returned by name."""
    n, ticks = r.n, r.ticks
    kbanks = tuple(_kernel_bank(b) for b in r.blocks)
    x, f, f_act, dx, observed = (_zeros(n) for _ in range(5))
    state = (x, f, f_act, dx, observed, r.peak)
    ring = _zeros(max(r.lag_f, 1), n)
    planes = ["f", "z1", "z1d", "z1c", "w", "z1m", "r", "F", *r.names[6:6 + r.extras]]
    if reduce is None:
        # not zeroed: the loop writes every trace a result reads (up to each run's end); f and z1 it does not record
        rec = np.empty((8 + r.extras, ticks, n))
        extra_arrays = tuple(np.zeros(1) for _ in range(9))
        mode, max_lag, xt1_extra, width = 0, 0, -1, 1
    else:
        reference, max_lag, xt1_extra = reduce
        rec = np.zeros(1)
        sums, peaks = _zeros(12, n), _zeros(5, n)
        cross, head, xt_ring = _zeros(max_lag + 1, n), _zeros(max(max_lag, 1), n), _zeros(max_lag + 1, n)
        width = min(J1_BLOCK, ticks) or 1
        extra_arrays = (_zeros(8, n), np.ascontiguousarray(reference[:ticks], dtype=float), sums, peaks, cross,
                        head, xt_ring, _zeros(width, n), _zeros(max_lag + width, n))
        mode = 2
    fixed = (np.ascontiguousarray(r.z0, dtype=float),)
    middle = (rec, *state, *(np.ascontiguousarray(a, dtype=float) for a in r.specimen), ring, _zeros(2, n))
    converters = _converters(r)
    settings = (float(r.tick), int(r.lag_f), 0, bool(r.derivative), float(DEMAND_LIMIT), float(r.limit.min()),
                float(r.capacity.min()), r.extras, mode)
    draws, noise_arrays = None, noise
    if isinstance(noise, _Draws):
        if reduce is None:
            raise ValueError("the kernel draws the noise in the reduced loop only")
        draws = (noise.bitgens_x, noise.bitgens_f, noise.rms_x, noise.rms_f)
        noise_arrays = (np.zeros(1), np.zeros(1))  # not read
    active = r.active

    def run_tile(lo: int, hi: int) -> None:
        # the runs are independent: a tile of them through every tick (the kernel releases the GIL)
        tile = slice(lo, hi)
        pos = 0
        # the traces' loop in one span; the reduced one in blocks of J1_BLOCK ticks (J1's cross sums a block)
        span = width if reduce is not None else ticks
        spans = [(k, min(k + span, ticks)) for k in range(0, ticks, span)] if ticks else []
        # the noise of run i at tick k: [k * stride + i]; a row (n,) is every tick's
        stride = 0 if noise_arrays[0].ndim == 1 else n
        arrays = (*fixed, *noise_arrays, *middle, *extra_arrays)
        for start, end in spans:
            k = start
            while k < end:
                k, pos = kernel.run(k, ticks, n, lo, hi, kbanks, arrays, converters,
                                    (*settings[:2], pos, *settings[3:], end, stride, max_lag,
                                     xt1_extra, start, width), draws)
                if k >= end:
                    if reduce is not None:  # J1's cross sums of the block's ticks
                        kernel.correlate(extra_arrays[7], extra_arrays[8], cross, n, lo, hi, width, end - start,
                                         max_lag)
                    break
                z1c = rec[3, k] if reduce is None else extra_arrays[0][3]
                if not _stop_runs(k, z1c, x, f_act, r.limit, r.capacity, r.faults, active, r.reasons, r.ends, tile):
                    return
                # a stopped run: its blocks at zero, its values cleared, so that no check sees it again
                drop = np.flatnonzero(~active[tile]) + lo
                for c, v, *_ in kbanks:
                    c[:, :, drop] = 0.0
                    v[:, drop] = 0.0
                for arr in (x, f, f_act, dx, observed):
                    arr[drop] = 0.0
                k += 1

    _tiles(n, threads, run_tile)
    if reduce is None:
        # f and z1 are not recorded (no result reads them); every other trace is written up to each run's end
        return {name: trace for name, trace in zip(planes, rec) if name not in ("f", "z1")}
    return {"sums": sums, "peaks": peaks, "cross": cross, "head": head, "xt_ring": xt_ring}


def _run_numpy(r: _Runs, noise_x: np.ndarray, noise_f: np.ndarray) -> dict:
    """The loop of :func:`simulate_many` in numpy (the reference the kernel is tested against); noises (ticks,
    n). Returns the records by name."""
    n, ticks, conv, tick = r.n, r.ticks, r.conv, r.tick
    numerical, prefilter, pi, plant = (LinearBank(b) for b in r.blocks)
    inner_da, inner_ad, derivative = r.inner_da, r.inner_ad, r.derivative
    ke, ce, me = r.specimen
    limit, capacity, active, peak = r.limit, r.capacity, r.active, r.peak
    f_line = deque(np.zeros(n) for _ in range(r.lag_f))
    rec = {name: np.zeros((ticks, n)) for name in r.names}
    x, f, f_act, dx = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    observed = np.zeros(n)
    tmp, tmp2 = np.empty(n), np.empty(n)
    rec_f, rec_z1, rec_z1d, rec_z1c, rec_w, rec_z1m, rec_r, rec_F = (rec[k] for k in
                                                                      ("f", "z1", "z1d", "z1c", "w", "z1m", "r", "F"))
    extra = [rec[name] for name in r.names[6:6 + r.extras]]
    with np.errstate(all="ignore"):
        for k in range(ticks):
            # 1 sense (the plant's state at t_k), 2 w and z1m
            rec_f[k] = f
            rec_z1[k] = x
            rec_F[k] = observed
            w = np.add(f, noise_f[k], out=tmp)
            if "f" in conv:
                w = conv["f"](w, tmp)
            if r.lag_f:
                f_line.append(w.copy())
                w = f_line.popleft()
            rec_w[k] = w
            z1m = rec_z1m[k]
            np.add(x, noise_x[k], out=z1m)
            if "z1" in conv:
                conv["z1"](z1m, z1m)
            # 3 the numerical substructure, its A/D
            v_z0, v_w = numerical.inputs
            v_z0[:] = r.z0[k]
            v_w[:] = w
            y = numerical.step()
            z1d = rec_z1d[k]
            np.copyto(z1d, y[0])
            for j, row in enumerate(extra):
                row[k] = y[j + 1]
            if "z1d" in conv:
                conv["z1d"](z1d, z1d)
            # 4 the tracking controller: r = DA(prefilter(x_t)), u = PI(AD(r - x_m))
            ref = rec_r[k]
            np.copyto(ref, prefilter.step(z1d)[0])
            if inner_da is not None:
                inner_da(ref, ref)
            e = np.subtract(ref, z1m, out=tmp)
            if inner_ad is not None:
                inner_ad(e, e)
            z1c = rec_z1c[k]
            np.copyto(z1c, pi.step(e)[0])
            if "z1c" in conv:
                conv["z1c"](z1c, z1c)
            # 5 actuate, 6 advance: (x, F_act) at t_k+1, the load cell's force
            x_old = x.copy() if derivative else None
            out = plant.step(z1c)
            np.copyto(x, out[0])
            np.copyto(f_act, out[1])
            np.copyto(observed, f_act)
            np.fmax(peak, np.abs(f_act), out=peak)  # "if a > peak: peak = a" (a NaN leaves it)
            if derivative:
                new_dx = np.subtract(x, x_old, out=tmp)
                new_dx /= tick
                ddx = np.subtract(new_dx, dx, out=tmp2)
                ddx /= tick
                np.copyto(dx, new_dx)
                np.multiply(ke, x, out=f)
                f += ce * dx
                f += me * ddx
            else:
                np.copyto(f, f_act)
            # the checks: the demand's divergence, then the plant's faults
            nan_sum = np.abs(z1c).max()
            bad = (not nan_sum < DEMAND_LIMIT or not np.abs(x).max() < limit.min()
                   or not np.abs(f_act).max() <= capacity.min())
            if bad:
                if not _stop_runs(k, z1c, x, f_act, limit, capacity, r.faults, active, r.reasons, r.ends):
                    break
                # a stopped run: its blocks at zero, its values cleared, so that no check sees it again
                for bank in (numerical, plant, prefilter, pi):
                    bank.take(active)
                for arr in (x, f, f_act, dx, observed):
                    arr[~active] = 0.0
    return rec


def _reduced_criteria(red: dict, ticks: int, reference: np.ndarray, tick: float, max_lag: int) -> list:
    """J1-J9 of every run from the reduced loop's sums (:func:`_run_compiled`), as
    :func:`milsim.metrics.rths_criteria` forms them from the traces of ``ticks`` ticks: the peaks (J3, J5, J8,
    J9) bit for bit (the same differences and maxima); the standard deviations from one pass of sums instead of
    numpy's two passes of pairwise sums, and J1's Pearson coefficients from direct sums instead of an FFT
    correlation of centred signals: J2, J4, J6, J7 to about 1e-14 relative, J1 (the first lag of the largest
    coefficient, in 0.1 ms) equal unless two lags' coefficients tie to that precision. Each entry is a
    :class:`milsim.rths.Criteria` (``J1_subsample`` NaN) or the message of the ValueError the traces' criteria
    raise."""
    from milsim import metrics

    n_ticks = ticks
    if n_ticks < 2 * max_lag + 3:
        message = f"run is too short for J1: {n_ticks} ticks, need {2 * max_lag + 3}"
        return [message] * red["sums"].shape[1]
    s, p = red["sums"], red["peaks"]
    y = np.asarray(reference[:n_ticks], dtype=float)
    y_std = [float(np.std(y[:, j])) for j in range(3)]
    y_peak = [float(np.max(np.abs(y[:, j]))) for j in range(3)]
    with np.errstate(all="ignore"):
        def std(row):
            mean = s[row] / n_ticks
            return np.sqrt(np.maximum(s[row + 1] / n_ticks - mean * mean, 0.0))

        xt1_std, e2_std, e4_std, e6_std, e7_std = std(0), std(4), std(6), std(8), std(10)
        # J1: the Pearson coefficient of m[l:] with r[:N-l] at l = 0..L (m = x_m, r = x_t1)
        lags = np.arange(max_lag + 1)
        count = (n_ticks - lags)[:, None]
        head = np.concatenate([np.zeros((1, s.shape[1])), np.cumsum(red["head"][:max_lag], axis=0)])
        head2 = np.concatenate([np.zeros((1, s.shape[1])), np.cumsum(red["head"][:max_lag] ** 2, axis=0)])
        # the last L values of x_t1, newest first: ring slot (N - 1 - j) mod (L + 1)
        slots = (n_ticks - 1 - np.arange(max_lag)) % (max_lag + 1)
        tail_values = red["xt_ring"][slots]
        tail = np.concatenate([np.zeros((1, s.shape[1])), np.cumsum(tail_values, axis=0)])
        tail2 = np.concatenate([np.zeros((1, s.shape[1])), np.cumsum(tail_values ** 2, axis=0)])
        sa, saa = s[2] - head[lags], s[3] - head2[lags]
        sb, sbb = s[0] - tail[lags], s[1] - tail2[lags]
        cov = red["cross"] - sa * sb / count
        var_a, var_b = saa - sa * sa / count, sbb - sb * sb / count
        den = np.sqrt(np.clip(var_a, 0.0, None) * np.clip(var_b, 0.0, None))
        coeff = cov / den
    out = []
    for i in range(s.shape[1]):
        if y_std[0] == 0.0 or y_std[1] == 0.0 or y_std[2] == 0.0 or xt1_std[i] == 0.0:
            out.append("reference has zero std; the normalised error is undefined")
            continue
        if 0.0 in (y_peak[0], y_peak[1], y_peak[2], float(p[0, i])):
            out.append("reference is zero everywhere; the normalised peak error is undefined")
            continue
        d = den[:, i]
        if np.any(d <= 1e-300 * np.maximum(1.0, np.abs(cov[:, i]))) or np.any(d == 0.0):
            out.append("reference and measured must not be constant over the lag window")
            continue
        lag = int(np.argmax(coeff[:, i]))  # the first of equal maxima, as MATLAB's max (metrics.rths_j1)
        j1 = math.floor(10000.0 * lag * tick + 0.5) / 10.0
        out.append(metrics.RTHSCriteria(
            J1=j1, J2=100.0 * float(e2_std[i]) / float(xt1_std[i]), J3=100.0 * float(p[1, i]) / float(p[0, i]),
            J4=100.0 * float(e4_std[i]) / y_std[0], J5=100.0 * float(p[2, i]) / y_peak[0],
            J6=100.0 * float(e6_std[i]) / y_std[1], J7=100.0 * float(e7_std[i]) / y_std[2],
            J8=100.0 * float(p[3, i]) / y_peak[1], J9=100.0 * float(p[4, i]) / y_peak[2], J1_subsample=math.nan))
    return out


class _OneBlasThread:
    """Scipy's bundled OpenBLAS on one thread while the setup discretises its plants, then as it was.

    The setup's matrix exponentials (6x6 to 8x8, three a plant) cost about 0.05 ms each on one thread; with
    OpenBLAS's second thread woken for their solves they took 1.4-8 ms each on this 2-core machine shared with
    other jobs (and its worker then spins on a core the loop's threads need). One thread gives the same bits
    (the solves of these sizes split no sum; ``tests/test_rths_batch.py`` compares with ``simulate``, which
    runs at the library's default). Without the library's thread control (another BLAS), nothing changes."""

    def __enter__(self):
        self.lib, self.before = None, None
        try:
            import ctypes

            import scipy.linalg  # noqa: F401  (its OpenBLAS loaded)

            with open("/proc/self/maps") as maps:
                paths = {line.split()[-1] for line in maps if "scipy_openblas-" in line and ".so" in line}
            for path in sorted(paths):
                lib = ctypes.CDLL(path)
                if hasattr(lib, "scipy_openblas_set_num_threads") and hasattr(lib, "scipy_openblas_get_num_threads"):
                    self.lib, self.before = lib, int(lib.scipy_openblas_get_num_threads())
                    lib.scipy_openblas_set_num_threads(1)
                    break
        except (OSError, ImportError, ValueError):
            self.lib = None
        return self

    def __exit__(self, *exc):
        if self.lib is not None:
            self.lib.scipy_openblas_set_num_threads(self.before)
        return False


def simulate_many(controllers: Sequence, plants: Sequence, config, seeds: Sequence[int], *, ground_motion=None,
                  reference: np.ndarray | None = None, compiled: bool | None = None, threads: int = 1,
                  output: str = "traces") -> list:
    """Run ``controllers[i]`` on ``plants[i]`` with noise seed ``seeds[i]``, all under ``config`` (its own
    seed ignored), vectorised (module docstring); one :class:`milsim.rths.RTHSResult` each, or with
    ``output="metrics"`` one :class:`RunMetrics` (its J1-J9, no traces).

    ``compiled``: the loop in the compiled kernel (True; ``milsim/plugin/rths_kernel.cc``), in numpy (False:
    the reference the kernel is tested against), or the kernel where it is built (None, the default). Both
    give the same results. ``threads``: the compiled loop's threads (tiles of runs; the runs are independent,
    so the results do not depend on it). ``output="metrics"`` in the kernel reduces each run as it goes
    (:func:`_reduced_criteria` says how close its J1-J9 are to those of the traces); in numpy it forms them
    from the traces (:func:`milsim.rths.criteria`).

    Raises
    ------
    ValueError
        For a run :func:`refusal` refuses (naming the reason and the run), a controller discretised at
        another tick, an unknown ``output``, or ``compiled=True`` without the kernel built. The stability
        check of ``simulate`` is the caller's (a run it refuses never starts).
    """
    from milsim import rths
    from milsim.rths import timing as timings
    from milsim.rths.control_plant import exact_blocks
    from milsim.rths.frame import numerical_substructures
    from milsim.rths.plant import DIVERGENCE_LIMIT

    n = len(controllers)
    if isinstance(threads, bool) or int(threads) != threads or threads < 1:
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    threads = int(threads)
    if output not in OUTPUTS:
        raise ValueError(f"output must be one of {', '.join(OUTPUTS)}, got {output!r}")
    if not (n == len(plants) == len(seeds)) or n == 0:
        raise ValueError(f"give one plant and one seed per controller, got {n}, {len(plants)} and {len(seeds)}")
    tick = config.tick
    for i, c in enumerate(controllers):
        reason = refusal(c, config)
        if reason:
            raise ValueError(f"run {i} ({c.name}): {reason}")
        if abs(c.tick - tick) > 1e-12 * tick:
            raise ValueError(f"run {i} ({c.name}): discretised at {1 / c.tick:g} Hz, the runs at {config.rate:g} Hz")
    from milsim.plugin import extension

    kernel = extension("_rths", compiled)
    case = rths.load_building_case(config.case)
    record = ground_motion if ground_motion is not None else rths.load_ground_motion(
        config.ground_motion, config.scale, config.start, config.duration)
    ag = record.sampled(tick)
    ticks = ag.size
    ref = reference if reference is not None else rths.reference_response(config, ag)
    converter = config.converter if config.converters else None
    loop = timings.loop_config(config.timing, converter)
    inner = timings.inner_converters(config.timing, converter)
    force_mode = timings.force_sensing(config.timing)
    # each distinct plant discretised once (a sweep runs every plant under several controllers), all of them
    # at once (exact_blocks, numerical_substructures: exact_block's and numerical_substructure's bits)
    distinct_plants = {(p.transfer, p.specimen): p for p in plants}
    specimens = list(dict.fromkeys(p.specimen for p in plants))
    with _OneBlasThread():
        plant_blocks = dict(zip(distinct_plants, exact_blocks(list(distinct_plants.values()), tick)))
        numerical_blocks = dict(zip(specimens, numerical_substructures(case, specimens, tick,
                                                                       discretisation=config.timing)))
    numerical = [numerical_blocks[p.specimen] for p in plants]
    outputs = numerical[0].outputs
    # no prefilter: r = x_t, the static gain 1 (1.0 * x_t is x_t, bit for bit)
    through = DiscreteSS([], [], [], [[1.0]], tick, ("x_t",), ("r",), name="no prefilter")
    blocks = (numerical, [c.prefilter.block if c.prefilter is not None else through for c in controllers],
              [c.pi.block for c in controllers], [plant_blocks[(p.transfer, p.specimen)] for p in plants])
    lag_z0 = int(loop.delays.get("z0", 0))
    z0 = np.concatenate([np.zeros(min(lag_z0, ticks)), ag[:max(ticks - lag_z0, 0)]]) if lag_z0 else ag
    names = ["f", "z1", "z1d", "z1c", "w", "z1m", *outputs[1:], "r", "F"]
    runs = _Runs(ticks=ticks, n=n, tick=tick, z0=z0, blocks=blocks,
                 conv={name: _Convert(ch) for name, ch in loop.converters.items()},
                 inner_da=_Convert(converter) if inner[0] is not None else None,
                 inner_ad=_Convert(converter) if inner[1] is not None else None,
                 lag_f=int(loop.delays.get("f", 0)),
                 specimen=tuple(np.array([getattr(p.specimen, k) for p in plants])
                                for k in ("stiffness", "damping", "mass")),
                 limit=np.full(n, float(DIVERGENCE_LIMIT)), capacity=np.full(n, float(config.capacity)),
                 faults=_Faults(plants, tick, force_mode, config), derivative=force_mode == "derivative",
                 extras=len(outputs) - 1, names=names, active=np.ones(n, dtype=bool), ends=np.full(n, ticks),
                 reasons=[None] * n, peak=_zeros(n))
    configs = [replace(config, seed=int(seed)) for seed in seeds]
    reduce = output == "metrics" and kernel is not None
    start, cpu_start = time.perf_counter(), time.thread_time()
    if reduce:
        # each run's noise generators, from which the kernel draws a tick at a time in its tile's thread (the
        # same streams as sensor_noises draws at once); no noise: zeros, read a tick at a time (stride 0)
        noise = _noise_draws(configs, tick) if config.noise else (np.zeros(n), np.zeros(n))
        xt1_extra = 0 if config.timing == "reference" else -1  # x_t1: x1 (unconverted), or z1d
        red = _run_compiled(kernel, runs, noise, threads, (ref, rths.J1_MAX_LAG_TICKS, xt1_extra))
    else:
        # the noises, drawn by simulate's own function (its displacement and force streams of each run's seed)
        noise_x, noise_f = np.zeros((ticks, n)), np.zeros((ticks, n))
        if config.noise:
            from milsim.rths.simulate import sensor_noises

            for i, c in enumerate(configs):
                noise_x[:, i], noise_f[:, i] = sensor_noises(c, ticks)
        if kernel is not None:
            rec = _run_compiled(kernel, runs, (noise_x, noise_f), threads)
        else:
            rec = _run_numpy(runs, noise_x, noise_f)
    wall = time.perf_counter() - start
    LAST_LOOP.update(wall_s=wall, thread_cpu_s=time.thread_time() - cpu_start, compiled=kernel is not None,
                     threads=threads, output=output)

    ends, reasons, peak = runs.ends, runs.reasons, runs.peak
    if reduce:
        crit = _reduced_criteria(red, ticks, ref, tick, rths.J1_MAX_LAG_TICKS)
        results = []
        for i, c in enumerate(controllers):
            done = reasons[i] is None
            value = crit[i] if done else None
            results.append(RunMetrics(c.name, plants[i], configs[i], done, reasons[i], int(ends[i]),
                                      value if not isinstance(value, str) else None,
                                      value if isinstance(value, str) else None,
                                      {"saturated_ticks": 0.0, "peak_force": float(peak[i])}, wall))
        return results
    results = []
    for i, c in enumerate(controllers):
        k = int(ends[i])
        s = {name: trace[:k, i].copy() for name, trace in rec.items()}
        if config.timing == "reference":
            x_t = np.column_stack([s["x1"], s["x2"], s["x3"]])
        else:
            x_t = np.column_stack([s["z1d"], s["x2"], s["x3"]])
        counters = {"saturated_ticks": 0.0, "peak_force": float(peak[i])}
        results.append(rths.RTHSResult(c.name, plants[i], configs[i], np.arange(k) * tick, ag[:k], x_t, s["z1m"],
                                       s["r"], s["z1c"], s["w"], ref[:k], reasons[i] is None, reasons[i], wall,
                                       c.state(), s["F"], tick, counters))
    if output == "metrics":  # the numpy loop: J1-J9 from the traces
        out = []
        for res in results:
            value, error = None, None
            if res.completed:
                try:
                    value = replace(rths.criteria(res), J1_subsample=math.nan)
                except ValueError as exc:
                    error = str(exc)
            out.append(RunMetrics(res.controller, res.plant, res.config, res.completed, res.reason, res.t.size,
                                  value, error, res.counters, wall))
        return out
    return results


@dataclass(frozen=True)
class _Draws:
    """Each run's displacement and force noise generators (numpy Generators; the kernel draws from their bit
    generators, through ``bitgens_x`` and ``bitgens_f``, their capsules) and RMS values [m, N]."""

    generators: tuple  # kept alive while the kernel draws: a capsule does not own its bit generator
    bitgens_x: tuple
    bitgens_f: tuple
    rms_x: np.ndarray
    rms_f: np.ndarray


def _noise_draws(configs, tick) -> _Draws:
    """Each run's generators and RMS values of its displacement and force noise: the streams and scales of
    :func:`milsim.rths.simulate.sensor_noises`."""
    from milsim.noise import stream_rng

    gens, rms = [], []
    for c in configs:
        gens.append((stream_rng(c.seed, "sensor_x"), stream_rng(c.seed, "sensor_f")))
        rms.append(c.sensor_noise.rms(tick))
    rms_x, rms_f = (np.array([r[j] for r in rms], dtype=float) for j in (0, 1))
    return _Draws(tuple(gens), tuple(g.bit_generator.capsule for g, _ in gens),
                  tuple(g.bit_generator.capsule for _, g in gens), rms_x, rms_f)
