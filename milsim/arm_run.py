"""One MiL run of the 1-DOF test on the arm rig (thesis Ch. 5): run one compensator, summarise it, record it.

The numerical substructure is the spring-damper of (3.6) (:class:`milsim.substructures.SpringDamper`), the
physical one the arm at its shoulder cylinder (:mod:`milsim.arm_rig`). A run takes the input z0 and the
load-cell noise n on the tick grid, runs the loop (:func:`milsim.loop.run_loop`), and measures z1 against
the ideal reference z1_ref: the emulated system with an ideal actuator and the given mass (the rig's measured
equivalent mass, in the experiments) on the same grid (:func:`milsim.substructures.ideal_response`).

- :class:`ArmRun`: the record of one compensator's run (loop result, reference, metrics, status);
- :func:`run_test`: run one on a rig (:func:`evaluate_run`: the record of a finished loop run);
- :func:`run_metrics`: the summary figures (accuracy, delay, saturation, noise in z1c);
- :class:`ChirpTest`: the Ch. 5 chirp test (Sec. 5.3, 6.3), which the chirp and envelope-check experiments
  both run;
- :func:`record_run`: a run's traces (mm, N, bar; labelled) and the arm in 3D;
- :class:`TraceStream`: the loop's own traces, with z1_ref and e, sent to the recording in blocks while the
  loop runs, so that the recording's writer (:mod:`milsim.rerun_writer`) encodes them on the other core while
  the loop steps (:func:`run_test` computes the reference before the loop; :func:`record_run` then sends only
  what the loop does not know: the limits, the arm in 3D, and z1_ref and e when the reference could not be
  computed).

The compensator is resolved by the caller (an experiment, from :mod:`milsim.compensators`) and handed over
as its stepper; one the loop must refuse is reported with :meth:`ArmRun.rejected`.
"""

from __future__ import annotations

import contextlib
import math
import signal
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from milsim import arm
from milsim import metrics as metrics_lib
from milsim.arm_rig import record_arm
from milsim.loop import LoopConfig, LoopResult, run_loop
from milsim.lti import Stepper
from milsim.monitors import DelayEstimate, MonitorGroup, TrackingIndicator, one_dof_delay_limit, valve_drive
from milsim.noise import RigNoise
from milsim.recording import Recording, color, signal_color
from milsim.rig import Rig
from milsim.signals import Chirp
from milsim.spectral import high_band_rms
from milsim.substructures import SpringDamper, ideal_response

__all__ = ["ArmRun", "ChirpTest", "TraceStream", "run_test", "default_monitors", "monitor_warnings", "evaluate_run",
           "ideal_reference", "run_metrics", "record_run", "chirp_end", "NOISE_BAND_HZ", "SATURATION",
           "DELAY_WINDOW_S", "CHIRP_TAIL", "STREAM_BLOCK_S"]

#: z1c above this frequency is noise-driven: the chirp input stops at 2 Hz (Sec. 5.3).
NOISE_BAND_HZ = 20.0
#: |u| at or above this is saturation (the valve drive saturates at 1, Fig. 6.9).
SATURATION = 1.0
#: Lag window of the delay estimate (J1 by cross-correlation): up to 200 ms either way, twice the
#: uncompensated arm's low-frequency lag a1 = 0.081 s of (5.15).
DELAY_WINDOW_S = 0.2
#: Zero input after the chirp [s] (our choice: the test's slowest mode, the emulated system's pole pair
#: at 0.62 Hz decaying at C / (2 M) = 5 1/s (400 kg on C, K of Sec. 4.4.1), is down to e^-5 = 0.7 % by then).
CHIRP_TAIL = 1.0
#: Fewest ticks a run needs for its figures (the delay window and the RMS need a few).
_MIN_TICKS = 10
#: How long [s] the tracking monitors' delay must stay above 80 % of its limit before the test is stopped:
#: one window (1 s), four periods of the arm loop's critical mode (25.5 rad/s); an adaptive compensator's
#: estimate passes it only briefly while it adapts (milsim.monitors).
TRACKING_PERSIST = 1.0


@dataclass
class ArmRun:
    """One compensator's run: the loop result, the reference, the metrics and how it ended.

    Attributes
    ----------
    compensator : str
        The compensator's name (as given to the experiment).
    loop : LoopResult or None
        None if the compensator was rejected before the run.
    z1_ref : numpy.ndarray or None
        The ideal reference on the run's ticks [m].
    metrics : dict
        :func:`run_metrics` (units in the keys).
    status : str
        ``completed``, ``aborted: <reason> at t = ... s`` or ``rejected: <reason>``.
    """

    compensator: str
    loop: LoopResult | None
    z1_ref: np.ndarray | None
    metrics: dict
    status: str

    @classmethod
    def rejected(cls, compensator: str, reason) -> "ArmRun":
        """The record of a compensator the loop refused (improper, unstable, unknown)."""
        return cls(compensator, None, None, {}, f"rejected: {reason}")

    @property
    def completed(self) -> bool:
        return self.loop is not None and self.loop.completed


def run_metrics(t: np.ndarray, signals: dict, z1_ref: np.ndarray, tick: float) -> dict:
    """Accuracy and saturation figures of a run, from :mod:`milsim.metrics`.

    Keys: ``rms_error_mm``, ``peak_error_mm``, ``rms_error_pct`` (of the reference's RMS), ``rms_error_deg``
    (of theta1 at the thesis's l1, the thesis's likely unit), ``reference_rms_mm``, ``delay_ms`` (J1 by
    cross-correlation; NaN at the window's edge), ``tracking_indicator_m2``; with a valve,
    ``saturated_ticks_pct`` (|u| before the clip >= :data:`SATURATION`), ``peak_u``, ``peak_pi_output``; and
    ``z1c_noise_rms_mm``, the RMS of z1c above :data:`NOISE_BAND_HZ`.
    """
    z1 = signals["z1"]
    out: dict = {}
    if z1.size < _MIN_TICKS:
        # too short for the error figures; the drive's are still the run's (an interlock's stop in the
        # first ticks is a saturation check's verdict too)
        out = {"rms_error_mm": float("nan"), "peak_error_mm": float("nan")}
        if "u_raw" in signals and z1.size:
            out.update(_drive_metrics(signals))
        return out
    rms = metrics_lib.rms_error(z1_ref, z1)
    out["rms_error_mm"] = rms * 1e3
    out["peak_error_mm"] = metrics_lib.peak_error(z1_ref, z1) * 1e3
    out["rms_error_pct"] = metrics_lib.nrms_error(z1_ref, z1, normalisation="rms")
    out["rms_error_deg"] = math.degrees(rms / arm.thesis_l1())
    out["reference_rms_mm"] = metrics_lib.rms(z1_ref) * 1e3
    window = min(DELAY_WINDOW_S, (z1.size - 4) * tick / 2)
    delay = metrics_lib.delay_xcorr(z1_ref, z1, tick, max_lag=window)
    out["delay_ms"] = float("nan") if delay.at_window_edge else delay.delay * 1e3
    out["tracking_indicator_m2"] = metrics_lib.tracking_indicator(z1_ref, z1)
    if "u_raw" in signals:
        out.update(_drive_metrics(signals))
    out["z1c_noise_rms_mm"] = high_band_rms(signals["z1c"], tick, NOISE_BAND_HZ) * 1e3
    return out


def _drive_metrics(signals: dict) -> dict:
    u_raw = signals["u_raw"]
    return {"saturated_ticks_pct": 100 * float(np.mean(np.abs(u_raw) >= SATURATION)),
            "peak_u": float(np.max(np.abs(signals["u"]))), "peak_pi_output": float(np.max(np.abs(u_raw)))}


def default_monitors(rig: Rig, numerical, reference_mass: float) -> dict:
    """The arm test's monitors, on in every run (:func:`run_test`; thresholds in :mod:`milsim.monitors`):

    - ``z1c``: the rig's actuator-capacity interlock (:meth:`milsim.rig.Rig.interlocks`,
      :func:`milsim.monitors.rig_capacity`: +-30 mm, the valve's 0.129 m/s full-opening speed through the
      actuator's 81 ms lag; warn 60 %, stop 80 %), held here for its warnings;
    - ``u_raw`` (a valve rig): the valve-drive interlock (:func:`milsim.monitors.valve_drive`: the drive
      saturated for 80 % of the 0.233 s the full-opening speed takes over the half stroke);
    - ``("z1d", "z1")``: the tracking indicator and the delay estimate
      (:class:`milsim.monitors.TrackingIndicator`, :class:`milsim.monitors.DelayEstimate`) against the test's
      delay limit (:func:`milsim.monitors.one_dof_delay_limit` of the reference mass and the numerical
      part's C and K, 166 ms for the thesis's test): warn at 60 %, stop when above 80 % for 1 s.
    """
    part = getattr(numerical, "substructure", numerical)  # a NumericalPart wraps the spring-damper
    monitors: dict = dict(rig.interlocks()) if hasattr(rig, "interlocks") else {}
    if rig.has_valve and "u_raw" in getattr(rig, "recorded", ()):
        monitors["u_raw"] = valve_drive(rig)
    C, K = getattr(part, "C", None), getattr(part, "K", None)
    if C is not None and K is not None and reference_mass > 0:
        limit = one_dof_delay_limit(float(reference_mass), float(C), float(K))
        if math.isfinite(limit):  # inf: the uncompensated loop's gain never reaches 1, no delay limits it
            monitors[("z1d", "z1")] = MonitorGroup(TrackingIndicator(limit, rig.tick, persist=TRACKING_PERSIST),
                                                   DelayEstimate(limit, rig.tick, persist=TRACKING_PERSIST))
    return monitors


def monitor_warnings(monitors: dict) -> list[str]:
    """The warnings the monitors recorded in a run, in the order of their ticks (:func:`run_test` also prints
    them on stdout, ``warning: <compensator>: <text>``)."""
    found = sorted(w for m in monitors.values() for w in getattr(m, "warnings", ()))
    return [text for _, text in found]


def run_test(name: str, rig: Rig, compensator: Stepper, numerical: SpringDamper, z0: np.ndarray, n: np.ndarray,
             reference_mass: float, loop: LoopConfig = LoopConfig(), *, monitors: dict | None = None,
             stream: "TraceStream | None" = None) -> ArmRun:
    """Run the 1-DOF MiL test once on ``rig`` and measure it against its ideal reference.

    Parameters
    ----------
    name : str
        The compensator's name (for the record).
    rig : milsim.rig.Rig
        The calibrated arm rig (reset by the loop).
    compensator : Stepper
        The compensator's fresh stepper z1d -> z1c at the rig's tick.
    numerical : SpringDamper
        The numerical substructure (discretised exactly at the tick).
    z0, n : numpy.ndarray
        The input [m] and the load-cell noise [N] at every tick (the run's length).
    reference_mass : float
        The mass of the ideal reference [kg] (the rig's measured Meq).
    loop : LoopConfig
        Delays and pose sampling.
    monitors : dict, optional
        The run's monitors (:func:`default_monitors` when None; ``{}`` leaves only the rig's own
        interlocks, a monitor of the same key replacing one of them).
    stream : TraceStream, optional
        Streams the loop's traces to a recording while the loop runs (then :func:`record_run` with
        ``streamed=stream``); the run's result is the same bits with it or without.
    """
    z0 = np.asarray(z0, dtype=float)
    watch = default_monitors(rig, numerical, reference_mass) if monitors is None else monitors
    blocks, reference = {}, None
    if stream is not None:
        blocks = {"on_block": stream, "block_ticks": stream.block_ticks}
        # z1_ref does not depend on the loop: computed before it, so that the stream sends z1_ref and e with
        # each block (the writer encodes them while the loop runs, not after it); a reference that
        # cannot be computed is left to evaluate_run, which records the run as failed and says why
        try:
            reference = ideal_reference(numerical, z0, reference_mass, rig.tick)
        except ValueError:
            reference = None
        stream.reference = reference
    result = run_loop(rig, numerical.discretise(rig.tick).stepper(), compensator, z0, n, loop, monitors=watch,
                      **blocks)
    run = evaluate_run(name, result, numerical, z0, reference_mass, rig.tick, reference=reference)
    warned = monitor_warnings(watch)
    if warned:
        run.metrics["monitor_warnings"] = warned
        for text in warned:  # on the console with the run's table (stdout: stderr is for errors only)
            print(f"warning: {name}: {text}", flush=True)
    return run


def evaluate_run(name: str, result: LoopResult, numerical: SpringDamper, z0: np.ndarray, reference_mass: float,
                 tick: float, *, reference: np.ndarray | None = None) -> ArmRun:
    """The record of a finished loop run of the 1-DOF test: its ideal reference, metrics and status
    (:func:`run_test` runs the loop and calls this; so does the lockstep sweep runner,
    :mod:`milsim.sweep.batch_runner`, for each rig of a batch, with the ``reference`` over the whole input
    that it computed once for every run of the same z0 and mass, :func:`ideal_reference`)."""
    z0 = np.asarray(z0, dtype=float)
    status = ("completed" if result.completed
              else f"aborted: {result.reason} at t = {result.ticks * tick:.3f} s")
    try:
        full = reference if reference is not None else ideal_reference(numerical, z0, reference_mass, tick)
        z1_ref = full[: result.ticks]
        metrics = run_metrics(result.t, result.signals, z1_ref, tick)
    except ValueError as exc:
        # the reference or a metric is undefined (a singular reference, a reference with no motion): the
        # simulation is kept and recorded, and the run is a failed one that says why (milsim.outputs)
        message = " ".join(str(exc).split())
        if "z1_ref" not in locals():
            z1_ref = np.full(result.ticks, np.nan)
        return ArmRun(name, result, z1_ref, {}, f"failed: {message}" if result.completed else f"{status}; {message}")
    return ArmRun(name, result, z1_ref, metrics, status)


def ideal_reference(numerical: SpringDamper, z0: np.ndarray, reference_mass: float, tick: float) -> np.ndarray:
    """z1_ref over the whole input: the emulated system with an ideal actuator and ``reference_mass`` on the
    tick grid (:func:`milsim.substructures.ideal_response`)."""
    z0 = np.asarray(z0, dtype=float)
    return ideal_response(numerical.reference(reference_mass), np.arange(z0.size) * tick, z0)


@dataclass(frozen=True)
class ChirpTest:
    """The Ch. 5 MiL chirp test on the arm rig (Sec. 5.3-5.6, 6.3); the defaults are the thesis's.

    Parameters
    ----------
    chirp : Chirp
        z0: 0.5 to 2 Hz, 0.0077 m, 30 s (Sec. 5.3, 6.3).
    tail : float
        Zero input after the chirp [s] (:data:`CHIRP_TAIL`), >= 0.
    numerical : SpringDamper
        C = 4000 N s/m, K = 16000 N/m (Sec. 4.4.1, 5.3).
    noise : noise model
        The load-cell noise n (:mod:`milsim.noise`; default the rig's, Sec. 6.3).
    loop : LoopConfig
        Delays and pose sampling.
    """

    chirp: Chirp = field(default_factory=Chirp)
    tail: float = CHIRP_TAIL
    numerical: SpringDamper = field(default_factory=SpringDamper)
    noise: Any = field(default_factory=RigNoise)
    loop: LoopConfig = field(default_factory=LoopConfig)

    def __post_init__(self):
        if not (math.isfinite(self.tail) and self.tail >= 0):
            raise ValueError(f"tail must be a finite number >= 0 s, got {self.tail!r}")

    def inputs(self, tick: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(t, z0, n) on the tick grid over the chirp and its tail. The chirp ends at its last zero
        crossing (:func:`chirp_end`), so that z0 does not step to the tail's zero."""
        ticks = int(round((self.chirp.duration + self.tail) / tick))
        t = np.arange(ticks) * tick
        z0 = self.chirp.sample(t)
        end = chirp_end(self.chirp)
        if end < self.chirp.duration:
            z0 = np.where(t < end, z0, 0.0)
        return t, z0, self.noise.sample(t)

    @property
    def band(self) -> tuple[float, float]:
        """The input band (f0, f1) [Hz]."""
        return self.chirp.f0, self.chirp.f1

    def run(self, name: str, rig: Rig, compensator: Stepper, reference_mass: float, *,
            stream: "TraceStream | None" = None) -> ArmRun:
        """Run the test with one compensator's stepper (:func:`run_test`; ``stream`` records its traces
        while it runs)."""
        _, z0, n = self.inputs(rig.tick)
        return run_test(name, rig, compensator, self.numerical, z0, n, reference_mass, self.loop, stream=stream)


def chirp_end(chirp: Chirp) -> float:
    """The time [s] the chirp test's z0 ends: the chirp's last zero crossing at or before its ``duration``
    (a whole number of half cycles, the phase a multiple of pi), or ``duration`` itself when that is one
    (within 1e-9 of a half cycle: the thesis's 30 s, 0.5-2 Hz chirp ends after 37.5 cycles, its samples
    unchanged).

    A chirp cut mid-cycle would step z0 from its last value to the tail's zero (``--duration 0.5``: from
    -5.4 mm), and the step through the numerical substructure and a compensator's high-frequency gain is a
    demand no actuator follows (hinf-rig: 59.6 mm in one tick, which the arm's capacity interlock stops):
    an artefact of the input, not of the test. Ending on a zero keeps z0 continuous."""
    half_cycles = float(chirp.phase(np.array([chirp.duration]))[0]) / math.pi
    whole = math.floor(half_cycles + 1e-9)
    if abs(half_cycles - round(half_cycles)) <= 1e-9 or whole < 1:
        return float(chirp.duration)
    # the phase grows monotonically: bisect for phase(t) = whole pi
    low, high = 0.0, float(chirp.duration)
    for _ in range(200):
        mid = 0.5 * (low + high)
        if float(chirp.phase(np.array([mid]))[0]) < whole * math.pi:
            low = mid
        else:
            high = mid
        if high - low <= 1e-12 * chirp.duration:
            break
    return high


#: The recorded traces: signal -> (unit, factor from SI), in the order sent; z1_ref and e come from the ideal
#: reference (:func:`ideal_reference`, which :func:`run_test` computes before a streamed loop, so that
#: :class:`TraceStream` sends them with the loop's own traces), the others are the loop's own.
TRACES = {"z0": ("mm", 1e3), "z1d": ("mm", 1e3), "z1c": ("mm", 1e3), "z1": ("mm", 1e3), "z1_ref": ("mm", 1e3),
          "e": ("mm", 1e3), "f": ("N", 1.0), "n": ("N", 1.0), "u": ("-", 1.0), "P1": ("bar", 1e-5),
          "P2": ("bar", 1e-5)}
#: The traces the loop itself records (the others are computed after it).
LOOP_TRACES = ("z0", "z1d", "z1c", "z1", "f", "n", "u", "P1", "P2")
#: Simulated time [s] of a streamed block (our choice: blocks of 8 s keep the 31 s chirp's 11 traces at 44
#: sends, each a few tens of microseconds of the loop's thread; the writer is left with the last block, which
#: it encodes while the metrics and delay margins are computed. Blocks of 2 s, 178 sends, added about 35 ms of
#: the writer's CPU to the run and did not shorten the wait at close: 8-18 ms against 7-16 ms, ten runs each).
STREAM_BLOCK_S = 8.0


def _trace_style(key: str, prefix: str, index: int) -> tuple[str, tuple[int, ...]]:
    """Label and colour of trace ``key`` (:func:`record_run`)."""
    shared = key in ("z1_ref", "z0")
    label = f"{key} ({TRACES[key][0]})" if not prefix or shared else prefix.rstrip("/")
    return label, (color(index) if prefix and not shared else signal_color(key))


class TraceStream:
    """The loop's own traces (:data:`LOOP_TRACES`), and z1_ref and e when the reference is known before the
    loop (:attr:`reference`, set by :func:`run_test`), sent to a recording while the loop runs, in blocks of
    :data:`STREAM_BLOCK_S`: the loop's ``on_block`` callback (:func:`milsim.loop.run_loop`), handed to
    :func:`run_test` as ``stream``, then to :func:`record_run` as ``streamed``, which sends the rest.

    Each block sends each trace's new samples, in the same units and with the same style as
    :func:`record_run` (the values are the same products, so the recording holds the same bits); a run that
    stops early keeps every tick up to its stop. A Ctrl-C during a block's sends is held until they are done
    (the block is sent whole, and counted once).

    Parameters
    ----------
    recording : Recording
    tick : float
        The loop's tick [s] (the traces' times are ``k * tick``, as the loop's).
    prefix, index : str, int
        The run's branch and colour index (:func:`record_run`).
    block_s : float
        Simulated time of a block [s], > 0.
    """

    def __init__(self, recording: Recording, tick: float, prefix: str = "", index: int = 0,
                 block_s: float = STREAM_BLOCK_S):
        if not (math.isfinite(block_s) and block_s > 0):
            raise ValueError(f"block_s must be a finite number > 0 s, got {block_s!r}")
        self.recording, self.tick, self.prefix, self.index = recording, float(tick), prefix, index
        self.block_ticks = max(1, int(round(block_s / tick)))
        #: the traces sent so far (their styles are logged with their first block)
        self.sent: set[str] = set()
        #: z1_ref [m] over the whole input, when known before the loop (:func:`run_test` sets it): z1_ref and
        #: e = z1_ref - z1 are then sent with each block too
        self.reference: np.ndarray | None = None
        #: ticks sent
        self.ticks = 0

    @classmethod
    def of(cls, recording, tick: float, prefix: str = "", index: int = 0) -> "TraceStream | None":
        """A stream to ``recording``, or None when it is not a :class:`Recording` (a sweep's case without a
        recording: the loop then runs without blocks)."""
        return cls(recording, tick, prefix, index) if isinstance(recording, Recording) else None

    def __call__(self, signals, start: int, stop: int) -> None:
        with _held_interrupt():
            t = np.arange(start, stop) * self.tick  # the loop's t_k = k T, the same products
            parts = {key: signals[key][start:stop] for key in LOOP_TRACES if key in signals}
            if self.reference is not None and "z1" in parts:
                # record_run's z1_ref[:ticks] and z1_ref - z1, a block at a time: the same bits
                parts["z1_ref"] = self.reference[start:stop]
                parts["e"] = parts["z1_ref"] - parts["z1"]
            for key, part in parts.items():
                entity = f"{self.prefix}signals/{key}"
                if key not in self.sent:
                    label, colour = _trace_style(key, self.prefix, self.index)
                    self.recording.series_style(entity, label=label, series_color=colour)
                    self.sent.add(key)
                factor = TRACES[key][1]
                self.recording.append_scalars(entity, t, part * factor if factor != 1.0 else part)
            self.ticks = stop


@contextlib.contextmanager
def _held_interrupt():
    """Hold SIGINT for the duration (delivered when it ends), where the platform can."""
    mask = getattr(signal, "pthread_sigmask", None)
    if mask is None:
        yield
        return
    previous = mask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        mask(signal.SIG_SETMASK, previous)


def record_run(recording: Recording, run: ArmRun, rig: Rig, prefix: str = "", index: int = 0, *,
               streamed: TraceStream | None = None) -> None:
    """Send a run's traces (mm, N, bar; labelled) under ``<prefix>signals/``, the valve's +-1 saturation lines
    under ``<prefix>limits/``, and the arm in 3D.

    In a compare run (``prefix`` set) every trace of the run has the run's colour and is named by its branch,
    so that a view of one signal over the branches has a short, complete legend; z1_ref and z0, the same in
    every run, keep their own colours. In a single run each signal has its own colour
    (:func:`milsim.recording.signal_color`).

    ``streamed``: the :class:`TraceStream` that sent the loop's traces while it ran; they are not sent again."""
    if run.loop is None:
        recording.text(f"{prefix}status", f"**{run.compensator}**: {run.status}")
        return
    s, t = run.loop.signals, run.loop.t
    done = set() if streamed is None else streamed.sent
    if streamed is not None and streamed.ticks != run.loop.ticks:
        raise ValueError(f"the stream sent {streamed.ticks} ticks of the run's {run.loop.ticks}")
    values = {**s, "z1_ref": run.z1_ref, "e": run.z1_ref - s["z1"]}
    for key, (unit, factor) in TRACES.items():
        if key in done or key not in values:
            continue
        label, colour = _trace_style(key, prefix, index)
        recording.scalars(f"{prefix}signals/{key}", t, values[key] * factor if factor != 1.0 else values[key],
                          label=label, series_color=colour)
    if "u" in s:
        end = float(t[-1]) if t.size else 0.0
        recording.constant(f"{prefix}limits/u_max", 0.0, end, SATURATION, label="u = +1 (saturation)")
        recording.constant(f"{prefix}limits/u_min", 0.0, end, -SATURATION, label="u = -1 (saturation)")
    record_arm(recording, rig, run.loop.poses, prefix=prefix)
    recording.text(f"{prefix}status", f"**{run.compensator}**: {run.status}")
