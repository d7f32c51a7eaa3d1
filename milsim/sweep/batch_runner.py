"""The lockstep runner: a chunk's chirp cases as many rigs on one ``mujoco.batch`` (:mod:`milsim.batch_loop`),
its vRTHS cases as numpy-vectorised linear plants (:mod:`milsim.rths_batch`); the rows are those of the
default runner (:class:`milsim.sweep.runner.DefaultRunner`), the wall time apart.

``milsim sweep`` uses it unless ``--runner default`` is given (runner ``auto``). Per case it decides:

- **chirp**: a case runs in lockstep when its compensator is a linear time-invariant block and its loop
  options are vectorised (:func:`milsim.batch_loop.lockstep_refusal`); its rig is built and characterised
  exactly as the default path does (:class:`milsim.sweep.cases.ChirpAdapter`: the same overrides, the same
  cached characterisation), and its result is scored by the same code (:func:`milsim.arm_run.evaluate_run`).
  Cases with the same tick share one batch (of at least ``min_rigs``, 8); a rig settles once
  for all its cases.
- **rths-benchmark**: a case whose controller's blocks are linear runs among the chunk's vectorised plants
  (:func:`milsim.rths_batch.simulate_many`, :data:`RTHS_MIN_BATCH` to :data:`RTHS_BATCH` at once, on ``nthread``
  threads), prepared by the adapter's own code (:meth:`milsim.sweep.cases.RTHSAdapter.prepare`); the loop
  reduces each run to its J1-J9 as it goes (``output="metrics"``: no traces; J1 and the peak errors equal
  those of the traces, the NRMS errors to about 1e-14 relative) and the row is ``RTHSAdapter.outcome``'s.
- anything else -- another experiment, an adaptive compensator, a case the adapter rejects, a rig that
  diverges while settling -- runs through the default path, case by case.

A lockstep case's ``wall_time_s`` is its own preparation plus its share of the batch's run.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from milsim.sweep.cases import _get, scalar_metrics
from milsim.sweep.runner import RUNNERS, DefaultRunner, adapter_for, case_row
from milsim.sweep.spec import SweepSpec

__all__ = ["LockstepRunner", "CHIRP_RECORDED"]

#: What a chirp case's metrics read (:func:`milsim.arm_run.run_metrics`); a lockstep chunk keeps only these
#: traces, 8 bytes a tick each.
CHIRP_RECORDED = ("z1", "z1c", "u", "u_raw")


@dataclass(frozen=True)
class _ChirpCase:
    index: int
    columns: dict
    name: str
    case: Any            # milsim.batch_loop.LockstepCase
    numerical: Any       # the SpringDamper (for the reference)
    reference_mass: float
    tick: float
    prepare_s: float


@dataclass(frozen=True)
class LockstepRunner:
    """Chunks in lockstep where the experiment and the case allow it, the default path otherwise (module
    docstring); picklable, for process pools and Dask workers.

    Parameters
    ----------
    resolve : callable
        ``milsim.experiments.get`` (given by the caller: the core does not import experiments).
    workdir : str
        The sweep's cache folder (characterisations, derived models), as for the default runner.
    nthread : int
        Threads of each batch (0: every CPU of the worker).
    min_rigs, min_plants : int
        Fewest chirp rigs (vRTHS plants) run as a batch; fewer run case by case (where a batch starts to gain,
        :data:`ARM_MIN_BATCH`; ``min_plants=None``: :data:`RTHS_MIN_BATCH` where the compiled vRTHS loop is
        built, :data:`RTHS_MIN_BATCH_NUMPY` where not).
    """

    resolve: Callable[[str], Any]
    workdir: str
    nthread: int = 0
    min_rigs: int = 8
    min_plants: int | None = None

    @property
    def default(self) -> DefaultRunner:
        return DefaultRunner(self.resolve, self.workdir)

    def run_chunk(self, spec: SweepSpec, cases: Sequence[int]) -> list[dict]:
        if spec.experiment == "chirp":
            return self._chirp_chunk(spec, [int(i) for i in cases])
        if spec.experiment == "rths-benchmark":
            return self._rths_chunk(spec, [int(i) for i in cases])
        return self.default.run_chunk(spec, cases)

    def record_case(self, spec: SweepSpec, index: int, path) -> dict:
        """A recorded case runs alone through the experiment's own code (:meth:`DefaultRunner.record_case`)."""
        return self.default.record_case(spec, index, path)

    # ------------------------------------------------------------------ chirp
    def _prepare_chirp(self, adapter, index: int, columns: dict, overrides: dict, memo: dict) -> _ChirpCase | None:
        """The case as a lockstep rig, built as :meth:`ChirpAdapter._run` builds it; None when it must take the
        default path (rejected, adaptive compensator, loop options not vectorised). ``memo`` keeps, for the
        chunk, what cases share: the config's validation (its noise seed apart), the rig's characterisation,
        the compensator's and the substructure's blocks (immutable)."""
        from milsim.arm_rig import rig_config
        from milsim.arm_run import default_monitors
        from milsim.batch_loop import LockstepCase, lockstep_refusal
        from milsim.rig import RigError
        from milsim.sweep.overrides import apply_to_rig_config

        start = time.perf_counter()
        module = adapter.module
        try:
            config, rest = adapter.split(overrides)
            test = module.chirp_test(config)  # the config's fields, seed included, are checked here
            if hasattr(module, "validate"):
                key = ("validate", _without_seed(config))
                if key not in memo:
                    module.validate(config)
                    memo[key] = True
            base = apply_to_rig_config(rig_config(tick=float(_get(config, "tick"))), rest, adapter.workdir)
            name = str(_get(config, "compensator"))
            identify = name == "identified-inverse"
            key = ("rig", str(base.model), tuple(sorted(base.plugin.items())), base.tick, base.timestep,
                   base.settle_time, base.displacement_limit, identify)
            if key not in memo:
                memo[key] = adapter._characterise(base, identify)
            char = memo[key]
            options = {}
            if identify:
                path = adapter.workdir / "identified" / f"{char.key}.json"
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(char.identified_A, indent=2) + "\n")
                options = {"path": str(path)}
            key = ("compensator", name, tuple(sorted(options.items())), base.tick)
            if key not in memo:
                # the experiment's own compensator registry (the core does not import milsim.compensators)
                memo[key] = module.compensators.get(name, **options).stepper(base.tick)
            stepper = memo[key]
        except (ValueError, RigError):
            return None
        if lockstep_refusal(test.loop, stepper) is not None:
            return None
        key = ("numerical", test.numerical, base.tick)
        if key not in memo:
            memo[key] = test.numerical.discretise(base.tick)
        _, z0, n = test.inputs(base.tick)
        reference_mass = float(_get(config, "reference_mass")) or char.equivalent_mass
        # the arm test's monitors, as the default path runs them (milsim.arm_run.run_test)
        watch = functools.partial(default_monitors, numerical=test.numerical, reference_mass=reference_mass)
        case = LockstepCase(base.with_(calibration=char.calibration), memo[key], stepper.block, z0, n, test.loop,
                            watch)
        return _ChirpCase(index, columns, name, case, test.numerical, reference_mass, base.tick,
                          time.perf_counter() - start)

    def _chirp_chunk(self, spec: SweepSpec, cases: list[int]) -> list[dict]:
        from milsim.arm_run import evaluate_run, ideal_reference
        from milsim.batch_loop import run_lockstep
        from milsim.rig import RigError

        adapter = adapter_for(spec.experiment, self.resolve, self.workdir)
        rows: dict[int, dict] = {}
        groups: dict[tuple, list[_ChirpCase]] = {}
        memo: dict = {}
        for index in cases:
            columns, overrides = spec.case(index)
            prepared = self._prepare_chirp(adapter, index, columns, overrides, memo)
            if prepared is None:
                rows[index] = case_row(spec, adapter, index)
            else:
                groups.setdefault((prepared.tick, prepared.case.rig.timestep), []).append(prepared)
        for group in groups.values():
            if len(group) < self.min_rigs:  # too few rigs to gain: case by case
                for g in group:
                    rows[g.index] = case_row(spec, adapter, g.index)
                continue
            start = time.perf_counter()
            try:
                if len(_SETTLED) > 4096:
                    _SETTLED.clear()
                results = run_lockstep([g.case for g in group], nthread=self.nthread, record=CHIRP_RECORDED,
                                       settled=_SETTLED)
            except (RigError, ValueError):  # a rig diverging while settling, rigs one batch cannot hold: case by case
                for g in group:
                    rows[g.index] = case_row(spec, adapter, g.index)
                continue
            share = (time.perf_counter() - start) / len(group)
            for g, result in zip(group, results):
                key = ("reference", g.numerical, g.reference_mass, g.tick, hashlib.sha256(g.case.z0.tobytes()).digest())
                if key not in memo:
                    try:
                        memo[key] = ideal_reference(g.numerical, g.case.z0, g.reference_mass, g.tick)
                    except ValueError:  # evaluate_run reports why (a failed run)
                        memo[key] = None
                run = evaluate_run(g.name, result, g.numerical, g.case.z0, g.reference_mass, g.tick,
                                   reference=memo[key])
                metrics = {"reference_mass_kg": float(g.reference_mass), **scalar_metrics(run.metrics)}
                rows[g.index] = _row(g.columns, run.status, run.status == "completed", g.prepare_s + share, metrics)
        return [rows[i] for i in cases]

    # ------------------------------------------------------------------ rths-benchmark
    def _rths_chunk(self, spec: SweepSpec, cases: list[int]) -> list[dict]:
        from dataclasses import replace

        from milsim import rths
        from milsim.plugin import extension
        from milsim.rths_batch import refusal, simulate_many

        adapter = adapter_for(spec.experiment, self.resolve, self.workdir)
        rows: dict[int, dict] = {}
        groups: dict[tuple, list] = {}
        fewest = self.min_plants
        if fewest is None:
            fewest = RTHS_MIN_BATCH if extension("_rths") is not None else RTHS_MIN_BATCH_NUMPY
        for index in cases:
            start = time.perf_counter()
            columns, overrides = spec.case(index)
            try:
                config, rest = adapter.split(overrides)
                label, factory, plant, sim, record, reference = adapter.prepare(config, rest)
                controller = factory()
                rths.stability_check(controller, plant)  # simulate refuses such a run: the default path reports it
            except ValueError:
                rows[index] = case_row(spec, adapter, index)
                continue
            if refusal(controller, sim) is not None:
                rows[index] = case_row(spec, adapter, index)
                continue
            entry = (index, columns, label, controller, plant, sim.seed, record, reference,
                     time.perf_counter() - start)
            groups.setdefault((replace(sim, seed=0), id(record), id(reference)), []).append(entry)
        for (sim, _, _), group in groups.items():
            if len(group) < fewest:  # too few plants to gain: case by case
                for entry in group:
                    rows[entry[0]] = case_row(spec, adapter, entry[0])
                continue
            for part in (group[i:i + RTHS_BATCH] for i in range(0, len(group), RTHS_BATCH)):
                start = time.perf_counter()
                # the runs reduced to their J1-J9 as they go (no traces: a row keeps only its metrics)
                results = simulate_many([g[3] for g in part], [g[4] for g in part], sim, [g[5] for g in part],
                                        ground_motion=part[0][6], reference=part[0][7], output="metrics",
                                        threads=self.nthread or os.cpu_count() or 1)
                share = (time.perf_counter() - start) / len(part)
                for (index, columns, label, *_, prepare_s), result in zip(part, results):
                    if result.completed and result.criteria is None:  # criteria undefined: the default path says why
                        rows[index] = case_row(spec, adapter, index)
                        continue
                    out = adapter.outcome(label, result, result.criteria)
                    rows[index] = _row(columns, out.status, out.completed, prepare_s + share, out.metrics)
        return [rows[i] for i in cases]


#: Settled rig states of this process's batches (:func:`milsim.batch_loop.run_lockstep`): a rig met in an
#: earlier chunk is not settled again.
_SETTLED: dict = {}
#: vRTHS runs vectorised together at most (their per-run arrays stay in the caches; more gain nothing).
RTHS_BATCH = 256
#: Fewest cases worth a batch (``LockstepRunner.min_rigs``, ``min_plants``; fewer run case by case, with the
#: same rows). Break-evens on this machine (two cores): one rig's own loop costs about 8 us a tick on one core
#: (6 us of physics), a lockstep tick about 3 us a rig on two threads plus 40 us of numpy, so a batch gains
#: from about 8 rigs. One vRTHS run alone (``rths.simulate``, 10 s at 4096 Hz) took 1.02 s here, the compiled
#: loop reduced to J1-J9 0.08 s for one plant and 0.44 s for nine (``simulate_many(..., output="metrics",
#: threads=2)``, at a load average of 2 from other jobs), so a batch gains from two plants; the numpy loop
#: (a tick about 100 us plus 0.3 us a plant) from about 25.
ARM_MIN_BATCH = LockstepRunner.min_rigs
RTHS_MIN_BATCH = 2
RTHS_MIN_BATCH_NUMPY = 32

def _without_seed(config):
    """``config`` with its noise seed set to 0, as a key (the seed does not change what validation checks)."""
    import dataclasses

    if dataclasses.is_dataclass(config):
        config = dataclasses.asdict(config)
    return json.dumps({**dict(config), "seed": 0}, sort_keys=True, default=str)


def _row(columns: dict, status: str, completed: bool, wall: float, metrics: dict) -> dict:
    """A row as :func:`milsim.sweep.runner.case_row` builds it."""
    row = {**columns, "status": status, "completed": bool(completed), "wall_time_s": wall}
    for key, value in metrics.items():
        row[key if key not in row else f"result.{key}"] = value
    return row


#: ``auto`` (what ``milsim sweep`` uses): chirp cases in lockstep on mujoco.batch, vRTHS cases as vectorised
#: plants, everything else case by case; the same rows as ``default``.
RUNNERS["auto"] = LockstepRunner
