"""The headline result (issue 4; the thesis's main claim, Sec. 5.6): the H-infinity compensator designed
with milsim's tuner for the virtual rig (its identified A(s), measured Meq and 100 Hz noise line) beats the
low-pass filtered inverse and no compensator on the chirp MiL test, with zero valve saturation; and the
committed design is what the tuner produces."""

import dataclasses
import json

import numpy as np
import pytest

from milsim import compensators
from milsim.compensators.hinf_rig import DESIGN_PATH, RigDesign, design_rig, noise_line_weight
from milsim.experiments import chirp


@pytest.fixture(scope="module")
def rig_and_char(characterised_arm):
    # the session's characterised arm rig (tests/conftest.py)
    return characterised_arm.rig(), characterised_arm.characterisation


@pytest.fixture(scope="module")
def chirp_runs(rig_and_char):
    rig, char = rig_and_char
    config = chirp.default_config()
    return {name: chirp.run_one(name, config, rig, char.equivalent_mass)
            for name in ("none", "lowpass-inverse", "hinf-rig")}


@pytest.mark.slow
def test_rig_design_beats_lowpass_inverse_and_none_without_saturation(chirp_runs):
    hinf, lowpass, none = (chirp_runs[n].metrics for n in ("hinf-rig", "lowpass-inverse", "none"))
    assert chirp_runs["hinf-rig"].status == "completed"
    # the acceptance: better RMS error than both, and zero saturated ticks
    assert hinf["rms_error_mm"] < lowpass["rms_error_mm"]
    assert hinf["rms_error_mm"] < none["rms_error_mm"]
    assert hinf["saturated_ticks_pct"] == 0.0 and hinf["peak_u"] < 1.0


@pytest.mark.slow
def test_committed_design_is_what_the_tuner_produces(rig_and_char):
    _, char = rig_and_char
    committed = json.loads(DESIGN_PATH.read_text())
    # the rig's own measurements are the committed ones (within the fits' tolerance, below) ...
    np.testing.assert_allclose(committed["rig"]["identified_A"]["den"], char.identified_A["den"], rtol=1e-6)
    assert committed["rig"]["equivalent_mass_kg"] == pytest.approx(char.equivalent_mass, rel=1e-6)
    # ... and the tuner, from exactly those, gives the committed design: the same gamma to 1e-6 and the same
    # compensator to the square root of that. At an optimum gamma is flat to first order in the coefficients,
    # so gamma to 1e-6 fixes them only to about sqrt(1e-6) = 1e-3: on another CPU (measured here, an AMD EPYC
    # against the machine that committed the design) the same inputs give the same gamma to 1e-6 and
    # coefficients that differ by 3e-5, BFGS having taken other last digits along the optimum's flat
    # directions. A design from other measurements differs by far more (the thesis's A(s) is 11 % off the fit).
    char = dataclasses.replace(char, identified_A=committed["rig"]["identified_A"],
                               equivalent_mass=committed["rig"]["equivalent_mass_kg"])
    result = design_rig(RigDesign(**{k: committed["rig_design"][k] for k in ("n2", "starts", "seed")}),
                        out=None, characterisation=char)
    assert result.certificate.certified
    # Tolerances, not ==: the measurements come out of least-squares fits (scipy's least_squares stops at
    # xtol = 1e-8) of a simulated rig, and the design out of a BFGS search, so another BLAS, CPU (FMA) or
    # numpy may move their last digits; 1e-6 is far below what a different rig moves them (halving the
    # timestep alone changes the response by ~0.6 %, tests/test_rig_experiments.py) or the thesis's A(s)
    # (5.15) differs from the fit (11 % in a3), so a design from other measurements still fails.
    # deterministic for the seed: the same gamma and compensator as the committed file
    assert result.gamma == pytest.approx(committed["gamma"], rel=1e-6)
    np.testing.assert_allclose(np.ravel(result.blocks["C"].num[0][0]), committed["num"], rtol=1e-3)
    np.testing.assert_allclose(np.ravel(result.blocks["C"].den[0][0]), committed["den"], rtol=1e-3)


def test_noise_line_weight():
    w = noise_line_weight(100.0)
    on = abs(w(2j * np.pi * 100.0))
    assert on == pytest.approx(7.0, rel=1e-9)  # zeta_num / zeta_den = 0.7 / 0.1
    assert abs(abs(w(2j * np.pi * 1.0)) - 1.0) < 1e-3 and abs(abs(w(2j * np.pi * 1e4)) - 1.0) < 1e-3
    with pytest.raises(ValueError, match="peak dampings must satisfy"):
        noise_line_weight(100.0, zeta_num=0.1, zeta_den=0.7)


def test_registered_and_loadable():
    comp = compensators.get("hinf-rig")
    assert comp.name == "hinf-rig" and len(comp.den) == 5
    assert comp.discretise(1e-3).is_stable()
