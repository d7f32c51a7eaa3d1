"""Safety monitors of a MiL test: the interlocks a rig runs at every tick, on by default.

A monitor is any object with ``reset()`` and ``check(value) -> str | None`` (a reason to abort, or None),
handed to the loop with the signal it watches: ``run_loop(..., monitors={"z1c": capacity})``
(:mod:`milsim.loop`; the loop calls ``check`` after the rig's own fault check, once a tick, so a monitor
costs one Python call a tick and a run without monitors pays nothing).

Monitors on by default
----------------------
- The rig's own faults (:meth:`milsim.rig.Rig.fault`, every tick): the valve's end stop, the displacement
  limit (90 % of the stroke), a non-finite state, and MuJoCo's own warnings (a bad qpos, qvel, qacc or
  ctrl, :data:`milsim.rig.MUJOCO_FAULT_WARNINGS`: MuJoCo would otherwise reset the state silently). A
  non-finite demand stops the loop (divergence) and never reaches MuJoCo in :meth:`milsim.rig.Rig.drive`.
- The engine mount's growth detector (:class:`milsim.growth.GrowthDetector` on z2; ``--detector false``
  turns it off to watch a growth).
- :class:`ActuatorCapacity` on the demand z1c, every rig's interlock (``Rig.interlocks()``,
  ``EngineMountRig.interlocks()``; :func:`milsim.loop.run_loop` adds a physical substructure's
  ``interlocks()`` to the monitors it is given, a monitor of z1c given to the loop replacing it). The stroke
  is checked on the demand itself (a demand beyond it is one no actuator of that stroke follows, at any
  frequency); the velocity on the demand through the actuator's own dynamics (the velocity it would have to
  give), against its valves' rated flow over the piston area (6.2). The MAST table
  (:func:`milsim.engine_mount.mast_capacity`): +-75 mm and 1.0 m/s through its A(s) (3.27) as three lags,
  choices and reasons in models/engine_mount/README.md. The arm (:func:`rig_capacity`): +-30 mm, half the
  plugin's 60 mm ``stroke``, and the valve's slower full-opening speed, 0.129 m/s
  (:func:`milsim.hydraulics.flow_limits`, (6.2)), through the thesis's arm actuator A(s) (5.15). On the
  chirp it stops the inverse models (5.31) and ``ats`` at t = 2 ms (|z1c| 774 and 435 mm: the 100 Hz
  load-cell noise through their near-inverse gain; ``ats`` stays beyond the stroke on 2593 ticks and holds
  its drive saturated for 0.83 s without the interlock): true over-demands, not start transients. It is
  written into the compiled tick (:meth:`ActuatorCapacity.inline`: a few float operations, one Python call
  only on a tick above a warn threshold) and stops the test on the tick the demand passes the limit.
- :class:`ValveDrive` on the valve rig's drive ``u_raw`` (:func:`valve_drive`, on in every arm test,
  :func:`milsim.arm_run.default_monitors`): the drive saturated one way for longer than 80 % of the time
  the full-opening speed takes over the half stroke (0.186 s of 0.233 s on the arm); the demanded flow
  beyond the valve's rated flow is :class:`ActuatorCapacity`'s velocity check, not repeated here.

Run-time tracking monitors (as RTHS labs use them; on in every arm test)
------------------------------------------------------------------------
- :class:`TrackingIndicator` (Mercan and Ricles 2007) and :class:`DelayEstimate` watch ``("z1d", "z1")``
  (``run_loop(..., monitors={("z1d", "z1"): MonitorGroup(TrackingIndicator(limit, tick), ...)})``) and
  express the lag of z1 behind z1d as a delay [s] over an exponential window (``window``, default 1 s;
  nothing is judged before one window has passed). The arm test's limit is :func:`one_dof_delay_limit`
  (166 ms for the thesis's test: the actuator's 81 ms mean delay plus the 85 ms the uncompensated loop
  tolerates on top); a loop's own margin is :func:`milsim.stability.delay_margin` (aliased here as
  :func:`delay_margin`). They warn at 60 % and stop the test once above 80 % for ``persist`` (1 s).
  Measured on the chirp (the largest estimate after the first window): none 74 ms, hinf-c3 70 ms,
  hinf-rig 39 ms; ats swings between -71 and +149 ms while it adapts, above 133 ms for at most 0.33 s.

Warnings are kept in each monitor's ``warnings`` (tick and text); the arm test puts them into its run's
metrics (``monitor_warnings``, in results.json) and prints them on stdout with the run's table.

Thresholds follow OpenFresco's practice for limits of this kind: warn at :data:`WARN_FRACTION` (60 %) of a
limit, stop at :data:`ABORT_FRACTION` (80 %) of it, so that the rig is stopped before it reaches the
physical limit rather than at it.

Length: over 600 lines, because it holds every monitor with its compiled-tick form (``inline``), so that a
monitor and the statements it writes into the compiled loop are read side by side.
"""

from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["ActuatorCapacity", "lag_of", "rig_capacity", "ValveDrive", "valve_drive", "MonitorGroup",
           "TrackingIndicator", "DelayEstimate", "delay_margin", "one_dof_delay_limit", "WARN_FRACTION",
           "ABORT_FRACTION"]

#: Fraction of a limit at which a monitor warns (OpenFresco's practice: 60 %).
WARN_FRACTION = 0.6
#: Fraction of a limit at which a monitor stops the test (OpenFresco's practice: 80 %).
ABORT_FRACTION = 0.8


class ActuatorCapacity:
    """Abort when the demand z1c asks more than the actuator can give: a stroke or a velocity.

    The stroke is checked on the demand itself. The velocity is the one the actuator would have to give:
    the demand through the actuator's own lags (a cascade of first-order lags of time constants ``lag``,
    e.g. the MAST's A(s) (3.27), or one lag of the actuator's mean delay a1 / a0, :func:`lag_of`),
    the last stage's difference over one tick. A demand's content far above the actuator's bandwidth
    (a 500 Hz alternation, a compensator's start-up step) does not move the actuator at that speed, so the
    raw tick-to-tick difference would stop runs the actuator follows safely (0.8-2.4 m/s in the first 10 ms
    of every H-infinity run of the engine mount); a demand the lags still follow too fast is one the
    actuator would really be asked to exceed. One lag of a step h gives at most h (1 - exp(-T / lag)) / T.

    Parameters
    ----------
    stroke : float
        Half stroke [m]: the demand's largest |z1c| the actuator can follow (e.g. 0.075 m, the MAST
        table's +-75 mm).
    velocity : float
        Largest velocity [m/s] the actuator can give: its valves' flow over its piston area (thesis (6.2),
        V = Q / A); ``math.inf`` for none.
    tick : float
        The loop's tick [s].
    lag : float or sequence of float
        Time constants [s] of the lags the velocity is taken through (0 or empty: the raw difference).
    warn, abort : float
        Fractions of each limit at which it warns and aborts (:data:`WARN_FRACTION`,
        :data:`ABORT_FRACTION`).
    name : str
        The actuator's name, in the reasons.
    """

    def __init__(self, stroke: float, velocity: float, tick: float, *, lag=0.0, den=None,
                 warn: float = WARN_FRACTION, abort: float = ABORT_FRACTION, name: str = "actuator"):
        for label, value in (("stroke", stroke), ("tick", tick)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name}: {label} must be a finite number > 0, got {value!r}")
        if not (velocity > 0):
            raise ValueError(f"{name}: velocity must be a number > 0 (inf for none), got {velocity!r}")
        lags = tuple(float(x) for x in (lag if isinstance(lag, (tuple, list)) else (lag,)) if x != 0)
        if not all(math.isfinite(x) and x > 0 for x in lags):
            raise ValueError(f"{name}: lag must be finite time constants >= 0 s, got {lag!r}")
        if not (0 < warn <= abort <= 1):
            raise ValueError(f"{name}: need 0 < warn <= abort <= 1, got warn={warn!r}, abort={abort!r}")
        self.stroke, self.velocity, self.tick, self.lag = float(stroke), float(velocity), float(tick), lags
        self.warn, self.abort, self.name = float(warn), float(abort), name
        #: each lag's gain a tick: y += alpha (u - y), exact for an input held over the tick
        self.alphas = tuple(1.0 - math.exp(-self.tick / x) for x in lags)
        #: the last stage's gain (its difference d gives the velocity alpha d / T)
        self.alpha = self.alphas[-1] if lags else 1.0
        self._x_abort, self._x_warn = self.abort * self.stroke, self.warn * self.stroke
        # |alpha (z1c - y)| = |dy| against the velocity's thresholds times the tick
        #: with ``den``: the all-pole actuator A(s) = a0 / den(s) in phase variables (y, y', ...), exactly
        #: discretised for a demand held over the tick (x <- ad x + bd u, each row summed left to right)
        self.den, self.ad, self.bd = None, None, None
        if den is not None:
            if lags:
                raise ValueError(f"{name}: give lag or den, not both")
            self.den, self.ad, self.bd = _phase_variables(tuple(den), self.tick, name)
        self._dx_abort = self.abort * self.velocity * self.tick / self.alpha
        self._dx_warn = self.warn * self.velocity * self.tick / self.alpha
        self.reset()

    def reset(self) -> None:
        """Forget the run so far (the loop resets its monitors before the first tick)."""
        self.k = -1
        self.y = [0.0] * (len(self.ad) if self.ad is not None else len(self.alphas))  # at rest (z1 = 0)
        self.previous = 0.0
        self.warnings: list[tuple[int, str]] = []
        self._warned = {"stroke": False, "velocity": False}

    def check(self, z1c: float) -> str | None:
        """The reason to abort on this tick's demand z1c [m], or None."""
        self.k += 1
        u = d = z1c
        y = self.y
        if self.ad is not None:
            new = [_row(a, y) + b * z1c for a, b in zip(self.ad, self.bd)]
            d = new[0] - y[0]
            y[:] = new
            return self.examine(z1c, d)
        for i, a in enumerate(self.alphas):
            d = u - y[i]
            y[i] += a * d
            u = y[i]
        if not self.alphas:
            d, self.previous = z1c - self.previous, z1c
        return self.examine(z1c, d)

    def examine(self, z1c: float, d: float) -> str | None:
        """The reason to abort for demand z1c [m] whose lag moved by alpha d this tick, or None (records
        a warning above the warn fraction)."""
        x = abs(z1c)
        if x > self._x_warn:
            if x > self._x_abort:
                return (f"actuator capacity: {self.name} demand |z1c| = {x * 1e3:.1f} mm above "
                        f"{self.abort:.0%} of its {self.stroke * 1e3:g} mm stroke")
            self._warn("stroke", f"demand |z1c| = {x * 1e3:.1f} mm above {self.warn:.0%} of the stroke")
        dx = abs(d)
        if dx > self._dx_warn:
            v = self.alpha * dx / self.tick
            if dx > self._dx_abort:
                return (f"actuator capacity: {self.name} demand velocity {v:.3g} m/s above "
                        f"{self.abort:.0%} of its {self.velocity:g} m/s (valve flow)")
            self._warn("velocity", f"demand velocity {v:.3g} m/s above {self.warn:.0%} of the limit")
        return None

    def inline(self, prefix: str, value: str) -> tuple[dict, list[str], list[str]]:
        """The check as statements of the compiled tick (:mod:`milsim.loop.compiled`): bindings, setup
        lines and body lines that set ``reason`` (the same floating-point operations as :meth:`check`; the
        Python call is made only on a tick above a warn threshold)."""
        p = prefix
        bindings = {f"{p}examine": self.examine, f"{p}self": self, f"{p}xw": self._x_warn, f"{p}dw": self._dx_warn}
        setup, body = [], []
        u = value
        if self.ad is not None:
            n = len(self.ad)
            setup += [f"{p}y{i} = 0.0" for i in range(n)]
            for i, (a, b) in enumerate(zip(self.ad, self.bd)):
                terms = " + ".join(f"{c!r} * {p}y{j}" for j, c in enumerate(a))
                body.append(f"{p}n{i} = {terms} + {b!r} * {value}")
            body.append(f"{p}d = {p}n0 - {p}y0")
            body += [f"{p}y{i} = {p}n{i}" for i in range(n)]
        for i, a in enumerate(self.alphas):
            setup.append(f"{p}y{i} = 0.0")
            body += [f"{p}d = {u} - {p}y{i}", f"{p}y{i} += {a!r} * {p}d"]
            u = f"{p}y{i}"
        if not self.alphas and self.ad is None:
            setup.append(f"{p}y = 0.0")
            body += [f"{p}d = {value} - {p}y", f"{p}y = {value}"]
        body += [
                f"if not (-{p}xw <= {value} <= {p}xw and -{p}dw <= {p}d <= {p}dw):",
                f"    {p}self.k = k", f"    reason = {p}examine({value}, {p}d)",
                "    if reason is not None:", "        break"]
        return bindings, setup, body

    def _warn(self, kind: str, text: str) -> None:
        if not self._warned[kind]:
            self._warned[kind] = True
            self.warnings.append((self.k, f"{self.name}: {text} at t = {self.k * self.tick:.3f} s"))


def _row(a, y) -> float:
    """sum a[j] y[j], left to right (the compiled tick writes the same sum)."""
    total = a[0] * y[0]
    for c, v in zip(a[1:], y[1:]):
        total = total + c * v
    return total


@functools.lru_cache(maxsize=64)
def _phase_variables(den: tuple, tick: float, name: str):
    """A(s) = a0 / den(s) (``den`` descending, degree n >= 2) as x = (y, y', ..., y^(n-1)), discretised
    exactly (zero-order hold) at ``tick``: (den, ad, bd) with ad, bd as tuples of floats. Cached: every
    rig of a sweep has the same A(s) and tick, and the matrix exponential costs about 5 ms."""
    import scipy.linalg

    den = tuple(float(c) for c in den)
    if len(den) < 3 or den[0] == 0 or den[-1] == 0 or not all(math.isfinite(c) for c in den):
        raise ValueError(f"{name}: den must be an all-pole A(s) of degree >= 2 with a_n, a0 != 0, got {den!r}")
    n = len(den) - 1
    a = np.asarray(den[::-1]) / den[0]  # a0 / an, a1 / an, ..., 1
    m = np.zeros((n + 1, n + 1))
    m[:n - 1, 1:n] = np.eye(n - 1)
    m[n - 1, :n] = -a[:n]
    m[n - 1, n] = a[0]  # y^(n) = (a0 u - a0 y - a1 y' - ...) / an
    e = scipy.linalg.expm(m * tick)
    if not np.all(np.abs(np.linalg.eigvals(e[:n, :n])) < 1):
        raise ValueError(f"{name}: den must be a stable A(s), got {den!r}")
    return den, tuple(tuple(float(c) for c in row) for row in e[:n, :n]), tuple(float(c) for c in e[:n, n])


def lag_of(den) -> float:
    """The mean delay a1 / a0 [s] of an all-pole actuator model A(s) = a0 / (... + a1 s + a0) (``den`` in
    descending powers): the first-order lag with the same group delay at low frequency."""
    den = [float(c) for c in den]
    if len(den) < 2 or den[-1] == 0:
        raise ValueError(f"actuator denominator must have degree >= 1 and a0 != 0, got {den!r}")
    return den[-2] / den[-1]


def rig_capacity(rig) -> ActuatorCapacity:
    """The actuator-capacity interlock of a :class:`milsim.rig.Rig` (its ``interlocks()``, on in every loop
    run): the stroke is the rig's (half of the plugin's ``stroke``, +-30 mm on the arm); with the hydraulic
    valve, the velocity is the slower of its full-opening speeds (:func:`milsim.hydraulics.flow_limits`,
    (6.2), 0.129 m/s on the arm) of the demand through the thesis's arm actuator A(s) (5.15) itself
    (``den``: its complex pair at 15.7 rad/s and real pole at 66.7 rad/s, which no cascade of real lags
    gives); without the valve the velocity is unlimited (a linear actuator model has no flow limit of its
    own).

    The velocity through A(s) is the velocity the rig gives while it follows linearly: on the chirp runs
    that complete, its largest value is within 4 % of the largest measured dz1/dt (hinf-c3 0.0647 against
    0.0633 m/s, adaptive inverse compensation 0.0766 against 0.0792 m/s). One lag of A(s)'s mean delay
    (81 ms), used before, passes the high-frequency content of a demand at -20 dB a decade instead of -60 and
    read 0.107 m/s on the adaptive inverse compensation's demand at the chirp's end (its velocity step),
    above 80 % of the limit, where the rig moved at 0.079 m/s."""
    cached = getattr(rig, "_capacity_limits", None)
    if cached is None:
        if rig.has_valve:
            from milsim import hydraulics, thesis
            from milsim.mjcf import plugin_config

            config = {k: v for k, v in plugin_config(rig.model, rig.plugin_id).items() if v not in (None, "")}
            limits = hydraulics.flow_limits(hydraulics.ValveCylinder.from_plugin_config(config))
            cached = (min(limits.extend, limits.retract), tuple(thesis.ARM_ACTUATOR_DEN))
        else:
            cached = (math.inf, None)
        rig._capacity_limits = cached
    velocity, den = cached
    return ActuatorCapacity(0.5 * rig.stroke, velocity, rig.tick, den=den, name="actuator")


class ValveDrive:
    """Abort when the valve's drive stays saturated one way: u_raw >= 1, or u_raw <= -1 (the PI output before
    its clip, the loop's ``u_raw``), on more consecutive ticks than ``abort`` of ``limit`` [s]; warn at
    ``warn`` of it.

    While the drive is saturated one way the valve is fully open and the position loop no longer steers the
    cylinder: it moves at its full-opening speed whatever the demand. :func:`valve_drive` takes as the limit
    the time that speed needs to cross the half stroke, so that a drive held saturated that long could carry
    the cylinder from the centre into its end stop before the loop regains it. A drive that chatters between
    +1 and -1 (a noise-driven demand) moves the cylinder little and restarts the count; the demand behind it
    is :class:`ActuatorCapacity`'s to judge. This is the valve-drive interlock; the demanded flow beyond the
    valve's rated flow is :class:`ActuatorCapacity`'s velocity check (its velocity limit is the rated flow
    over the piston area, (6.2)), which the rig has no other check of (saturated ticks are counted and
    reported, :mod:`milsim.arm_run`, never a reason to stop).
    """

    def __init__(self, limit: float, tick: float, *, warn: float = WARN_FRACTION, abort: float = ABORT_FRACTION,
                 level: float = 1.0, name: str = "valve"):
        for label, value in (("limit", limit), ("tick", tick), ("level", level)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} drive monitor: {label} must be a finite number > 0, got {value!r}")
        if not (0 < warn <= abort <= 1):
            raise ValueError(f"{name} drive monitor: need 0 < warn <= abort <= 1, got warn={warn!r}, abort={abort!r}")
        self.limit, self.tick, self.level, self.name = float(limit), float(tick), float(level), name
        self.warn, self.abort = float(warn), float(abort)
        #: consecutive saturated ticks that warn and stop (a run of more than these)
        self._n_warn = int(self.warn * self.limit / self.tick)
        self._n_abort = int(self.abort * self.limit / self.tick)
        self.reset()

    def reset(self) -> None:
        """Forget the run so far."""
        self.k = -1
        self.run = 0  # > 0: ticks saturated at +level in a row; < 0: at -level
        self.warnings: list[tuple[int, str]] = []
        self._warned = False

    def check(self, u_raw: float) -> str | None:
        """The reason to abort on this tick's drive before its clip, or None."""
        self.k += 1
        if u_raw >= self.level:
            self.run = self.run + 1 if self.run > 0 else 1
        elif u_raw <= -self.level:
            self.run = self.run - 1 if self.run < 0 else -1
        else:
            self.run = 0
            return None
        return self.examine(self.k, self.run) if abs(self.run) > self._n_warn else None

    def examine(self, k: int, run: int) -> str | None:
        """The verdict on tick ``k`` after ``|run|`` consecutive ticks saturated one way (above the warn
        count)."""
        self.k, self.run = k, run
        seconds = abs(run) * self.tick
        if abs(run) > self._n_abort:
            return (f"valve drive: {self.name} saturated at u = {self.level if run > 0 else -self.level:+g} for "
                    f"{seconds:.3f} s, above {self.abort:.0%} of its {self.limit:.3f} s limit")
        if not self._warned:
            self._warned = True
            self.warnings.append((k, f"{self.name}: drive saturated one way for {seconds:.3f} s, above "
                                     f"{self.warn:.0%} of the {self.limit:.3f} s limit at t = {k * self.tick:.3f} s"))
        return None

    def inline(self, prefix: str, value: str) -> tuple[dict, list[str], list[str]]:
        """The check as statements of the compiled tick (two comparisons a tick; a call only past the warn
        count)."""
        p, level, n = prefix, self.level, self._n_warn
        bindings = {f"{p}examine": self.examine}
        body = [f"if {-level!r} < {value} < {level!r}:", f"    {p}run = 0",  # the common path: one test
                f"elif {value} >= {level!r}:", f"    {p}run = {p}run + 1 if {p}run > 0 else 1",
                f"    if {p}run > {n}:",
                f"        reason = {p}examine(k, {p}run)", "        if reason is not None:", "            break",
                f"elif {value} <= {-level!r}:", f"    {p}run = {p}run - 1 if {p}run < 0 else -1",
                f"    if {p}run < {-n}:",
                f"        reason = {p}examine(k, {p}run)", "        if reason is not None:", "            break",
                "else:", f"    {p}run = 0"]
        return bindings, [f"{p}run = 0"], body


def valve_drive(rig) -> ValveDrive:
    """The valve-drive interlock of a valve rig (:class:`ValveDrive`): the limit is the half stroke over the
    slower full-opening speed (:func:`milsim.hydraulics.flow_limits`, (6.2)), 0.233 s on the arm (30 mm at
    0.129 m/s): it stops a test whose drive stays saturated for 80 % of it, 0.186 s."""
    capacity = rig_capacity(rig)
    if not math.isfinite(capacity.velocity):
        raise ValueError("valve drive monitor: the rig has no valve (no full-opening speed)")
    return ValveDrive(capacity.stroke / capacity.velocity, rig.tick)


class MonitorGroup:
    """Several monitors of the same signals under one key of the loop's ``monitors`` (e.g. the tracking
    indicator and the delay estimate, both of ``("z1d", "z1")``): each checked in turn every tick, the first
    reason stops the test."""

    def __init__(self, *monitors):
        if not monitors:
            raise ValueError("monitor group: give at least one monitor")
        self.monitors = tuple(monitors)

    def reset(self) -> None:
        for m in self.monitors:
            m.reset()

    def check(self, *values) -> str | None:
        for m in self.monitors:
            reason = m.check(*values)
            if reason is not None:
                return reason
        return None

    def inline(self, prefix: str, value) -> tuple[dict, list[str], list[str]]:
        """The members' compiled checks one after the other (each member's own prefix); a member that does
        not write its check as statements is called."""
        bindings, setup, body = {}, [], []
        args = ", ".join(value) if isinstance(value, tuple) else value
        for j, m in enumerate(self.monitors):
            p = f"{prefix}{j}_"
            if hasattr(m, "inline"):
                more, lines, checks = m.inline(p, value)
                bindings.update(more)
                setup += lines
                body += checks
            else:
                bindings[f"{p}check"] = m.check
                body += [f"reason = {p}check({args})", "if reason is not None:", "    break"]
        return bindings, setup, body

    @property
    def warnings(self) -> list[tuple[int, str]]:
        return sorted(w for m in self.monitors for w in getattr(m, "warnings", ()))


# ----------------------------------------------------------------------------- tracking monitors (RTHS)
def delay_margin(report) -> float:
    """The delay margin [s] of a MiL loop, the limit of the tracking monitors: a thin alias of
    :func:`milsim.stability.delay_margin` (the exact margin: the loop's gain crossovers, the one-sided phase
    lag to -180 deg, 0 for an unstable loop) for a :class:`milsim.stability.StabilityReport`, a
    :class:`milsim.linear.MilDiagram` or a :class:`milsim.stability.LoopGain`. Any other object with
    ``phase_margins`` (the phase lag [deg] to -180 deg at each crossover) and ``gain_crossovers`` [rad/s] gives
    ``min(lag_i / w_i)``. ``inf`` when |L| never reaches 1."""
    if hasattr(report, "open_loop") or hasattr(report, "blocks") or hasattr(report, "substructures"):
        from milsim import stability

        return stability.delay_margin(report).margin
    pm = np.radians(np.asarray(report.phase_margins, dtype=float))
    w = np.asarray(report.gain_crossovers, dtype=float)
    keep = w > 0
    return float(np.min(pm[keep] / w[keep])) if np.any(keep) else math.inf


@functools.lru_cache(maxsize=64)
def one_dof_delay_limit(M: float, C: float, K: float, den: tuple = None) -> float:
    """The tracking monitors' default limit [s] for the 1-DOF test (mass M physical, C and K numerical,
    (3.6)) on an actuator A(s) = 1 / den(s) (default the thesis's arm actuator (5.15)): A's mean delay
    a1 / a0 (:func:`lag_of`) plus the delay margin of the uncompensated MiL loop
    L(s) = M s^2 A(s) / (C s + K), the smallest extra delay (phase distance down to -180 deg over the
    crossover frequency, over every crossover |L| = 1) that puts L on -1.

    The monitors read the whole lag of z1 behind z1d (:class:`TrackingIndicator`, :class:`DelayEstimate`):
    with no compensator about a1 (60-74 ms on the chirp), and the uncompensated loop goes unstable when a
    further delay of its margin is added, so a1 + margin is the lag at which the test as run without
    compensation would lose stability. On the arm (M = 400 kg, C = 4000 N s/m, K = 16000 N/m, (5.15)):
    81.2 + 84.7 ms (the crossover at 25.5 rad/s) = 166 ms; warn at 100 ms, stop at 133 ms held for 1 s.
    (A fixed limit of the test, not of the compensator: :func:`delay_margin` of the compensated loop, from
    :mod:`milsim.stability`, gives the margin left by each compensator.)
    """
    from milsim import thesis

    den = tuple(float(c) for c in (den if den is not None else thesis.ARM_ACTUATOR_DEN))
    lag = lag_of(den)
    for label, value in (("M", M), ("K", K)):
        if not (math.isfinite(value) and value > 0):
            raise ValueError(f"delay limit: {label} must be a finite number > 0, got {value!r}")
    if not (math.isfinite(C) and C >= 0):
        raise ValueError(f"delay limit: C must be a finite number >= 0, got {C!r}")

    def loop(w):
        s = 1j * w
        return M * s * s / (np.polyval(den, s) * (C * s + K))

    w = np.logspace(-3, 5, 20001)
    gap = np.log(np.abs(loop(w)))
    margins = []
    for i in np.flatnonzero(np.sign(gap[:-1]) != np.sign(gap[1:])):
        a, b = math.log(w[i]), math.log(w[i + 1])
        for _ in range(60):  # bisection on log|L| in log w: 60 halvings of a grid step are below 1 ulp
            mid = 0.5 * (a + b)
            if (math.log(abs(loop(math.exp(mid)))) > 0) == (gap[i] > 0):
                a = mid
            else:
                b = mid
        wc = math.exp(0.5 * (a + b))
        margins.append(((np.angle(loop(wc)) + math.pi) % (2 * math.pi)) / wc)
    return lag + (min(margins) if margins else math.inf)


class _DelayMonitor:
    """The common part of :class:`TrackingIndicator` and :class:`DelayEstimate`: an online delay [s] of the
    measured z1 behind the commanded z1d over an exponential window, warned at ``warn`` of ``limit`` and
    stopped once it has stayed above ``abort`` of it for ``persist`` s (0: on the first tick above; once
    ``window`` of the run has passed and the command has moved).

    The arm test's monitors hold for one window, ``persist`` = 1 s
    (:func:`milsim.arm_run.default_monitors`), because a delay destabilises a loop only when it lasts:
    the loop's critical mode (the arm's at 25.5 rad/s, a 0.25 s period) needs several periods to
    grow; an adaptive compensator's estimate swings through brief excursions while it adapts (``ats`` on
    the chirp: above 133 ms for at most 0.33 s, between -71 and +150 ms in its first seconds).
    """

    kind = "delay"

    def __init__(self, limit: float, tick: float, *, window: float = 1.0, warn: float = WARN_FRACTION,
                 abort: float = ABORT_FRACTION, persist: float = 0.0):
        for label, value in (("limit", limit), ("tick", tick), ("window", window)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{self.kind} monitor: {label} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(persist) and persist >= 0):
            raise ValueError(f"{self.kind} monitor: persist must be a finite number >= 0 s, got {persist!r}")
        if not (0 < warn <= abort <= 1):
            raise ValueError(f"{self.kind} monitor: need 0 < warn <= abort <= 1, got warn={warn!r}, abort={abort!r}")
        self.limit, self.tick, self.window = float(limit), float(tick), float(window)
        self.warn, self.abort, self.persist = float(warn), float(abort), float(persist)
        #: the window's forgetting factor a tick (time constant ``window``)
        self.forget = math.exp(-self.tick / self.window)
        self._settle = int(math.ceil(self.window / self.tick))
        #: ticks above the abort fraction before the test is stopped (at least one)
        self._persist_ticks = max(1, int(round(self.persist / self.tick)))
        # |num| > these times den <=> |delay| above the warn / abort fraction (den > 0)
        self._nw, self._na = self.warn * self.limit / self.tick, self.abort * self.limit / self.tick
        self.reset()

    def reset(self) -> None:
        self.k = -1
        self.num = self.den = 0.0
        self.c1 = self.c2 = self.m1 = 0.0
        self.delay = math.nan
        self.warnings: list[tuple[int, str]] = []
        self._warned = False
        self._above = 0

    def _judge(self) -> str | None:
        if self.k < self._settle or not self.den > 0:
            return None
        return self.examine(self.k, self.num, self.den)

    def examine(self, k: int, num: float, den: float) -> str | None:
        """The verdict on tick ``k`` for the window's sums ``num`` and ``den`` (den > 0): the delay is
        T num / den. Records a warning above the warn fraction; the reason to stop once the delay has stayed
        above the abort fraction for ``persist``; None otherwise."""
        self.k = k
        self.delay = d = self.tick * num / den
        if abs(d) > self.abort * self.limit:
            self._above += 1
            if self._above >= self._persist_ticks:
                held = f" for {self._above * self.tick:.2f} s" if self._persist_ticks > 1 else ""
                return (f"{self.kind}: z1 {d * 1e3:.1f} ms behind z1d, above {self.abort:.0%} of the "
                        f"{self.limit * 1e3:.1f} ms limit{held}")
        else:
            self._above = 0
        if abs(d) > self.warn * self.limit and not self._warned:
            self._warned = True
            self.warnings.append((k, f"{self.kind}: z1 {d * 1e3:.1f} ms behind z1d, above "
                                      f"{self.warn:.0%} of the {self.limit * 1e3:.1f} ms limit at "
                                      f"t = {k * self.tick:.3f} s"))
        return None

    def _judge_lines(self, p: str) -> list[str]:
        """The compiled tick's verdict (``examine`` called only on a tick above the warn fraction)."""
        return [f"if k >= {self._settle} and {p}den > 0.0 and ({p}num > {self._nw!r} * {p}den "
                f"or {p}num < {-self._nw!r} * {p}den):",
                f"    {p}hot = True", f"    reason = {p}examine(k, {p}num, {p}den)",
                "    if reason is not None:", "        break",
                f"elif {p}hot:", f"    {p}hot = False", f"    {p}self._above = 0"]


class TrackingIndicator(_DelayMonitor):
    """The tracking indicator TI (Mercan and Ricles 2007, :func:`milsim.metrics.tracking_indicator`) online,
    as the delay it stands for: watch ``("z1d", "z1")``.

    TI's increment a tick is 1/2 (c[k-1] m[k] - m[k-1] c[k]) (c = z1d, m = z1); for a sine delayed by tau it is
    1/2 A^2 sin(w T) sin(w tau), while a delay of one tick gives 1/2 (c[k-1]^2 - c[k-2] c[k]) = 1/2 A^2
    sin^2(w T). Their ratio over the window times T is the delay, sin(w tau) / sin(w T) T ~ tau, whatever the
    amplitude: a TI with a limit in seconds. :attr:`ti` keeps the run's cumulative TI [m^2].
    """

    kind = "tracking indicator"

    def reset(self) -> None:
        super().reset()
        self.ti = 0.0

    def check(self, z1d: float, z1: float) -> str | None:
        self.k += 1
        c2, c1, m1 = self.c2, self.c1, self.m1
        if self.k >= 1:
            inc = 0.5 * (c1 * z1 - m1 * z1d)
            self.ti += inc
            if self.k >= 2:  # TI and its one-tick reference over the same ticks
                self.num = self.forget * self.num + inc
                self.den = self.forget * self.den + 0.5 * (c1 * c1 - c2 * z1d)
        self.c2, self.c1, self.m1 = c1, z1d, z1
        return self._judge()

    def inline(self, prefix: str, value) -> tuple[dict, list[str], list[str]]:
        """The check as statements of the compiled tick (the same floating-point operations as
        :meth:`check`; ``value`` the expressions of z1d and z1)."""
        p, (c, m) = prefix, value
        bindings = {f"{p}examine": self.examine, f"{p}self": self}
        setup = [f"{p}num = 0.0", f"{p}den = 0.0", f"{p}c1 = 0.0", f"{p}c2 = 0.0", f"{p}m1 = 0.0", f"{p}hot = False"]
        body = ["if k >= 1:",
                f"    {p}inc = 0.5 * ({p}c1 * {m} - {p}m1 * {c})",
                "    if k >= 2:",
                f"        {p}num = {self.forget!r} * {p}num + {p}inc",
                f"        {p}den = {self.forget!r} * {p}den + 0.5 * ({p}c1 * {p}c1 - {p}c2 * {c})",
                f"{p}c2 = {p}c1", f"{p}c1 = {c}", f"{p}m1 = {m}"]
        return bindings, setup, body + self._judge_lines(p)


class DelayEstimate(_DelayMonitor):
    """The delay of z1 behind z1d estimated online by least squares on the command's slope: watch
    ``("z1d", "z1")``.

    For z1 = z1d(t - tau), z1d - z1 ~ tau dz1d/dt, so tau = sum (c - m) dc / sum dc^2 T over the window
    (dc the command's change over a tick): an estimate independent of :class:`TrackingIndicator`'s (the
    delay-estimate monitor of adaptive compensation, e.g. Chen and Ricles's).

    ``estimator="darby"`` or ``"ahmadizadeh"`` takes the delay from Darby et al.'s (2.9) or Ahmadizadeh et
    al.'s (2.10) online estimator instead (:mod:`milsim.delay_estimation`, ``"delayed"`` mode, its default
    gains at the tick, bounded to [0, limit]); the window then only sets when judging starts. The default,
    ``"least-squares"``, is the estimate above.
    """

    kind = "delay estimate"

    def __init__(self, limit: float, tick: float, *, estimator: str = "least-squares", **options):
        from milsim import delay_estimation

        if estimator != "least-squares" and estimator not in delay_estimation.ESTIMATORS:
            raise ValueError(f"delay estimate monitor: estimator must be one of least-squares, "
                             f"{', '.join(delay_estimation.ESTIMATORS)}, got {estimator!r}")
        self.estimator = estimator
        self._estimator = None
        super().__init__(limit, tick, **options)
        if estimator != "least-squares":
            self._estimator = delay_estimation.make_estimator(
                estimator, self.tick, max_delay=self.limit, mode="delayed",
                **delay_estimation.default_options(estimator, self.tick))
            self.reset()

    def reset(self) -> None:
        super().reset()
        if self._estimator is not None:
            self._estimator.reset()

    def check(self, z1d: float, z1: float) -> str | None:
        if self._estimator is not None:  # judged as tick * num / den: num = tau / tick, den = 1 once z1d moved
            self.k += 1
            self.num = self._estimator.update(z1d, z1) / self.tick
            if z1d != 0.0:
                self.den = 1.0
            return self._judge()
        self.k += 1
        if self.k >= 1:
            dc = z1d - self.c1
            self.num = self.forget * self.num + (z1d - z1) * dc
            self.den = self.forget * self.den + dc * dc
        self.c1 = z1d
        return self._judge()

    def inline(self, prefix: str, value) -> tuple[dict, list[str], list[str]]:
        """The check as statements of the compiled tick (the same floating-point operations as
        :meth:`check`; ``value`` the expressions of z1d and z1)."""
        p, (c, m) = prefix, value
        if self._estimator is not None:  # another estimator: its own Python call a tick
            return ({f"{p}check": self.check}, [],
                    [f"reason = {p}check({c}, {m})", "if reason is not None:", "    break"])
        bindings = {f"{p}examine": self.examine, f"{p}self": self}
        setup = [f"{p}num = 0.0", f"{p}den = 0.0", f"{p}c1 = 0.0", f"{p}hot = False"]
        body = ["if k >= 1:",
                f"    {p}dc = {c} - {p}c1",
                f"    {p}num = {self.forget!r} * {p}num + ({c} - {m}) * {p}dc",
                f"    {p}den = {self.forget!r} * {p}den + {p}dc * {p}dc",
                f"{p}c1 = {c}"]
        return bindings, setup, body + self._judge_lines(p)
