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
- **interlocks and monitors**: a rig's own interlocks (``Rig.interlocks()``, the actuator's capacity on
  z1c, :class:`milsim.monitors.ActuatorCapacity`) merged with the case's own monitors
  (:attr:`LockstepCase.monitors`, e.g. the arm tests' :func:`milsim.arm_run.default_monitors`: the valve
  drive on u_raw, the tracking indicator and delay estimate on (z1d, z1)) as ``run_loop`` merges them. Each is
  stepped for every rig at once with its compiled check's floating-point operations; a rig's own monitor
  object gives the verdict (its ``examine``) only where it can matter -- a stop, or its one warning not yet
  given -- after the rig's faults and in the loop's order of monitors, so reasons and stopping ticks are
  ``run_loop``'s (``tests/test_batch_loop.py``, every monitor tripped).

Not vectorised (a lockstep run refuses them with the reason, and the sweep runs such cases one at a time):
compensators that are not linear time-invariant or that need the measured displacement (adaptive ones),
converters, displacement noise, other monitors (e.g. a delay estimate by Darby's or Ahmadizadeh's
estimator), and rigs not driven by the valve plugin. Poses are not stored.

Cost: the tick's vector work (the list above, about 45 numpy ufunc calls over the rigs) runs in the
compiled kernel :mod:`milsim.plugin._lockstep` (``milsim/plugin/lockstep_kernel.cc``) where it is built, one
call before and one after ``Batch.step``, on the same arrays; the numpy path (``compiled=False``) is kept as
its reference, and the two give the same bits (``tests/test_batch_loop.py``). The per-rig checks and the
monitors' verdicts stay in Python. Measured on this machine with the chirp benchmark of ``milsim bench
--only batch`` (:func:`milsim.batch_bench.chirp_lockstep`, 10 s chirps, the arm tests' monitors, two
threads): the loop runs at 0.76-0.95 of the throughput of bare ``Batch.step`` replaying the same demands on
the same settled rigs with 64 rigs, 0.77-0.97 with 256, over runs of two sessions on a host whose speed
drifts within one run (the README's benchmark table gives each run). At
64 rigs on one thread the loop costs about 20 us a tick besides ``Batch.step`` compiled, 130-170 us in numpy
(the rigs' interlocks only / the arm tests' monitors, both paths in one process).

Length: over 600 lines, because the lockstep loop is here twice, the compiled tick's arguments
(:func:`_compiled_spec`) beside the numpy path it must equal bit for bit (the reference, as
:mod:`milsim.rths_batch` keeps its numpy loop), and with them the vectorised forms of every monitor the arm
tests run (capacity, valve drive, tracking), each beside the state the kernel steps in place.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable, Sequence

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
    monitors : callable, optional
        ``monitors(rig) -> dict``: the monitors :func:`milsim.loop.run_loop` is given for this case, built
        for the case's :class:`Rig` (e.g. :func:`milsim.arm_run.default_monitors` with the case's numerical
        part and reference mass, as the arm tests run them); merged over the rig's own interlocks as
        ``run_loop`` merges them. Vectorised: an actuator capacity on ``z1c``, a valve drive on ``u_raw`` and
        the tracking indicator and least-squares delay estimate on ``("z1d", "z1")`` (alone or grouped).
    """

    rig: RigConfig
    numerical: DiscreteSS
    compensator: DiscreteSS
    z0: np.ndarray
    n: np.ndarray
    loop: LoopConfig = field(default_factory=LoopConfig)
    monitors: Callable[[Rig], dict] | None = None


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
    def of(monitors: list) -> "_Interlocks | None":
        """The cases' capacity monitors on z1c (one each, or None for every case), vectorised."""
        if all(m is None for m in monitors):
            return None
        for monitor in monitors:
            if monitor is None or not all(hasattr(monitor, a) for a in ("alphas", "_x_warn", "_dx_warn", "examine")):
                raise ValueError(f"the monitor of z1c {type(monitor).__name__} is not vectorised "
                                 "(only an actuator capacity, on every case)")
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


class _Drive:
    """The cases' valve-drive interlocks on u_raw (:class:`milsim.monitors.ValveDrive`), vectorised: each rig's
    count of consecutive ticks saturated one way, and the monitor's own ``examine`` for a rig past its warn
    count whose verdict can matter (past its abort count, or its one warning not given yet)."""

    def __init__(self, monitors: list):
        self.monitors = monitors
        n = len(monitors)
        self.level = np.array([m.level for m in monitors])
        self.low = float(self.level.min())
        self.n_warn = np.array([m._n_warn for m in monitors])
        self.n_abort = np.array([m._n_abort for m in monitors])
        self.warn_low = int(self.n_warn.min())
        self.run = np.zeros(n, dtype=np.int64)
        self.warned = np.zeros(n, dtype=bool)
        for m in monitors:
            m.reset()

    def step(self, u_raw: np.ndarray) -> bool:
        """Count this tick's drive (the monitor's ``check``); True if some rig is past its warn count."""
        run = self.run
        if u_raw.max() < self.low and u_raw.min() > -self.low:  # the common tick: nothing saturated
            if run.any():
                run[:] = 0
            return False
        up, down = u_raw >= self.level, u_raw <= -self.level
        self.run = run = np.where(up, np.maximum(run, 0) + 1, np.where(down, np.minimum(run, 0) - 1, 0))
        return bool(np.abs(run).max() > self.warn_low)

    def candidates(self) -> np.ndarray:
        size = np.abs(self.run)
        return (size > self.n_abort) | ((size > self.n_warn) & ~self.warned)

    def check(self, i: int, k: int) -> str | None:
        monitor = self.monitors[i]
        reason = monitor.examine(k, int(self.run[i]))
        self.warned[i] = monitor._warned
        return reason

    def stop(self, rigs: np.ndarray) -> None:
        self.run[rigs] = 0


class _Delays:
    """The cases' tracking monitors on (z1d, z1) (:class:`milsim.monitors.TrackingIndicator`, the
    least-squares :class:`milsim.monitors.DelayEstimate`, in the case's order), vectorised: each member's
    window sums stepped with the same floating-point operations as its compiled check, the delay judged
    over every rig at once, and the member's own ``examine`` called only for a rig whose verdict can matter
    (a stop: above the abort fraction for ``persist``; or its one warning not given yet)."""

    def __init__(self, members: list[list]):
        # members[i]: case i's monitors of (z1d, z1), in their order; every case has the same kinds
        self.members = members
        n = len(members)
        self.kinds = [type(m).__name__ for m in members[0]]
        self.slots = []
        for j, kind in enumerate(self.kinds):
            ms = [row[j] for row in members]
            slot = {
                "kind": kind, "monitors": ms,
                "forget": np.array([m.forget for m in ms]),
                "settle": int(min(m._settle for m in ms)), "settle_of": np.array([m._settle for m in ms]),
                "nw": np.array([m._nw for m in ms]),
                "tick": np.array([m.tick for m in ms]),
                "abort": np.array([m.abort * m.limit for m in ms]),
                "warn": np.array([m.warn * m.limit for m in ms]),
                "persist": np.array([m._persist_ticks for m in ms]),
                "num": np.zeros(n), "den": np.zeros(n), "c1": np.zeros(n), "c2": np.zeros(n), "m1": np.zeros(n),
                "above": np.zeros(n, dtype=np.int64), "warned": np.zeros(n, dtype=bool),
                "hot": np.zeros(n, dtype=bool), "candidates": np.zeros(n, dtype=bool),
                # the compiled tick's (milsim.plugin._lockstep): its kind, and the judge's counts in place
                "kind_code": 0 if kind == "TrackingIndicator" else 1, "next_above": np.zeros(n, dtype=np.int64),
            }
            self.slots.append(slot)
            for m in ms:
                m.reset()
        self.t1, self.t2 = np.empty(n), np.empty(n)

    @staticmethod
    def vectorised(monitor) -> list | None:
        """The members of a (z1d, z1) monitor this class vectorises, or None."""
        from milsim.monitors import DelayEstimate, MonitorGroup, TrackingIndicator

        members = list(monitor.monitors) if isinstance(monitor, MonitorGroup) else [monitor]
        for m in members:
            if type(m) is TrackingIndicator:
                continue
            if type(m) is DelayEstimate and m._estimator is None:
                continue
            return None
        return members

    def step(self, k: int, z1d: np.ndarray, z1: np.ndarray) -> bool:
        """This tick's window sums (the members' checks); True if some rig's delay is above its warn fraction
        (past the window, the command moved)."""
        t1, t2 = self.t1, self.t2
        watch = False
        for slot in self.slots:
            num, den, c1 = slot["num"], slot["den"], slot["c1"]
            f = slot["forget"]
            if slot["kind"] == "TrackingIndicator":
                if k >= 1:
                    # inc = 0.5 * (c1 * z1 - m1 * z1d)
                    np.multiply(c1, z1, out=t1)
                    np.multiply(slot["m1"], z1d, out=t2)
                    t1 -= t2
                    t1 *= 0.5
                    if k >= 2:
                        num *= f
                        num += t1
                        # den = forget * den + 0.5 * (c1 * c1 - c2 * z1d)
                        np.multiply(c1, c1, out=t1)
                        np.multiply(slot["c2"], z1d, out=t2)
                        t1 -= t2
                        t1 *= 0.5
                        den *= f
                        den += t1
                slot["c2"], slot["c1"] = c1, slot["c2"]
                np.copyto(slot["c1"], z1d)
                np.copyto(slot["m1"], z1)
            else:  # the least-squares delay estimate
                if k >= 1:
                    np.subtract(z1d, c1, out=t2)          # dc = z1d - c1
                    np.subtract(z1d, z1, out=t1)          # (z1d - z1) * dc
                    t1 *= t2
                    num *= f
                    num += t1
                    t2 *= t2                               # dc * dc
                    den *= f
                    den += t2
                np.copyto(c1, z1d)
            hot = slot["hot"]
            if k >= slot["settle"]:
                # the compiled judge: k >= settle and den > 0 and |num| > nw den
                np.multiply(slot["nw"], den, out=t1)
                now = ((num > t1) | (num < -t1)) & (den > 0.0) & (k >= slot["settle_of"])
            else:
                now = np.zeros_like(hot)
            above = slot["above"]
            if now.any():
                d = slot["tick"] * num / den
                size = np.abs(d)
                over = now & (size > slot["abort"])
                new_above = np.where(over, above + 1, 0)
                slot["candidates"] = now & ((new_above >= slot["persist"]) | ((size > slot["warn"]) & ~slot["warned"]))
                slot["next_above"] = new_above
                watch = watch or bool(slot["candidates"].any())
                slot["pending"] = True
            else:
                if hot.any():
                    above[:] = 0  # leaving the hot ticks resets the count (the compiled judge's elif)
                slot["pending"] = False
            slot["hot"] = now
        return watch

    def settle(self) -> None:
        """The counts after this tick's judge (for the rigs not examined: examine's own count)."""
        for slot in self.slots:
            if slot["pending"]:
                slot["above"] = slot["next_above"]

    def check(self, i: int, k: int) -> str | None:
        """Rig i's members in order: the first reason, from the member's own ``examine``."""
        for slot in self.slots:
            if not slot["pending"] or not slot["candidates"][i]:
                continue
            monitor = slot["monitors"][i]
            # the member's count before this tick, then its own verdict (which counts this tick)
            monitor._above = int(slot["above"][i])
            reason = monitor.examine(k, float(slot["num"][i]), float(slot["den"][i]))
            slot["warned"][i] = monitor._warned
            if reason is not None:
                return reason
        return None

    def wants(self) -> np.ndarray | None:
        masks = [slot["candidates"] for slot in self.slots if slot["pending"]]
        if not masks:
            return None
        out = masks[0].copy()
        for m in masks[1:]:
            out |= m
        return out


def _case_monitors(cases, rigs: list[Rig], which: list[int]):
    """Every case's monitors as ``run_loop`` merges them (the rig's interlocks, then the case's own, a monitor
    of the same signal replacing the interlock), split into the vectorised kinds: (capacity, drive,
    delays), each a list over cases or None."""
    merged = []
    for i, case in enumerate(cases):
        rig = rigs[which[i]]
        own = rig.interlocks() if hasattr(rig, "interlocks") else {}
        extra = case.monitors(rig) if case.monitors is not None else {}
        merged.append({**own, **extra})
    keys = list(merged[0])
    for i, m in enumerate(merged):
        if list(m) != keys:
            raise ValueError(f"case {i}: every case of a lockstep run must have the same monitors "
                             f"({', '.join(map(str, keys)) or 'none'}), it has {', '.join(map(str, m)) or 'none'}")
    known = ["z1c", "u_raw", ("z1d", "z1")]
    order = [k for k in known if k in keys]
    if any(k not in known for k in keys) or keys != order:
        raise ValueError(f"monitors of {', '.join(map(str, keys))} are not vectorised (only, in this order: "
                         "z1c, u_raw, (z1d, z1))")
    from milsim.monitors import ValveDrive

    capacity = [m["z1c"] for m in merged] if "z1c" in keys else None
    drive = None
    if "u_raw" in keys:
        drive = [m["u_raw"] for m in merged]
        if not all(type(d) is ValveDrive for d in drive):
            raise ValueError("the monitor of u_raw is not vectorised (only a valve drive)")
    delays = None
    if ("z1d", "z1") in keys:
        delays = [_Delays.vectorised(m[("z1d", "z1")]) for m in merged]
        if any(d is None for d in delays) or len({tuple(type(x).__name__ for x in d) for d in delays}) != 1:
            raise ValueError("the monitors of (z1d, z1) are not vectorised (only the tracking indicator and the "
                             "least-squares delay estimate, the same on every case)")
    return capacity, drive, delays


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


def _compiled_spec(**arrays) -> dict:
    """The loop's arrays as :func:`milsim.plugin._lockstep.make` takes them (the same arrays, not copies, where
    the kernel writes or the Python checks read; constants converted to the kernel's types)."""
    numerical, compensator = arrays.pop("numerical"), arrays.pop("compensator")
    for name, bank in (("numerical", numerical), ("compensator", compensator)):
        if bank._current != 0:  # pragma: no cover - a fresh bank
            raise ValueError("the compiled tick steps a bank in its first buffer")
        arrays[name] = (bank._coeffs, bank._buffers[0], bank._buffers[1], np.array(bank._columns, dtype=np.int64),
                        bank.nx, bank.nu, bank.ny)
    for name in ("f_ring", "z1d_ring", "z1c_ring"):
        ring = arrays[name]
        arrays[name] = None if ring is None else (ring.rows, np.asarray(ring.delays, dtype=np.int64))
    interlocks = arrays["interlocks"]
    if interlocks is not None:
        lock = {"y": interlocks.y, "d": interlocks.d, "x_low": interlocks.x_low, "dx_low": interlocks.dx_low}
        if interlocks.ad is not None:
            lock.update(mode=0, ad=np.ascontiguousarray(interlocks.ad, dtype=float),
                        bd=np.ascontiguousarray(interlocks.bd, dtype=float), new=interlocks._new)
        elif interlocks.stages:
            lock.update(mode=1, alphas=np.array(interlocks.alphas, dtype=float))
        else:
            lock.update(mode=2)
        arrays["interlocks"] = lock
    drive = arrays["drive"]
    if drive is not None:
        arrays["drive"] = {"level": np.asarray(drive.level, dtype=float), "run": drive.run,
                           "u_raw": arrays.pop("u_raw"), "low": drive.low, "warn_low": drive.warn_low}
    arrays.pop("u_raw", None)
    tracking = arrays["tracking"]
    if tracking is not None:
        slots = []
        for slot in tracking.slots:
            s = dict(slot)
            for key in ("forget", "nw", "tick", "abort", "warn"):
                s[key] = np.asarray(slot[key], dtype=float)
            for key in ("settle_of", "persist"):
                s[key] = np.asarray(slot[key], dtype=np.int64)
            slots.append(s)
        arrays["tracking"] = slots
    arrays["sense_obs"] = [(rows, col) for rows, _, col in arrays["sense_obs"]]
    arrays["advance_obs"] = [(rows, col) for rows, _, col in arrays["advance_obs"]]
    return arrays


def run_lockstep(cases: Sequence[LockstepCase], *, nthread: int = 0, record: Sequence[str] | None = None,
                 progress=None, settled: dict | None = None, compiled: bool | None = None) -> list[LoopResult]:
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
    compiled : bool, optional
        The tick's vector work in the compiled kernel :mod:`milsim.plugin._lockstep` (True;
        ``milsim/plugin/lockstep_kernel.cc``) or in numpy (False); None: compiled where it is built. Both give
        the same results bit for bit (``tests/test_batch_loop.py``).

    Returns
    -------
    list of LoopResult
        ``t``, ``signals`` (z0, n, w, z1m and the recorded signals), ``completed``, ``reason``, ``ticks``,
        ``counters``, ``units``; ``wall_time`` is the whole batch's.

    Raises
    ------
    ValueError
        For options a lockstep run does not vectorise (:func:`lockstep_refusal`), mismatched ticks, a
        block of the wrong shape, or ``compiled=True`` without the kernel built.
    RigError
        If a rig diverges while settling.
    """
    cases = list(cases)
    kernel = _plugin.extension("_lockstep", compiled)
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
    capacity, drive_monitors, delay_monitors = _case_monitors(cases, rigs, which)
    interlocks = _Interlocks.of(capacity) if capacity is not None else None
    drive = _Drive(drive_monitors) if drive_monitors is not None else None
    tracking = _Delays(delay_monitors) if delay_monitors is not None else None
    u_raw_col = None
    if drive is not None:
        if "u_raw" not in lead.observables:
            raise ValueError("a valve-drive monitor needs the rig's u_raw observable")
        o = lead.observables["u_raw"]
        if o.stage == "sense" or o.field not in ("plugin_state", "act", "sensordata"):
            raise ValueError("the valve-drive monitor's u_raw must be read after the physics step")
        u_raw_col = {"plugin_state": ps, "act": act, "sensordata": sd}[o.field][:, int(o.index)]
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
    if kernel is not None:
        handle = kernel.make(_compiled_spec(
            n=n, total=total, calib=calib, th=th, fr=fr, xr=xr, x0=x0, n_rows=n_rows, z0_rows=z0_rows,
            rec_f=rec_f, rec_z1=rec_z1, rec_z1d=rec_z1d, rec_z1c=rec_z1c, ctrl=ctrl_col, demand=demand,
            active=active, es=es_col, act0=act0, warned=warned, limit_low=limit_low, demand_limit=DEMAND_LIMIT,
            numerical=numerical, compensator=compensator, f_ring=f_ring, z1d_ring=z1d_ring, z1c_ring=z1c_ring,
            sense_obs=sense_obs, advance_obs=advance_obs, interlocks=interlocks, drive=drive, u_raw=u_raw_col,
            tracking=tracking))
        pre, post = kernel.pre, kernel.post
    start = time.perf_counter()
    with np.errstate(all="ignore"):  # a stopped rig's frozen values may be NaN; they touch no other rig
        for k in range(total):
            if kernel is not None:
                # the tick's vector work in two calls (milsim/plugin/lockstep_kernel.cc): the numpy path's
                # operations below, on the same arrays
                bits = pre(handle, k)
                delay_watch = bool(bits & 1)
                if delay_watch:
                    for j, slot in enumerate(tracking.slots):
                        slot["pending"] = bool(bits >> (j + 1) & 1)
                step(ids, substeps, _STAGE_VEL)
                flags = post(handle, k)
                z1c, x = rec_z1c[k], rec_z1[k + 1]
                flagged, watch, drive_watch = bool(flags & 1), bool(flags & 2), bool(flags & 4)
            else:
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
                # the tracking monitors' sums on this tick's z1d and z1 (sensed at the tick; read before the row of
                # z1 is written below, which an unrecorded z1 shares)
                delay_watch = tracking is not None and tracking.step(k, z1d, rec_z1[k])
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
                drive_watch = drive is not None and drive.step(u_raw_col)
            done = stops_at.get(k + 1)
            if flagged or watch or drive_watch or delay_watch or done is not None:
                newly = _stop_rigs(k, z1c, x, limit, es_col, act0, warned, active, reasons, rigs, which, batch,
                                   flagged, done, interlocks if watch else None, (sd, ps, act),
                                   drive if drive_watch else None, tracking if delay_watch else None)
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
                    if drive is not None:
                        drive.stop(newly)
                    if not active.any():
                        break
                    ids = np.flatnonzero(active).astype(np.int32)
                    stopped = np.flatnonzero(~active)
            if tracking is not None and kernel is None:  # the kernel settles at its next tick
                tracking.settle()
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
               done, interlocks=None, fields=None, drive=None, delays=None) -> np.ndarray:
    """The rigs that stop at tick k, in the loop's order of checks: the demand's divergence, then the rig's
    own fault (its :meth:`Rig.fault`, run on a copy of the rig's values), then its interlocks, then the end of
    its input. Only a tick flagged by the loop's reductions runs the fault checks (no rig has a fault
    otherwise), on the rigs its reductions point at; the interlocks examine only their
    :meth:`_Interlocks.candidates`."""
    newly = []
    if flagged or interlocks is not None or drive is not None or delays is not None:
        faulty = np.zeros(len(active), dtype=bool)
        if flagged:
            faulty = (~(np.abs(z1c) < DEMAND_LIMIT) | (es_col != 0.0) | (act0 != act0) | ~(np.abs(x) <= limit)
                      | warned.any(axis=1))
        none = np.zeros(len(active), dtype=bool)
        examined = interlocks.candidates(z1c) if interlocks is not None else none
        driven = drive.candidates() if drive is not None else none
        delayed = delays.wants() if delays is not None else None
        delayed = none if delayed is None else delayed
        sd, ps, act = fields if fields is not None else (batch.bind(f) for f in ("sensordata", "plugin_state", "act"))
        for i in np.flatnonzero((faulty | examined | driven | delayed) & active).tolist():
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
            if reason is None and driven[i]:
                reason = drive.check(i, k)
            if reason is None and delayed[i]:
                reason = delays.check(i, k)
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
