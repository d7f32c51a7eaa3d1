"""Test inputs z0 (milsim.signals) and noise models n (milsim.noise): their definitions, determinism for
a seed, the experiments' noise options (load_cell_noise), and errors on bad values."""

import numpy as np
import pytest

from milsim.noise import HighPassWhite, NoNoise, RigNoise, SineDisturbance, load_cell_noise, make_noise
from milsim.signals import Chirp, Road, Sine, Step, make_input

T = np.arange(30000) * 1e-3


def test_chirp_sweeps_from_f0_to_f1():
    chirp = Chirp()  # Sec. 5.3 defaults: 0.5 -> 2 Hz, 0.0077 m, 30 s
    z = chirp.sample(T)
    assert abs(np.max(np.abs(z)) - 0.0077) < 1e-6
    # instantaneous frequency = d(phase)/dt / (2 pi)
    f = np.gradient(chirp.phase(T), T) / (2 * np.pi)
    assert abs(f[10] - 0.5) < 1e-3 and abs(f[-10] - 2.0) < 1e-3
    log = Chirp(sweep="log")
    flog = np.gradient(log.phase(T), T) / (2 * np.pi)
    np.testing.assert_allclose(flog[100:-100], log.frequency(T[100:-100]), rtol=1e-4)


def test_sine_step_road():
    assert abs(np.max(Sine(frequency=1.0, amplitude=0.002).sample(T)) - 0.002) < 1e-9
    step = Step(amplitude=0.001, start=0.1).sample(T)
    assert step[99] == 0.0 and step[100] == 0.001
    a, b = Road(seed=3).sample(T), Road(seed=3).sample(T)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, Road(seed=4).sample(T))
    # integrated white noise: the increments are the white samples times dt, std sqrt(psd/dt) = 0.05 m/s
    inc = np.diff(a)[:10000]
    assert 0.8 < np.std(inc) / (0.05 * 1e-3) < 1.2
    # and its spectrum does not depend on the sample time: the profile's variance over 10 s is the same
    # at 1 kHz and 4 kHz within the sampling spread of 20 seeds
    fine = np.arange(40000) * 0.25e-3
    var_1k = np.mean([np.var(Road(seed=s).sample(T[:10000])) for s in range(20)])
    var_4k = np.mean([np.var(Road(seed=s).sample(fine)) for s in range(20)])
    assert 0.7 < var_4k / var_1k < 1.4


def test_rig_noise_has_its_lines():
    noise = RigNoise()
    n = noise.sample(T)
    spectrum = np.abs(np.fft.rfft(n)) * 2 / n.size
    freqs = np.fft.rfftfreq(n.size, 1e-3)
    for f, amp in noise.lines:
        k = int(np.argmin(np.abs(freqs - f)))
        assert abs(spectrum[k] - amp) < 1e-6 * 110
    np.testing.assert_array_equal(n, RigNoise().sample(T))  # same seed, same phases


def test_white_noise_is_high_passed():
    n = HighPassWhite(std=50.0, cutoff=20.0, order=2, seed=1).sample(T)
    spectrum = np.abs(np.fft.rfft(n)) ** 2
    freqs = np.fft.rfftfreq(n.size, 1e-3)
    low = spectrum[(freqs > 0.5) & (freqs < 2)].mean()
    high = spectrum[(freqs > 100) & (freqs < 200)].mean()
    # 2nd-order Butterworth: at 1 Hz the power is down by (1/20)^4 relative to the passband
    assert low / high < 1e-3


def test_sine_disturbance_is_the_engine_vibration():
    v = SineDisturbance().sample(T)
    assert abs(np.max(v) - 10000.0) < 1.0


def test_load_cell_noise_options_map_to_the_models():
    # the defaults are the rig's measured noise (Sec. 6.3: 110 N at 100 Hz) with our 30, 15, 10 N harmonics
    assert load_cell_noise("rig") == RigNoise(fundamental=100.0, amplitudes=(110.0, 30.0, 15.0, 10.0), seed=0)
    rig = load_cell_noise("rig", amplitude=50.0, frequency=80.0, harmonics=[5.0], seed=3)
    assert rig.lines == [(80.0, 50.0), (160.0, 5.0)] and rig.seed == 3
    # the same options read as the white noise's std and corner, and the sine's amplitude and frequency
    assert load_cell_noise("white", amplitude=20.0, frequency=30.0, seed=2) == HighPassWhite(std=20.0, cutoff=30.0,
                                                                                             seed=2)
    assert load_cell_noise("sine", amplitude=7.0, frequency=60.0) == SineDisturbance(frequency=60.0, amplitude=7.0)
    assert load_cell_noise("none") == NoNoise()
    with pytest.raises(ValueError, match="noise must be one of none, rig, white, sine"):
        load_cell_noise("brown")


@pytest.mark.parametrize("factory, match", [
    (lambda: Chirp(f0=-1.0), r"chirp f0 \(Hz\) must be in \(0, inf\)"),
    (lambda: Chirp(sweep="square"), "chirp sweep must be 'linear' or 'log'"),
    (lambda: make_input("ramp"), "input must be one of chirp, sine, step, road"),
    (lambda: make_input("sine", period=1.0), "sine input has no option"),
    (lambda: RigNoise(amplitudes=(110.0, -1.0)), "rig noise amplitudes must be finite and >= 0 N"),
    (lambda: HighPassWhite(order=9), r"white noise order must be an integer in \[1, 8\]"),
    (lambda: make_noise("pink"), "noise must be one of none, rig, white, sine"),
    (lambda: HighPassWhite(cutoff=600.0).sample(T), "white noise cutoff must be below Nyquist 500 Hz"),
])
def test_bad_values_are_rejected(factory, match):
    with pytest.raises(ValueError, match=match):
        factory()


def test_each_stream_is_its_child_of_the_seeds_seed_sequence():
    # numpy's documented spawning (SeedSequence(seed).spawn(k)[i]), against the child built alone in stream_rng
    from milsim.noise import STREAMS, stream_rng

    for seed in (0, 7, 2**40 + 3):
        children = np.random.SeedSequence(seed).spawn(len(STREAMS))
        for name, child in zip(STREAMS, children):
            np.testing.assert_array_equal(stream_rng(seed, name).standard_normal(64),
                                          np.random.default_rng(child).standard_normal(64))
