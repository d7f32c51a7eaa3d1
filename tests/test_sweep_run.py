"""Sweeps that run: each row equals the experiment run alone (``milsim run chirp``; the chirp experiment on a
rig whose model file is edited as text; the vRTHS benchmark's own trials), an aborted case among them;
resuming skips finished chunks; Ctrl-C keeps the finished chunks and exits 130; the Parquet metadata; the
progress bar. The runs are short (1.5 s chirps, 6 s of the El Centro record) to keep the suite fast."""

from __future__ import annotations

import importlib.metadata
import io
import json
import math
import re
import shutil
import subprocess
from pathlib import Path

import mujoco
import pyarrow.parquet as pq
import pytest

from milsim import cli, experiments, sweep
from milsim.progress import Progress
from milsim.sweep.spec import parse_spec


def keys_for(name):
    return sweep.override_keys(name, experiments.get)


def spec_of(data):
    return parse_spec(data, keys_for, sweep.EXPERIMENTS)


def runner_for(out: Path) -> sweep.DefaultRunner:
    return sweep.DefaultRunner(experiments.get, str(out / "cache"))


def seed_cache(characterised_arm, out: Path) -> None:
    """The session's characterisation of the nominal arm where the sweep's cases look for it."""
    characterised_arm.seed(out / "cache")


def without_wall(rows):
    """Rows without the wall time; NaN as its text so that equal rows compare equal."""
    return [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items() if k != "wall_time_s"}
            for r in rows]


def same(a, b) -> bool:
    """Equal, NaN equal to NaN (a JSON file holds a non-finite number as its text)."""
    if isinstance(b, str) and isinstance(a, float) and not math.isfinite(a):
        return str(a) == b
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


SHORT_CHIRP = {"duration": 1.5, "tail": 0.2, "seed": 3}


@pytest.mark.slow
def test_chirp_rows_equal_milsim_run_of_each_case(tmp_path, characterised_arm, capsys):
    """`milsim sweep` of two compensators (one aborts: a gain of 4 on z1d asks more than 80 % of the arm's
    stroke at 0.46 s; the inverse model, used before, is now stopped by the capacity interlock on its second
    tick, too short for metrics or a worst-case recording) gives, per case, exactly the status and metrics
    `milsim run chirp` of that case alone reports."""
    spec_file = tmp_path / "spec.toml"
    spec_file.write_text('experiment = "chirp"\nchunk = 1\n[fixed]\nduration = 1.5\ntail = 0.2\nseed = 3\n'
                         '[axes]\ncompensator = ["none", "num=4;den=1"]\n[record]\nworst = 1\nmetric = "rms_error_mm"\n')
    out = tmp_path / "sweep"
    seed_cache(characterised_arm, out)
    assert cli.main(["sweep", str(spec_file), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["compensator"] for r in rows] == ["none", "num=4;den=1"]
    assert rows[0]["completed"] and rows[0]["status"] == "completed"
    assert rows[1]["status"].startswith("aborted: ") and not rows[1]["completed"]
    for row in rows:
        name = row["compensator"]
        run_out = characterised_arm.seed(tmp_path / f"run-{name}")
        assert cli.main(["run", "chirp", "--compensator", name, "--duration", "1.5", "--tail", "0.2", "--seed", "3",
                         "--out", str(run_out)]) == (0 if row["completed"] else 1)  # 1: the test aborted
        alone = json.loads((run_out / "chirp" / "results.json").read_text())
        reported = alone["results"]["runs"][name]
        assert reported["status"] == row["status"]
        # a row holds the scalar metrics (the monitors' warnings, a list of texts, stay in results.json)
        metrics = {k: v for k, v in reported.items() if k not in ("status", "monitor_warnings")}
        assert metrics and all(same(row[k], v) for k, v in metrics.items()), name
        assert row["reference_mass_kg"] == alone["results"]["reference_mass_kg"]
    # the summary, the figures and the recordings of the worst case of each compensator
    assert re.search(r"^none\s+1\s+100\s", printed, re.M) and re.search(r"^num=4;den=1\s+1\s+0\s", printed, re.M)
    assert (out / "figures" / "distribution-rms-error-mm.png").is_file()
    from milsim.recording import read_scalars

    for index in (0, 1):
        traces = read_scalars(out / "recordings" / f"case-{index:06d}.rrd", ["signals/z1"])
        assert traces["signals/z1"].t.size > 100


def _edited_model(tmp_path: Path, beta: str, hand_mass: str) -> Path:
    """The arm's model folder copied with the valve's beta and the hand's mass edited as text."""
    from milsim.models import ARM_SCENE_XML

    folder = tmp_path / "edited"
    shutil.copytree(Path(ARM_SCENE_XML).parent, folder)
    arm = folder / "arm.xml"
    text = arm.read_text()
    text, n1 = re.subn(r'(<config key="beta" value=")[^"]*(")', rf"\g<1>{beta}\g<2>", text)
    text, n2 = re.subn(r'(<body name="hand_link"[^>]*>\s*<inertial[^>]*mass=")[^"]*(")', rf"\g<1>{hand_mass}\g<2>", text)
    assert n1 == 1 and n2 == 1
    arm.write_text(text)
    return folder / Path(ARM_SCENE_XML).name


@pytest.mark.slow
def test_perturbed_rig_row_equals_the_experiment_on_an_edited_model(tmp_path, monkeypatch):
    """A case with rig keys (bulk modulus, payload) equals the chirp experiment's own run() on a model whose
    XML was edited by hand: the overrides reach the rig, and the rig is characterised again (its Meq moves
    with the payload)."""
    from milsim.arm_rig import rig_config
    from milsim.recording import Recording

    beta, mass = 1.15e9, 1.25
    spec = spec_of({"experiment": "chirp", "fixed": {**SHORT_CHIRP, "compensator": "lowpass-inverse",
                                                     "plugin.beta": beta, "body.hand_link.mass": mass}})
    out = tmp_path / "sweep"
    row, = sweep.run_sweep(spec, out, runner_for(out), metrics=sweep.ADAPTERS["chirp"].metrics).rows
    assert row["status"] == "completed"

    model = _edited_model(tmp_path, repr(beta), repr(mass))
    chirp = experiments.get("chirp")
    monkeypatch.setattr(chirp, "rig_config", lambda **kw: rig_config(**kw).with_(model=model))
    config = {**chirp.default_config(), **SHORT_CHIRP, "compensator": "lowpass-inverse"}
    with Recording(tmp_path / "alone" / "chirp" / "chirp.rrd") as recording:
        result = chirp.run(config, recording)
    alone = result.results["runs"]["lowpass-inverse"]
    assert all(same(row[k], v) for k, v in alone.items() if k != "status")
    assert row["reference_mass_kg"] == result.results["reference_mass_kg"]
    # heavier payload at the hand: a larger measured equivalent mass than the nominal rig's 399.9 kg (README)
    assert row["reference_mass_kg"] > 401.0


@pytest.mark.slow
def test_rths_rows_equal_the_benchmark_trials(tmp_path):
    """The vRTHS rows of trials 0..2 equal `rths.run_benchmark`'s nominal and perturbed trials (J1-J9 exactly)."""
    from milsim import rths

    spec = spec_of({"experiment": "rths-benchmark", "chunk": 2, "fixed": {"duration": 6.0},
                    "axes": {"trial": {"range": [0, 3]}, "controller": ["sample"]}})
    out = tmp_path / "sweep"
    rows = sweep.run_sweep(spec, out, runner_for(out), metrics=sweep.ADAPTERS["rths-benchmark"].metrics).rows
    module = experiments.get("rths-benchmark")
    config = {**module.default_config(), "duration": 6.0, "controller": "sample"}
    factories = module.controller_factories(config)
    sim = rths.SimulationConfig(duration=6.0, seed=int(config["noise_seed"]))
    bench = rths.run_benchmark(factories, trials=2, seed=int(config["seed"]), config=sim)
    label, = factories
    expected = [bench.nominal[label], *bench.trials[label]]
    assert [r["trial"] for r in rows] == [0, 1, 2]
    for row, crit in zip(rows, expected):
        assert row["status"] == "completed" and row["controller_label"] == label
        assert {k: row[k] for k in crit.as_dict()} == crit.as_dict()


def _rths_spec(**extra):
    return spec_of({"experiment": "rths-benchmark", "chunk": 2, "fixed": {"duration": 4.0, **extra},
                    "axes": {"trial": {"range": [0, 4]}, "controller": ["pi"]}})


@pytest.mark.slow
def test_resume_skips_finished_chunks_and_refuses_another_spec(tmp_path):
    spec = _rths_spec()
    out = tmp_path / "sweep"
    first = sweep.run_sweep(spec, out, runner_for(out))
    assert (first.ran, first.skipped, first.chunks_run) == (4, 0, 2)
    chunks = sorted((out / "chunks").glob("*.parquet"))
    assert [c.name for c in chunks] == ["cases-000000-000001.parquet", "cases-000002-000003.parquet"]
    # nothing to do on a rerun, whatever the chunk size
    again = sweep.run_sweep(spec.with_chunk(3), out, runner_for(out))
    assert (again.ran, again.skipped) == (0, 4)
    # a lost chunk is run again, and only it
    chunks[1].unlink()
    resumed = sweep.run_sweep(spec, out, runner_for(out))
    assert (resumed.ran, resumed.skipped, resumed.chunks_run) == (2, 2, 1)
    assert without_wall(resumed.rows) == without_wall(first.rows)
    # chunking does not change the rows
    other = tmp_path / "chunk1"
    assert without_wall(sweep.run_sweep(spec.with_chunk(1), other, runner_for(other)).rows) == without_wall(first.rows)
    with pytest.raises(sweep.SweepFolderError, match=r"sweep holds another sweep \(spec hash [0-9a-f]{16}, this spec "
                                                     r"[0-9a-f]{16}\): give another --out"):
        sweep.run_sweep(_rths_spec(noise_seed=5), out, runner_for(out))


class _InterruptOnSecondChunk:
    def __init__(self, inner):
        self.inner, self.calls = inner, 0

    def run_chunk(self, spec, cases):
        self.calls += 1
        if self.calls == 2:
            raise KeyboardInterrupt
        return self.inner.run_chunk(spec, cases)


def test_ctrl_c_keeps_finished_chunks_and_exits_130(tmp_path, monkeypatch, capsys):
    spec = _rths_spec()
    out = tmp_path / "sweep"
    with pytest.raises(sweep.SweepInterrupted, match=r"interrupted: 2 of 4 cases are on disk in .*; rerun the same"):
        sweep.run_sweep(spec, out, _InterruptOnSecondChunk(runner_for(out)))
    assert len(list((out / "chunks").glob("*.parquet"))) == 1
    assert not (out / "results.parquet").exists()

    spec_file = tmp_path / "spec.toml"
    spec_file.write_text('experiment = "rths-benchmark"\nchunk = 2\n[fixed]\nduration = 4.0\n'
                         '[axes]\ntrial = { range = [0, 4] }\ncontroller = ["pi"]\n')
    calls = []
    original = sweep.DefaultRunner.run_chunk

    def interrupt_second(self, spec, cases):
        calls.append(cases)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return original(self, spec, cases)

    monkeypatch.setattr(sweep.DefaultRunner, "run_chunk", interrupt_second)
    fresh = tmp_path / "cli"
    # the patch is on the case-by-case runner, so the command is told to use it (its default is "auto")
    assert cli.main(["sweep", str(spec_file), "--out", str(fresh), "--no-figures", "--runner", "default"]) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("milsim sweep: interrupted: 2 of 4 cases are on disk")
    assert len(list((fresh / "chunks").glob("*.parquet"))) == 1


def test_parquet_metadata_holds_spec_and_provenance(tmp_path):
    spec = _rths_spec()
    out = tmp_path / "sweep"
    result = sweep.run_sweep(spec, out, runner_for(out))
    meta = pq.read_schema(result.path).metadata
    stored = json.loads(meta[b"milsim.spec"])
    assert sweep.SweepSpec.from_dict(stored).hash == spec.hash == meta[b"milsim.spec_hash"].decode()
    prov = json.loads(meta[b"milsim.provenance"])
    assert prov["milsim"] == importlib.metadata.version("milsim")
    assert prov["mujoco"] == mujoco.__version__
    root = Path(__file__).resolve().parents[1]
    head = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True)
    if head.returncode == 0:
        assert prov["git_revision"].split("-")[0] == head.stdout.strip()
    # one row per case, sorted; every value a scalar (rows only: no traces are kept)
    rows = pq.read_table(result.path).to_pylist()
    assert [r["case"] for r in rows] == list(range(spec.cases))
    assert all(isinstance(v, (bool, int, float, str, type(None))) for r in rows for v in r.values())
    assert all(r["wall_time_s"] > 0 for r in rows)
    # no temporary file is left beside the results
    assert not list(out.rglob("*.tmp"))


def test_rejected_case_is_a_row():
    """A draw outside a key's range (a normal distribution's tail) is a rejected case, not an error."""
    adapter = sweep.adapter("chirp", experiments.get)
    outcome = adapter.run({"plugin.beta": -1.0})
    assert not outcome.completed
    from milsim.plugin import RANGES

    assert outcome.status == f"rejected: plugin.beta = -1.0 is outside its range: {RANGES['beta']}"


def test_progress_bar_with_eta_on_a_terminal_only():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    tty = Terminal()
    progress = Progress(10, "sweep chirp", stream=tty, start=4)
    progress.advance(2)
    progress.close()
    line = tty.getvalue()
    assert "sweep chirp: [" in line and "6/10" in line and "ETA" in line
    assert progress.eta() < float("inf")
    quiet = io.StringIO()
    with Progress(3, "x", stream=quiet) as p:
        p.advance()
    assert quiet.getvalue() == ""


def test_sweep_command_imports_nothing_heavy():
    """`milsim --help` stays fast: the sweep command imports its machinery only when it runs."""
    code = ("import sys, milsim.commands.sweep; "
            "heavy = [m for m in ('milsim.sweep', 'pyarrow', 'dask', 'matplotlib') if m in sys.modules]; "
            "print(heavy)")
    out = subprocess.run([sys_executable(), "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


def sys_executable() -> str:
    import sys

    return sys.executable


def test_keys_listing(capsys):
    assert cli.main(["sweep", "--keys", "chirp"]) == 0
    listing = capsys.readouterr().out
    from milsim.plugin import RANGES

    assert re.search(r"^\s+plugin\.beta\s+plugin\s+1000000000\.0\s+-\s+" + re.escape(RANGES["beta"]) + "$", listing, re.M)
    assert re.search(r"^\s+body\.hand_link\.mass\s+body\s+1\.039\s+kg\s", listing, re.M)


def test_worst_cases_put_aborted_runs_first():
    """A run stopped before its metrics (NaN) is the worst of its group; a rejected case is never recorded."""
    from milsim.sweep.summary import select_cases

    nan = float("nan")
    rows = [{"case": 0, "compensator": "a", "rms": 1.0, "status": "completed"},
            {"case": 1, "compensator": "a", "rms": nan, "status": "aborted: actuator capacity"},
            {"case": 2, "compensator": "a", "rms": 3.0, "status": "completed"},
            {"case": 3, "compensator": "b", "rms": nan, "status": "rejected: unstable"},
            {"case": 4, "compensator": "b", "rms": 0.5, "status": "completed"}]
    assert select_cases(rows, "compensator", "rms", 1) == [1, 4]
    assert select_cases(rows, "compensator", "rms", 2) == [1, 2, 4]
    assert select_cases(rows, "compensator", "rms", 0, cases=[3]) == [3]


def test_a_recorded_rerun_is_the_sweeps_row_within_1e_12():
    # issue 13: a case equals its run alone bit for bit or within 1e-12 relative; the vRTHS rows' NRMS errors
    # (one pass of sums) lie 1.6e-14 from the rerun's (numpy's std) on examples/rths-perturbed.toml's case 44
    from milsim.commands.sweep import _same_row

    row = {"case": 44, "status": "completed", "J2": 11.139029156670581, "J1_subsample": math.nan, "wall_time_s": 1.0}
    rerun = dict(row, J2=11.13902915667063, wall_time_s=9.0)
    assert _same_row(rerun, row)
    assert not _same_row(dict(rerun, J2=11.139029156670581 * (1 + 1e-9)), row)
    assert not _same_row(dict(rerun, J2=math.nan), row)
    assert not _same_row(dict(rerun, status="actuator capacity exceeded"), row)
    assert not _same_row(rerun, None)
