"""Noise n added to the fed-back force f (Sec. 3.4, Fig. 3.17) and disturbances, in newtons.

Each model is a frozen dataclass with ``sample(t)`` returning n [N] on a time grid; random models
take a seed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import scipy.signal

__all__ = ["NoNoise", "RigNoise", "HighPassWhite", "SineDisturbance", "make_noise", "load_cell_noise", "NOISES"]


#: The random inputs of a test. Each draws from its own child of ``SeedSequence(seed)`` (spawned in this
#: order), so that the streams of one seed are independent: the white load-cell noise was the road's
#: filtered normals (correlation 0.99993) when both drew from ``default_rng(seed)``. ``sensor_x`` and
#: ``sensor_f`` are the vRTHS loop's measured-displacement and measured-force noises (:mod:`milsim.rths`).
#: A child's key is its place in this tuple, whatever its length: a name appended here leaves every
#: earlier stream's draws unchanged.
STREAMS = ("road", "noise", "perturbation", "white", "sensor_x", "sensor_f")


def stream_rng(seed: int, stream: str) -> np.random.Generator:
    """The generator of one random input (:data:`STREAMS`) of seed ``seed``."""
    if stream not in STREAMS:
        raise ValueError(f"random stream must be one of {', '.join(STREAMS)}, got {stream!r}")
    # the child SeedSequence(seed).spawn(len(STREAMS))[i] is SeedSequence(seed, spawn_key=(i,)): built alone
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=(STREAMS.index(stream),)))


@dataclass(frozen=True)
class NoNoise:
    """n = 0."""

    def sample(self, t: np.ndarray) -> np.ndarray:
        return np.zeros_like(np.asarray(t, dtype=float))


@dataclass(frozen=True)
class RigNoise:
    """The rig's measured load-cell noise (Sec. 6.3, Fig. 6.10-6.11): a 100 Hz sine of 110 N plus
    harmonics at 200, 300 and 400 Hz.

    The thesis gives the fundamental's amplitude only (110 N) and says the harmonics are smaller; their
    amplitudes here, 30, 15 and 10 N, are our choice (configurable). Phases are drawn from ``seed``'s
    ``"noise"`` stream (:func:`stream_rng`; the measurement gives none).
    """

    fundamental: float = 100.0
    amplitudes: tuple[float, ...] = (110.0, 30.0, 15.0, 10.0)
    seed: int = 0

    def __post_init__(self):
        if not (math.isfinite(self.fundamental) and self.fundamental > 0):
            raise ValueError(f"rig noise fundamental must be a frequency > 0 Hz, got {self.fundamental!r}")
        amps = tuple(float(a) for a in self.amplitudes)
        if not amps or any(not math.isfinite(a) or a < 0 for a in amps):
            raise ValueError(f"rig noise amplitudes must be finite and >= 0 N, got {self.amplitudes!r}")
        object.__setattr__(self, "amplitudes", amps)

    @property
    def lines(self) -> list[tuple[float, float]]:
        """(frequency Hz, amplitude N) of every spectral line."""
        return [((i + 1) * self.fundamental, a) for i, a in enumerate(self.amplitudes)]

    def sample(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        phases = stream_rng(self.seed, "noise").uniform(0, 2 * np.pi, len(self.amplitudes))
        n = np.zeros_like(t)
        for (freq, amp), phase in zip(self.lines, phases):
            n += amp * np.sin(2 * np.pi * freq * t + phase)
        return n


@dataclass(frozen=True)
class HighPassWhite:
    """Band-limited white noise through a Butterworth high-pass filter (Sec. 3.5.1, Fig. 3.23).

    White Gaussian samples of standard deviation ``std`` [N] at the grid's rate, filtered by an
    ``order``-th order Butterworth high-pass with corner ``cutoff`` [Hz] (zero-phase is not used: the
    filter is causal like a real sensor chain). Seeded.
    """

    std: float = 50.0
    cutoff: float = 20.0
    order: int = 2
    seed: int = 0

    def __post_init__(self):
        if not (math.isfinite(self.std) and self.std >= 0):
            raise ValueError(f"white noise std must be >= 0 N, got {self.std!r}")
        if not (math.isfinite(self.cutoff) and self.cutoff > 0):
            raise ValueError(f"white noise cutoff must be > 0 Hz, got {self.cutoff!r}")
        if int(self.order) != self.order or not 1 <= self.order <= 8:
            raise ValueError(f"white noise order must be an integer in [1, 8], got {self.order!r}")

    def sample(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        if t.size < 2:
            return np.zeros_like(t)
        fs = 1.0 / float(t[1] - t[0])
        if self.cutoff >= fs / 2:
            raise ValueError(f"white noise cutoff must be below Nyquist {fs / 2:g} Hz, got {self.cutoff!r}")
        w = stream_rng(self.seed, "white").standard_normal(t.size) * self.std
        sos = scipy.signal.butter(int(self.order), self.cutoff, btype="highpass", fs=fs, output="sos")
        return scipy.signal.sosfilt(sos, w)


@dataclass(frozen=True)
class SineDisturbance:
    """A sine disturbance, e.g. the engine vibration: 50 Hz (3000 rpm), 10000 N (Sec. 3.5.2)."""

    frequency: float = 50.0
    amplitude: float = 10000.0
    phase: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.frequency) and self.frequency > 0):
            raise ValueError(f"sine disturbance frequency must be > 0 Hz, got {self.frequency!r}")
        if not (math.isfinite(self.amplitude) and self.amplitude >= 0):
            raise ValueError(f"sine disturbance amplitude must be >= 0 N, got {self.amplitude!r}")

    @property
    def lines(self) -> list[tuple[float, float]]:
        return [(self.frequency, self.amplitude)]

    def sample(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        return self.amplitude * np.sin(2 * np.pi * self.frequency * t + self.phase)


NOISES = {"none": NoNoise, "rig": RigNoise, "white": HighPassWhite, "sine": SineDisturbance}


def make_noise(kind: str, **options):
    """Build a noise model by name (``none``, ``rig``, ``white``, ``sine``)."""
    try:
        cls = NOISES[kind]
    except KeyError:
        raise ValueError(f"noise must be one of {', '.join(NOISES)}, got {kind!r}") from None
    unknown = set(options) - set(cls.__dataclass_fields__)
    if unknown:
        raise ValueError(f"{kind} noise has no option(s) {', '.join(sorted(unknown))}")
    return cls(**options)


def load_cell_noise(kind: str, *, amplitude: float = RigNoise.amplitudes[0],
                    frequency: float = RigNoise.fundamental, harmonics=RigNoise.amplitudes[1:],
                    seed: int = 0):
    """The load-cell noise n of a MiL experiment from its four noise options (the chirp, step and
    engine-mount tests share them).

    Parameters
    ----------
    kind : {'rig', 'white', 'sine', 'none'}
        ``rig``: the rig's measured noise (:class:`RigNoise`, Sec. 6.3); ``white``: high-pass white noise
        (:class:`HighPassWhite`, Sec. 3.5.1); ``sine``: one line (:class:`SineDisturbance`); ``none``: n = 0.
    amplitude : float
        [N]: the rig noise's fundamental (110 N), the white noise's standard deviation, or the sine's
        amplitude.
    frequency : float
        [Hz]: the rig noise's fundamental (100 Hz), the white noise's high-pass corner, or the sine's
        frequency.
    harmonics : sequence of float
        [N] at 2, 3, 4, ... times the rig noise's fundamental (rig only; 30, 15, 10 N, our choice).
    seed : int
        The random phases (rig) or samples (white).

    Examples
    --------
    >>> load_cell_noise("rig").lines
    [(100.0, 110.0), (200.0, 30.0), (300.0, 15.0), (400.0, 10.0)]
    """
    if kind == "rig":
        return make_noise("rig", fundamental=float(frequency),
                          amplitudes=(float(amplitude), *[float(a) for a in harmonics]), seed=int(seed))
    if kind == "white":
        return make_noise("white", std=float(amplitude), cutoff=float(frequency), seed=int(seed))
    if kind == "sine":
        return make_noise("sine", frequency=float(frequency), amplitude=float(amplitude))
    return make_noise(kind)


def describe(model) -> dict:
    name = {v: k for k, v in NOISES.items()}[type(model)]
    return {"kind": name, **asdict(model)}
