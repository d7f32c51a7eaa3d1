"""The delay margin of a MiL loop (milsim.stability.delay_margin, sampled_loop, LoopGain) and its maps.

Checked against: closed forms (L = k/s, a first-order lag, a discrete integrator), the exact eigenvalues of the
sampled loop with whole ticks of delay, a time-domain simulation of the sampled 1-DOF and 2-DOF MiL loops with
a pure delay of 0.9 and 1.1 times the margin (built from the loop's own blocks, not from the analysis), the
ZOH's half-tick delays (the sampled loop tends to the continuous loop with one tick of delay, second order in
the tick), and the maps' boundaries against the single-point margin.
"""

from __future__ import annotations

import collections
import math

import control
import numpy as np
import pytest

from milsim import thesis
from milsim.linear import MilDiagram, OneDOF, TwoDOF
from milsim.lti import DiscreteSS
from milsim.stability import LoopGain, analyse_stability, delay_margin, sampled_loop
from milsim.substructures import ChassisSuspension, SpringDamper


def one_dof_example() -> MilDiagram:
    """Sec. 3.3.1: M = 400 kg, C = 1000 N s/m, K = 16000 N/m, the arm actuator (3.18)."""
    return MilDiagram(OneDOF.stability_example().substructures(), thesis.arm_actuator(thesis.ARM_ACTUATOR_DEN_318))


def two_dof_example(c2: float) -> MilDiagram:
    """Sec. 3.3.2: the engine mount with damping C2 on the MAST (3.27)."""
    return MilDiagram(TwoDOF.stability_example(C2=c2).substructures(), thesis.mast_actuator())


# ----------------------------------------------------------------------------- closed forms
@pytest.mark.parametrize("k", [0.3, 5.0, 2000.0])
def test_integrator_margin_is_pi_over_2k(k):
    # L = k / s: |L| = 1 at w = k, phase -90 deg, 90 deg short of -180 deg: tau = (pi / 2) / k
    m = delay_margin(control.tf([k], [1.0, 0.0]))
    assert m.margin == pytest.approx(math.pi / (2 * k), rel=1e-12)
    assert m.frequency == pytest.approx(k, rel=1e-12)
    assert m.stable and m.crossovers.size == 1 and m.destabilising[0]
    # the loop's own delay D is part of L: the margin left is pi / (2k) - D, and 0 once D passes it
    own = 0.4 * math.pi / (2 * k)
    assert delay_margin(control.tf([k], [1.0, 0.0]), delay=own).margin == pytest.approx(0.6 * math.pi / (2 * k),
                                                                                         rel=1e-12)
    late = delay_margin(control.tf([k], [1.0, 0.0]), delay=1.5 * math.pi / (2 * k))
    assert late.margin == 0.0 and not late.stable and "already unstable" in late.reason


@pytest.mark.parametrize("k, a", [(10.0, 1.0), (3.0, 2.0), (500.0, 400.0)])
def test_first_order_lag_margin(k, a):
    # L = k / (s + a), k > a: |L| = 1 at w = sqrt(k^2 - a^2), phase -atan(w / a): tau = (pi - atan(w / a)) / w
    w = math.sqrt(k * k - a * a)
    m = delay_margin(control.tf([k], [1.0, a]))
    assert m.frequency == pytest.approx(w, rel=1e-12)
    assert m.margin == pytest.approx((math.pi - math.atan(w / a)) / w, rel=1e-12)


def test_gain_below_one_everywhere_has_infinite_margin():
    m = delay_margin(control.tf([0.5], [1.0, 1.0]))  # |L| <= 0.5
    assert m.margin == math.inf and m.crossovers.size == 0 and "inf" in m.reason


def test_discrete_integrator_margin():
    # L(z) = k T / (z - 1): |L| = k T / (2 sin(w T / 2)) = 1 at w = (2 / T) asin(k T / 2); its phase is
    # -(pi / 2 + w T / 2), so it lags pi / 2 - w T / 2 short of -180 deg
    T, k = 1e-3, 40.0
    m = delay_margin(control.tf([k * T], [1.0, -1.0], T))
    w = 2 / T * math.asin(k * T / 2)
    assert m.dt == T and m.frequency == pytest.approx(w, rel=1e-12)
    assert m.margin == pytest.approx((math.pi / 2 - w * T / 2) / w, rel=1e-11)


def test_unstable_example_has_zero_margin_and_says_so():
    # Sec. 3.3.2 with C2 = 20 N s/m is unstable (Fig. 3.14): the first cut's min PM / w gave 2.1 ms
    report = analyse_stability(two_dof_example(20.0))
    assert not report.stable
    m = delay_margin(report)
    assert m.margin == 0.0 and m.unstable_roots_nominal == 2 and "already unstable" in m.reason


def test_monitors_alias_is_the_exact_margin():
    from milsim.monitors import delay_margin as alias

    report = analyse_stability(two_dof_example(150.0))
    assert alias(report) == delay_margin(report).margin
    assert alias(analyse_stability(two_dof_example(20.0))) == 0.0


def test_neutral_loop_is_refused():
    with pytest.raises(ValueError, match="does not fall below 1 at high frequency"):
        delay_margin(control.tf([2.0, 1.0], [1.0, 1.0]))  # |L(j inf)| = 2


@pytest.mark.parametrize("kwargs, match", [
    ({"delay": -1e-3}, "delay must be a finite number >= 0 s"),
    ({"delay": 1.5e-3}, "whole number of its 0.001 s ticks"),
])
def test_bad_delays_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LoopGain((control.tf([1.0], [1.0, -1.0], 1e-3),), **kwargs)


def test_sampled_loop_needs_the_compensators_block():
    d = MilDiagram(OneDOF().substructures(), thesis.arm_actuator(), thesis.hinf_c3())
    with pytest.raises(ValueError, match="needs the compensator's discrete block"):
        sampled_loop(d, 1e-3)
    with pytest.raises(ValueError, match="sensor_delay must be an integer number of ticks >= 0"):
        sampled_loop(d, 1e-3, sensor_delay=-1)


# ----------------------------------------------------------------------------- the sampled loop
@pytest.mark.parametrize("diagram", [one_dof_example(), two_dof_example(150.0)], ids=["1dof", "2dof"])
def test_sampled_loop_tends_to_the_continuous_loop_with_one_tick(diagram):
    # two zero-order holds (the force into S2, the demand into the rig) are half a tick of delay each to
    # first order in w T: the sampled loop's margin differs from the continuous loop's with one tick of delay
    # by a term of second order in T, so a 4x finer tick shrinks the difference about 16x (at least 10x here)
    diffs = [abs(delay_margin(sampled_loop(diagram, T)).margin - delay_margin(diagram, delay=T).margin)
             for T in (1e-3, 2.5e-4)]
    assert diffs[1] < diffs[0] / 10


@pytest.mark.parametrize("diagram", [one_dof_example(), two_dof_example(150.0), two_dof_example(20.0)],
                         ids=["1dof", "2dof-C2-150", "2dof-C2-20"])
def test_root_count_equals_the_eigenvalues_with_whole_ticks_of_delay(diagram):
    # the exact count (rational loop's poles plus the crossings) against the eigenvalues of the sampled loop
    # with m ticks of delay as shift states, at every m from 0 to 1.5 margins (or 40 ticks)
    T = 1e-3
    loop = sampled_loop(diagram, T)
    m = delay_margin(loop)
    top = int(1.5 * m.margin / T) if m.margin > 0 else 40
    for ticks in range(0, top + 1):
        shift = control.tf([1.0], [1.0] + [0.0] * ticks, T) if ticks else control.tf([1.0], [1.0], T)
        delayed = LoopGain(loop.blocks + (shift,))
        eig = int(np.sum(np.abs(delayed.rational_poles()) >= 1.0))
        assert int(m.unstable_roots(ticks * T)[0]) == eig, ticks


# ----------------------------------------------------------------------------- the time domain
H = 1e-4  # a fine tick [s]: the margin is 181 (1-DOF) and 278 (2-DOF) ticks of it


def _simulate(numerical: DiscreteSS, rig: DiscreteSS, extra: int, seconds: float) -> np.ndarray:
    """The sampled MiL loop stepped tick by tick as milsim.loop runs it (force -> numerical part -> z1d,
    ``extra`` ticks of delay, demand held into the rig -> force at the next tick), kicked by a unit impulse of
    force noise n at t = 0; returns z1c."""
    s, r = numerical.stepper(), rig.stepper()
    line = collections.deque([0.0] * extra)
    out = np.empty(int(round(seconds / H)))
    f = 0.0
    for k in range(out.size):
        line.append(s.step(0.0, f + (1.0 if k == 0 else 0.0)))
        z1c = line.popleft()
        f = r.step(z1c)
        out[k] = z1c
    return out


def _rig(p1, actuator) -> DiscreteSS:
    """P1 A (demand z1c to force f), ZOH at the fine tick, from the blocks' polynomials."""
    tf = p1 * actuator
    return DiscreteSS.from_lti(control.tf(np.ravel(tf.num[0][0]), np.ravel(tf.den[0][0])), H, method="zoh",
                               inputs=("z1c",), outputs=("f",))


@pytest.mark.parametrize("system", ["1dof", "2dof"])
def test_delay_below_the_margin_settles_and_above_it_grows(system):
    if system == "1dof":
        diagram = one_dof_example()
        p = thesis.ONE_DOF_STABILITY
        numerical = SpringDamper(C=p["C"], K=p["K"]).discretise(H)
    else:
        diagram = two_dof_example(150.0)
        p = thesis.TWO_DOF_STABILITY
        numerical = ChassisSuspension(M1=p["M1"], C1=p["C1"], K1=p["K1"]).discretise(H)
    rig = _rig(diagram.substructures.P1, diagram.actuator)
    margin = delay_margin(sampled_loop(diagram, H)).margin
    growth = {}
    for fraction in (0.9, 1.1):
        z1c = _simulate(numerical, rig, int(round(fraction * margin / H)), 20.0)
        n = z1c.size
        # the envelope: the peak of the last 4 s against the peak of 4-8 s (after the kick's transient); the
        # 2-DOF loop's slowest mode decays at 0.75 1/s, so its crossing root moves slowly (measured ratios
        # 0.43 and 2.2; 1-DOF 3e-10 and 6e8)
        growth[fraction] = np.max(np.abs(z1c[4 * n // 5:])) / np.max(np.abs(z1c[n // 5:2 * n // 5]))
    assert growth[0.9] < 1.0 < growth[1.1], growth


# ----------------------------------------------------------------------------- maps
def test_c2_map_boundary_is_the_single_point_margin(tmp_path):
    from milsim import stability_maps

    step = 2.5e-4
    delays = np.arange(0.0, 0.06 + step / 2, step)
    m = stability_maps.c2_map(delays, c2_values=(20.0, 100.0, 150.0))
    for c2, boundary in zip(m.values, m.boundary()):
        single = delay_margin(two_dof_example(c2), delay=1e-3).margin
        # the first unstable grid delay lies within one grid step above the margin (0 for C2 = 20)
        assert single <= boundary < single + step + 1e-15, c2
    assert m.boundary()[0] == 0.0 and not m.stable[0].any()
    path = stability_maps.draw([m], tmp_path / "map.png", title="test")
    assert path.stat().st_size > 10_000


def test_n2_map_boundary_is_the_designs_margin():
    from milsim import stability_maps
    from milsim.hinf.problems import OneDOFDesign

    designs: dict = {}
    step = 5e-4
    m = stability_maps.n2_map(np.arange(0.0, 0.12, step), n2_values=(1.0,), starts=1, designs=designs)
    base = OneDOFDesign()
    single = delay_margin(MilDiagram(base.system.substructures(), base.actuator_tf(), designs[1.0]), delay=1e-3)
    assert single.margin > 0 and single.margin <= m.boundary()[0] < single.margin + step


# ----------------------------------------------------------------------------- the command
def test_cli_prints_the_delay_margins(tmp_path, capsys):
    from milsim import cli

    assert cli.main(["analyse", "stability", "--system", "2dof", "--delay-margin", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    d = two_dof_example(150.0)
    continuous, sampled = delay_margin(d, delay=1e-3), delay_margin(sampled_loop(d, 1e-3))
    assert f"{continuous.margin * 1e3:.4g}" in out and f"{sampled.margin * 1e3:.4g}" in out
    assert f"{continuous.frequency / (2 * math.pi):.4g}" in out
    # a sensor delay of 5 ticks comes off the sampled margin (5 ms, exactly: a pure delay)
    assert cli.main(["analyse", "stability", "--system", "2dof", "--delay-margin", "--sensor-delay", "5", "--out",
                     str(tmp_path)]) == 0
    assert f"{(sampled.margin - 5e-3) * 1e3:.4g}" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message, code", [
    (["--delay-margin", "--sensor-delay", "1.5"], "--sensor-delay must be a whole number of --tick 1 ms ticks", 2),
    (["--map", "C2", "--C2", "20"], "--C2 do(es) not apply to --map", 2),
])
def test_cli_errors_name_the_option(argv, message, code, tmp_path, capsys):
    from milsim import cli

    assert cli.main(["analyse", "stability", *argv, "--out", str(tmp_path)]) == code
    err = capsys.readouterr()
    assert message in err.err and "verdict" not in err.out


def test_cli_rejects_a_bad_tick(capsys):
    from milsim import cli

    with pytest.raises(SystemExit):
        cli.main(["analyse", "stability", "--delay-margin", "--tick", "0"])
    assert "argument --tick: must be a finite number > 0 ms" in capsys.readouterr().err


# ----------------------------------------------------------------------------- the chirp compare table
def test_chirp_table_margins_come_from_the_rigs_sampled_loop():
    from types import SimpleNamespace

    from milsim import compensators
    from milsim.experiments import ChirpConfig
    from milsim.experiments.chirp import delay_margins

    den = list(thesis.ARM_ACTUATOR_DEN)
    char = SimpleNamespace(identified_A={"num": [1.0], "den": den}, equivalent_mass=400.0)
    config = ChirpConfig(sensor_delay=2)
    names = ("none", "hinf-c3", "inverse-compensation", "adaptive-inverse-compensation", "ats")
    margins, source = delay_margins(config, names, char, {})
    assert source == "the rig's identified A(s)"
    assert margins["adaptive-inverse-compensation"] == margins["ats"] == "n/a (adaptive)"
    # 'none' is the chirp's 1-DOF loop (M = 400 kg, C = 4000 N s/m, K = 16000 N/m) sampled at 1 ms with its
    # two ticks of sensor delay: the sampled loop's margin less exactly those 2 ms (a pure delay)
    plain = delay_margin(sampled_loop(MilDiagram(OneDOF().substructures(), thesis.arm_actuator()), 1e-3)).margin
    assert margins["none"] == pytest.approx(1e3 * (plain - 2e-3), rel=1e-9)
    c3 = compensators.get("hinf-c3").discretise(1e-3)
    loop = sampled_loop(MilDiagram(OneDOF().substructures(), thesis.arm_actuator()), 1e-3, compensator=c3,
                        sensor_delay=2)
    assert margins["hinf-c3"] == pytest.approx(1e3 * delay_margin(loop).margin, rel=1e-12)
    assert all(isinstance(margins[n], float) and margins[n] > 0 for n in ("none", "hinf-c3", "inverse-compensation"))


def test_cli_discrete_and_adaptive_compensators(tmp_path, capsys):
    from milsim import cli, compensators

    # extrapolation has only a discrete block: the sampled loop's margin, no continuous analysis
    assert cli.main(["analyse", "stability", "--delay-margin", "--compensator", "extrapolation-1", "--out",
                     str(tmp_path)]) == 0
    out = capsys.readouterr().out
    block = compensators.get("extrapolation-1").discretise(1e-3)
    m = delay_margin(sampled_loop(one_dof_example(), 1e-3, compensator=block))
    assert "n/a (no continuous C(s))" in out and f"{m.margin * 1e3:.4g}" in out and "verdict" not in out
    assert cli.main(["analyse", "stability", "--delay-margin", "--compensator", "ats", "--out", str(tmp_path)]) == 0
    assert "n/a (adaptive)" in capsys.readouterr().out


@pytest.mark.slow
def test_a_compensators_margin_does_not_depend_on_the_runs_beside_it(tmp_path, characterised_arm):
    """`milsim run chirp` alone and in a set with identified-inverse (the one compensator that needs the
    identified A(s) for its own design) give hinf-rig the same delay margin, from the rig's identified A(s):
    once the single run used the thesis's (5.15) instead, 78.7 against 80.1 ms."""
    import json

    from milsim.cli import main

    # the session's calibration and Meq in the run's cache, without the A(s): as a rig characterised by an
    # experiment that does not identify it (calibration, equivalent-mass) leaves its entry
    out = characterised_arm.seed(tmp_path)
    entry = out / "characterisation" / f"{characterised_arm.characterisation.key}.json"
    data = json.loads(entry.read_text())
    data["identified_A"] = None
    entry.write_text(json.dumps(data))
    short = ["--duration", "0.5", "--out", str(out)]
    assert main(["run", "chirp", "--compensator", "hinf-rig", *short]) == 0
    alone = json.loads((out / "chirp" / "results.json").read_text())["results"]
    assert main(["run", "chirp", "--compare", "--compare-set", "hinf-rig,identified-inverse", *short]) in (0, 1)
    beside = json.loads((out / "chirp" / "results.json").read_text())["results"]
    assert alone["delay_margin_loop"].startswith("sampled at the tick, the rig's identified A(s)")
    assert beside["delay_margin_loop"] == alone["delay_margin_loop"]
    margin = alone["delay_margins_ms"]["hinf-rig"]
    assert isinstance(margin, float) and margin > 0
    assert beside["delay_margins_ms"]["hinf-rig"] == margin
