"""Step response of the MiL loop on the arm rig: its stability (thesis Sec. 3.3, Fig. 3.9).

A step of z0 drives the 1-DOF MiL test (numerical spring-damper, physical arm). The thesis's check is that
the response settles: here the error to the ideal reference must decay, measured by the ratio of the error's
RMS over the last quarter of the run to its RMS over the first quarter after the step (below 1: decaying).
The overshoot and 2 % settling time of z1 are reported beside the ideal reference's.
"""

from __future__ import annotations

import numpy as np
import rerun.blueprint as rrb

from milsim.compensators.base import CompensatorError, CompensatorSpecError
from milsim.experiments import REGISTRY, ExperimentResult, StepConfig
from milsim import layouts
from milsim.arm_rig import arm_view, rig_config
from milsim.characterisation import characterise
from milsim.arm_run import ArmRun, TraceStream, record_run, run_test
from milsim.noise import load_cell_noise
from milsim.recording import Recording
from milsim.rig import Rig
from milsim.signals import Step
from milsim.substructures import SpringDamper
from milsim.sweep.overrides import check_rig_items, overridden_rig

from milsim import compensators

NAME = "step"
DESCRIPTION = REGISTRY[NAME].description


def default_config() -> StepConfig:
    """The step test's options (:class:`milsim.experiments.configs.StepConfig`: units, ranges, help)."""
    return StepConfig()


def blueprint(config: StepConfig) -> rrb.Blueprint:
    """The single-run layout (:func:`milsim.layouts.single_run`): the step's traces, the summary, the arm."""
    return layouts.single_run(arm_view())


def noise_model(config: StepConfig):
    """The load-cell noise n of ``config`` (:func:`milsim.noise.load_cell_noise`)."""
    config = StepConfig.coerce(config)
    return load_cell_noise(config.noise, amplitude=config.noise_amplitude, frequency=config.noise_frequency,
                           harmonics=config.harmonics, seed=config.seed)


def validate(config: StepConfig) -> StepConfig:
    """Check the config before any simulation and return it typed: its fields (:class:`StepConfig`), the
    step, the numerical substructure, the noise, and the compensator resolved and discretised at the tick.

    Raises
    ------
    ValueError
        Naming the option and its range; :class:`CompensatorSpecError` for a compensator that does not
        resolve, :class:`CompensatorError` for one the loop refuses (improper, unstable).
    """
    config = StepConfig.coerce(config)
    Step(amplitude=config.amplitude, start=config.start, duration=config.duration)
    SpringDamper(C=config.C, K=config.K)
    noise_model(config)
    check_rig_items(rig_config(tick=config.tick), config.override, NAME)
    compensators.get(config.compensator).stepper(config.tick)
    return config


def step_figures(t: np.ndarray, y: np.ndarray, start: float, final: float) -> tuple[float, float]:
    """Overshoot (% of the final value) and 2 % settling time after the step [s]."""
    after = t >= start
    yy, tt = y[after], t[after]
    overshoot = 100.0 * (np.max(yy) - final) / final if final else float("nan")
    outside = np.nonzero(np.abs(yy - final) > 0.02 * abs(final))[0]
    settle = float(tt[outside[-1]] - start) if outside.size else 0.0
    return float(overshoot), settle


def run(config: StepConfig, recording: Recording) -> ExperimentResult:
    config = StepConfig.coerce(config)
    # the layout does not depend on the run: into the file now, on its own thread, while the test runs
    recording.send_blueprint(blueprint(config), final=True)
    try:
        validate(config)
    except CompensatorSpecError:
        raise
    except CompensatorError as exc:
        # refused before the rig is characterised: a rejected run, recorded as such
        rejected = ArmRun.rejected(config.compensator, exc)
        record_run(recording, rejected, None)
        outcome = ExperimentResult(NAME, [{"signal": "z1 (rig)", "status": rejected.status}], {},
                                   completed=False, reason=rejected.status)
        recording.summary(NAME, config, outcome)
        return outcome
    # the arm rig with the config's rig overrides (a derived model beside the characterisation cache)
    base = overridden_rig(rig_config(tick=config.tick), config.override, recording.path.parent.parent, NAME)
    char = characterise(base, cache_dir=recording.path.parent.parent / "characterisation")
    rig = Rig(base.with_(calibration=char.calibration))
    tick = rig.tick
    step = Step(amplitude=config.amplitude, start=config.start, duration=config.duration)
    t = np.arange(int(round(step.duration / tick))) * tick
    z0 = step.sample(t)
    numerical = SpringDamper(C=config.C, K=config.K)
    comp = compensators.get(config.compensator)
    stream = TraceStream.of(recording, tick)  # the loop's traces recorded while it runs
    result = run_test(config.compensator, rig, comp.stepper(tick), numerical, z0, noise_model(config).sample(t),
                      char.equivalent_mass, stream=stream)
    loop, z1_ref = result.loop, result.z1_ref
    record_run(recording, result, rig, streamed=stream)
    e = z1_ref - loop.signals["z1"]
    after = loop.t >= step.start
    n = int(after.sum())
    first, last = e[after][: n // 4], e[after][-(n // 4):]
    decay = float(np.sqrt(np.mean(last**2)) / np.sqrt(np.mean(first**2))) if n >= 8 else float("nan")
    over, settle = step_figures(loop.t, loop.signals["z1"], step.start, step.amplitude)
    over_ref, settle_ref = step_figures(loop.t, z1_ref, step.start, step.amplitude)
    stable = loop.completed and decay < 1.0
    table = [{"signal": "z1 (rig)", "overshoot (%)": over, "2% settling (s)": settle},
             {"signal": "z1_ref (ideal actuator)", "overshoot (%)": over_ref, "2% settling (s)": settle_ref}]
    results = {"overshoot_pct": over, "settling_time_s": settle, "reference_overshoot_pct": over_ref,
               "reference_settling_time_s": settle_ref, "error_decay_ratio": decay, "stable": stable,
               **result.metrics}
    notes = [f"error RMS, last quarter over first quarter after the step: {decay:.3g} "
             f"({'decaying: stable' if stable else 'not decaying: UNSTABLE'})"]
    outcome = ExperimentResult(NAME, table, results, completed=loop.completed, reason=loop.reason, notes=notes)
    recording.summary(NAME, config, outcome)
    return outcome
