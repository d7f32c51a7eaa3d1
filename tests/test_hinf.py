"""The fixed-structure H-infinity tuner (milsim.hinf): structures, gradients, certificate, and the
thesis's Appendix 4.1 designs.

The designs are the 1-DOF problem of Appendix 4.1.1 (n2 = 1 and 1.5, 20 starts) and the 2-DOF problem
of Appendix 4.1.2 (n2 = 10 and 40 of Sec. 4.4.2, 3 starts to keep the suite fast). Sec. 4.4 states
what they must show: the tuned loop stays under the real bounds gamma/W (Fig. 4.6, 4.9, 4.21, 4.23),
and a larger n2 attenuates the compensated signal more at high frequency and costs more T11 error
(Fig. 4.4-4.9, 4.20-4.23).
"""

import json
import math

import control
import numpy as np
import pytest
import scipy.optimize

from milsim import compensators
from milsim import cli, thesis
from milsim.compensators.base import Compensator
from milsim.hinf import (Channel, TunableBlock, TuningOptions, TuningProblem, channel_response, evaluate, gain,
                         lead, low_pass, pi, transfer_function, tune)
from milsim.hinf import engine as engine_module
from milsim.hinf import optimiser
from milsim.hinf.problems import (N2_SETS, OneDOFDesign, TwoDOFDesign, design, n2_values,
                                  thesis_compensator_gammas)
from milsim.linear import evaluate_tf

W = np.logspace(-3, 5, 400)
S = 1j * W
# "well below": the tuned gamma must be at most half the initial compensator's (6 dB on both weighted
# channels). The thesis's one figure of the kind, the z1c noise RMS of Sec. 4.4.1, falls from 0.0035
# (inverse model) to 0.0014 (n2 = 1): a factor 2.5.
WELL_BELOW = 0.5
# The certified gamma is the larger of the Hamiltonian bound (to 1e-10) and exact samples, on a
# realisation within 1e-8 of the exact response for these designs: the dense-grid bound check allows 1e-6.
BOUND_RTOL = 1e-6


# ============================================================================= structures
STRUCTURE_CASES = [
    pytest.param(transfer_function(4, 4), thesis.initial_compensator_1dof(), id="tf44-4.29"),
    pytest.param(transfer_function(4, 4, max_frequency=1e4, min_damping=0.1), thesis.hinf_c3(), id="tf44-C3-capped"),
    pytest.param(transfer_function(3, 3), thesis.lowpass_inverse_arm(), id="tf33-5.32"),
    pytest.param(lead(), control.tf([0.1, 1.0], [0.01, 1.0]), id="lead"),
    pytest.param(low_pass(2), control.tf([2.0], [1e-4, 0.01, 1.0]), id="low-pass-2"),
    pytest.param(pi(), control.tf([2.0, 3.0], [1.0, 0.0]), id="pi"),
    pytest.param(gain(), control.tf([-3.0], [1.0]), id="gain"),
]


@pytest.mark.parametrize("structure, tf", STRUCTURE_CASES)
def test_structure_reproduces_its_initial_value(structure, tf):
    theta, sign = structure.from_tf(tf)
    exact = evaluate_tf(tf, S)
    # the factored form is evaluated directly: round-off only (a few ulps per factor)
    assert np.allclose(structure.response(theta, S, sign), exact, rtol=1e-12)
    num, den = structure.coefficients(theta, sign)
    assert np.allclose(np.polyval(num, S) / np.polyval(den, S), exact, rtol=1e-12)


@pytest.mark.parametrize("structure, tf", STRUCTURE_CASES[:5])
def test_state_space_cascade_matches_the_factored_form(structure, tf):
    theta, sign = structure.from_tf(tf)
    a, b, c, d = structure.state_space(theta, sign)
    realised = np.array([(c @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b) + d)[0, 0] for s in S])
    # each section is realised in its own frequency scale; these blocks' HF/DC gain ratios are <= 1e2
    assert np.allclose(realised, structure.response(theta, S, sign), rtol=1e-10)


@pytest.mark.parametrize("structure, tf", STRUCTURE_CASES)
def test_analytic_gradient_matches_central_differences(structure, tf):
    theta, sign = structure.from_tf(tf)
    rng = np.random.default_rng(0)
    theta = theta + 0.1 * rng.normal(size=theta.size)
    _, grad = structure.response(theta, S, sign, gradient=True)
    h = 1e-6
    for k in range(theta.size):
        e = np.zeros(theta.size)
        e[k] = h
        fd = (structure.response(theta + e, S, sign) - structure.response(theta - e, S, sign)) / (2 * h)
        # central differences: truncation h^2 ~ 1e-12, round-off eps/h ~ 2e-10 of the scale
        assert np.max(np.abs(fd - grad[k])) <= 1e-7 * np.max(np.abs(grad[k])) + 1e-9 * np.max(np.abs(fd))


def test_random_parameters_keep_the_block_stable_and_within_its_bounds():
    st = transfer_function(4, 4, max_frequency=1e3, min_damping=0.1)
    rng = np.random.default_rng(1)
    for _ in range(200):
        theta = rng.normal(0.0, 8.0, st.nparams)
        poles = st.poles(theta)
        assert np.all(poles.real < 0)
        # complex pairs |p| = w <= cap; real pairs: the faster root is below 2 sigma <= 2 cap
        assert np.all(np.abs(poles) < 2 * st.max_frequency)
        pairs = poles[poles.imag > 0]
        assert np.all(-pairs.real / np.abs(pairs) > st.min_damping)


def test_structure_rejects_what_it_cannot_hold():
    with pytest.raises(ValueError, match="num_degree must be <= den_degree"):
        transfer_function(3, 2)
    with pytest.raises(ValueError, match=r"pole\(s\) with real part >= 0"):
        transfer_function(0, 2).from_tf(control.tf([1.0], [1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match=r"has degrees \(1, 1\)"):
        transfer_function(4, 4).from_tf(control.tf([1.0, 1.0], [1.0, 2.0]))
    with pytest.raises(ValueError, match="not below the structure's max_frequency"):
        transfer_function(0, 1, max_frequency=10.0).from_tf(control.tf([1.0], [0.01, 1.0]))
    with pytest.raises(ValueError, match="not above the structure's min_damping"):
        transfer_function(0, 2, min_damping=0.1).from_tf(control.tf([1.0], [1.0, 0.1, 1.0]))


# ============================================================================= tuner internals
def _mil_engine(n2=1.0):
    problem = OneDOFDesign(n2=n2).problem()
    return problem, engine_module.Engine(problem, TuningOptions())


def test_peak_gradients_match_finite_differences():
    problem, engine = _mil_engine()
    theta = np.concatenate([th for th, _ in engine.initial])
    point = engine.evaluate(theta)
    peaks = engine.active(point)
    values, grads = engine.gradients(theta, peaks)
    h = 1e-6
    for j, (value, k, w) in enumerate(peaks):
        assert values[j] == pytest.approx(value, rel=1e-9)
        for i in range(theta.size):
            e = np.zeros(theta.size)
            e[i] = h
            fd = (engine.weighted(theta + e, [w])[0, k] - engine.weighted(theta - e, [w])[0, k]) / (2 * h)
            assert fd == pytest.approx(grads[j, i], rel=1e-5, abs=1e-8 * value)


def _two_block_problem():
    """A lightly damped plant y1 = y2 = P (w + u1 + u2), P = 1/(s^2 + s + 4), with two tunable
    feedback blocks u1 = K1 y1 (lead) and u2 = K2 y2 (low-pass); mixed sensitivity: the disturbance
    response w -> y1 and the control effort w -> u1 are weighted."""
    g = control.ss(control.tf([1.0], [1.0, 1.0, 4.0]))
    a, b, c = g.A, g.B, g.C
    plant = control.ss(a, np.hstack([b, b, b]), np.vstack([c, c]), np.zeros((2, 3)),
                       inputs=["w", "u1", "u2"], outputs=["y1", "y2"])
    # corners capped a decade above the plant's 2 rad/s mode and the initial 20 rad/s pole
    blocks = (TunableBlock("K1", lead(max_frequency=200.0), "y1", "u1", control.tf([-0.5, -1.0], [0.05, 1.0])),
              TunableBlock("K2", low_pass(1, max_frequency=200.0), "y2", "u2", control.tf([-0.3], [0.1, 1.0])))
    channels = (Channel("S", "w", "y1", control.tf([10.0], [1.0, 1.0])),
                Channel("U", "w", "u1", control.tf([0.1], [1.0])))
    return TuningProblem("two-blocks", plant, blocks, channels)


def test_two_block_closed_loop_matches_interconnect():
    problem = _two_block_problem()
    k1, k2 = (b.initial for b in problem.blocks)
    ref = control.interconnect(
        [problem.plant, control.ss(control.tf(k1.num, k1.den, inputs="y1", outputs="u1", name="K1")),
         control.ss(control.tf(k2.num, k2.den, inputs="y2", outputs="u2", name="K2"))],
        inplist=["w"], outlist=["y1", "u1"])
    w = np.logspace(-2, 2, 200)
    expected = np.array([ref(1j * x)[:, 0] for x in w])
    got = channel_response(problem, {"K1": k1, "K2": k2}, w)
    # both are exact evaluations of rational functions of degree <= 4: round-off only
    assert np.allclose(got["S"], expected[:, 0], rtol=1e-10)
    assert np.allclose(got["U"], expected[:, 1], rtol=1e-10)
    ev = evaluate(problem)
    assert ev.stable


def test_two_block_gradients_match_finite_differences():
    problem = _two_block_problem()
    engine = engine_module.Engine(problem, TuningOptions())
    theta = np.concatenate([th for th, _ in engine.initial])
    peaks = engine.active(engine.evaluate(theta))
    values, grads = engine.gradients(theta, peaks)
    h = 1e-6
    for j, (value, k, w) in enumerate(peaks):
        for i in range(theta.size):
            e = np.zeros(theta.size)
            e[i] = h
            fd = (engine.weighted(theta + e, [w])[0, k] - engine.weighted(theta - e, [w])[0, k]) / (2 * h)
            assert fd == pytest.approx(grads[j, i], rel=1e-5, abs=1e-8 * value)


def test_two_block_tuning_lowers_a_certified_gamma():
    problem = _two_block_problem()
    result = tune(problem, TuningOptions(starts=3, seed=0))
    assert result.certificate.certified
    assert result.gamma < result.initial_gamma
    assert set(result.blocks) == {"K1", "K2"}
    assert set(result.channel_norms) == {"S", "U"}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_simplex_qp_matches_a_general_solver(seed):
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(5, 3))
    q = g @ g.T
    v = rng.normal(size=5)
    lam = optimiser.simplex_qp(q, v)
    ref = scipy.optimize.minimize(lambda l: 0.5 * l @ q @ l - v @ l, np.full(5, 0.2), method="SLSQP",
                                  bounds=[(0, 1)] * 5, constraints=[{"type": "eq", "fun": lambda l: l.sum() - 1}],
                                  options={"ftol": 1e-14, "maxiter": 500})
    assert lam.sum() == pytest.approx(1.0) and np.all(lam >= 0)
    assert 0.5 * lam @ q @ lam - v @ lam <= ref.fun + 1e-9


def test_each_tuned_block_is_plain_data_and_a_compensator():
    # the core hands out plain data (milsim.hinf.Design); milsim.compensators builds the runnable block
    result = tune(_two_block_problem(), TuningOptions(starts=1))
    d = result.design("K2")
    assert d.name == "two-blocks-K2" and d.metadata["design"]["block"] == "K2"
    assert d.num == tuple(np.ravel(result.blocks["K2"].num[0][0]))
    assert d.den == tuple(np.ravel(result.blocks["K2"].den[0][0]))
    comp = Compensator.from_design(result, block="K2")
    assert (comp.name, comp.num, comp.den, comp.metadata["gamma"]) == (d.name, d.num, d.den, result.gamma)
    assert result.design().name == "two-blocks-K1"          # the first block by default
    with pytest.raises(ValueError, match="block must be one of K1, K2, got 'K3'"):
        result.design("K3")
    with pytest.raises(compensators.CompensatorError, match="block applies only to a tuning result"):
        Compensator.from_design(d, block="K1")


def test_problem_and_options_validation():
    problem = _two_block_problem()
    with pytest.raises(ValueError, match="input 'nope' is not a plant output"):
        TuningProblem("x", problem.plant, (TunableBlock("K", gain(), "nope", "u1", control.tf([1.0], [1.0])),),
                      problem.channels)
    with pytest.raises(ValueError, match="the weight must be stable"):
        TuningProblem("x", problem.plant, problem.blocks, (Channel("T", "w", "y1", control.tf([1.0], [1.0, -1.0])),))
    with pytest.raises(ValueError, match="the weight is improper"):
        TuningProblem("x", problem.plant, problem.blocks, (Channel("T", "w", "y1", control.tf([1.0, 0.0], [1.0])),))
    with pytest.raises(ValueError, match="output 'z' is neither a plant output nor a block output"):
        TuningProblem("x", problem.plant, problem.blocks, (Channel("T", "w", "z", control.tf([1.0], [1.0])),))
    with pytest.raises(ValueError, match="starts must be an integer >= 1"):
        TuningOptions(starts=0)
    with pytest.raises(ValueError, match="min_decay must be a finite number >= 0"):
        TuningOptions(min_decay=-1.0)


def test_unstable_initial_loop_is_refused():
    problem = _two_block_problem()
    # y = P (w + (K1 + K2) y): characteristic s^2 + s + 4 - (K1 + K2), unstable for K1 + K2 > 4
    bad = TuningProblem("x", problem.plant,
                        (TunableBlock("K1", gain(), "y1", "u1", control.tf([5.0], [1.0])),
                         TunableBlock("K2", gain(), "y2", "u2", control.tf([1e-3], [1.0]))), problem.channels)
    with pytest.raises(ValueError, match="initial blocks do not give a stable closed loop"):
        tune(bad, TuningOptions(starts=1))


# ============================================================================= the thesis's designs
@pytest.fixture(scope="module")
def one_dof():
    return {n2: design(OneDOFDesign(n2=n2)) for n2 in N2_SETS["1dof"]["text"]}


@pytest.fixture(scope="module")
def two_dof():
    # the thesis's 10 random starts (Appendix 4.1.2): with 3, this machine's n2 = 40 optimum (gamma 0.566)
    # is worse than the n2 = 10 design rescaled to the n2 = 40 weights (4 x 0.140 = 0.560)
    return {n2: design(TwoDOFDesign(n2=n2, starts=10)) for n2 in (10.0, 40.0)}


def _all(one_dof, two_dof):
    return list(one_dof.values()) + list(two_dof.values())


@pytest.mark.slow
def test_designs_are_certified_and_well_below_the_initial_gamma(one_dof, two_dof):
    for result in _all(one_dof, two_dof):
        cert = result.certificate
        assert cert.certified, result.problem.name
        assert cert.closed_loop_stable and cert.blocks_stable and cert.blocks_proper
        assert result.gamma <= WELL_BELOW * result.initial_gamma, result.problem.name
        assert Compensator.from_design(result).name == result.problem.name     # loads as a Compensator: stable, proper


@pytest.mark.slow
def test_tuned_channels_stay_under_the_real_bounds(one_dof, two_dof):
    # (4.8): |T11| <= gamma/|W11| and |T22| <= gamma/|W22| at every frequency
    w = np.concatenate([[0.0], np.logspace(-4, 6, 20001)])
    for result in _all(one_dof, two_dof):
        t = channel_response(result.problem, result.blocks, w)
        for ch in result.problem.channels:
            weight = np.abs(evaluate_tf(ch.weight, 1j * w))
            assert np.all(np.abs(t[ch.name]) * weight <= result.gamma * (1 + BOUND_RTOL)), (result.problem.name, ch.name)


@pytest.mark.slow
def test_larger_n2_attenuates_t22_more_and_costs_t11_error_1dof(one_dof):
    low, high = one_dof[1.0], one_dof[1.5]
    # T22 above W22's high-pass corner whd = 8 pi rad/s (4 Hz) up to the rig's 100 Hz noise line (Sec. 6.3)
    w = 2 * np.pi * np.logspace(np.log10(4.0), 2.0, 400)
    assert np.all(np.abs(channel_response(high.problem, high.blocks, w)["T22"])
                  < np.abs(channel_response(low.problem, low.blocks, w)["T22"]))
    # T11 over the thesis's test band, the 0.5-2 Hz chirp (Sec. 5.3), and against the same loop shape W11
    w = 2 * np.pi * np.logspace(np.log10(0.5), np.log10(2.0), 200)
    assert np.all(np.abs(channel_response(high.problem, high.blocks, w)["T11"])
                  > np.abs(channel_response(low.problem, low.blocks, w)["T11"]))
    assert high.channel_norms["T11"] > low.channel_norms["T11"]


@pytest.mark.slow
def test_larger_n2_attenuates_t22_more_and_costs_t11_error_2dof(two_dof):
    low, high = two_dof[10.0], two_dof[40.0]
    # Fig. 4.23: the real upper bound gamma/|W22| on T22 is lower for the larger n2 at every frequency, from
    # W22's corner wh = 80 pi rad/s (40 Hz) to the 500 Hz end of Fig. 4.22
    w = 2 * np.pi * np.logspace(np.log10(40.0), np.log10(500.0), 400)
    assert all(r.problem.channels[1].name == "T22" for r in (low, high))
    bound_low, bound_high = (r.gamma / np.abs(evaluate_tf(r.problem.channels[1].weight, 1j * w)) for r in (low, high))
    assert np.all(bound_high < bound_low)
    # Figs. 4.25-4.30: the larger n2 attenuates the 50 Hz engine vibration v in z1c more (Sec. 4.4.2). H-infinity
    # bounds only the peak of W22 T22; above the peak of the n2 = 10 design's (about 130 Hz) either design's
    # T22 may lie anywhere below its bound, so a pointwise order there is a property of the optimum reached
    w50 = np.array([2 * np.pi * 50.0])
    assert (np.abs(channel_response(high.problem, high.blocks, w50)["T22"])
            < np.abs(channel_response(low.problem, low.blocks, w50)["T22"]))[0]
    # Figs. 4.20-4.21: the cost is error. W11 is the same for both, so the real bound gamma/|W11| on T11 rises
    # with gamma, and the weighted error ||W11 T11|| rises with it; pointwise, T11 of this machine's n2 = 40
    # optimum lies below the n2 = 10 one's at 0.1 Hz and above 20 Hz, where neither design's W11 T11 peaks
    w = 2 * np.pi * np.logspace(-1.0, np.log10(40.0), 400)
    w11_low, w11_high = (np.abs(evaluate_tf(r.problem.channels[0].weight, 1j * w)) for r in (low, high))
    np.testing.assert_allclose(w11_high, w11_low, rtol=1e-12)
    assert high.gamma > low.gamma
    assert high.channel_norms["T11"] > low.channel_norms["T11"]


@pytest.mark.slow
def test_thesis_c3_scores_worse_than_the_tuned_design(one_dof):
    scores = thesis_compensator_gammas(OneDOFDesign(n2=1.0))
    c3 = scores["H-infinity C3 (5.33)"]
    assert c3.stable and math.isfinite(c3.gamma)
    assert one_dof[1.0].gamma < c3.gamma
    # the tuner starts from (4.29) and never returns worse than it
    assert scores["initial (4.29)"].gamma == pytest.approx(one_dof[1.0].initial_gamma, rel=1e-9)


@pytest.mark.slow
def test_json_round_trip_through_the_registry(one_dof, tmp_path):
    result = one_dof[1.0]
    path = Compensator.from_design(result).to_json(tmp_path / "c.json")
    loaded = compensators.get(str(path))
    assert np.allclose(loaded.num, result.design().num, rtol=1e-15)
    assert np.allclose(loaded.den, result.design().den, rtol=1e-15)
    data = json.loads(path.read_text())
    assert data["format"] == "milsim.compensator/1"
    assert data["gamma"] == pytest.approx(result.gamma)
    assert set(data["weights"]) == {"T11", "T22"} and "num" in data["weights"]["T11"]
    for key in ("settings", "seed", "channel_norms", "initial_gammas", "iterations", "runtime_s", "certificate"):
        assert key in data
    assert loaded.metadata["seed"] == 0


@pytest.mark.slow
def test_same_seed_same_design():
    a = design(OneDOFDesign(n2=1.0, starts=2, seed=7))
    b = design(OneDOFDesign(n2=1.0, starts=2, seed=7))
    assert a.parameters == b.parameters and a.gamma == b.gamma
    c = design(OneDOFDesign(n2=1.0, starts=2, seed=8))
    assert c.starts[1].parameters != a.starts[1].parameters


# ============================================================================= problem builders
def test_n2_sets_text_and_code():
    assert n2_values("1dof", "text") == n2_values("1dof", "code") == (1.0, 1.5)
    assert n2_values("2dof", "text") == (10.0, 20.0, 40.0)           # Sec. 4.4.2, Fig. 4.20-4.30
    assert n2_values("2dof", "code") == (20.0, 40.0, 100.0)          # Appendix 4.1.2
    with pytest.raises(ValueError, match="system must be one of 1dof, 2dof"):
        n2_values("3dof")


def test_code_initial_compensator_matches_appendix_4_1_2():
    # ltiblock.tf('C', tf([8.395e-11, 8.746e-07, 0.0003542, 0.0363, 1], [6.25e-18, 5e-13, 1.5e-08, 0.0002, 1]))
    c = TwoDOFDesign(initial_tau_n=1e-4, initial_tau_d=5e-5).initial_tf()
    num, den = np.ravel(c.num[0][0]), np.ravel(c.den[0][0])
    assert np.allclose(num / num[-1], [8.395e-11, 8.746e-07, 0.0003542, 0.0363, 1], rtol=2e-3)   # printed to 4 digits
    assert np.allclose(den / den[-1], [6.25e-18, 5e-13, 1.5e-08, 0.0002, 1], rtol=1e-12)


def test_normalisers_make_the_initial_channels_comparable():
    # UB1 = 1/||T11 FILTER||, UB2 = 1/||T22 FILTER|| with (4.29): the FILTER-weighted channels have norm 1
    problem = OneDOFDesign(n2=1.0).problem()
    filt = control.tf([1.0], [0.01, 1.0])
    probe = TuningProblem("p", problem.plant, problem.blocks,
                          (Channel("a", "z0", "e", problem.metadata["UB1"] * filt),
                           Channel("b", "n", "z1c", problem.metadata["UB2"] * filt)))
    ev = evaluate(probe)
    assert ev.channel_norms["a"] == pytest.approx(1.0, rel=1e-8)
    assert ev.channel_norms["b"] == pytest.approx(1.0, rel=1e-8)


def test_extra_noise_weight_enters_w22_and_its_normaliser():
    # a band-pass on the rig's 100 Hz load-cell line (Sec. 6.3)
    w0 = 2 * np.pi * 100.0
    band = control.tf([2 * 0.1 * w0, 0.0], [1.0, 2 * 0.1 * w0, w0 ** 2])
    plain = OneDOFDesign(n2=1.0).problem()
    weighted = OneDOFDesign(n2=1.0, noise_weight=band).problem()
    assert weighted.metadata["UB2"] != plain.metadata["UB2"]
    w22 = evaluate_tf(weighted.channels[1].weight, 1j * np.array([w0]))
    ref = evaluate_tf(plain.channels[1].weight, 1j * np.array([w0])) / plain.metadata["UB2"] * weighted.metadata["UB2"]
    assert np.allclose(w22, ref * evaluate_tf(band, 1j * np.array([w0])), rtol=1e-12)


@pytest.mark.parametrize("kwargs, message", [
    ({"n2": -1.0}, "n2 must be a finite number > 0"),
    ({"wl": 0.0}, "wl must be a finite number > 0"),
])
def test_design_configs_reject_bad_values(kwargs, message):
    with pytest.raises(ValueError, match=message):
        OneDOFDesign(**kwargs)


# ============================================================================= CLI
@pytest.mark.slow
def test_cli_design_writes_json_figures_and_summary(tmp_path, capsys):
    assert cli.main(["design", "hinf", "--system", "1dof", "--n2", "1.0", "--starts", "1", "--seed", "0",
                     "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "hinf-1dof-n2-1" in out and "H-infinity C3 (5.33)" in out
    for name in ("hinf-1dof-n2-1.json", "1dof-T11.png", "1dof-T22.png", "1dof-compensators.png", "1dof-summary.txt"):
        assert (tmp_path / name).stat().st_size > 0
    assert compensators.get(str(tmp_path / "hinf-1dof-n2-1.json")).name == "hinf-1dof-n2-1"


@pytest.mark.parametrize("argv, message", [
    (["--n2", "-1"], "argument --n2: must be a finite number > 0"),
    (["--starts", "0"], "argument --starts: must be an integer >= 1"),
    (["--system", "3dof"], "argument --system: invalid choice: '3dof'"),
    (["--n2-set", "paper"], "argument --n2-set: invalid choice: 'paper'"),
])
def test_cli_design_rejects_bad_values(argv, message, capsys):
    with pytest.raises(SystemExit):
        cli.main(["design", "hinf", *argv])
    assert message in capsys.readouterr().err
