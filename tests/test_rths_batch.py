"""The vRTHS benchmark vectorised over plants (milsim.rths_batch) against ``milsim.rths.simulate`` of each run
alone, bit for bit: perturbed plants (Silva et al. 2020's trials), three controllers, noise seeds, both loop
timings, and runs that exceed the actuator's capacity at different ticks; the compiled loop
(milsim/plugin/rths_kernel.cc) against the numpy loop it replaces, bit for bit; and the lockstep sweep
runner's vRTHS rows against the default runner's."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from milsim import compensators, experiments, rths
from milsim.compensators.rths import compensated_controller
from milsim.rths_batch import RunMetrics, refusal, simulate_many

FIELDS = ("t", "ag", "x_t", "x_m", "r", "u", "f", "reference", "force")


def _controllers():
    return [rths.sample_controller(), compensated_controller(compensators.get("extrapolation-3", delay=0.004)),
            rths.pi_controller(), compensated_controller(compensators.get("inverse-compensation", delay=0.004))]


def _compare(config, plants, seeds, make=_controllers):
    record = rths.load_ground_motion(config.ground_motion, config.scale, config.start, config.duration)
    reference = rths.reference_response(config, record.sampled(config.tick))
    many = simulate_many(make(), plants, config, seeds, ground_motion=record, reference=reference)
    singles = [rths.simulate(c, p, replace(config, seed=s), ground_motion=record, reference=reference)
               for c, p, s in zip(make(), plants, seeds)]
    for got, want in zip(many, singles):
        assert (got.controller, got.completed, got.reason) == (want.controller, want.completed, want.reason)
        for name in FIELDS:
            a, b = getattr(got, name), getattr(want, name)
            assert a.shape == b.shape and np.array_equal(a, b), f"{want.controller}: {name}"
        assert got.counters == want.counters and got.config == want.config
    return singles


@pytest.mark.parametrize("timing", ["reference", "milsim-zero-delay"])
def test_every_run_equals_simulate_alone_bit_for_bit(timing):
    config = rths.SimulationConfig(start=5.0, duration=2.0, timing=timing)
    plants = [rths.PlantParameters(), *rths.perturbed_plants(3, 2020)]
    singles = _compare(config, plants, [11, 12, 13, 14])
    assert all(s.completed for s in singles)


def test_runs_that_exceed_the_capacity_stop_alone():
    """El Centro at 0.71 instead of the benchmark's 0.4 brings the actuator's force to its 8900 N capacity
    near 7.5 s (F4_evaluation.m's check): the runs whose force passes it stop there, each on its own tick
    with the plant's message, and the others go on to the end."""
    config = rths.SimulationConfig(start=5.0, duration=3.0, scale=0.71)
    # seed 0's perturbation stream: two of these four plants pass the capacity, two do not (seed 7's all do)
    plants = [rths.PlantParameters(), *rths.perturbed_plants(3, 0)]
    singles = _compare(config, plants, [1, 2, 3, 4], lambda: [rths.sample_controller() for _ in range(4)])
    stopped = [s for s in singles if not s.completed]
    assert stopped and all(s.reason.startswith("actuator capacity exceeded") for s in stopped)
    assert any(s.completed for s in singles)


def test_refusals():
    config = rths.SimulationConfig()
    ats = compensated_controller(compensators.get("ats", initial=(1.0, 0.0, 0.0)))
    assert "prefilter" in refusal(ats, config)
    assert "solver" in refusal(rths.sample_controller(), replace(config, solver="ode4"))
    assert refusal(rths.sample_controller(), config) is None
    with pytest.raises(ValueError, match=r"run 0 \(PI \+ ats\): the prefilter is not a linear"):
        simulate_many([ats], [rths.PlantParameters()], config, [0])
    with pytest.raises(ValueError, match="one plant and one seed per controller"):
        simulate_many([rths.sample_controller()], [], config, [0])


def test_runner_rows_equal_the_default_runners(tmp_path, monkeypatch):
    from milsim import sweep
    from milsim.sweep.batch_runner import LockstepRunner
    from milsim.sweep.spec import parse_spec
    import milsim.rths_batch

    spec = parse_spec({"experiment": "rths-benchmark", "chunk": 12, "fixed": {"duration": 3.0, "start": 4.0},
                       "axes": {"trial": {"range": [0, 3]}, "controller": ["sample", "extrapolation-3", "pi", "ats"]}},
                      lambda name: sweep.override_keys(name, experiments.get), sweep.EXPERIMENTS)
    ran = []
    real = milsim.rths_batch.simulate_many
    monkeypatch.setattr(milsim.rths_batch, "simulate_many", lambda *a, **kw: ran.append(len(a[0])) or real(*a, **kw))
    cases = list(range(spec.cases))
    got = LockstepRunner(experiments.get, str(tmp_path / "a"), min_plants=2).run_chunk(spec, cases)
    want = sweep.DefaultRunner(experiments.get, str(tmp_path / "b")).run_chunk(spec, cases)
    assert ran == [9]  # three trials under the three linear controllers; the ATS case by case
    # the lockstep rows' criteria are reduced as the loop runs (simulate_many(output="metrics")): the NRMS
    # errors from one pass of sums, within 1e-12 relative of the traces' two-pass std; the rest equal
    nrms = ("J2", "J4", "J6", "J7")
    strip = [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()
              if k not in ("wall_time_s", *nrms)} for r in got + want]
    assert strip[:len(got)] == strip[len(got):]
    for a, b in zip(got, want):
        for key in nrms:
            assert a[key] == pytest.approx(b[key], rel=1e-12, abs=0.0), (a["case"], key)
    assert all(r["status"] == "completed" for r in want)


@pytest.mark.slow
def test_sweep_case_takes_the_experiments_timing_rate_and_solver(tmp_path):
    """A one-case rths sweep with `timing`, `rate`, `capacity_mode` and `solver` set gives exactly the J1-J9
    `milsim run rths-benchmark` reports for its nominal plant with the same options (the sweep's adapter builds
    its simulation through the experiment's `simulation_config`, not a config of its own)."""
    import json

    import pyarrow.parquet as pq

    from milsim import cli

    options = {"duration": 3.0, "start": 4.0, "timing": "milsim-zero-delay", "rate": 2048.0,
               "capacity_mode": "saturate", "solver": "ode4", "controller": "sample"}
    spec = tmp_path / "spec.toml"
    spec.write_text('experiment = "rths-benchmark"\n[fixed]\n' + "".join(
        f"{k} = {json.dumps(v)}\n" for k, v in options.items()))
    assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "sweep"), "--no-figures"]) == 0
    row, = pq.read_table(tmp_path / "sweep" / "results.parquet").to_pylist()
    argv = [token for k, v in options.items() for token in (f"--{k.replace('_', '-')}", str(v))]
    assert cli.main(["run", "rths-benchmark", *argv, "--trials", "0", "--out", str(tmp_path / "run")]) == 0
    alone = json.loads((tmp_path / "run" / "rths-benchmark" / "results.json").read_text())["results"]
    assert alone["timing"]["timing"] == "milsim-zero-delay" and alone["timing"]["rate_hz"] == 2048.0
    nominal, = alone["trials"]
    assert row["status"] == "completed" and row["controller_label"] == nominal["controller"]
    for key in ("J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8", "J9"):
        assert row[key] == nominal[f"{key} [ms]" if key == "J1" else f"{key} [%]"], key


def _many(config, plants, seeds, make, **options):
    record = rths.load_ground_motion(config.ground_motion, config.scale, config.start, config.duration)
    reference = rths.reference_response(config, record.sampled(config.tick))
    return simulate_many(make(), plants, config, seeds, ground_motion=record, reference=reference, **options)


def _cycled(n):
    """n controllers, the three linear ones of the benchmark cycled."""
    def make():
        pick = (rths.sample_controller, rths.pi_controller,
                lambda: compensated_controller(compensators.get("extrapolation-3", delay=0.004)))
        return [pick[i % 3]() for i in range(n)]
    return make


@pytest.mark.parametrize("timing, scale, threads", [("reference", 0.4, 1), ("milsim-zero-delay", 0.4, 2),
                                                    ("reference", 0.71, 2)])
def test_compiled_loop_equals_the_numpy_loop_bit_for_bit(timing, scale, threads):
    """37 runs (two blocks of 16 through the kernel's vector path, 5 through its one-run path; on two threads,
    two tiles): every trace, status and counter equals the numpy loop's. At El Centro x 0.71 runs stop on the
    capacity at their own ticks (the kernel returns, the runs stop, it goes on) and others complete."""
    n = 37
    config = rths.SimulationConfig(start=5.0, duration=3.0, timing=timing, scale=scale)
    plants = [rths.PlantParameters(), *rths.perturbed_plants(n - 1, 0)]
    seeds = [100 + i for i in range(n)]
    numpy_runs = _many(config, plants, seeds, _cycled(n), compiled=False)
    compiled_runs = _many(config, plants, seeds, _cycled(n), compiled=True, threads=threads)
    for got, want in zip(compiled_runs, numpy_runs):
        assert (got.controller, got.completed, got.reason) == (want.controller, want.completed, want.reason)
        for name in FIELDS:
            a, b = getattr(got, name), getattr(want, name)
            assert a.shape == b.shape and np.array_equal(a, b), f"{want.controller}: {name}"
        assert got.counters == want.counters
    stopped = sum(not r.completed for r in numpy_runs)
    if scale > 0.5:
        assert 0 < stopped < n and all(r.reason.startswith("actuator capacity exceeded") for r in numpy_runs
                                       if not r.completed)
    else:
        assert stopped == 0


def test_compiled_loop_options(monkeypatch):
    config = rths.SimulationConfig(duration=0.5)
    with pytest.raises(ValueError, match=r"threads must be an integer >= 1, got 0"):
        simulate_many([rths.sample_controller()], [rths.PlantParameters()], config, [0], threads=0)
    import sys

    monkeypatch.setitem(sys.modules, "milsim.plugin._rths", None)  # as if not built: its import fails
    with pytest.raises(ValueError, match=r"compiled=True needs milsim.plugin._rths, not built here"):
        simulate_many([rths.sample_controller()], [rths.PlantParameters()], config, [0], compiled=True)
    # without the kernel the default is the numpy loop, with the same results
    alone = rths.simulate(rths.sample_controller(), rths.PlantParameters(), replace(config, seed=0))
    got, = simulate_many([rths.sample_controller()], [rths.PlantParameters()], config, [0])
    assert np.array_equal(got.x_m, alone.x_m) and np.array_equal(got.u, alone.u)


#: What the reduced loop computes as numpy does (the same differences and maxima): equal bit for bit. The
#: NRMS errors (one pass of sums against numpy's two-pass std) are within 1e-12 relative; J1 (an integer lag of
#: the largest Pearson coefficient, direct sums against an FFT correlation) equal.
EXACT = ("J1", "J3", "J5", "J8", "J9")
NRMS = ("J2", "J4", "J6", "J7")


@pytest.mark.parametrize("timing, scale, threads", [("reference", 0.71, 2), ("milsim-zero-delay", 0.4, 1)])
def test_reduced_metrics_equal_the_criteria_of_simulate_alone(timing, scale, threads):
    """37 runs through the compiled loop's reduced mode (output="metrics": no traces) against
    ``rths.criteria(rths.simulate(...))`` of each run alone, an independent path (the scalar loop, the traces,
    numpy's std and the FFT correlation). At El Centro x 0.71 some runs stop on the actuator capacity: the same
    tick, reason and no criteria; the others complete with their J1-J9."""
    n = 37
    config = rths.SimulationConfig(start=5.0, duration=3.0, timing=timing, scale=scale)
    plants = [rths.PlantParameters(), *rths.perturbed_plants(n - 1, 0)]
    seeds = [200 + i for i in range(n)]
    record = rths.load_ground_motion(config.ground_motion, config.scale, config.start, config.duration)
    reference = rths.reference_response(config, record.sampled(config.tick))
    reduced = simulate_many(_cycled(n)(), plants, config, seeds, ground_motion=record, reference=reference,
                            compiled=True, threads=threads, output="metrics")
    singles = [rths.simulate(c, p, replace(config, seed=s), ground_motion=record, reference=reference)
               for c, p, s in zip(_cycled(n)(), plants, seeds)]
    for got, want in zip(reduced, singles):
        assert isinstance(got, RunMetrics)
        assert (got.controller, got.completed, got.reason, got.ticks) == (want.controller, want.completed,
                                                                          want.reason, want.t.size)
        assert got.counters == want.counters and got.config == want.config
        if not want.completed:
            assert got.criteria is None and got.error is None
            continue
        expected, value = rths.criteria(want).as_dict(), got.criteria.as_dict()
        for key in EXACT:
            assert value[key] == expected[key], (want.controller, key)
        for key in NRMS:
            assert value[key] == pytest.approx(expected[key], rel=1e-12, abs=0.0), (want.controller, key)
        assert math.isnan(got.criteria.J1_subsample)
    stopped = [s for s in singles if not s.completed]
    if scale > 0.5:
        assert 0 < len(stopped) < n and all(s.reason.startswith("actuator capacity exceeded") for s in stopped)
    else:
        assert not stopped


def test_reduced_metrics_options():
    config = rths.SimulationConfig(start=5.0, duration=0.5)
    with pytest.raises(ValueError, match=r"output must be one of traces, metrics, got 'trace'"):
        simulate_many([rths.sample_controller()], [rths.PlantParameters()], config, [0], output="trace")
    # the numpy loop's metrics: the traces' own criteria
    got, = simulate_many([rths.sample_controller()], [rths.PlantParameters()], config, [3], compiled=False,
                         output="metrics")
    alone = rths.simulate(rths.sample_controller(), rths.PlantParameters(), replace(config, seed=3))
    assert got.criteria.as_dict() == rths.criteria(alone).as_dict()
    # a run too short for J1's lag window completes without criteria, saying why
    short = replace(config, duration=0.02)
    got, = simulate_many([rths.sample_controller()], [rths.PlantParameters()], short, [0], compiled=True,
                         output="metrics")
    assert got.completed and got.criteria is None and got.error.startswith("run is too short for J1")


@pytest.mark.parametrize("discretisation", ["reference", "milsim-zero-delay"])
def test_the_setup_discretises_a_stack_of_plants_as_one_by_one(discretisation):
    """simulate_many's setup samples every distinct plant at once (exact_blocks, numerical_substructures):
    the matrices equal exact_block's and numerical_substructure's of each plant alone, bit for bit, for the
    benchmark's perturbed trials (Silva et al. 2020, seed 2020) and the nominal plant."""
    from milsim.rths.control_plant import exact_block, exact_blocks
    from milsim.rths.frame import numerical_substructure, numerical_substructures

    config = rths.SimulationConfig()
    case = rths.load_building_case(config.case)
    plants = [rths.PlantParameters(), *rths.perturbed_plants(40, 2020)]
    pairs = [(exact_blocks(plants, config.tick), [exact_block(p, config.tick) for p in plants]),
             (numerical_substructures(case, [p.specimen for p in plants], config.tick, discretisation),
              [numerical_substructure(case, p.specimen, config.tick, discretisation) for p in plants])]
    for stacked, alone in pairs:
        assert len(stacked) == len(alone) == len(plants)
        for got, want in zip(stacked, alone):
            assert (got.inputs, got.outputs, got.name, got.method, got.dt) == (want.inputs, want.outputs, want.name,
                                                                              want.method, want.dt)
            for m in ("A", "B", "C", "D", "x0"):
                assert np.array_equal(getattr(got, m), getattr(want, m)), (want.name, m)
    assert exact_blocks([], config.tick) == [] and numerical_substructures(case, [], config.tick) == []
    with pytest.raises(ValueError, match="discretisation must be one of reference, milsim-zero-delay"):
        numerical_substructures(case, [plants[0].specimen], config.tick, "tustin")
