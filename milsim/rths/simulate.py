"""One vRTHS run: the benchmark's loop on :func:`milsim.loop.run_loop`, the one scheduler every physical
substructure runs through, with the timing of :mod:`milsim.rths.timing` (the reference's by default).

Before the first tick the run is checked as F2_controller_PI.m checks it
(:func:`milsim.rths.stability_check`: the feedback controller and the closed loop on this plant must be
stable) and refused with the reason otherwise (:class:`Refused`). During the run the plant stops it on a
fault (:class:`milsim.rths.ControlPlant`: the actuator capacity, or under its saturation a force held at
the capacity for most of a quarter second, and divergence), and the loop on a diverging demand;
everything recorded until then is kept.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from milsim.loop import Converter, LoopConfig, run_loop
from milsim.noise import stream_rng

from . import timing as timings
from .control_plant import CAPACITY, CAPACITY_MODES, SOLVERS, ControlPlant
from .controllers import TrackingController, stability_check
from .data import DEFAULT_SCALE, RECORDS, SAMPLE_RATE, GroundMotion, load_building_case, load_ground_motion
from .frame import monolithic_reference, numerical_substructure
from .plant import IdealTransfer, PlantParameters

__all__ = ["Converter", "SensorNoise", "SimulationConfig", "RTHSResult", "Refused", "simulate", "loop_config",
           "reference_response", "sensor_noises", "RATES"]

#: The rates the benchmark study runs (Hz): the reference's 4096 and the two that a port of the benchmark
#: reports J shifts (2048) and closed-loop instability (1024) at. Any rate > 0 may be given.
RATES = (4096.0, 2048.0, 1024.0)


class Refused(ValueError):
    """A run refused before its first tick (F2_controller_PI.m's stability check)."""


@dataclass(frozen=True)
class SensorNoise:
    """Sensor noise powers (F1_input_file.m): displacement [m^2 s] and force [N^2 s]."""

    displacement_power: float = 6.25e-14
    force_power: float = 1.16e-3

    def __post_init__(self):
        for label in ("displacement_power", "force_power"):
            value = getattr(self, label)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"noise {label} must be finite and >= 0, got {value!r}")

    def rms(self, tick: float) -> tuple[float, float]:
        """(displacement [m], force [N]) RMS of samples at ``tick``: sqrt(power / tick)."""
        return math.sqrt(self.displacement_power / tick), math.sqrt(self.force_power / tick)


@dataclass(frozen=True)
class SimulationConfig:
    """One vRTHS run.

    Parameters
    ----------
    ground_motion : str
        One of :data:`GROUND_MOTIONS`.
    scale : float
        Record scale (benchmark 0.4).
    start, duration : float
        Segment of the record [s] (``duration`` None: to its end); see :func:`load_ground_motion`.
    case : int
        Partitioning case 1..4.
    noise : bool
        Add the sensor noise.
    converters : bool
        Apply the A/D and D/A converters.
    seed : int
        Seed of the sensor noises (:func:`sensor_noises`: its ``"sensor_x"`` and ``"sensor_f"`` streams).
    timing : {'reference', 'milsim-zero-delay'}
        The loop's timing (:mod:`milsim.rths.timing`).
    rate : float
        Sampling rate [Hz], > 0 (the reference: 4096; :data:`RATES`).
    capacity_mode : {'check', 'saturate'}
        At the actuator capacity: stop the test, or clip the force (:class:`milsim.rths.ControlPlant`).
    capacity : float
        The actuator capacity [N] (the benchmark's 8900).
    solver : {'exact', 'ode4'}
        How the plant's continuous blocks are integrated (:class:`milsim.rths.ControlPlant`).
    """

    ground_motion: str = "el-centro"
    scale: float = DEFAULT_SCALE
    start: float = 0.0
    duration: float | None = None
    case: int = 1
    noise: bool = True
    converters: bool = True
    seed: int = 0
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    converter: Converter = field(default_factory=Converter)
    timing: str = timings.DEFAULT_TIMING
    rate: float = SAMPLE_RATE
    capacity_mode: str = "check"
    capacity: float = CAPACITY
    solver: str = "exact"

    def __post_init__(self):
        if self.ground_motion not in RECORDS:
            raise ValueError(f"ground motion must be one of {', '.join(RECORDS)}, got {self.ground_motion!r}")
        if self.timing not in timings.TIMINGS:
            raise ValueError(f"timing must be one of {', '.join(timings.TIMINGS)}, got {self.timing!r}")
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be a finite sampling rate > 0 Hz, got {self.rate!r}")
        if self.capacity_mode not in CAPACITY_MODES:
            raise ValueError(f"capacity_mode must be one of {', '.join(CAPACITY_MODES)}, got {self.capacity_mode!r}")
        if not (math.isfinite(self.capacity) and self.capacity > 0):
            raise ValueError(f"actuator capacity must be a finite force > 0 N, got {self.capacity!r}")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")

    @property
    def tick(self) -> float:
        """The control tick 1 / rate [s]."""
        return 1.0 / float(self.rate)


@dataclass
class RTHSResult:
    """Signals of one run, one row per tick (t = k / 4096).

    Attributes
    ----------
    t : (N,) s;  ag : (N,) m/s^2 (its samples at the ticks);  x_t : (N, 3) m target (the numerical floors,
    as the reference records them: before any converter)
    x_m : (N,) m measured floor-1 displacement (after noise, and the A/D in the earlier timing);
    r : (N,) m compensated reference;  u : (N,) m demand after the D/A;  f : (N,) N measured force, as the
    numerical part receives it (noise, delay);  force : (N,) N the actuator's force on the specimen at the
    tick;  reference : (N, 3) m monolithic response;  tick : s;  counters : the plant's
    (``saturated_ticks``, ``peak_force``)
    """

    controller: str
    plant: PlantParameters
    config: SimulationConfig
    t: np.ndarray
    ag: np.ndarray
    x_t: np.ndarray
    x_m: np.ndarray
    r: np.ndarray
    u: np.ndarray
    f: np.ndarray
    reference: np.ndarray
    completed: bool
    reason: str | None
    wall_time: float
    compensator_state: dict = field(default_factory=dict)
    force: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tick: float = 1.0 / SAMPLE_RATE
    counters: dict = field(default_factory=dict)


def loop_config(config: SimulationConfig) -> LoopConfig:
    """The loop's options for a vRTHS run (:func:`milsim.rths.timing.loop_config` of its timing, with the
    converters if ``config.converters``)."""
    return timings.loop_config(config.timing, config.converter if config.converters else None)


def reference_response(config: SimulationConfig, ag: np.ndarray) -> np.ndarray:
    """The monolithic reference of ``config``'s case for the samples ``ag``, discretised as its timing's."""
    return monolithic_reference(load_building_case(config.case), ag, config.tick, discretisation=config.timing)


def simulate(controller: TrackingController, plant: PlantParameters | None = None,
             config: SimulationConfig | None = None, *, ideal_transfer: bool = False,
             ground_motion: GroundMotion | None = None, reference: np.ndarray | None = None) -> RTHSResult:
    """Run the vRTHS loop (module docstring) for one controller and one plant.

    Parameters
    ----------
    controller : TrackingController
        Discretised at ``config.tick``; reset before the run. Its inner converters are set here for the
        timing.
    plant : PlantParameters, optional
        Nominal by default.
    config : SimulationConfig, optional
    ideal_transfer : bool
        Use :class:`IdealTransfer` instead of the benchmark plant (no stability check then).
    ground_motion, reference : optional
        A loaded record and its monolithic response (:func:`reference_response`), to share between runs
        (computed otherwise).

    Returns
    -------
    RTHSResult

    Raises
    ------
    Refused
        If F2_controller_PI.m's stability check fails (before the first tick).
    ValueError
        If the controller is discretised at another tick, or ``reference`` has the wrong shape.
    """
    plant = plant if plant is not None else PlantParameters()
    config = config if config is not None else SimulationConfig()
    tick = config.tick
    if not math.isclose(controller.tick, tick, rel_tol=1e-12):
        raise ValueError(f"controller {controller.name!r} is discretised at {1 / controller.tick:g} Hz, the run at "
                         f"{config.rate:g} Hz: build it for the run's rate")
    if not ideal_transfer:
        try:
            stability_check(controller, plant)
        except ValueError as exc:
            raise Refused(str(exc)) from None
    case = load_building_case(config.case)
    record = ground_motion if ground_motion is not None else load_ground_motion(
        config.ground_motion, config.scale, config.start, config.duration)
    ag = record.sampled(tick)
    n = ag.size
    ref = reference if reference is not None else reference_response(config, ag)
    if ref.shape != (n, 3):
        raise ValueError(f"reference must have shape ({n}, 3), got {ref.shape}")
    if ideal_transfer:
        physical = IdealTransfer(plant.specimen, tick)
        loop = LoopConfig(**{**_fields(loop_config(config)), "observables": ()})
    else:
        physical = ControlPlant(plant, tick, force=timings.force_sensing(config.timing), solver=config.solver,
                                capacity=config.capacity, capacity_mode=config.capacity_mode)
        loop = loop_config(config)
    numerical = numerical_substructure(case, plant.specimen, tick, discretisation=config.timing).stepper()
    controller.with_converters(*timings.inner_converters(config.timing,
                                                          config.converter if config.converters else None))
    noise_x, noise_f = sensor_noises(config, n)
    res = run_loop(physical, numerical, controller, ag, noise_f, loop, n_z1=noise_x)
    s, k = res.signals, res.ticks
    if config.timing == "reference":
        x_t = np.column_stack([s["x1"], s["x2"], s["x3"]])
    else:
        x_t = np.column_stack([s["z1d"], s["x2"], s["x3"]])
    force = s["F"] if "F" in s else np.full(k, np.nan)
    return RTHSResult(controller.name, plant, config, res.t, s["z0"], x_t, s["z1m"], s["r"], s["z1c"], s["w"],
                      ref[:k], res.completed, res.reason, res.wall_time, controller.state(), force, tick,
                      dict(res.counters))


def sensor_noises(config: SimulationConfig, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """The run's sensor noises (n_x [m] on the measured displacement, n_f [N] on the measured force) over
    ``ticks`` ticks, zero without ``config.noise``.

    Each draws from its own stream of the run's seed, the ``"sensor_x"`` and ``"sensor_f"`` children of
    ``SeedSequence(config.seed)`` (:func:`milsim.noise.stream_rng`): independent of each other and of the
    perturbed plants' ``"perturbation"`` stream (they once shared one generator, x drawn before f). The
    vectorised runner (:mod:`milsim.rths_batch`) draws its traced runs' noise here too, and its reduced loop
    the same streams a tick at a time in its kernel, with numpy's own normal generator, so its noise is this
    one bit for bit."""
    ticks = int(ticks)
    if not config.noise:
        return np.zeros(ticks), np.zeros(ticks)
    sd_x, sd_f = config.sensor_noise.rms(config.tick)
    return (sd_x * stream_rng(config.seed, "sensor_x").standard_normal(ticks),
            sd_f * stream_rng(config.seed, "sensor_f").standard_normal(ticks))


def _fields(config: LoopConfig) -> dict:
    return {"delays": dict(config.delays), "converters": dict(config.converters), "observables": config.observables,
            "pose_every": config.pose_every}
