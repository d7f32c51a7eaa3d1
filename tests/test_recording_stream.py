"""Traces streamed to the recording while the loop runs (milsim.loop.run_loop's on_block,
milsim.arm_run.TraceStream): the recording read back (milsim.recording.read_scalars) holds exactly the loop's
arrays, for a completed run and for one a monitor stops mid-block; a run that streams gives the same
LoopResult, bit for bit, as one that does not; the blocks cover every tick once, in order, also when Ctrl-C
lands in a block's callback; a sweep's case (no recording) does not stream. The reference values are the
loop's own arrays of the same run and of a run without streaming, not the recording code."""

import numpy as np
import pytest

from milsim import compensators
from milsim.arm_run import LOOP_TRACES, TRACES, ChirpTest, TraceStream, record_run
from milsim.loop import LoopConfig, run_loop
from milsim.loop.interrupts import interrupt_scope
from milsim.loop.plan import INTERRUPTED
from milsim.recording import Recording, read_scalars
from milsim.signals import Chirp
from milsim.substructures import SpringDamper
from milsim.sweep.cases import NullRecording

#: A short chirp test: 2.5 s of chirp and 0.5 s of tail, 3000 ticks at 1 kHz.
TEST = ChirpTest(chirp=Chirp(duration=2.5), tail=0.5)
#: Blocks of 0.7 s: four whole blocks and a partial one over the 3 s.
BLOCK_S = 0.7


class StopAt:
    """A monitor that stops the run at tick ``stop`` (0-based), inside a block."""

    def __init__(self, stop: int):
        self.stop, self.k = stop, 0

    def reset(self):
        self.k = 0

    def check(self, value):
        self.k += 1
        return "stopped by the test" if self.k > self.stop else None


class CountingStream(TraceStream):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.blocks = []

    def __call__(self, signals, start, stop):
        self.blocks.append((start, stop))
        super().__call__(signals, start, stop)


def recorded_run(path, rig, meq, monitors=None):
    """One chirp run streamed to a recording at ``path``; returns the run and its stream."""
    _, z0, n = TEST.inputs(rig.tick)
    from milsim.arm_run import run_test

    with Recording(path) as rec:
        stream = CountingStream(rec, rig.tick, block_s=BLOCK_S)
        run = run_test("hinf-rig", rig, compensators.get("hinf-rig").stepper(rig.tick), TEST.numerical, z0, n,
                       meq, monitors=monitors, stream=stream)
        record_run(rec, run, rig, streamed=stream)
    return run, stream


def check_traces(path, run):
    """Every trace of the recording is the run's array, bit for bit, at the loop's tick times."""
    traces = read_scalars(path)
    s = run.loop.signals
    values = {**s, "z1_ref": run.z1_ref, "e": run.z1_ref - s["z1"]}
    ns = np.round(run.loop.t * 1e9).astype(np.int64)
    for key, (_, factor) in TRACES.items():
        trace = traces[f"signals/{key}"]
        expected = values[key] * factor if factor != 1.0 else values[key]
        assert trace.values.size == run.loop.ticks, key
        assert np.array_equal(trace.values, expected), key
        assert np.array_equal(np.round(trace.t * 1e9).astype(np.int64), ns), key


def test_streamed_traces_equal_the_loops_arrays(tmp_path, characterised_arm):
    rig = characterised_arm.rig()
    run, stream = recorded_run(tmp_path / "done.rrd", rig, characterised_arm.characterisation.equivalent_mass)
    assert run.completed and run.loop.ticks == 3000
    # four whole blocks of 700 ticks while the loop ran, then the last 200 ticks after it
    assert stream.blocks == [(0, 700), (700, 1400), (1400, 2100), (2100, 2800), (2800, 3000)]
    # the loop's traces, and z1_ref and e of the reference run_test computed before the loop
    assert stream.sent == set(LOOP_TRACES) | {"z1_ref", "e"}
    check_traces(tmp_path / "done.rrd", run)


def test_an_aborted_run_keeps_every_streamed_tick_up_to_its_stop(tmp_path, characterised_arm):
    rig = characterised_arm.rig()
    run, stream = recorded_run(tmp_path / "aborted.rrd", rig, characterised_arm.characterisation.equivalent_mass,
                               monitors={"z1": StopAt(1633)})
    assert not run.completed and run.loop.reason == "stopped by the test"
    assert run.loop.ticks == 1634  # the stopping tick is recorded
    assert stream.blocks == [(0, 700), (700, 1400), (1400, 1634)]
    assert stream.sent == set(LOOP_TRACES) | {"z1_ref", "e"}
    check_traces(tmp_path / "aborted.rrd", run)


def _arm_loop(rig, on_block=None, block_ticks=4096, monitors=None, config=LoopConfig()):
    _, z0, n = TEST.inputs(rig.tick)
    numerical = SpringDamper().discretise(rig.tick).stepper()
    return run_loop(rig, numerical, compensators.get("hinf-rig").stepper(rig.tick), z0, n, config,
                    on_block=on_block, block_ticks=block_ticks, monitors=monitors)


def _same(a, b):
    assert (a.completed, a.reason, a.ticks, a.counters, a.units) == (b.completed, b.reason, b.ticks, b.counters, b.units)
    assert np.array_equal(a.t, b.t)
    assert a.signals.keys() == b.signals.keys()
    for key in a.signals:
        assert np.array_equal(a.signals[key], b.signals[key], equal_nan=True), key
    assert a.poses.keys() == b.poses.keys()
    for key in a.poses:
        assert np.array_equal(a.poses[key], b.poses[key]), key


@pytest.mark.parametrize("stop", [None, 1633])
def test_streaming_gives_the_same_loop_result_bit_for_bit(characterised_arm, stop):
    rig = characterised_arm.rig()
    monitors = None if stop is None else {"z1": StopAt(stop)}
    plain = _arm_loop(rig, monitors=monitors)
    seen = {}

    def on_block(signals, start, stop_):
        for key, values in signals.items():
            seen.setdefault(key, []).append(np.array(values[start:stop_]))

    streamed = _arm_loop(rig, on_block=on_block, block_ticks=500,
                         monitors=None if stop is None else {"z1": StopAt(stop)})
    _same(plain, streamed)
    # what the callback saw, joined, is the result's arrays (the columns it was handed were final)
    for key, parts in seen.items():
        assert np.array_equal(np.concatenate(parts), streamed.signals[key]), key


def test_the_reference_interpreter_hands_over_the_whole_run_once(characterised_arm):
    rig = characterised_arm.rig()
    calls = []
    res = _arm_loop(rig, on_block=lambda s, a, b: calls.append((a, b)), block_ticks=500,
                    config=LoopConfig(compiled=False))
    assert calls == [(0, res.ticks)]


def test_ctrl_c_in_a_block_counts_the_handed_over_ticks_once(characterised_arm):
    rig = characterised_arm.rig()
    calls = []

    def on_block(signals, start, stop):
        calls.append((start, stop))
        if stop == 1000:
            raise KeyboardInterrupt

    with interrupt_scope():
        res = _arm_loop(rig, on_block=on_block, block_ticks=500)
    assert res.reason == INTERRUPTED and res.ticks == 1000
    assert calls == [(0, 500), (500, 1000)]  # the interrupted block is not handed over again


def test_block_ticks_must_be_a_positive_integer(characterised_arm):
    with pytest.raises(ValueError, match="block_ticks must be an integer >= 1"):
        _arm_loop(characterised_arm.rig(), on_block=lambda *a: None, block_ticks=0)
    with pytest.raises(ValueError, match="block_s must be a finite number > 0 s"):
        TraceStream(NullRecording("x.rrd"), 1e-3, block_s=0.0)


def test_a_run_without_a_recording_does_not_stream():
    assert TraceStream.of(NullRecording("x.rrd"), 1e-3) is None


def test_a_reference_that_cannot_be_computed_is_recorded_after_the_loop(tmp_path, characterised_arm, monkeypatch):
    """run_test computes z1_ref before a streamed loop; when that fails the stream sends only the loop's traces
    and the run is recorded as evaluate_run records it (failed, its reason given, z1_ref and e NaN)."""
    import milsim.arm_run as arm_run

    def singular(*args, **kwargs):
        raise ValueError("the reference is singular (test)")

    monkeypatch.setattr(arm_run, "ideal_reference", singular)
    rig = characterised_arm.rig()
    run, stream = recorded_run(tmp_path / "failed.rrd", rig, characterised_arm.characterisation.equivalent_mass)
    assert run.status == "failed: the reference is singular (test)"
    assert stream.sent == set(LOOP_TRACES)
    assert np.isnan(run.z1_ref).all() and run.z1_ref.size == run.loop.ticks
    traces = read_scalars(tmp_path / "failed.rrd")
    assert np.isnan(traces["signals/z1_ref"].values).all() and np.isnan(traces["signals/e"].values).all()
    assert np.array_equal(traces["signals/z1"].values, run.loop.signals["z1"] * 1e3)
