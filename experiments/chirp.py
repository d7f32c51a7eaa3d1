"""The Ch. 5 MiL chirp test on the virtual arm rig (Sec. 5.3-5.6, 6.3).

Numerical substructure: the spring-damper of (3.6) with C = 4000 N s/m and K = 16000 N/m; physical
substructure: the arm at its shoulder cylinder (Meq about 400 kg). z0 is a chirp from 0.5 to 2 Hz of
0.0077 m over 30 s; the load-cell force is fed back with the rig's measured noise (110 N at 100 Hz with
harmonics, Sec. 6.3). The ideal reference is the emulated system with an ideal actuator: the *measured*
equivalent mass (:func:`milsim.characterisation.characterise`) on the numerical spring-damper, on the same time grid.

``milsim run chirp --compensator NAME --noise rig`` runs one compensator; ``--compare`` runs the set and
prints one table: RMS and peak error of z1 against the reference (mm and % of the reference RMS; also in
degrees of theta1, the thesis's likely unit), the fraction of ticks at valve saturation, the peak |u|, the RMS
of z1c excited by the noise (its content above 20 Hz, where the 0.5-2 Hz test has none), and whether the test
completed or was aborted. Every run's recording is kept, aborted or not.

``--compare --set literature`` runs issue 16's ranking set (:data:`milsim.experiments.configs.CHIRP_LITERATURE_SET`);
a compare set's name may carry a variant (:func:`variant`): ``NAME + force-correction``, ``+ foh``,
``+ foh-integral``, ``+ cdm`` or ``+ amri-R`` runs NAME with that loop or numerical-side option of the config,
``adaptive-inverse-compensation (darby)`` with that delay estimator; its recording branch is the name with
every run of other characters than letters, digits, ``-``, ``_`` and ``.`` made one ``_`` (:func:`branch`).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import control
import numpy as np
import rerun.blueprint as rrb

from milsim import compensators
from milsim.compensators.base import CompensatorError, CompensatorSpecError
from milsim.experiments import REGISTRY, ChirpConfig, ExperimentResult
from milsim import layouts, thesis
from milsim.arm_rig import arm_view, rig_config
from milsim.characterisation import characterise
from milsim.discretisation import NumericalPart
from milsim.arm_run import SATURATION, ArmRun, ChirpTest, TraceStream, record_run
from milsim.force_correction import ForceCorrection
from milsim.loop import LoopConfig
from milsim.noise import load_cell_noise
from milsim.progress import Progress
from milsim.recording import Recording
from milsim.rig import Rig
from milsim.signals import Chirp
from milsim.stability import rig_delay_margin
from milsim.substructures import SpringDamper
from milsim.sweep.overrides import check_rig_items, overridden_rig

NAME = "chirp"
DESCRIPTION = REGISTRY[NAME].description

#: The compare set (comma-separated): the thesis's compensators (Sec. 5.3-5.6), the rig's own identified
#: inverse, and the compensators from the literature (docs/literature.md); :class:`ChirpConfig`'s default.
COMPARE_SET = ",".join(ChirpConfig.compare_set)


#: Loop and numerical-side variants "NAME + OPTION": the config's fields they set (Ahmadizadeh et al.'s force
#: correction [15], Darby et al.'s discretisations [13]; ``amri-R``, the AMRI [17] at R ticks a numerical step,
#: is parsed apart). docs/literature.md describes each.
LOOP_VARIANTS = {"force-correction": {"force_correction": True}, "foh": {"integration": "foh"},
                 "foh-integral": {"integration": "foh-integral"}, "cdm": {"integration": "cdm"}}
#: Option variants "NAME (VALUE)": the factory options of NAME they set (the online delay estimators of
#: milsim.delay_estimation driving the adaptive inverse compensation).
OPTION_VARIANTS = {"adaptive-inverse-compensation": {"darby": {"delay_estimator": "darby"},
                                                     "ahmadizadeh": {"delay_estimator": "ahmadizadeh"}}}
_AMRI = re.compile(r"amri-(\d+)")
_OPTION = re.compile(r"(.+?) \(([^()]+)\)")


def variant(name: str) -> tuple[str, dict, dict]:
    """A compare-set name split into (compensator spec, its factory options, the config's changes).

    A plain name, a JSON file or inline coefficients give ``(name, {}, {})``. ``"hinf-rig + foh"`` gives
    ``("hinf-rig", {}, {"integration": "foh"})``, ``"hinf-rig + amri-4"`` ``{"numerical_rate_ratio": 4}``,
    ``"adaptive-inverse-compensation (darby)"`` ``({"delay_estimator": "darby"}, {})``.

    Raises
    ------
    CompensatorSpecError
        For an unknown variant (naming it and the allowed ones).
    """
    if name.startswith("num=") or ";den=" in name or Path(name).is_file():
        return name, {}, {}
    base, changes = name, {}
    if " + " in name:
        base, _, option = name.partition(" + ")
        option = option.strip()
        amri = _AMRI.fullmatch(option)
        if amri:
            changes = {"numerical_rate_ratio": int(amri.group(1))}
        elif option in LOOP_VARIANTS:
            changes = dict(LOOP_VARIANTS[option])
        else:
            raise CompensatorSpecError(f"compensator {name!r}: the variant after ' + ' must be one of "
                                       f"{', '.join(LOOP_VARIANTS)} or amri-R (R ticks a numerical step), "
                                       f"got {option!r}")
    base, options = base.strip(), {}
    match = _OPTION.fullmatch(base)
    if match and match.group(1) in OPTION_VARIANTS:
        allowed = OPTION_VARIANTS[match.group(1)]
        if match.group(2) not in allowed:
            raise CompensatorSpecError(f"compensator {name!r}: the variant in brackets must be one of "
                                       f"{', '.join(allowed)}, got {match.group(2)!r}")
        base, options = match.group(1), dict(allowed[match.group(2)])
    return base, options, changes


def branch(name: str) -> str:
    """The recording branch of a compare-set name: the name itself when it is letters, digits, ``-``, ``_`` and
    ``.`` only (every registered name), else each run of other characters made one ``_`` (``"hinf-rig + foh"``
    -> ``"hinf-rig_foh"``), which an entity path takes unescaped."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "_"


def _variant_config(config: ChirpConfig, changes: dict) -> ChirpConfig:
    return config.replace(**changes) if changes else config


def default_config() -> ChirpConfig:
    """The chirp test's options (:class:`milsim.experiments.configs.ChirpConfig`: units, ranges, help)."""
    return ChirpConfig()


def _signal_names() -> list[str]:
    return ["z0", "z1d", "z1c", "z1", "z1_ref", "e", "f", "n", "u", "P1", "P2"]


def blueprint(config: ChirpConfig) -> rrb.Blueprint:
    """The viewer layout before the runs (:mod:`milsim.layouts`); a compare run refines it after them."""
    config = ChirpConfig.coerce(config)
    if config.compare:
        return layouts.compare([branch(n) for n in config.compensator_names])
    return layouts.single_run(arm_view())


def _view_arrays(run) -> dict[str, list[np.ndarray]]:
    """What each view of a run shows, in the recording's units (mm, -, N, bar)."""
    s = run.loop.signals
    out = {"z1": [1e3 * s["z1"], 1e3 * run.z1_ref, 1e3 * s["z0"]], "e": [1e3 * (run.z1_ref - s["z1"])],
           "z1c": [1e3 * s["z1c"], 1e3 * s["z1d"]], "f": [s["f"], s["n"]]}
    if "u" in s:
        out.update(u=[s["u"], np.array([-SATURATION, SATURATION])], P=[1e-5 * s["P1"], 1e-5 * s["P2"]])
    return out


def _single_layout(run) -> rrb.Blueprint:
    """The single-run layout once the run is known: y-ranges that leave the legends room above the data."""
    if run.loop is None:
        return layouts.single_run(arm_view())
    return layouts.single_run(arm_view(), ranges={k: layouts.value_range(v) for k, v in _view_arrays(run).items()})


def _compare_layout(runs: list, table_columns: list[str] | None) -> rrb.Blueprint:
    """The compare layout once the runs are known: failed runs apart, y-ranges from the completed ones, the
    table's columns."""
    failed = {branch(r.compensator): r.status for r in runs if r.status != "completed"}
    done = [r for r in runs if r.status == "completed" and r.loop is not None]
    views = [_view_arrays(r) for r in done]
    # z1 without z0 (not drawn in the compare views), z1c without z1d
    ranges = {sig: layouts.value_range([v[sig][i] for v in views for i in picks if sig in v])
              for sig, picks in (("z1", (0, 1)), ("e", (0,)), ("u", (0, 1)), ("z1c", (0,)))}
    ran = [r for r in runs if branch(r.compensator) in failed and r.loop is not None]
    longest = branch(max(ran, key=lambda r: r.loop.ticks).compensator) if ran else None
    return layouts.compare([branch(r.compensator) for r in runs], failed=failed, ranges=ranges,
                           table_columns=table_columns, failed_reference=longest)


def noise_model(config: ChirpConfig):
    """The load-cell noise n of ``config`` (:func:`milsim.noise.load_cell_noise`)."""
    config = ChirpConfig.coerce(config)
    return load_cell_noise(config.noise, amplitude=config.noise_amplitude, frequency=config.noise_frequency,
                           harmonics=config.harmonics, seed=config.seed)


def numerical_part(config: ChirpConfig):
    """The numerical spring-damper as ``config`` integrates it: the substructure itself (its exact ZOH, the
    default) or :class:`milsim.discretisation.NumericalPart` for another scheme or a lower rate."""
    part = SpringDamper(C=config.C, K=config.K)
    if config.integration == "zoh" and config.numerical_rate_ratio == 1:
        return part
    return NumericalPart(part, integration=config.integration, rate_ratio=config.numerical_rate_ratio,
                         predictor=config.amri_predictor)


def chirp_test(config: ChirpConfig) -> ChirpTest:
    """The chirp test of ``config``: the input, the numerical substructure, the noise and the loop's delays."""
    config = ChirpConfig.coerce(config)
    chirp = Chirp(f0=config.f0, f1=config.f1, duration=config.duration, amplitude=config.amplitude,
                  sweep=config.sweep)
    return ChirpTest(chirp=chirp, tail=config.tail, numerical=numerical_part(config),
                     noise=noise_model(config),
                     loop=LoopConfig(sensor_delay=config.sensor_delay, computation_delay=config.computation_delay,
                                     force_correction=ForceCorrection() if config.force_correction else None))


def run_one(name: str, config: ChirpConfig, rig: Rig, reference_mass: float, options: dict | None = None, *,
            stream: TraceStream | None = None) -> ArmRun:
    """Run the chirp test with one compensator on ``rig`` (``options`` go to its factory); a compensator the
    loop refuses (unknown, improper, unstable) is a rejected run, not an error. A variant name (:func:`variant`)
    runs its compensator with the variant's options and the config's fields it changes. ``stream`` sends the
    loop's traces to a recording while it runs (:class:`milsim.arm_run.TraceStream`)."""
    spec, variant_options, changes = variant(name)
    try:
        stepper = compensators.get(spec, **{**variant_options, **(options or {})}).stepper(rig.tick)
    except CompensatorError as exc:
        return ArmRun.rejected(name, exc)
    return chirp_test(_variant_config(config, changes)).run(name, rig, stepper, reference_mass, stream=stream)


def table_row(run: ArmRun) -> dict:
    m = run.metrics
    return {"compensator": run.compensator,
            "RMS e (mm)": m.get("rms_error_mm", float("nan")),
            "peak e (mm)": m.get("peak_error_mm", float("nan")),
            "RMS e (% ref)": m.get("rms_error_pct", float("nan")),
            "RMS e (deg)": m.get("rms_error_deg", float("nan")),
            "delay (ms)": m.get("delay_ms", float("nan")),
            "sat ticks (%)": m.get("saturated_ticks_pct", float("nan")),
            "peak |u|": m.get("peak_u", float("nan")),
            "z1c noise RMS (mm)": m.get("z1c_noise_rms_mm", float("nan")),
            "status": run.status}


#: The delay-margin column of the compare table (the sampled loop's extra delay before instability).
DELAY_MARGIN_COLUMN = "delay margin (ms)"


def delay_margins(config: ChirpConfig, names, char, options: dict) -> tuple[dict, str]:
    """Each compensator's delay margin [ms] (:func:`milsim.stability.rig_delay_margin`): the linear MiL loop of
    the rig (its identified A(s), or the thesis's (5.15) for a characterisation without one, and its measured
    Meq), the numerical part's C, K, the compensator's own discrete block, the run's tick and delays. An
    adaptive compensator (no discrete block) is ``"n/a (adaptive)"``, a rejected one ``"n/a (rejected)"``;
    another integration scheme or rate of the numerical part than its ZOH at the tick ``"n/a (numerical part)"``.

    Returns
    -------
    (dict, str)
        name -> margin [ms] (float, 0 for an unstable loop) or the reason it is not given; the actuator used.
    """
    if char.identified_A is not None:
        actuator = control.tf(char.identified_A["num"], char.identified_A["den"])
        source = "the rig's identified A(s)"
    else:
        actuator = thesis.arm_actuator()
        source = "the thesis's arm A(s) (5.15) (not identified in this run)"
    out = {}
    for name in names:
        spec, variant_options, changes = variant(name)
        run_config = _variant_config(config, changes)
        linear_numerical = (getattr(run_config, "integration", "zoh") == "zoh"
                            and getattr(run_config, "numerical_rate_ratio", 1) == 1)
        if not linear_numerical:
            out[name] = "n/a (numerical part)"
            continue
        try:
            comp = compensators.get(spec, **{**variant_options, **(options.get(spec) or {})})
            block = comp.discretise(config.tick) if hasattr(comp, "discretise") else None
        except CompensatorError:
            out[name] = "n/a (rejected)"
            continue
        if block is None:
            out[name] = "n/a (adaptive)"
            continue
        m = rig_delay_margin(actuator, char.equivalent_mass, config.C, config.K, config.tick, compensator=block,
                             sensor_delay=config.sensor_delay, computation_delay=int(config.computation_delay))
        out[name] = 1e3 * m.margin
    return out, source


def _resolve(config: ChirpConfig, reject: bool) -> None:
    """Resolve every compensator of ``config`` before the rig is characterised: a name or file that does not
    resolve raises :class:`CompensatorSpecError`; with ``reject``, an improper or unstable one (or one whose
    discretisation at the tick is unstable) raises :class:`CompensatorError`. ``identified-inverse`` is
    made from the rig's own A(s), measured by the characterisation, so only its name is known here. A variant
    (:func:`variant`) must name a known variant, and the config's fields it changes must be in their ranges."""
    for name in config.compensator_names:
        spec, variant_options, changes = variant(name)
        _variant_config(config, changes)
        if spec == "identified-inverse":
            continue
        try:
            compensators.get(spec, **variant_options).stepper(config.tick)
        except CompensatorSpecError:
            raise
        except CompensatorError:
            if reject:
                raise


def validate(config: ChirpConfig) -> ChirpConfig:
    """Check the config before any simulation and return it typed: its fields (:class:`ChirpConfig`), the
    test's objects, and its compensators resolved (:func:`_resolve`; a rejected compensator raises
    :class:`CompensatorError` for a single run, and is a result of a comparison).

    Raises
    ------
    ValueError
        Naming the option and its range (:class:`milsim.config.ConfigError`), or the compensator.
    """
    config = ChirpConfig.coerce(config)
    chirp_test(config)
    check_rig_items(rig_config(tick=config.tick), config.override, NAME)
    _resolve(config, reject=not config.compare)
    return config


def rig_of(config: ChirpConfig, workdir):
    """The arm rig's config at the config's tick with its ``override`` rig keys applied
    (:func:`milsim.sweep.overrides.overridden_rig`; a derived model under ``workdir/models/``)."""
    config = ChirpConfig.coerce(config)
    return overridden_rig(rig_config(tick=config.tick), config.override, workdir, NAME)


def run(config: ChirpConfig, recording: Recording) -> ExperimentResult:
    config = ChirpConfig.coerce(config)
    chirp_test(config)
    _resolve(config, reject=False)  # a rejected compensator is a rejected run, recorded as such
    base = rig_of(config, recording.path.parent.parent)
    names = list(config.compensator_names)
    needs_identified = any(variant(n)[0] == "identified-inverse" for n in names)
    # A(s) is identified for every run, not only for identified-inverse: the delay margins come from it, so a
    # compensator's margin does not depend on which others ran beside it (the thesis's (5.15) gave hinf-rig
    # 78.7 ms alone against 80.1 ms in a compare run); measured once, then read from the cache
    char = characterise(base, identify=True, cache_dir=recording.path.parent.parent / "characterisation")
    reference_mass = config.reference_mass or char.equivalent_mass
    rig = Rig(base.with_(calibration=char.calibration))
    options: dict[str, dict] = {}
    if needs_identified:
        # the rig's identified A(s), beside this run's recording, for the identified-inverse compensator
        path = recording.path.parent / "identified_A.json"
        path.write_text(json.dumps(char.identified_A, indent=2) + "\n")
        options["identified-inverse"] = {"path": str(path)}
    runs = []
    with Progress(len(names), "chirp runs") as progress:
        for i, name in enumerate(names):
            # the loop's traces go to the recording while it runs (its writer encodes them meanwhile)
            prefix = f"{branch(name)}/" if config.compare else ""
            stream = TraceStream.of(recording, rig.tick, prefix, i)
            result = run_one(name, config, rig, reference_mass, options.get(variant(name)[0]), stream=stream)
            record_run(recording, result, rig, prefix=prefix, index=i, streamed=stream)
            runs.append(result)
            progress.advance(note=name)
    table = [table_row(r) for r in runs]
    # the layout is known now (the margins only add a column): into the file while the margins are computed
    if config.compare:
        columns = [c for c in table[0] if c != "status"] + [DELAY_MARGIN_COLUMN, "status"] if table else None
        recording.send_blueprint(_compare_layout(runs, columns), final=True)
    else:
        recording.send_blueprint(_single_layout(runs[0]), final=True)
    margins, margin_source = delay_margins(config, names, char, options)
    for row, r in zip(table, runs):
        margin = margins[r.compensator]
        row[DELAY_MARGIN_COLUMN] = "0 (unstable)" if margin == 0 else margin
        row["status"] = row.pop("status")  # the verdict stays the last column
    results = {"reference_mass_kg": reference_mass, "reference_mass_source":
               "config" if config.reference_mass else "measured (equivalent-mass experiment)",
               "calibration": list(char.calibration.coefficients),
               "runs": {r.compensator: {"status": r.status, **r.metrics} for r in runs},
               # beside the runs' metrics, which a sweep's rows repeat: the margin is the linear loop's, not the run's
               "delay_margins_ms": margins,
               "delay_margin_loop": f"sampled at the tick, {margin_source}, Meq {char.equivalent_mass:.1f} kg",
               "thesis_rms_errors": thesis.RIG_RMS_ERRORS}
    notes = [f"ideal reference: {reference_mass:.1f} kg (measured Meq) on C = {config.C:g} N s/m, "
             f"K = {config.K:g} N/m; noise: {config.noise}"]
    failed = [f"{r.compensator}: {r.status}" for r in runs if r.status != "completed"]
    if config.compare:
        # a compensator that fails (saturates, hits the end stop) is a result of the comparison, not a failure of it
        notes += [f"failed test: {f}" for f in failed]
        result = ExperimentResult(NAME, table, results, notes=notes)
        recording.table("table", table)
    else:
        result = ExperimentResult(NAME, table, results, completed=not failed, reason="; ".join(failed) or None,
                                  notes=notes)
    recording.summary(NAME, config, result)
    return result
