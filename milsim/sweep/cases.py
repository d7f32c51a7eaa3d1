"""One sweep case through an experiment's own code path: the per-experiment adapters.

An adapter knows, for one experiment, which override keys a case may set (:meth:`Adapter.keys`), how to
turn a case's override set into the experiment's config (and rig overrides), how to run the case with the
functions ``milsim run`` uses, and which of the reported numbers are its headline metrics. The core never
imports an experiment module (the package's layering): the adapter is handed the module by its caller
(``milsim sweep``, which may import experiments).

- **chirp**: every option of the experiment, every valve plugin attribute and every body's mass and
  principal inertia of the arm (:mod:`milsim.sweep.overrides`). A case builds the rig with its overrides,
  characterises it as ``milsim run chirp`` does (calibration and equivalent mass, cached by the rig's
  content under ``<workdir>/characterisation``: a perturbed rig is measured, the nominal one once), and runs
  the experiment's ``run_one`` with its compensator; a recording, when asked, is the experiment's own
  ``record_run``. Consecutive cases on the same rig (e.g. one rig under each compensator) share one
  :class:`milsim.rig.Rig`, which ``run_loop`` resets to its settled state before every run.
- **step** and **engine-mount**: the experiment's options and its rig keys (step: the arm's, as chirp;
  engine-mount: the inertias of the MAST table and the engine, not the engine's mass, which is the mount's
  M2); a case is the experiment's ``run(config, recording)`` itself, its rig keys handed over as the
  experiment's ``override`` option (what ``milsim run NAME --override KEY=VALUE`` sets), with a recording
  that keeps nothing unless one is asked for (:class:`NullRecording`).

Every adapter writes a case as the ``milsim run`` command that reruns it alone (:meth:`Adapter.rerun`).
- **rths-benchmark**: the experiment's options (one ``controller`` per case), ``trial`` (0: the nominal
  plant, i >= 1: the benchmark's i-th perturbed plant of ``seed``, :func:`milsim.rths.perturbed_plants`, with
  the sensor noise seeded from ``(noise_seed, trial)`` as :func:`milsim.rths.run_benchmark` seeds it, so a
  row equals that trial of the benchmark) and the plant parameters ``plant.<transfer-system parameter>`` and
  ``specimen.<mass|stiffness|damping_ratio>`` on top of the trial's plant. A case runs
  :func:`milsim.rths.simulate` under the experiment's own ``simulation_config`` (record, case, noise,
  converters, timing, rate, capacity mode, solver) with its controller factory and the reference of
  :func:`milsim.rths.reference_response`, and scores it with :func:`milsim.rths.criteria`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from milsim.sweep.overrides import (OverrideKey, Range, apply_to_rig_config, body_keys, config_keys, is_rig_key,
                                    plugin_keys, PLANT_FIELDS, rerun_command, rig_keys, rig_texts, split_overrides,
                                    with_plant_overrides)

__all__ = ["Outcome", "Adapter", "ChirpAdapter", "StepAdapter", "EngineMountAdapter", "RTHSAdapter", "ADAPTERS",
           "NullRecording", "scalar_metrics"]


@dataclass
class Outcome:
    """How one case ended and what it reported (scalars only: no traces)."""

    status: str
    completed: bool
    metrics: dict = field(default_factory=dict)


class NullRecording:
    """A stand-in for :class:`milsim.recording.Recording` that keeps nothing: a case run without a recording.

    ``path`` is where the recording would be; experiments put their caches beside it. Every method of a
    recording is accepted and ignored.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)

    def __getattr__(self, name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        return _ignore

    def __enter__(self) -> "NullRecording":
        return self

    def __exit__(self, *exc) -> None:
        return None



def quiet_console():
    """A case's console output muted: a run prints its monitors' warnings with its table, a sweep of hundreds
    of cases keeps them out of its progress line (each case's status and metrics carry its outcome)."""
    return contextlib.redirect_stdout(io.StringIO())

def _ignore(*args, **kwargs) -> None:
    return None


def scalar_metrics(values: Mapping[str, Any], prefix: str = "") -> dict:
    """The scalar entries of a results dict (nested dicts flattened as ``a.b``; lists and None dropped),
    as plain Python bool, int, float or str."""
    import numpy as np

    out = {}
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(scalar_metrics(value, f"{name}."))
        elif isinstance(value, (bool, np.bool_)):
            out[name] = bool(value)
        elif isinstance(value, (int, np.integer)):
            out[name] = int(value)
        elif isinstance(value, (float, np.floating)):
            out[name] = float(value)
        elif isinstance(value, str):
            out[name] = value
    return out


def _defaults(module) -> Any:
    return module.default_config()


def _configure(defaults: Any, changes: Mapping[str, Any]) -> Any:
    """The experiment's config with ``changes``: a dict, or the same dataclass type as its defaults."""
    if dataclasses.is_dataclass(defaults):
        return dataclasses.replace(defaults, **changes)
    config = dict(defaults)
    for key, value in changes.items():
        default = config[key]
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        config[key] = value
    return config


def _get(config: Any, key: str) -> Any:
    return getattr(config, key) if dataclasses.is_dataclass(config) else config[key]


class Adapter:
    """One experiment seen by the sweep (module docstring); subclasses set the class attributes."""

    #: the experiment's registered name
    name = ""
    #: the column summaries are grouped by (one row of the printed summary per value)
    group = "compensator"
    #: headline metrics: a distribution figure each, and plotted against each axis
    headline: tuple[str, ...] = ()
    #: the accuracy metric of the summary ("median and worst RMS e")
    accuracy = ""
    #: a case saturated if this metric is > 0 (None: the experiment has no valve drive)
    saturation: str | None = None
    #: the peak drive metric of the summary (None: none)
    peak_drive: str | None = None
    #: the metrics a row always has, in column order (others follow sorted)
    metrics: tuple[str, ...] = ()
    #: experiment options a case cannot set (e.g. a compare mode)
    exclude: tuple[str, ...] = ()

    def __init__(self, module, workdir: str | Path):
        self.module = module
        self.workdir = Path(workdir)
        self._keys: dict[str, OverrideKey] | None = None

    # ------------------------------------------------------------------ keys
    def keys(self) -> dict[str, OverrideKey]:
        """Every override key a case of this experiment accepts, with nominal values and ranges."""
        if self._keys is None:
            self._keys = self._list_keys()
        return dict(self._keys)

    def _list_keys(self) -> dict[str, OverrideKey]:
        return config_keys(_defaults(self.module), self.exclude)

    def split(self, overrides: Mapping[str, Any]) -> tuple[Any, dict]:
        """``(config, rig overrides)`` of an override set; values are checked against their keys first."""
        keys = self.keys()
        for key, value in overrides.items():
            if key not in keys:
                raise ValueError(f"{self.name} does not accept the key {key!r}")
            keys[key].check(value)
        plugin, body, other = split_overrides(overrides)
        config_changes = {k: v for k, v in other.items() if keys[k].kind == "config"}
        rest = {k: v for k, v in overrides.items() if k not in config_changes}
        return _configure(_defaults(self.module), config_changes), rest

    def blueprint(self, overrides: Mapping[str, Any]):
        config, _ = self.split(overrides)
        return self.module.blueprint(config)

    def rerun(self, overrides: Mapping[str, Any]) -> str:
        """The command that reruns a case alone: ``milsim run NAME --override KEY=VALUE ...`` (values exact)."""
        return rerun_command(self.name, overrides)

    # ------------------------------------------------------------------ running
    def run(self, overrides: Mapping[str, Any], recording=None) -> Outcome:
        """Run one case; ``recording`` (a :class:`milsim.recording.Recording`) receives its traces if given.

        Bad values of a case (e.g. a normal draw outside a key's range) make a *rejected* case, not an error
        of the sweep.
        """
        try:
            config, rest = self.split(overrides)
        except ValueError as exc:
            return Outcome(f"rejected: {exc}", False)
        return self._run(config, rest, recording)

    def _run(self, config: Any, rest: dict, recording) -> Outcome:  # pragma: no cover - abstract
        raise NotImplementedError

    def _experiment_run(self, config: Any, recording, results_of, rest: Mapping[str, Any] | None = None) -> Outcome:
        """The experiment's own ``run(config, recording)`` (a :class:`NullRecording` without a recording), the
        rig keys of ``rest`` as its ``override`` option (a derived model goes under the workdir, the recording's
        folder's parent, as for ``milsim run``)."""
        texts = rig_texts(rest or {})
        if texts:
            config = _configure(config, {"override": texts})
        sink = recording if recording is not None else NullRecording(self.workdir / self.name / f"{self.name}.rrd")
        try:
            with quiet_console():
                result = self.module.run(config, sink)
        except ValueError as exc:
            return Outcome(f"rejected: {exc}", False)
        status = "completed" if result.completed else f"aborted: {result.reason}"
        return Outcome(status, bool(result.completed), scalar_metrics(results_of(result.results)))


class ChirpAdapter(Adapter):
    name = "chirp"
    headline = ("rms_error_mm", "peak_error_mm", "delay_ms", "saturated_ticks_pct", "peak_u", "z1c_noise_rms_mm")
    accuracy = "rms_error_mm"
    saturation = "saturated_ticks_pct"
    peak_drive = "peak_u"
    metrics = ("reference_mass_kg", "rms_error_mm", "peak_error_mm", "rms_error_pct", "rms_error_deg",
               "reference_rms_mm", "delay_ms", "tracking_indicator_m2", "saturated_ticks_pct", "peak_u",
               "peak_pi_output", "z1c_noise_rms_mm")
    exclude = ("compare", "compare_set")

    def __init__(self, module, workdir):
        super().__init__(module, workdir)
        self._rig_cache: tuple | None = None

    def _base(self):
        from milsim.arm_rig import rig_config

        return rig_config()

    def _list_keys(self) -> dict[str, OverrideKey]:
        base = self._base()
        return {**super()._list_keys(), **plugin_keys(base.model, base.layout.plugin_instance), **body_keys(base.model)}

    def _characterise(self, base, identify: bool):
        """The rig's characterisation (:func:`milsim.characterisation.characterise`), cached in
        ``<workdir>/characterisation/<rig key>.json``; the entry is written atomically (a temporary file
        renamed), so workers that characterise the same rig at once never read a partial entry."""
        import os
        import tempfile

        from milsim.characterisation import Characterisation, characterise, rig_key

        path = self.workdir / "characterisation" / f"{rig_key(base)}.json"
        if path.is_file():
            cached = Characterisation.from_dict(json.loads(path.read_text()))
            if cached.identified_A is not None or not identify:
                return cached
        char = characterise(base, identify=identify, cache_dir=None)
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w") as handle:
            handle.write(json.dumps(char.to_dict(), indent=2) + "\n")
        os.replace(tmp, path)
        return char

    def _rig(self, base, identify: bool):
        from milsim.rig import Rig

        key = (str(base.model), tuple(sorted(base.plugin.items())), base.tick, base.timestep, identify)
        if self._rig_cache is not None and self._rig_cache[0] == key:
            return self._rig_cache[1], self._rig_cache[2]
        char = self._characterise(base, identify)
        rig = Rig(base.with_(calibration=char.calibration))
        self._rig_cache = (key, rig, char)
        return rig, char

    def _run(self, config, rest, recording) -> Outcome:
        from milsim.arm_rig import rig_config
        from milsim.rig import RigError

        module = self.module
        try:
            if hasattr(module, "validate"):
                module.validate(config)
            base = apply_to_rig_config(rig_config(tick=float(_get(config, "tick"))), rest, self.workdir)
            name = str(_get(config, "compensator"))
            identify = name == "identified-inverse"
            rig, char = self._rig(base, identify)
        except (ValueError, RigError) as exc:
            return Outcome(f"rejected: {exc}", False)
        reference_mass = float(_get(config, "reference_mass")) or char.equivalent_mass
        options = None
        if identify:
            # the rig's identified A(s) for identified-inverse, as `milsim run chirp` hands it over
            path = self.workdir / "identified" / f"{char.key}.json"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(char.identified_A, indent=2) + "\n")
            options = {"path": str(path)}
        with quiet_console():
            result = module.run_one(name, config, rig, reference_mass, options)
        if recording is not None:
            module.record_run(recording, result, rig)
        metrics = {"reference_mass_kg": float(reference_mass), **scalar_metrics(result.metrics)}
        return Outcome(result.status, result.status == "completed", metrics)


class StepAdapter(Adapter):
    name = "step"
    headline = ("rms_error_mm", "overshoot_pct", "settling_time_s", "error_decay_ratio", "peak_u")
    accuracy = "rms_error_mm"
    saturation = "saturated_ticks_pct"
    peak_drive = "peak_u"
    metrics = ("overshoot_pct", "settling_time_s", "reference_overshoot_pct", "reference_settling_time_s",
               "error_decay_ratio", "stable", "rms_error_mm", "peak_error_mm", "saturated_ticks_pct", "peak_u")

    def _list_keys(self) -> dict[str, OverrideKey]:
        from milsim.arm_rig import rig_config

        base = rig_config()
        return {**super()._list_keys(), **rig_keys(base.model, base.layout.plugin_instance)}

    def _run(self, config, rest, recording) -> Outcome:
        return self._experiment_run(config, recording, lambda results: results, rest)


class EngineMountAdapter(Adapter):
    name = "engine-mount"
    exclude = ("compare", "stability_duration", "amplification_duration", "hinf_duration", "lag_duration")

    def _list_keys(self) -> dict[str, OverrideKey]:
        from milsim.engine_mount import rig_config

        own = getattr(self.module, "OWN_RIG_KEYS", ())
        return {**super()._list_keys(), **rig_keys(rig_config().model, None, own)}

    def _run(self, config, rest, recording) -> Outcome:
        def results_of(results):
            run = dict(results.get("run", {}))
            for echo in ("spec", "status", "completed"):  # the row has its own status columns
                run.pop(echo, None)
            return run

        return self._experiment_run(config, recording, results_of, rest)

    # the engine-mount's metric names are the experiment's (its results["run"]); e = z2_ref - z2
    headline = ("rms_e_um", "max_e_um", "z1c_line_um", "z1c_high_band_rms_mm")
    accuracy = "rms_e_um"
    metrics = ("rms_e_um", "max_e_um", "z1c_line_um", "z1d_line_um", "z1_line_um", "z2_line_um",
               "z1c_high_band_rms_mm", "max_z1_mm", "max_z1c_mm", "max_z2_mm")


#: Transfer-system and specimen parameters a rths case may set (``milsim.rths.TransferSystem``, ``Specimen``).
_PLANT_FIELDS = PLANT_FIELDS


class RTHSAdapter(Adapter):
    name = "rths-benchmark"
    group = "controller"
    headline = ("J1", "J2", "J4", "J6")
    accuracy = "J4"
    metrics = ("controller_label", "J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9")
    exclude = ("trials", "record_every")

    def __init__(self, module, workdir):
        super().__init__(module, workdir)
        self._factories: dict = {}
        self._motions: dict = {}

    def _list_keys(self) -> dict[str, OverrideKey]:
        from milsim import rths

        nominal = rths.PlantParameters()
        out = super()._list_keys()
        out["trial"] = OverrideKey("trial", "trial", 0, "", Range(0, None, integer=True, text="an integer >= 0"),
                                   help="0: the nominal plant; i: the benchmark's i-th perturbed plant of `seed`")
        for key, unit in _PLANT_FIELDS.items():
            group, name = key.split(".")
            value = getattr(nominal.transfer if group == "plant" else nominal.specimen, name)
            positive = Range(0.0, None, name == "damping_ratio", text="a finite number >= 0" if name == "damping_ratio"
                             else "a finite number > 0")
            out[key] = OverrideKey(key, "plant", float(value), unit, positive if group == "specimen" else None,
                                   help=f"vRTHS {'transfer system' if group == 'plant' else 'specimen'} {name}")
        return out

    def rerun(self, overrides: Mapping[str, Any]) -> str:
        """The command that reruns a case: ``milsim run rths-benchmark --override ... --trials T``, whose
        trial ``T`` (0: the nominal plant) is the case (the benchmark draws its perturbed plants in order, so
        the first ``T`` are those of any larger ``trials``); the plant keys (``plant.*``, ``specimen.*``) go
        to every plant of that run as to the case's."""
        trial = int(overrides.get("trial", 0))
        options = {k: v for k, v in overrides.items() if k != "trial"}
        return rerun_command(self.name, options) + f" --trials {trial}  # its trial {trial}"

    def _plant(self, config, rest):
        from milsim import rths

        trial = int(rest.get("trial", 0))
        plant = rths.PlantParameters()
        if trial:
            plant = rths.perturbed_plants(trial, int(_get(config, "seed")))[trial - 1]
        # the trial's plant as drawn, then the plant keys set on it (milsim run rths-benchmark --override does
        # the same to every plant)
        return trial, with_plant_overrides(plant, {k: v for k, v in rest.items() if k in PLANT_FIELDS})

    def _factory(self, config):
        names = [n.strip() for n in str(_get(config, "controller")).split(",") if n.strip()]
        if len(names) != 1:
            raise ValueError(f"controller must name one controller per case, got {_get(config, 'controller')!r}")
        key = json.dumps(dataclasses.asdict(config) if dataclasses.is_dataclass(config) else config,
                         sort_keys=True, default=str)
        if key not in self._factories:
            if len(self._factories) > 8:
                self._factories.clear()
            (label, factory), = self.module.controller_factories(config).items()
            self._factories[key] = (label, factory)
        return self._factories[key]

    def _motion(self, sim):
        """The ground motion and its monolithic reference (:func:`milsim.rths.reference_response`: at the
        run's rate, discretised as its timing's), as :func:`milsim.rths.run_benchmark` computes them."""
        from milsim import rths

        key = (sim.ground_motion, sim.scale, sim.start, sim.duration, sim.case, sim.tick, sim.timing)
        if key not in self._motions:
            if len(self._motions) > 4:
                self._motions.clear()
            record = rths.load_ground_motion(sim.ground_motion, sim.scale, sim.start, sim.duration)
            self._motions[key] = (record, rths.reference_response(sim, record.sampled(sim.tick)))
        return self._motions[key]

    def prepare(self, config, rest) -> tuple:
        """``(label, factory, plant, sim, record, reference)`` of a case: the controller's label and factory,
        the trial's plant, its :class:`milsim.rths.SimulationConfig` (the trial's noise seed), the ground
        motion and the monolithic reference (shared with the lockstep runner, :mod:`milsim.sweep.batch_runner`).

        Raises
        ------
        ValueError
            For a value the case may not take (a rejected case).
        """
        from milsim import rths

        trial, plant = self._plant(config, rest)
        label, factory = self._factory(config)
        # the benchmark's seeding of each trial's sensor noise (milsim.rths.run_benchmark)
        noise_seed = rths.benchmark.trial_seed(int(_get(config, "noise_seed")), trial)
        # the experiment's own SimulationConfig (record, case, noise, converters, timing, rate, capacity
        # mode, solver): what `milsim run rths-benchmark` runs
        sim = self.module.simulation_config(config, seed=noise_seed)
        record, reference = self._motion(sim)
        return label, factory, plant, sim, record, reference

    @staticmethod
    def outcome(label: str, result, criteria=None) -> Outcome:
        """The row's status and metrics of a finished run (J1-J9 when it completed): ``criteria`` when given
        (the reduced loop's, :class:`milsim.rths_batch.RunMetrics`), else those of the run's traces."""
        from milsim import rths

        if not result.completed:
            return Outcome(f"aborted: {result.reason}", False, {"controller_label": label})
        crit = criteria if criteria is not None else rths.criteria(result)
        return Outcome("completed", True, {"controller_label": label, **scalar_metrics(crit.as_dict())})

    def _run(self, config, rest, recording) -> Outcome:
        from milsim import rths

        try:
            label, factory, plant, sim, record, reference = self.prepare(config, rest)
        except ValueError as exc:
            return Outcome(f"rejected: {exc}", False)
        result = rths.simulate(factory(), plant, sim, ground_motion=record, reference=reference)
        if recording is not None:
            self._record(recording, label, result, int(_get(config, "record_every")))
        return self.outcome(label, result)

    @staticmethod
    def _record(recording, label: str, res, every: int) -> None:
        """The case's floor-1 traces (mm), as the benchmark experiment records its nominal runs."""
        t = res.t[::every]
        recording.scalars("signals/x_t", t, 1e3 * res.x_t[::every, 0], label="x_t floor 1 (mm)")
        recording.scalars("signals/x_m", t, 1e3 * res.x_m[::every], label="x_m (mm)")
        recording.scalars("signals/reference", t, 1e3 * res.reference[::every, 0], label="reference floor 1 (mm)")
        recording.scalars("signals/error", t, 1e3 * (res.x_m - res.x_t[:, 0])[::every], label="x_m - x_t (mm)")
        recording.scalars("signals/u", t, 1e3 * res.u[::every], label="demand u (mm)")
        recording.text("status", f"**{label}**, {res.plant.label}: "
                                 f"{'completed' if res.completed else 'aborted: ' + str(res.reason)}")

    def blueprint(self, overrides):
        import rerun.blueprint as rrb

        return rrb.Blueprint(rrb.Vertical(
            rrb.TimeSeriesView(origin="/signals", contents=["/signals/x_t", "/signals/x_m", "/signals/reference"],
                               name="floor 1 (mm)"),
            rrb.TimeSeriesView(origin="/signals", contents=["/signals/error"], name="x_m - x_t (mm)"),
            rrb.TimeSeriesView(origin="/signals", contents=["/signals/u"], name="demand u (mm)")))


#: Experiment name -> adapter class.
ADAPTERS = {a.name: a for a in (ChirpAdapter, StepAdapter, EngineMountAdapter, RTHSAdapter)}


def finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
