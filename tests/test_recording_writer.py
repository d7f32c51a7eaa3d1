"""Recordings written from a process of their own (milsim.recording: the writer server).

A recording's Rerun work runs in a writer server beside the process that records. These tests check that
this changes nothing in the file: a chirp's recording holds the same entities, components, traces (bit for
bit) and documents as one written by Rerun in the recording's own process, which is the path a live
viewer's recording takes. They also check that the writer loses nothing and hides no failure. A recording
whose process is killed, or that is hit by a terminal's Ctrl-C, keeps every sample it sent. A send the writer
cannot carry out is raised when the recording closes, and the sends after it are kept. A writer server that
died is replaced, and the recording it was writing reports this instead of passing for complete; one that
cannot start leaves the recording written from its own process, whole."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from milsim.experiments import chirp
from milsim.recording import Recording, ViewerOptions, application_id, read_entities, read_scalars
from milsim.rerun_writer import WriterServer
from test_recording import chunks


def _documents(path):
    """Entity -> the text of its static TextDocument (the run's summary and notes)."""
    out = {}
    for chunk in chunks(path):
        if not chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            if name.endswith("TextDocument:text"):
                out[chunk.entity_path] = batch.column(name).to_pylist()[-1]
    return out


def test_a_recording_written_from_its_own_process_holds_what_one_written_here_holds(tmp_path, characterised_arm):
    out = characterised_arm.seed(tmp_path)
    config = {**chirp.default_config(), "duration": 2.0}
    paths = {}
    for process in (True, False):
        path = paths[process] = out / "chirp" / f"chirp-{process}.rrd"
        with Recording(path, application_id=application_id("chirp"), blueprint=chirp.blueprint(config),
                       recording_id="same", process=process) as recording:
            assert recording.out_of_process is process
            chirp.run(config, recording)
        assert (recording.writer_cpu_s is not None) is process
    ours, rerun_here = (read_entities(paths[p]) for p in (True, False))
    assert {e: sorted(c) for e, c in ours.items()} == {e: sorted(c) for e, c in rerun_here.items()}
    traces, reference = read_scalars(paths[True]), read_scalars(paths[False])
    assert sorted(traces) == sorted(reference) and len(traces) > 10
    for entity, trace in reference.items():
        np.testing.assert_array_equal(traces[entity].t, trace.t, err_msg=entity)
        np.testing.assert_array_equal(traces[entity].values, trace.values, err_msg=entity)
    assert _documents(paths[True]) == _documents(paths[False]) != {}


def _run_script(tmp_path, body: str, **kwargs) -> subprocess.CompletedProcess:
    script = tmp_path / "script.py"
    script.write_text(textwrap.dedent("""
        import os, signal, sys
        import numpy as np
        from milsim.recording import Recording
        t = np.arange(1000) * 1e-3
        """) + textwrap.dedent(body))
    return subprocess.run([sys.executable, str(script), str(tmp_path / "r.rrd")], capture_output=True, text=True,
                          timeout=120, **kwargs)


def _wait_for_traces(path, count: int, timeout: float = 60.0) -> dict:
    """The recording's traces once ``count`` are readable (a writer finishes the file after its process
    is gone, on its own time)."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            traces = read_scalars(path)
            if len(traces) >= count:
                return traces
        except Exception:  # noqa: BLE001 - not written yet
            if time.monotonic() > deadline:
                raise
        if time.monotonic() > deadline:
            return traces
        time.sleep(0.2)


def test_a_recording_whose_process_is_killed_keeps_what_it_sent(tmp_path):
    run = _run_script(tmp_path, """
        recording = Recording(sys.argv[1])
        for k in range(3):
            recording.append_scalars(f"signals/s{k}", t, np.sin(t * (k + 1)))
        recording.flush()  # handed to the writer: from here on the writer has it
        os.kill(os.getpid(), signal.SIGKILL)  # no close, no flush, no interpreter teardown
        """)
    assert run.returncode == -signal.SIGKILL, run.stderr
    traces = _wait_for_traces(tmp_path / "r.rrd", 3)
    t = np.arange(1000) * 1e-3
    assert sorted(traces) == ["signals/s0", "signals/s1", "signals/s2"]
    for k in range(3):
        np.testing.assert_array_equal(traces[f"signals/s{k}"].values, np.sin(t * (k + 1)))


def test_a_terminals_ctrl_c_does_not_stop_the_writer(tmp_path):
    # the script's own process group, as a terminal's foreground job: Ctrl-C reaches every process in it
    run = _run_script(tmp_path, """
        recording = Recording(sys.argv[1])
        recording.append_scalars("signals/before", t, t)
        recording.flush()
        try:
            os.killpg(os.getpgid(0), signal.SIGINT)
            import time
            time.sleep(1.0)
        except KeyboardInterrupt:  # the experiment decides what Ctrl-C means: here, record on
            pass
        recording.append_scalars("signals/after", t, 2 * t)
        recording.close()
        print("closed")
        """, start_new_session=True)
    assert run.returncode == 0 and "closed" in run.stdout, run.stderr
    traces = read_scalars(tmp_path / "r.rrd")
    t = np.arange(1000) * 1e-3
    np.testing.assert_array_equal(traces["signals/before"].values, t)
    np.testing.assert_array_equal(traces["signals/after"].values, 2 * t)


def test_a_send_the_writer_cannot_carry_out_is_raised_at_close_and_the_rest_is_kept(tmp_path):
    t = np.arange(100) * 1e-3
    recording = Recording(tmp_path / "r.rrd")
    recording.append_scalars("signals/first", t, t)
    recording.static("not/an/archetype", 3.5)  # Rerun logs archetypes and component batches, not a float
    recording.append_scalars("signals/after", t, -t)
    with pytest.raises(RuntimeError, match=r"static\('not/an/archetype'\)"):
        recording.close()
    traces = read_scalars(tmp_path / "r.rrd")
    np.testing.assert_array_equal(traces["signals/first"].values, t)
    np.testing.assert_array_equal(traces["signals/after"].values, -t)


def test_bad_sends_are_refused_at_the_call_naming_the_entity(tmp_path):
    with Recording(tmp_path / "r.rrd") as recording:
        with pytest.raises(ValueError, match="signals/z1: times and values must be 1-D of one length"):
            recording.append_scalars("signals/z1", np.arange(3) * 1e-3, np.zeros(4))
        with pytest.raises(ValueError, match="process=True: a recording streamed to a live viewer"):
            Recording(tmp_path / "live.rrd", viewer=ViewerOptions(connect="rerun+http://127.0.0.1:1/proxy"),
                      process=True)


def test_a_writer_server_that_died_is_replaced_and_its_recording_says_so(tmp_path):
    t = np.arange(100) * 1e-3
    open_one = Recording(tmp_path / "lost.rrd")
    open_one.append_scalars("signals/z1", t, t)
    open_one.flush()  # with its writer (before that, a recording whose writer never answered is written here)
    server = WriterServer._current.process
    os.kill(server.pid, signal.SIGKILL)
    server.wait(timeout=30)
    with pytest.raises(RuntimeError, match="ended without finishing it"):
        open_one.close()
    with Recording(tmp_path / "next.rrd") as recording:
        recording.append_scalars("signals/z1", t, 3 * t)
    assert WriterServer._current.process.pid != server.pid
    np.testing.assert_array_equal(read_scalars(tmp_path / "next.rrd")["signals/z1"].values, 3 * t)


def test_a_writer_server_that_cannot_start_leaves_the_recording_written_here(tmp_path, monkeypatch, capsys):
    # a server whose interpreter cannot import milsim: it ends without answering, and nothing is lost
    import milsim.rerun_writer as rerun_writer

    monkeypatch.setattr(rerun_writer.WriterServer, "_current", None)
    real_popen = subprocess.Popen

    def broken_interpreter(args, **kwargs):
        return real_popen([args[0], "-c", "raise SystemExit(1)", *args[3:]], **kwargs)

    monkeypatch.setattr(subprocess, "Popen", broken_interpreter)
    t = np.arange(100) * 1e-3
    with Recording(tmp_path / "r.rrd") as recording:
        recording.append_scalars("signals/z1", t, 5 * t)
        recording.flush()
    assert "could not start" in capsys.readouterr().err
    np.testing.assert_array_equal(read_scalars(tmp_path / "r.rrd")["signals/z1"].values, 5 * t)
    monkeypatch.undo()  # the working server again, for the tests after this one


def test_a_relative_path_is_this_processs_not_the_servers(tmp_path, monkeypatch):
    with Recording(tmp_path / "first.rrd"):  # the server is up, in the folder it started in
        pass
    monkeypatch.chdir(tmp_path)
    t = np.arange(10) * 1e-3
    with Recording("relative.rrd") as recording:
        recording.append_scalars("signals/z1", t, t)
    np.testing.assert_array_equal(read_scalars(tmp_path / "relative.rrd")["signals/z1"].values, t)


def test_a_recording_with_a_layout_and_no_data_reads_back_empty(tmp_path):
    # a run interrupted before its loop: the file holds its layout only
    with Recording(tmp_path / "r.rrd", blueprint=chirp.blueprint(chirp.default_config())):
        pass
    assert read_scalars(tmp_path / "r.rrd") == {} and read_entities(tmp_path / "r.rrd") == {}
