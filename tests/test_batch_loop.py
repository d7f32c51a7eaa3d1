"""Many rigs in lockstep on one mujoco.batch (milsim.batch_loop) against the single-rig loop, rig by rig.

The reference is outside the code under test: ``milsim.loop.run_loop`` on a ``milsim.rig.Rig`` of each case
alone (the path of ``milsim run chirp``), and the scalar steppers of ``milsim.lti``. Every trace must be equal
bit for bit: the lockstep loop does the same floating-point operations in the same order, and mujoco.batch
steps each simulation as ``mj_step`` does. The cases differ in plugin parameters, payload, calibration,
compensator, noise seed, delays and length; two abort, on different ticks.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from milsim import compensators, experiments
from milsim.arm_run import ChirpTest
from milsim.bank import LinearBank
from milsim.batch_loop import LockstepCase, lockstep_refusal, run_lockstep
from milsim.loop import Converter, LoopConfig, run_loop
from milsim.lti import DiscreteSS
from milsim.noise import RigNoise
from milsim.rig import ForceCalibration, Rig
from milsim.signals import Chirp
from milsim.sweep.overrides import apply_to_rig_config

TICK = 1e-3


def _random_block(rng, nx: int, nu: int, name: str) -> DiscreteSS:
    a = rng.standard_normal((nx, nx))
    a *= 0.9 / max(1e-9, float(np.max(np.abs(np.linalg.eigvals(a))))) if nx else 1.0
    b = rng.standard_normal((nx, nu)) * 10.0 ** rng.integers(-3, 3, (nx, nu))
    c = rng.standard_normal((1, nx))
    d = rng.standard_normal((1, nu))
    for m in (a, b, c, d):  # zeros and unit factors, which the scalar steppers skip or leave out
        m[rng.random(m.shape) < 0.25] = 0.0
        m[rng.random(m.shape) < 0.1] = 1.0
        m[rng.random(m.shape) < 0.1] = -1.0
    return DiscreteSS(a, b, c, d, TICK, tuple(f"u{j}" for j in range(nu)), ("y",), name=name)


@pytest.mark.parametrize("nu", [1, 2])
def test_linear_bank_is_each_rigs_scalar_stepper_bit_for_bit(nu):
    rng = np.random.default_rng(7 + nu)
    blocks = [_random_block(rng, nx, nu, f"b{nx}") for nx in (0, 1, 3, 4, 6, 2)]
    bank = LinearBank(blocks)
    scalars = [b.stepper() for b in blocks]
    u = rng.standard_normal((200, nu, len(blocks))) * 10.0 ** rng.integers(-4, 4, (200, nu, len(blocks)))
    for k in range(u.shape[0]):
        out = bank.step(*u[k])[0].copy()
        expect = [s.step(*u[k, :, i]) for i, s in enumerate(scalars)]
        assert out.tolist() == expect, f"step {k}"
    for i, s in enumerate(scalars):
        assert bank.state[:blocks[i].nstates, i].tolist() == s.state.tolist()
        assert not bank.state[blocks[i].nstates:, i].any()  # padded states stay zero


def test_linear_bank_refuses_mixed_shapes():
    one = DiscreteSS([[0.5]], [[1.0]], [[1.0]], [[0.0]], TICK, ("u",), ("y",), name="one")
    two = DiscreteSS([[0.5]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]], TICK, ("a", "b"), ("y",), name="two")
    with pytest.raises(ValueError, match="every block of a bank must have 1 input"):
        LinearBank([one, two])
    with pytest.raises(ValueError, match="at least one block"):
        LinearBank([])


def _case(config, compensator: str, seed: int, duration: float = 2.0, loop: LoopConfig = LoopConfig()):
    test = ChirpTest(chirp=Chirp(duration=duration), tail=0.2, noise=RigNoise(seed=seed), loop=loop)
    _, z0, n = test.inputs(config.tick)
    block = compensators.get(compensator).stepper(config.tick).block
    return LockstepCase(config, test.numerical.discretise(config.tick), block, z0, n, loop), compensator


@pytest.fixture(scope="module")
def lockstep_cases(characterised_arm, tmp_path_factory):
    """Seven rigs: nominal (two compensators on one settling), two with valve parameters 20 % off nominal
    (bulk modulus, supply pressure; spool bandwidth, friction), one with a
    20 % heavier hand (a derived model), one with another calibration, the inverse model (Sec. 5.4: it
    saturates the valve and trips the displacement limit) and a short run with both delays; z0 lengths
    differ."""
    nominal = characterised_arm.calibrated_config
    cal = nominal.calibration
    heavy = apply_to_rig_config(nominal, {"body.hand_link.mass": 1.2 * _hand_mass(nominal)},
                                tmp_path_factory.mktemp("models"))
    assert heavy.model != nominal.model
    other_cal = nominal.with_(calibration=ForceCalibration(tuple(c * 1.01 for c in cal.coefficients)))
    made = [
        _case(nominal, "hinf-rig", 0),
        _case(nominal, "lowpass-inverse", 1),
        _case(nominal.with_(plugin={"beta": 1.2e9, "ps": 1.2 * 3.8e6}), "none", 2),
        _case(nominal.with_(plugin={"spoolfreq": 0.8 * 16.0, "cfext": 0.8 * 2800.0, "cfret": 0.8 * 2400.0}),
              "hinf-c3", 3),
        _case(heavy, "extrapolation-1", 4),
        _case(other_cal, "inverse", 5, duration=3.0),
        _case(nominal.with_(plugin={"beta": 0.9e9}), "extrapolation-2", 6, duration=1.0,
              loop=LoopConfig(delays={"f": 2, "z1c": 1})),
    ]
    cases = [c for c, _ in made]
    return cases, [name for _, name in made], run_lockstep(cases, nthread=2)


def _hand_mass(config) -> float:
    rig = Rig(config.with_(settle_time=0.0))
    return float(rig.model.body("hand_link").mass[0])


def test_every_rig_equals_its_single_rig_loop_bit_for_bit(lockstep_cases):
    cases, names, results = lockstep_cases
    aborted = 0
    for case, name, got in zip(cases, names, results):
        rig = Rig(case.rig)
        ref = run_loop(rig, case.numerical.stepper(), compensators.get(name).stepper(TICK), case.z0, case.n,
                       case.loop)
        assert (got.ticks, got.completed, got.reason) == (ref.ticks, ref.completed, ref.reason), name
        assert set(got.signals) == set(ref.signals)
        for key, values in ref.signals.items():
            assert np.array_equal(got.signals[key], values), f"{name}: {key}"
        assert got.counters == ref.counters
        assert got.t.tolist() == ref.t.tolist()
        aborted += not ref.completed
    assert 1 <= aborted < len(cases)  # the inverse model at least; the test would prove little without one


def test_settled_states_kept_for_a_later_batch_give_the_same_bits(lockstep_cases):
    """A second batch of the same rigs in another order takes their settled states from the first's cache,
    settles none of them again, and gives the same traces."""
    cases, names, results = lockstep_cases
    cache: dict = {}
    run_lockstep(cases[:2], nthread=1, settled=cache)
    assert len(cache) == 1  # the two first cases share the nominal rig
    again = run_lockstep(cases[::-1], nthread=2, settled=cache)[::-1]
    assert len(cache) == 5  # five rigs to settle (a calibration does not change it), the nominal one not again
    for name, got, want in zip(names, again, results):
        assert (got.ticks, got.reason) == (want.ticks, want.reason)
        for key, values in want.signals.items():
            assert np.array_equal(got.signals[key], values), f"{name}: {key}"


def test_an_aborted_rig_stops_alone(lockstep_cases):
    cases, names, results = lockstep_cases
    inverse = results[names.index("inverse")]
    assert not inverse.completed and inverse.ticks < cases[names.index("inverse")].z0.size
    for case, name, result in zip(cases, names, results):
        assert result.completed == (result.ticks == case.z0.size), name  # the others ran to their own ends
    assert sum(r.completed for r in results) >= 4


def test_other_stops_with_the_rigs_own_reasons(characterised_arm):
    """No displacement limit (beyond the stroke): the inverse model drives the cylinder into its end stop (or
    trips the rig's interlocks before it); a compensator of gain 1e12 diverges at once. Each reason is the one
    run_loop reports."""
    nominal = characterised_arm.calibrated_config.with_(displacement_limit=1.0)
    huge = DiscreteSS([], [], [], [[1e12]], TICK, ("z1d",), ("z1c",), name="huge")
    made = [_case(nominal, "inverse", 5, duration=3.0), _case(nominal, "none", 1, duration=1.0)]
    cases = [made[0][0], LockstepCase(nominal, made[1][0].numerical, huge, made[1][0].z0, made[1][0].n)]
    results = run_lockstep(cases, nthread=1)
    refs = [run_loop(Rig(c.rig), c.numerical.stepper(), s, c.z0, c.n)
            for c, s in zip(cases, [compensators.get("inverse").stepper(TICK), huge.stepper()])]
    assert not refs[0].completed and refs[1].reason.startswith("divergence")
    assert not refs[0].reason.startswith("displacement limit")
    for got, ref in zip(results, refs):
        assert (got.ticks, got.reason) == (ref.ticks, ref.reason)
        for key, values in ref.signals.items():
            assert np.array_equal(got.signals[key], values), key


def test_the_rigs_interlocks_stop_a_rig_as_run_loop_does(characterised_arm, monkeypatch):
    """With the arm's actuator-capacity interlock on (milsim.monitors.rig_capacity: +-30 mm at 80 %, the valve's
    flow limit through A(s)'s lag; built but off by default), the lockstep loop steps every rig's lags and asks
    each rig's own monitor, as run_loop does: the inverse models trip it within milliseconds, the others run
    on; reasons, ticks and traces are run_loop's."""
    from milsim.monitors import rig_capacity

    monkeypatch.setattr(Rig, "interlocks", lambda self: {"z1c": rig_capacity(self)}, raising=False)
    nominal = characterised_arm.calibrated_config
    made = [_case(nominal, "inverse", 5), _case(nominal, "hinf-rig", 1), _case(nominal, "extrapolation-3", 2),
            _case(nominal.with_(plugin={"ps": 0.8 * 3.8e6}), "none", 3)]
    results = run_lockstep([c for c, _ in made], nthread=2)
    reasons = []
    for (case, name), got in zip(made, results):
        ref = run_loop(Rig(case.rig), case.numerical.stepper(), compensators.get(name).stepper(TICK), case.z0, case.n)
        assert (got.ticks, got.reason) == (ref.ticks, ref.reason), name
        for key, values in ref.signals.items():
            assert np.array_equal(got.signals[key], values), f"{name}: {key}"
        reasons.append(ref.reason)
    assert reasons[0].startswith("actuator capacity") and reasons[1] is None


def test_refusals_name_the_reason(characterised_arm):
    nominal = characterised_arm.calibrated_config
    case, _ = _case(nominal, "none", 0, duration=0.5)
    with pytest.raises(ValueError, match="converters are not vectorised"):
        run_lockstep([LockstepCase(nominal, case.numerical, case.compensator, case.z0, case.n,
                                   LoopConfig(converters={"z1c": Converter()}))])
    with pytest.raises(ValueError, match="delays on z1 are not vectorised"):
        run_lockstep([LockstepCase(nominal, case.numerical, case.compensator, case.z0, case.n,
                                   LoopConfig(delays={"z1": 1}))])
    with pytest.raises(ValueError, match="a lockstep run has one tick"):
        slow = nominal.with_(tick=2e-3)
        run_lockstep([case, _case(slow, "none", 0, duration=0.5)[0]])
    with pytest.raises(ValueError, match="the compensator 'two' must have 1 input"):
        two = DiscreteSS([[0.5]], [[1.0, 1.0]], [[1.0]], [[0.0, 0.0]], TICK, ("a", "b"), ("z1c",), name="two")
        run_lockstep([LockstepCase(nominal, case.numerical, two, case.z0, case.n)])
    assert "measured displacement" in lockstep_refusal(LoopConfig(), compensators.get("ats").stepper(TICK))
    assert lockstep_refusal(LoopConfig(), compensators.get("hinf-rig").stepper(TICK)) is None


def test_runner_rows_equal_the_default_runners(tmp_path, characterised_arm, monkeypatch):
    """A chirp sweep chunk through the lockstep runner gives the default runner's rows (wall time apart):
    perturbed rigs each characterised, one rig under several compensators, an adaptive compensator (run
    case by case), an aborted case and a rejected one."""
    from milsim import sweep
    from milsim.sweep.batch_runner import LockstepRunner
    from milsim.sweep.runner import RUNNERS
    from milsim.sweep.spec import parse_spec

    data = {"experiment": "chirp", "samples": 2, "seed": 11, "chunk": 10,
            "fixed": {"duration": 1.5, "tail": 0.2},
            "axes": {"plugin.beta": "±15 %", "seed": {"seed": True},
                     "compensator": ["none", "inverse", "hinf-rig", "adaptive-inverse-compensation",
                                     "num=1;den=-1,1"]}}
    spec = parse_spec(data, lambda name: sweep.override_keys(name, experiments.get), sweep.EXPERIMENTS)
    folder = tmp_path / "cache"
    characterised_arm.seed(folder)
    auto = RUNNERS["auto"](experiments.get, str(folder))
    assert isinstance(auto, LockstepRunner) and auto.min_rigs == 8
    lockstep = dataclasses.replace(auto, min_rigs=2)  # six rigs here: a batch all the same
    cases = list(range(spec.cases))
    import milsim.batch_loop

    ran = []
    real = milsim.batch_loop.run_lockstep
    monkeypatch.setattr(milsim.batch_loop, "run_lockstep", lambda c, **kw: ran.append(len(c)) or real(c, **kw))
    got = lockstep.run_chunk(spec, cases)
    assert ran == [6]  # two rigs under the three linear compensators; the adaptive and the rejected apart
    want = sweep.DefaultRunner(experiments.get, str(folder)).run_chunk(spec, cases)
    strip = [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items() if k != "wall_time_s"}
             for r in (got + want)]
    assert strip[:len(got)] == strip[len(got):]
    ran.clear()
    auto.run_chunk(spec, cases[:3])  # fewer rigs than a batch gains from: case by case
    assert ran == []
    statuses = [r["status"].split(":")[0] for r in want]
    assert {"completed", "aborted", "rejected"} <= set(statuses)
    assert all(r["wall_time_s"] > 0 for r in got)


def _strict_monitors(rig):
    """Tight limits, so that short runs trip them: a valve drive of 6 ms (stops after 5 saturated ticks),
    the tracking indicator and the delay estimate at 90 ms (stop above 72 ms held 0.1 s, judged after a
    0.3 s window); the rig's own capacity interlock stays."""
    from milsim.monitors import DelayEstimate, MonitorGroup, TrackingIndicator, ValveDrive

    return {"u_raw": ValveDrive(0.006, rig.tick),
            ("z1d", "z1"): MonitorGroup(TrackingIndicator(0.09, rig.tick, window=0.3, persist=0.1),
                                        DelayEstimate(0.09, rig.tick, window=0.3, persist=0.1))}


def _permissive_capacity(rig):
    """:func:`_strict_monitors` with a capacity of 1 m and 10 m/s on z1c, which replaces the rig's own (as a
    monitor given to run_loop replaces the interlock): the inverse models then run into the valve drive."""
    from milsim import thesis
    from milsim.monitors import ActuatorCapacity

    return {"z1c": ActuatorCapacity(1.0, 10.0, rig.tick, den=tuple(thesis.ARM_ACTUATOR_DEN)), **_strict_monitors(rig)}


def test_the_arm_tests_monitors_stop_a_rig_as_run_loop_does(characterised_arm):
    """The monitors the arm tests add (milsim.arm_run.default_monitors: a valve drive on u_raw, the tracking
    indicator and delay estimate on (z1d, z1)) are vectorised: each case's reason, stopping tick and traces
    are run_loop's with the same monitors. The cases trip each monitor (the delay estimate on an uncompensated
    rig, the tracking indicator on a slow-valve one, the valve drive on the inverse models) and others run
    through."""
    nominal = characterised_arm.calibrated_config
    strict = [_case(nominal, "hinf-rig", 0), _case(nominal, "none", 1),
              _case(nominal.with_(plugin={"ps": 0.5 * 3.8e6}), "none", 5),
              _case(nominal, "extrapolation-1", 4)]
    loose = [_case(nominal, "inverse", 7), _case(nominal, "extrapolation-2", 10), _case(nominal, "hinf-rig", 9)]
    kinds = set()
    for made, factory in ((strict, _strict_monitors), (loose, _permissive_capacity)):
        cases = [dataclasses.replace(c, monitors=factory) for c, _ in made]
        results = run_lockstep(cases, nthread=2)
        for case, (_, name), got in zip(cases, made, results):
            rig = Rig(case.rig)
            ref = run_loop(rig, case.numerical.stepper(), compensators.get(name).stepper(TICK), case.z0, case.n,
                           monitors=factory(rig))
            assert (got.ticks, got.reason) == (ref.ticks, ref.reason), name
            for key, values in ref.signals.items():
                assert np.array_equal(got.signals[key], values), f"{name}: {key}"
            kinds.add(None if ref.reason is None else ref.reason.split(":")[0])
    assert kinds == {None, "valve drive", "tracking indicator", "delay estimate"}


def test_monitors_it_cannot_vectorise_are_refused(characterised_arm):
    from milsim.monitors import DelayEstimate

    nominal = characterised_arm.calibrated_config
    case, _ = _case(nominal, "none", 0, duration=0.5)
    darby = dataclasses.replace(case, monitors=lambda rig: {("z1d", "z1"): DelayEstimate(0.1, rig.tick,
                                                                                            estimator="darby")})
    with pytest.raises(ValueError, match=r"monitors of \(z1d, z1\) are not vectorised"):
        run_lockstep([darby])
    other = dataclasses.replace(case, monitors=lambda rig: {"f": DelayEstimate(0.1, rig.tick)})
    with pytest.raises(ValueError, match="monitors of z1c, f are not vectorised"):
        run_lockstep([other])


def _assert_same_bits(got, want, label: str) -> None:
    """Two LoopResults equal bit for bit (the wall time apart): every signal's bytes, so -0.0 and NaN too."""
    assert (got.ticks, got.completed, got.reason, got.counters) == (want.ticks, want.completed, want.reason,
                                                                    want.counters), label
    assert set(got.signals) == set(want.signals), label
    for key, values in want.signals.items():
        assert got.signals[key].dtype == values.dtype and got.signals[key].tobytes() == values.tobytes(), \
            f"{label}: {key}"
    assert got.t.tobytes() == want.t.tobytes(), label


def _cascade_capacity(rig):
    """A capacity on z1c through a cascade of two real lags (the interlock's other form than the rig's A(s)),
    tight enough that the inverse model trips it."""
    from milsim.monitors import ActuatorCapacity

    return {"z1c": ActuatorCapacity(0.03, 0.1, rig.tick, lag=(0.02, 0.05))}


def _raw_capacity(rig):
    """A capacity on z1c on the demand's raw difference (no lag: the interlock's third form)."""
    from milsim.monitors import ActuatorCapacity

    return {"z1c": ActuatorCapacity(0.03, 5.0, rig.tick)}


def test_the_compiled_tick_gives_the_numpy_paths_bits(lockstep_cases, characterised_arm):
    """milsim.plugin._lockstep (the tick's vector work in C, milsim/plugin/lockstep_kernel.cc) against the
    numpy path it replaces (compiled=False), on this file's cases: the seven rigs (delays, different lengths,
    an abort), the arm tests' monitors (each tripped) and the capacity interlock in its three forms (A(s)'s
    phase variables, a cascade of lags, the raw difference). The other tests here check the compiled path
    against run_loop; the cascade and raw forms are checked against run_loop here too."""
    cases, names, results = lockstep_cases  # the fixture's run: compiled where built
    numpy_results = run_lockstep(cases, nthread=2, compiled=False)
    for name, got, want in zip(names, run_lockstep(cases, nthread=2, compiled=True), numpy_results):
        _assert_same_bits(got, want, name)
    for name, got, want in zip(names, results, numpy_results):
        _assert_same_bits(got, want, name)
    nominal = characterised_arm.calibrated_config
    made = [_case(nominal, "inverse", 7), _case(nominal, "none", 1), _case(nominal, "extrapolation-2", 10),
            _case(nominal.with_(plugin={"ps": 0.5 * 3.8e6}), "none", 5, duration=1.0),
            _case(nominal, "hinf-rig", 9, loop=LoopConfig(delays={"z1d": 3, "f": 1}))]
    reasons = set()
    for factory in (_strict_monitors, _permissive_capacity, _cascade_capacity, _raw_capacity):
        batch = [dataclasses.replace(c, monitors=factory) for c, _ in made]
        compiled = run_lockstep(batch, nthread=2, compiled=True)
        for (case, name), got, want in zip(made, compiled, run_lockstep(batch, nthread=2, compiled=False)):
            _assert_same_bits(got, want, f"{factory.__name__} {name}")
            reasons.add(None if got.reason is None else got.reason.split(":")[0])
        if factory in (_cascade_capacity, _raw_capacity):
            for (case, name), got in zip(made, compiled):
                rig = Rig(case.rig)
                ref = run_loop(rig, case.numerical.stepper(), compensators.get(name).stepper(TICK), case.z0,
                               case.n, case.loop, monitors=factory(rig))
                assert (got.ticks, got.reason) == (ref.ticks, ref.reason), f"{factory.__name__} {name}"
                for key, values in ref.signals.items():
                    assert np.array_equal(got.signals[key], values), f"{factory.__name__} {name}: {key}"
    assert {None, "valve drive", "actuator capacity"} <= reasons
