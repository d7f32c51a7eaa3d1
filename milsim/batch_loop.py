"""Many arm rigs in lockstep on one persistent ``mujoco.batch.Batch``: the loop of :mod:`milsim.loop`
vectorised over rigs (its docstring, "Many rigs at once").

Every rig of a lockstep run is a case of its own -- its own compiled model (plugin attributes, body
masses), calibration, numerical substructure, compensator, input z0, load-cell noise n and delays -- and
all of them are stepped by one ``Batch(model, nsim, nthread, persistent=True)``, one ``Batch.step`` a
tick. Each rig's result is the :class:`milsim.loop.LoopResult` that :func:`milsim.loop.run_loop` gives for
that rig alone, bit for bit (``tests/test_batch_loop.py``):

- **settling**: each distinct rig is settled once, in the batch itself, exactly as :class:`milsim.rig.Rig`
  settles (keyframe, ``mj_forward``, zero demand, ``settle_time`` of ``mj_step``; time and counters zeroed),
  or its settled state is taken from a cache of earlier batches; cases on the same rig copy its settled
  state row; then ``mj_forward``, as ``Rig.reset`` does.
- **the tick** is the rig's (:meth:`milsim.rig.Rig.tick_code`): the calibrated force and the displacement
  from the sensors, w = f + n, the numerical substructure, the compensator, the demand into ``ctrl``, and
  ``Batch.step(nstep=substeps, stage=mjSTAGE_VEL)``: a persistent batch continues each step from the stages
  the last call computed, so this is the rig's ``mj_step2``, ``mj_step``, ``mj_step1``, and the sensors at
  the next tick describe the state at that tick.
- **the blocks** are the same :class:`milsim.lti.DiscreteSS` as the single-rig loop's, stepped by a
  :class:`milsim.bank.LinearBank`: every rig's matrices side by side (padded with zeros to the largest
  block), one product a tick and the sums taken term by term in the scalar stepper's order, so each rig
  gets the bits of its :class:`milsim.lti.ScalarStepper` (``DiscreteSS.batch`` agrees only to rounding).
- **faults**, checked in the loop's order after the tick's row is recorded: the demand's divergence
  (:data:`milsim.loop.plan.DIVERGENCE`), then the rig's end stop, non-finite state, displacement limit and
  MuJoCo's fault warnings (:data:`milsim.rig.MUJOCO_FAULT_WARNINGS`, from ``Batch.warning``).
  A rig that stops is masked out of the next ``Batch.step`` calls and keeps its record up to and including
  its stopping tick, with the reason its own :meth:`milsim.rig.Rig.fault` gives; the others go on. Cheap
  reductions over all rigs (the largest ``|z1c|``, ``|z1|``, any end-stop flag, a NaN in ``act``, any
  warning) decide
  whether a tick needs the per-rig check at all.
- **delays** on z0, f, z1d and z1c (``LoopConfig.delays``, per rig) are rings of ``(ticks, n)`` rows.
- **interlocks**: a rig's own monitors (``Rig.interlocks()``, the actuator's capacity on z1c,
  :class:`milsim.monitors.ActuatorCapacity`) are stepped for every rig at once and consulted, through each
  rig's own monitor, for a rig outside its warn box, after its faults, as the loop consults them.

Not vectorised (a lockstep run refuses them with the reason, and the sweep runs such cases one at a time):
compensators that are not linear time-invariant or that need the measured displacement (adaptive ones),
converters, displacement noise, monitors, and rigs not driven by the valve plugin. Poses are not stored.

Cost: a tick is about thirty numpy operations over the rigs besides ``Batch.step``. Measured on this
machine (``milsim bench --only batch``, 11 s chirps, two threads, other processes on the cores): the loop
runs at 0.87 of the throughput of bare ``Batch.step`` replaying the same demands on the same settled rigs
with 64 rigs, 0.81 with 256.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import mujoco
import mujoco.batch
import numpy as np

from milsim import plugin as _plugin
from milsim.loop import LoopConfig, LoopResult, SIGNAL_UNITS
from milsim.loop.plan import DEMAND_LIMIT, DIVERGENCE
from milsim.bank import LinearBank
from milsim.lti import DiscreteSS
from milsim.rig import MUJOCO_FAULT_WARNINGS, PLUGIN_STATE, ForceCalibration, Rig, RigConfig, RigError

__all__ = ["LockstepCase", "run_lockstep", "LOOP_RECORDED", "lockstep_refusal"]

#: The loop signals a lockstep run can record (besides the rigs' observables).
LOOP_RECORDED = ("f", "z1", "z1d", "z1c")
_STAGE_VEL = int(mujoco.mjtStage.mjSTAGE_VEL)


@dataclass(frozen=True)
class LockstepCase:
    """One rig's run in a lockstep batch: what :func:`milsim.loop.run_loop` takes for one rig.

    Parameters
    ----------
    rig : RigConfig
        The (calibrated) rig; cases with equal configs share one settling.
    numerical : DiscreteSS
        The numerical substructure at the rig's tick: inputs (z0, w), output z1d.
    compensator : DiscreteSS
        The compensator at the rig's tick: input z1d, output z1c.
    z0, n : numpy.ndarray
        Input [m] and force noise [N] at every tick (the run's length).
    loop : LoopConfig
        Delays (z0, f, z1d, z1c) and the observables to record.
    """

    rig: RigConfig
    numerical: DiscreteSS
    compensator: DiscreteSS
    z0: np.ndarray
    n: np.ndarray
    loop: LoopConfig = field(default_factory=LoopConfig)


def lockstep_refusal(loop: LoopConfig, compensator=None) -> str | None:
    """Why a run with these loop options (and this compensator stepper) cannot run in lockstep, or None."""
    if loop.converters:
        return "converters are not vectorised"
    if getattr(loop, "force_correction", None) is not None:
        return "the force correction is not vectorised"
    bad = sorted(set(loop.delays) - {"z0", "f", "z1d", "z1c"})
    if bad:
        return f"delays on {', '.join(bad)} are not vectorised"
    if compensator is not None:
        if getattr(compensator, "needs_measurement", False):
            return "the compensator needs the measured displacement (not vectorised)"
        if not isinstance(getattr(compensator, "block", None), DiscreteSS) or hasattr(compensator, "needs_measurement"):
            return "the compensator is not a linear time-invariant block"
    return None


def _check_block(block, role: str, ninputs: int) -> None:
    if not isinstance(block, DiscreteSS):
        raise ValueError(f"{role} must be a DiscreteSS for a lockstep run, got {type(block).__name__}")
    if block.ninputs != ninputs or block.noutputs != 1:
        raise ValueError(f"{role} {block.name!r} must have {ninputs} input(s) and 1 output for a lockstep run, "
                         f"it has {block.ninputs} and {block.noutputs}")


class _Ring:
    """Per-rig delays of one signal: ``out[i]`` is ``value[i]`` of ``delay[i]`` ticks ago (zeros before)."""

    def __init__(self, delays: np.ndarray):
        self.length = int(delays.max()) + 1
        self.rows = np.zeros((self.length, delays.size))
        self.delays = delays
        self.rigs = np.arange(delays.size)

    def push(self, k: int, value: np.ndarray, out: np.ndarray) -> None:
        self.rows[k % self.length] = value
        np.copyto(out, self.rows[(k - self.delays) % self.length, self.rigs])


class _Interlocks:
    """The rigs' own interlocks on z1c (``Rig.interlocks()``, e.g. :class:`milsim.monitors.ActuatorCapacity`),
    vectorised: each rig's cascade of first-order lags of the demand, stepped as the monitor steps it
    (``d = u - y; y += alpha * d``), and the monitor's own ``examine`` for a rig outside its warn box (the
    compiled loop's test), so that reasons and warnings are the monitor's."""

    def __init__(self, monitors: list):
        self.monitors = monitors
        n = len(monitors)
        stages = {(len(m.alphas), None if getattr(m, "ad", None) is None else len(m.ad)) for m in monitors}
        if len(stages) != 1:
            raise ValueError("the rigs' actuator-capacity interlocks must have the same number of lags")
        self.stages, order = stages.pop()
        self.alphas = [np.array([m.alphas[i] for m in monitors]) for i in range(self.stages)]
        # an all-pole actuator model in phase variables (ActuatorCapacity's den), all rows at once:
        # ad[i, j] the coefficient of y[j] in row i, (order, order, n); each row summed left to right, as the
        # monitor sums it (milsim.monitors._row), with the input term last
        self.order = order
        if order is not None:
            self.ad = np.array([[[m.ad[i][j] for m in monitors] for j in range(order)] for i in range(order)])
            self.bd = np.array([[m.bd[i] for m in monitors] for i in range(order)])
            self.ad_cols = [np.ascontiguousarray(self.ad[:, j]) for j in range(order)]
            self.y = np.zeros((order, n))
            self._new = np.zeros((order, n))
            self._term = np.zeros((order, n))
        else:
            self.ad = self.bd = None
            self.y = np.zeros((max(self.stages, 1), n))
        self.d = np.zeros(n)
        self.scratch = np.zeros(n)
        self.x_warn = np.array([m._x_warn for m in monitors])
        self.dx_warn = np.array([m._dx_warn for m in monitors])
        self.x_abort = np.array([m._x_abort for m in monitors])
        self.dx_abort = np.array([m._dx_abort for m in monitors])
        self.x_low, self.dx_low = float(self.x_warn.min()), float(self.dx_warn.min())
        for m in monitors:
            m.reset()
        # whether each rig's monitor has given its one stroke / velocity warning (ActuatorCapacity._warn)
        self.warned_x = np.zeros(n, dtype=bool)
        self.warned_dx = np.zeros(n, dtype=bool)

    @staticmethod
    def of(rigs: list[Rig], which: list[int]) -> "_Interlocks | None":
        """The cases' interlocks (one monitor each), None when the rigs have none."""
        per_case = [rigs[j].interlocks() if hasattr(rigs[j], "interlocks") else {} for j in which]
        if not any(per_case):
            return None
        monitors = []
        for watched in per_case:
            if set(watched) != {"z1c"}:
                raise ValueError(f"interlocks on {', '.join(sorted(watched)) or 'nothing'} are not vectorised "
                                 "(only a demand's capacity, on z1c)")
            monitor = watched["z1c"]
            if not all(hasattr(monitor, a) for a in ("alphas", "_x_warn", "_dx_warn", "examine")):
                raise ValueError(f"the interlock {type(monitor).__name__} is not vectorised")
            monitors.append(monitor)
        return _Interlocks(monitors)

    def step(self, z1c: np.ndarray, z1c_max: float, z1c_min: float) -> bool:
        """Advance the lags by this tick's demand (whose largest and smallest values are given); True if some
        rig is outside its warn box."""
        d = self.d
        if self.ad is not None:
            y, new, term = self.y, self._new, self._term
            np.multiply(self.ad_cols[0], y[0], out=new)
            for j in range(1, self.order):
                np.multiply(self.ad_cols[j], y[j], out=term)
                new += term
            np.multiply(self.bd, z1c, out=term)
            new += term
            np.subtract(new[0], y[0], out=d)
            self.y, self._new = new, y
        elif self.stages:
            u = z1c
            for a, y in zip(self.alphas, self.y):
                np.subtract(u, y, out=d)
                np.multiply(a, d, out=self.scratch)
                y += self.scratch
                u = y
        else:
            np.subtract(z1c, self.y[0], out=d)
            np.copyto(self.y[0], z1c)
        # NaN compares false: a NaN demand or lag is outside the box
        return not (z1c_max <= self.x_low and z1c_min >= -self.x_low
                    and d.max() <= self.dx_low and d.min() >= -self.dx_low)

    def stop(self, rigs: np.ndarray) -> None:
        """Rigs that stopped: their demand is 0 from now on, their lags too."""
        self.y[:, rigs] = 0.0

    def candidates(self, z1c: np.ndarray) -> np.ndarray:
        """The rigs whose monitor must examine this tick (a boolean mask): above an abort level, or above a
        warn level whose one warning it has not given yet. For any other rig ``examine`` returns None and
        records nothing, so it is not called."""
        x, dx = np.abs(z1c), np.abs(self.d)
        over_x, over_dx = x > self.x_warn, dx > self.dx_warn
        # NaN: not over any level, as examine's own comparisons (and the demand's divergence check stops it)
        return ((over_x & ~self.warned_x) | (over_dx & ~self.warned_dx)
                | (x > self.x_abort) | (dx > self.dx_abort))

    def check(self, i: int, k: int, z1c: float) -> str | None:
        """Rig i's monitor on this tick (the compiled loop's ``examine`` call outside the warn box)."""
        d = float(self.d[i])
        if -self.x_warn[i] <= z1c <= self.x_warn[i] and -self.dx_warn[i] <= d <= self.dx_warn[i]:
            return None
        monitor = self.monitors[i]
        monitor.k = k
        reason = monitor.examine(z1c, d)
        self.warned_x[i] = monitor._warned["stroke"]
        self.warned_dx[i] = monitor._warned["velocity"]
        return reason


def _templates(cases: Sequence[LockstepCase]) -> tuple[list[Rig], list[int], list[RigConfig]]:
    """One unsettled :class:`Rig` per distinct rig config (its model, addresses and fault check), and the
    template index of every case."""
    configs: list[RigConfig] = []
    which = []
    for case in cases:
        for j, cfg in enumerate(configs):
            if cfg == case.rig:
                which.append(j)
                break
        else:
            configs.append(case.rig)
            which.append(len(configs) - 1)
    rigs = [Rig(cfg.with_(settle_time=0.0)) for cfg in configs]
    for cfg, rig in zip(configs, rigs):
        if not rig.has_valve:
            raise ValueError(f"a lockstep run needs rigs driven by {_plugin.PLUGIN_NAME}; "
                             f"{rig.config.model} is driven by {rig.plugin_names.get(cfg.layout.plugin_instance)}")
    return rigs, which, configs


def _sensor_address(rig: Rig, name: str) -> int:
    sid = mujoco.mj_name2id(rig.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
    return int(rig.model.sensor_adr[sid])


def run_lockstep(cases: Sequence[LockstepCase], *, nthread: int = 0, record: Sequence[str] | None = None,
                 progress=None, settled: dict | None = None) -> list[LoopResult]:
    """Run every case on one persistent batch, in lockstep; one :class:`milsim.loop.LoopResult` per case,
    equal to ``run_loop`` of that case alone (module docstring).

    Parameters
    ----------
    cases : sequence of LockstepCase
        The rigs' runs; every rig must have the same tick and physics timestep.
    nthread : int
        Threads of the batch (0: every CPU).
    record : sequence of str, optional
        Signals to keep (of :data:`LOOP_RECORDED` and the cases' observables); None keeps them all. A run
        that feeds a sweep keeps only what its metrics read (memory: 8 bytes a tick, a rig and a signal).
    progress : callable, optional
        Called as ``progress(k, ticks)`` every 1000 ticks.
    settled : dict, optional
        Settled states by rig (filled here): a rig already in it is not settled again (a sweep keeps one
        across its chunks).

    Returns
    -------
    list of LoopResult
        ``t``, ``signals`` (z0, n, w, z1m and the recorded signals), ``completed``, ``reason``, ``ticks``,
        ``counters``, ``units``; ``wall_time`` is the whole batch's.

    Raises
    ------
    ValueError
        For options a lockstep run does not vectorise (:func:`lockstep_refusal`), mismatched ticks, or a
        block of the wrong shape.
    RigError
        If a rig diverges while settling.
    """
    cases = list(cases)
    if not cases:
        return []
    n = len(cases)
    for i, case in enumerate(cases):
        reason = lockstep_refusal(case.loop)
        if reason:
            raise ValueError(f"case {i}: {reason}")
        _check_block(case.numerical, "the numerical substructure", 2)
        _check_block(case.compensator, "the compensator", 1)
        z0, noise = np.asarray(case.z0, dtype=float), np.asarray(case.n, dtype=float)
        if z0.ndim != 1 or z0.shape != noise.shape:
            raise ValueError(f"case {i}: z0 and n must be 1-D arrays of equal length, got {z0.shape} and {noise.shape}")
    rigs, which, configs = _templates(cases)
    lead = rigs[which[0]]
    for i, case in enumerate(cases):
        rig = rigs[which[i]]
        if rig.tick != lead.tick or rig.substeps != lead.substeps:
            raise ValueError(f"case {i}: tick {rig.tick} s with {rig.substeps} substeps differs from case 0's "
                             f"{lead.tick} s with {lead.substeps}: a lockstep run has one tick")
    tick, substeps = lead.tick, lead.substeps
    # observables: every case must record the same names (one column each)
    wanted = [c.loop.observables if c.loop.observables is not None else rigs[which[i]].recorded
              for i, c in enumerate(cases)]
    if any(tuple(w) != tuple(wanted[0]) for w in wanted):
        raise ValueError("every case of a lockstep run must record the same observables")
    observables = [name for name in wanted[0] if record is None or name in record]
    for name in observables:
        for rig in rigs:
            if name not in rig.observables:
                raise ValueError(f"observable {name!r} is not declared by the rig (it declares: "
                                 f"{', '.join(rig.observables)})")
            if rig.observables[name].field not in ("plugin_state", "act", "sensordata"):
                raise ValueError(f"observable {name!r} lives in {rig.observables[name].field}, not vectorised")
    keep = set(LOOP_RECORDED if record is None else [s for s in record if s in LOOP_RECORDED])

    batch = mujoco.batch.Batch(lead.model, n, int(nthread), persistent=True)
    batch.set_models([rigs[j].model for j in which])
    _settle(batch, rigs, which, configs, settled)

    # per-rig constants of the tick (the rig's tick code, vectorised)
    layout = lead.config.layout
    fa, xa, ta = (_sensor_address(lead, name) for name in (layout.load_cell, layout.displacement, layout.encoder))
    for rig in rigs:
        if (_sensor_address(rig, layout.load_cell), _sensor_address(rig, layout.displacement),
                _sensor_address(rig, layout.encoder)) != (fa, xa, ta) or rig.actuator_id != lead.actuator_id:
            raise ValueError("every rig of a lockstep run must have the same sensor and actuator layout")
    degree = max(len(c.calibration.coefficients) for c in configs)
    calib = np.zeros((degree, n))  # leading zeros: (0 * th + 0) * th + c = c, the same bits for finite th
    for i, j in enumerate(which):
        coeffs = configs[j].calibration.coefficients
        calib[degree - len(coeffs):, i] = coeffs
    x0 = np.array([float(rigs[j].length0 + rigs[j].xoffset) for j in which])
    limit = np.array([float(rigs[j].displacement_limit) for j in which])
    limit_low = float(limit.min())
    ticks_of = np.array([np.asarray(c.z0).size for c in cases])
    total = int(ticks_of.max())

    sd = batch.bind("sensordata")
    ps = batch.bind("plugin_state")
    act = batch.bind("act")
    ctrl_col = batch.bind("ctrl")[:, lead.actuator_id]
    fr, xr, th = sd[:, fa], sd[:, xa], sd[:, ta]
    es_col = ps[:, int(lead.model.plugin_stateadr[lead.plugin_id]) + PLUGIN_STATE["end_stop"]]
    act0 = act[:, int(lead.model.actuator_actadr[lead.actuator_id])]
    # MuJoCo's fault warnings (Rig.fault): their counts, (nsim, k), a view when the indices are consecutive
    low, high = min(MUJOCO_FAULT_WARNINGS), max(MUJOCO_FAULT_WARNINGS)
    if tuple(range(low, high + 1)) != tuple(sorted(MUJOCO_FAULT_WARNINGS)):  # pragma: no cover - MuJoCo's enum
        raise ValueError("MuJoCo's fault warnings are expected to be consecutive")
    warned = batch.warning[:, low:high + 1, 1]
    obs_cols = []
    for name in observables:
        o = lead.observables[name]
        source = {"plugin_state": ps, "act": act, "sensordata": sd}[o.field]
        obs_cols.append((name, o.stage, source[:, int(o.index)]))

    def trace(name):  # a recorded signal: one row a tick; an unrecorded one: one row reused every tick
        if name in keep:
            return np.zeros((total + 1, n))
        return np.lib.stride_tricks.as_strided(np.zeros(n), (total + 1, n), (0, 8))

    rec = {name: trace(name) for name in LOOP_RECORDED}
    rec_f, rec_z1, rec_z1d, rec_z1c = (rec[s] for s in LOOP_RECORDED)
    rec_obs = [(np.zeros((total + 1, n)), stage, col) for _, stage, col in obs_cols]
    sense_obs = [r for r in rec_obs if r[1] == "sense"]
    advance_obs = [r for r in rec_obs if r[1] != "sense"]
    z0_rows = np.zeros((total, n))
    n_rows = np.zeros((total, n))
    delays = {s: np.array([c.loop.delays.get(s, 0) for c in cases]) for s in ("z0", "f", "z1d", "z1c")}
    for i, c in enumerate(cases):
        z0 = np.asarray(c.z0, dtype=float)
        lag = int(delays["z0"][i])
        z0_rows[lag:ticks_of[i], i] = z0[:max(ticks_of[i] - lag, 0)]  # z0 is known in advance: delayed here
        n_rows[:ticks_of[i], i] = np.asarray(c.n, dtype=float)
    rings = {s: _Ring(delays[s]) for s in ("f", "z1d", "z1c") if delays[s].any()}

    numerical = LinearBank([c.numerical for c in cases])
    compensator = LinearBank([c.compensator for c in cases])
    interlocks = _Interlocks.of(rigs, which)
    horner = np.empty(n)
    scratch = np.empty(n)
    demand = np.empty(n)
    active = np.ones(n, dtype=bool)
    ids = None  # None: every rig steps
    stopped: np.ndarray | None = None
    reasons: list[str | None] = [None] * n
    ends = np.zeros(n, dtype=int)  # ticks recorded per rig
    finals: dict[int, dict[str, float]] = {}
    counter_index = {e.name: int(lead.model.plugin_stateadr[lead.plugin_id]) + e.index
                     for e in _plugin.layout(_plugin.PLUGIN_NAME, "plugin_state") if e.kind == "counter"}
    step = batch.step
    f_ring, z1d_ring, z1c_ring = rings.get("f"), rings.get("z1d"), rings.get("z1c")
    stops_at = {int(t): np.flatnonzero(ticks_of == t) for t in np.unique(ticks_of)}

    np.subtract(xr, x0, out=rec_z1[0])
    start = time.perf_counter()
    with np.errstate(all="ignore"):  # a stopped rig's frozen values may be NaN; they touch no other rig
        for k in range(total):
            # 1 sense: f = f_raw - p(theta) by Horner's rule, as the rig's tick code; z1 was computed after the
            # last tick's physics
            f = rec_f[k]
            if degree > 1:
                np.multiply(calib[0], th, out=horner)
                horner += calib[1]
                for c in calib[2:]:
                    horner *= th
                    horner += c
                np.subtract(fr, horner, out=f)
            else:
                np.subtract(fr, calib[0], out=f)
            for trace_rows, stage, col in sense_obs:
                np.copyto(trace_rows[k], col)
            # 2 w = f + n (delayed), 3 the numerical substructure
            v_z0, v_w = numerical.inputs
            np.copyto(v_z0, z0_rows[k])
            if f_ring is None:
                np.add(f, n_rows[k], out=v_w)
            else:
                np.add(f, n_rows[k], out=scratch)
                f_ring.push(k, scratch, v_w)
            z1d = rec_z1d[k]
            np.copyto(z1d, numerical.step()[0])
            # 4 the compensator
            (c_in,) = compensator.inputs
            if z1d_ring is None:
                np.copyto(c_in, z1d)
            else:
                z1d_ring.push(k, z1d, c_in)
            z1c = rec_z1c[k]
            np.copyto(z1c, compensator.step()[0])
            if stopped is not None:
                z1c[stopped] = 0.0
            # 5 actuate, 6 advance
            if z1c_ring is None:
                np.copyto(ctrl_col, z1c)
            else:
                z1c_ring.push(k, z1c, demand)
                np.copyto(ctrl_col, demand)
            step(ids, substeps, _STAGE_VEL)
            for trace_rows, stage, col in advance_obs:
                np.copyto(trace_rows[k], col)
            # the checks (the loop's order), first as reductions over every rig
            x = rec_z1[k + 1]
            np.subtract(xr, x0, out=x)
            if stopped is not None:
                x[stopped] = 0.0
            nan_check = act0.sum()
            z1c_max, z1c_min = z1c.max(), z1c.min()
            watch = interlocks is not None and interlocks.step(z1c, z1c_max, z1c_min)
            # NaN compares false: a NaN demand or displacement flags the tick
            flagged = (not (z1c_max < DEMAND_LIMIT and z1c_min > -DEMAND_LIMIT) or es_col.any()
                       or nan_check != nan_check or not (x.max() <= limit_low and x.min() >= -limit_low)
                       or warned.any())
            done = stops_at.get(k + 1)
            if flagged or watch or done is not None:
                newly = _stop_rigs(k, z1c, x, limit, es_col, act0, warned, active, reasons, rigs, which, batch,
                                   flagged, done, interlocks if watch else None, (sd, ps, act))
                if newly.size:
                    ends[newly] = k + 1
                    for i in newly.tolist():
                        finals[i] = {name: float(ps[i, index]) for name, index in counter_index.items()}
                    # a stopped rig: no more steps, its blocks at zero, its flags cleared
                    numerical.take(active)
                    compensator.take(active)
                    es_col[newly] = 0.0
                    act0[newly] = 0.0
                    warned[newly] = 0
                    if interlocks is not None:  # its demand is 0 from now on: its lags too
                        interlocks.stop(newly)
                    if not active.any():
                        break
                    ids = np.flatnonzero(active).astype(np.int32)
                    stopped = np.flatnonzero(~active)
            if progress is not None and k % 1000 == 0:
                progress(k, total)
    wall = time.perf_counter() - start

    results = []
    units = dict(SIGNAL_UNITS)
    units.update({name: lead.observables[name].unit for name in observables})
    for i, case in enumerate(cases):
        k = int(ends[i])
        signals = {"z0": np.asarray(case.z0, dtype=float)[:k], "n": np.asarray(case.n, dtype=float)[:k]}
        for name in LOOP_RECORDED:
            if name in keep:
                signals[name] = rec[name][:k, i].copy()
        for (name, _, _), (rows, _, _) in zip(obs_cols, rec_obs):
            signals[name] = rows[:k, i].copy()
        if "f" in keep:
            w = signals["f"] + signals["n"]  # the same IEEE addition as the tick's
            lag = int(delays["f"][i])
            signals["w"] = np.concatenate([np.zeros(min(lag, k)), w[:max(k - lag, 0)]]) if lag else w
        if "z1" in keep:
            signals["z1m"] = signals["z1"]
        results.append(LoopResult(t=np.arange(k) * tick, signals=signals, completed=reasons[i] is None,
                                  reason=reasons[i], ticks=k, wall_time=wall, counters=finals.get(i, {}),
                                  units=units))
    return results


def _settle_key(config: RigConfig) -> str:
    """What a rig's settled state depends on: its config apart from the force calibration."""
    return repr(config.with_(calibration=ForceCalibration()))


def _settle(batch, rigs: list[Rig], which: list[int], configs: list[RigConfig], cache: dict | None = None) -> None:
    """Settle every distinct rig once in the batch as :class:`Rig` does (or take its settled state from
    ``cache``, filled here), copy its state to the cases on the same rig, then ``mj_forward`` every rig
    (``Rig.reset``: the settled state, warnings cleared, forward)."""
    which = np.asarray(which)
    first = {j: int(np.flatnonzero(which == j)[0]) for j in range(len(rigs))}
    keys = {j: _settle_key(configs[j]) for j in first}
    known = {j: cache[keys[j]] for j in first if cache is not None and keys[j] in cache}
    todo = sorted((j for j in first if j not in known), key=first.get)
    if todo:
        sims = np.array([first[j] for j in todo], dtype=np.int32)
        batch.reset(ids=sims, keyframe=np.array([rigs[j].keyframe_id for j in todo], dtype=np.int32))
        ctrl = batch.bind("ctrl")
        steps: dict[int, list[int]] = {}
        for j in todo:
            ctrl[first[j], rigs[j].actuator_id] = 0.0
            steps.setdefault(int(round(configs[j].settle_time / rigs[j].model.opt.timestep)), []).append(first[j])
        for count, group in steps.items():
            if count:
                batch.step(ids=np.array(sorted(group), dtype=np.int32), nstep=count)
        qpos, act, ps = batch.bind("qpos"), batch.bind("act"), batch.bind("plugin_state")
        batch.bind("time")[sims] = 0.0
        for j in todo:
            sim = first[j]
            if not (np.all(np.isfinite(qpos[sim])) and np.all(np.isfinite(act[sim]))):
                raise RigError(f"the rig diverged while settling: check the valve plugin config and the timestep "
                               f"({configs[j].model}, plugin {dict(configs[j].plugin)})")
            base = int(rigs[j].model.plugin_stateadr[rigs[j].plugin_id])
            for e in _plugin.layout(_plugin.PLUGIN_NAME, "plugin_state"):
                if e.kind == "counter":
                    ps[sim, base + e.index] = 0.0
            if cache is not None:
                cache[keys[j]] = batch.state[sim].copy()
    state = batch.state
    for j, row in known.items():
        state[first[j]] = row
    for i, j in enumerate(which.tolist()):
        if i != first[j]:
            state[i] = state[first[j]]
    batch.warning[:, :, 1] = 0  # a warning during the test is a fault (Rig.reset, Rig.fault)
    batch.forward()


def _stop_rigs(k, z1c, x, limit, es_col, act0, warned, active, reasons, rigs, which, batch, flagged,
               done, interlocks=None, fields=None) -> np.ndarray:
    """The rigs that stop at tick k, in the loop's order of checks: the demand's divergence, then the rig's
    own fault (its :meth:`Rig.fault`, run on a copy of the rig's values), then its interlocks, then the end of
    its input. Only a tick flagged by the loop's reductions runs the fault checks (no rig has a fault
    otherwise), on the rigs its reductions point at; the interlocks examine only their
    :meth:`_Interlocks.candidates`."""
    newly = []
    if flagged or interlocks is not None:
        faulty = np.zeros(len(active), dtype=bool)
        if flagged:
            faulty = (~(np.abs(z1c) < DEMAND_LIMIT) | (es_col != 0.0) | (act0 != act0) | ~(np.abs(x) <= limit)
                      | warned.any(axis=1))
        examined = interlocks.candidates(z1c) if interlocks is not None else np.zeros(len(active), dtype=bool)
        sd, ps, act = fields if fields is not None else (batch.bind(f) for f in ("sensordata", "plugin_state", "act"))
        for i in np.flatnonzero((faulty | examined) & active).tolist():
            reason = None
            if faulty[i]:
                if not -DEMAND_LIMIT < z1c[i] < DEMAND_LIMIT:
                    reason = DIVERGENCE
                else:
                    rig = rigs[which[i]]
                    rig.data.sensordata[:] = sd[i]
                    rig.data.plugin_state[:] = ps[i]
                    rig.data.act[:] = act[i]
                    rig.data.warning.number[:] = batch.warning[i, :, 1]
                    reason = rig.fault()
            if reason is None and examined[i]:
                reason = interlocks.check(i, k, float(z1c[i]))
            if reason is not None:
                reasons[i] = reason
                active[i] = False
                newly.append(i)
    if done is not None:
        for i in done.tolist():
            if active[i]:
                active[i] = False
                newly.append(i)
    return np.array(sorted(newly), dtype=int)
