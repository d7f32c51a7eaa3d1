"""Rerun recordings of experiments: buffered traces sent as columns, saved to .rrd files, viewed live.

Logging one sample at a time (``rr.log``) costs about 40 us, ten times a physics step, so the loop
buffers its traces in numpy arrays and :class:`Recording` sends each trace once with
``rr.send_columns`` (about 0.2 us a sample). Entity paths are hierarchical: ``signals/z1``,
``signals/u``; a compare run puts each compensator under its own branch (``<name>/signals/z1``).
Styles (names with units, colours, line thinning) are logged once as static data, and every recording
carries a blueprint built in code (:mod:`milsim.layouts`); an experiment that learns something the layout
should show (which runs failed, the y-range of the completed ones) sends a refined one after its runs.

Identity: every recording has a fresh recording id (a UUID), so two .rrd files opened together stay two
recordings, and an application id naming the experiment (``milsim-chirp``), so that each experiment keeps
its own layout in the viewer.

Line thinning: Rerun draws a long series with min-max-average aggregation by default, which turns the 110 N,
100 Hz load-cell noise into a flat line and a bang-bang drive u = +-1 into a line at 0. The traces named in
:data:`UNTHINNED` are logged with aggregation off, or min-max (the envelope: the noise n, drawn translucent
under the force f, is one band then, not thousands of overlapping translucent lines that add up to opaque).

Live viewing (Rerun's script conventions, beside the .rrd file): :func:`add_viewer_args` adds ``--spawn``,
``--connect [URL]`` and ``--serve-web`` to a parser, :func:`viewer_options` reads them, and a
:class:`Recording` made with them streams to the viewer as well as to its file.

Cost: a recording is written from a process of its own, the writer server of :mod:`milsim.rerun_writer`,
so that Rerun's per-row work runs on the machine's other core while the loop runs, rather than on the loop's
thread. A live viewer's recording is written from this process (``process=False``). So that the work
overlaps the run instead of being waited for at the end, the experiments stream the loop's own traces, z1_ref
and e while the loop runs (:class:`milsim.arm_run.TraceStream`, in 8 s blocks: :meth:`append_scalars` after
:meth:`series_style`), send what is computed after the loop before the work that does not need the recording
(the delay margins), and send the final layout as soon as it is known (``send_blueprint(..., final=True)``);
:meth:`close` then only waits for the last of it. ``milsim bench --only chirp`` measures what the recording
adds to the experiment's run (``recording_over_loop``), and the CPU time it costs in each process.

Recordings are read back with :func:`read_scalars` and :func:`read_entities` (tests, post-processing).
"""

from __future__ import annotations

import math
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

# TIMELINE and TABLE_TIMELINE are this module's names for the layouts and readers too
from milsim.rerun_writer import (TABLE_TIMELINE, TIMELINE, ProcessWriter, Writer, prepare_writers,  # noqa: F401
                                 writers_possible)

__all__ = ["Recording", "read_scalars", "read_entities", "TIMELINE", "color", "UNTHINNED", "ViewerOptions",
           "add_viewer_args", "viewer_options", "prepare_writers", "writers_possible", "summary_markdown",
           "markdown_table", "application_id", "signal_color"]

#: Series colours, distinct for 20 series on the viewer's dark background (a maximum-contrast palette, with
#: its darkest entries left out: navy and maroon vanish on the dark background).
_PALETTE = [
    (0, 130, 200), (245, 130, 48), (60, 180, 75), (230, 25, 75), (145, 100, 220), (70, 240, 240),
    (240, 50, 230), (255, 225, 25), (170, 110, 40), (250, 190, 212), (0, 160, 150), (210, 245, 60),
    (220, 190, 255), (255, 250, 200), (170, 255, 195), (160, 160, 0), (255, 215, 180), (128, 128, 128),
    (200, 60, 60), (100, 160, 255),
]
#: The ideal reference and the input, drawn beside the traces of the runs.
REFERENCE_COLOR = (235, 235, 235)
INPUT_COLOR = (150, 150, 150)
#: Saturation limits and other constant lines.
LIMIT_COLOR = (200, 80, 80)

#: Traces whose fast content matters, and their line aggregation (module docstring): the valve drive, the
#: load-cell force and the compensated demand unthinned, the noise as its min-max envelope.
UNTHINNED = {"u": "off", "u_raw": "off", "f": "off", "f_raw": "off", "z1c": "off", "spool": "off", "n": "minmax"}

#: How long [s] closing a recording waits for a live viewer (spawned or connected) to take the data.
LIVE_FLUSH_TIMEOUT = 10.0
#: Rerun's default gRPC port (spawned viewer, served recording) and web-viewer port.
GRPC_PORT = 9876
WEB_PORT = 9090


def color(index: int) -> tuple[int, int, int]:
    """A distinct colour for series number ``index`` (20 before they repeat)."""
    return _PALETTE[index % len(_PALETTE)]


#: Each signal's colour in a single run's views: the pairs drawn together (z1 and z1_ref, z1c and z1d, f and
#: n, P1 and P2) far apart in hue; the noise n translucent, so that the force f shows through its band.
_SIGNAL_COLORS = {
    "z1": (0, 130, 200), "z1_ref": REFERENCE_COLOR, "z0": INPUT_COLOR, "e": (245, 130, 48),
    "z1c": (230, 25, 75), "z1d": (70, 240, 240), "f": (0, 130, 200), "n": (245, 130, 48, 110),
    "u": (60, 180, 75), "P1": (230, 25, 75), "P2": (0, 130, 200), "z2": (145, 100, 220), "z2_ref": REFERENCE_COLOR,
    "v": (255, 225, 25),
}


def signal_color(name: str) -> tuple[int, ...]:
    """The colour of signal ``name`` in a single run (a palette colour for signals without their own)."""
    return _SIGNAL_COLORS.get(name, _PALETTE[sum(map(ord, name)) % len(_PALETTE)])


def application_id(experiment: str) -> str:
    """The Rerun application id of an experiment's recordings: ``milsim-<experiment>``."""
    return f"milsim-{experiment}"


# ---------------------------------------------------------------------- live viewing
@dataclass(frozen=True)
class ViewerOptions:
    """Where a recording is streamed live besides its file (all on 127.0.0.1).

    Parameters
    ----------
    spawn : bool
        Start a native viewer and stream to it.
    connect : str or None
        Stream to a running viewer at this gRPC URL (``rerun+http://127.0.0.1:9876/proxy``).
    serve_web : bool
        Host a gRPC server and a web viewer connected to it; the process keeps serving after the run
        until Ctrl-C (:meth:`Recording.linger`).
    grpc_port, web_port : int
        Ports of the spawned viewer or the served recording, and of the web viewer.
    """

    spawn: bool = False
    connect: str | None = None
    serve_web: bool = False
    grpc_port: int = GRPC_PORT
    web_port: int = WEB_PORT

    def __post_init__(self):
        if sum([bool(self.spawn), self.connect is not None, bool(self.serve_web)]) > 1:
            raise ValueError("choose one of --spawn, --connect and --serve-web")
        for name in ("grpc_port", "web_port"):
            port = getattr(self, name)
            if int(port) != port or not 0 < port < 65536:
                raise ValueError(f"{name} must be an integer port in 1..65535, got {port!r}")
        if self.connect is not None and not self.connect.startswith(("rerun://", "rerun+http://", "rerun+https://")):
            raise ValueError(f"--connect takes a rerun+http://HOST:PORT/proxy url, got {self.connect!r}")

    @property
    def live(self) -> bool:
        return bool(self.spawn or self.connect is not None or self.serve_web)


def add_viewer_args(parser) -> None:
    """Add ``--spawn``, ``--connect [URL]``, ``--serve-web`` and their ports to an argparse parser.

    The names follow Rerun's ``rr.script_add_args`` (``--connect``, ``--url``, ``--serve``), except that the
    .rrd file is always written: these options add a live viewer beside it.
    """
    group = parser.add_argument_group("live viewer (besides the .rrd file)")
    group.add_argument("--spawn", action="store_true", help="start a Rerun viewer and stream the run to it")
    group.add_argument("--connect", nargs="?", const=f"rerun+http://127.0.0.1:{GRPC_PORT}/proxy", default=None,
                       metavar="URL", help="stream to a running viewer (default rerun+http://127.0.0.1:9876/proxy)")
    group.add_argument("--serve-web", action="store_true",
                       help="serve the run to a web viewer on 127.0.0.1 (kept up until Ctrl-C)")
    group.add_argument("--grpc-port", type=int, default=GRPC_PORT, help=f"gRPC port (default {GRPC_PORT})")
    group.add_argument("--web-port", type=int, default=WEB_PORT, help=f"web viewer port (default {WEB_PORT})")


def viewer_options(args) -> ViewerOptions:
    """The :class:`ViewerOptions` of parsed arguments (see :func:`add_viewer_args`; absent ones are off)."""
    return ViewerOptions(spawn=bool(getattr(args, "spawn", False)), connect=getattr(args, "connect", None),
                         serve_web=bool(getattr(args, "serve_web", False)),
                         grpc_port=getattr(args, "grpc_port", GRPC_PORT), web_port=getattr(args, "web_port", WEB_PORT))


def _port_open(port: int) -> bool:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(0.2)
        return sock.connect_ex(("127.0.0.1", port)) == 0


def _spawn_viewer(port: int, timeout: float = 15.0) -> None:
    """Start a native Rerun viewer listening on 127.0.0.1:``port`` (as ``rr.spawn``, which listens on every
    interface), detached, unless one listens there already; wait until it accepts connections."""
    import shutil
    import subprocess
    import sys

    if _port_open(port):
        return
    exe = shutil.which("rerun")
    command = [exe] if exe else [sys.executable, "-m", "rerun"]
    subprocess.Popen([*command, "--bind", "127.0.0.1", "--port", str(port), "--hide-welcome-screen"],
                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     start_new_session=True)
    deadline = time.monotonic() + timeout
    while not _port_open(port):
        if time.monotonic() > deadline:
            raise ValueError(f"--spawn: no Rerun viewer came up on 127.0.0.1:{port} within {timeout:g} s")
        time.sleep(0.1)


# ---------------------------------------------------------------------- the recording
class Recording:
    """A Rerun recording written to ``path`` (.rrd), and optionally streamed to a live viewer.

    Parameters
    ----------
    path : str or Path
        Output file; its folder is created.
    application_id : str
        Rerun application id, naming the experiment (``milsim-chirp``, :func:`application_id`).
    recording_id : str, optional
        Recording id; default a fresh UUID, so that no two recordings merge when opened together.
    blueprint : rerun.blueprint.Blueprint, optional
        Default viewer layout stored in the file (refined later with :meth:`send_blueprint`).
    viewer : ViewerOptions, optional
        A live viewer to stream to as well.
    process : bool, optional
        Write the file from a process of its own (module docstring, "Cost"). Default: yes unless a live
        viewer is on (its streams stay in this process) or the platform cannot pass a connection to another
        process (:func:`writers_possible`); False writes from this process, as a live recording does.
    """

    def __init__(self, path: str | Path, *, application_id: str = "milsim", recording_id: str | None = None,
                 blueprint: rrb.Blueprint | None = None, viewer: ViewerOptions | None = None,
                 process: bool | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.application_id = application_id
        self.recording_id = str(recording_id) if recording_id is not None else str(uuid.uuid4())
        self.viewer = viewer or ViewerOptions()
        #: the last blueprint given to the recording (the one a viewer opens it with)
        self.blueprint = blueprint
        self.web_url: str | None = None
        if process and self.viewer.live:
            raise ValueError("process=True: a recording streamed to a live viewer is written from this process")
        if process and not writers_possible():
            raise ValueError("process=True: this platform cannot hand a recording to a writer process")
        self.out_of_process = (not self.viewer.live and writers_possible()) if process is None else bool(process)
        self.stream: rr.RecordingStream | None = None
        if self.out_of_process:
            self._writer = ProcessWriter(self.path, application_id, self.recording_id)
            # the layout goes into the file when the recording closes, once however often it is refined
            self._pending_blueprint = blueprint is not None
        else:
            self.stream = rr.RecordingStream(application_id, recording_id=self.recording_id, send_properties=False)
            if not self.viewer.live:
                self.stream.save(str(self.path))
                self._pending_blueprint = blueprint is not None
            else:
                # a live viewer shows the layout from the start
                rr.set_sinks(rr.FileSink(str(self.path)), self._live_sink(), default_blueprint=blueprint,
                             recording=self.stream)
                self._pending_blueprint = False
            self._writer = Writer(self.stream)
        self._closed = False
        self._layout_thread: threading.Thread | None = None
        self._layout_error: BaseException | None = None

    @property
    def writer_cpu_s(self) -> float | None:
        """The CPU time [s] of the writer process, once the recording is closed (None when written here)."""
        return getattr(self._writer, "cpu_s", None)

    def _live_sink(self):
        v = self.viewer
        if v.spawn:
            _spawn_viewer(v.grpc_port)
            return rr.GrpcSink(f"rerun+http://127.0.0.1:{v.grpc_port}/proxy")
        if v.connect is not None:
            return rr.GrpcSink(v.connect)
        sink = rr.GrpcServerSink(bind_ip="127.0.0.1", port=v.grpc_port)
        rr.serve_web_viewer(web_port=v.web_port, open_browser=False, connect_to=sink.uri)
        self.web_url = f"http://127.0.0.1:{v.web_port}/?url={sink.uri}"
        print(f"serving the recording to the web viewer at {self.web_url}")
        return sink

    # ------------------------------------------------------------------ layout
    def send_blueprint(self, blueprint: rrb.Blueprint, *, final: bool = False) -> None:
        """Replace the recording's layout (made active and default): at once in a live viewer, in the file
        when the recording closes.

        ``final``: the experiment will not refine it again, so it goes into the file now: to the writer
        process, or, written here, on a thread of its own (serialising a layout is mostly Rerun's waits on
        its threads, which then overlap the experiment's remaining work, e.g. the delay margins); :meth:`close`
        waits for it. A layout sent after it still replaces it (the last one sent is the active and default
        one)."""
        self.blueprint = blueprint
        if self.viewer.live:
            self._writer.blueprint(blueprint)
        elif final and self.out_of_process:
            self._pending_blueprint = False
            self._writer.blueprint(blueprint)
        elif final:
            self._join_layout()
            self._pending_blueprint = False
            self._layout_thread = threading.Thread(target=self._send_layout, args=(blueprint,),
                                                   name="milsim-layout", daemon=True)
            self._layout_thread.start()
        else:
            self._pending_blueprint = True

    def _send_layout(self, blueprint: rrb.Blueprint) -> None:
        try:
            self._writer.blueprint(blueprint)
        except BaseException as exc:  # noqa: BLE001 - raised again by close, on the caller's thread
            self._layout_error = exc

    def _join_layout(self) -> None:
        thread, self._layout_thread = self._layout_thread, None
        if thread is not None:
            thread.join()
        error, self._layout_error = self._layout_error, None
        if error is not None:
            raise error

    # ------------------------------------------------------------------ data
    def scalars(self, entity: str, t: np.ndarray, values: np.ndarray, *, label: str | None = None,
                series_color: Sequence[int] | None = None, thinning: bool | None = None,
                width: float | None = None) -> None:
        """Send one scalar trace as columns, with its style as static data.

        ``label`` should carry the unit, e.g. ``"z1 (mm)"``. ``thinning`` False draws every sample; by default
        the traces in :data:`UNTHINNED` get their aggregation there, the others Rerun's default.
        """
        values = np.asarray(values, dtype=float)
        if np.shape(t) != values.shape:
            raise ValueError(f"{entity}: time has shape {np.shape(t)}, values {values.shape}")
        self.series_style(entity, label=label, series_color=series_color, thinning=thinning, width=width)
        self.append_scalars(entity, t, values)

    def series_style(self, entity: str, *, label: str | None = None, series_color: Sequence[int] | None = None,
                     thinning: bool | None = None, width: float | None = None) -> None:
        """A scalar trace's style alone, as static data (:meth:`scalars`' options); with
        :meth:`append_scalars`, a trace sent in parts."""
        policy = "off" if thinning is False else (UNTHINNED.get(entity.rsplit("/", 1)[-1]) if thinning is None
                                                   else None)
        style: dict[str, Any] = {}
        if label is not None:
            style["names"] = label
        if series_color is not None:
            style["colors"] = [list(series_color)]
        if width is not None:
            style["widths"] = width
        if policy is not None:
            style["aggregation_policy"] = policy
        if style:
            self._writer.style(entity, style)

    def append_scalars(self, entity: str, t: np.ndarray, values: np.ndarray) -> None:
        """Send samples of a scalar trace without its style (times [s] and values of equal length): a part of
        a trace streamed while the loop runs (:class:`milsim.arm_run.TraceStream`); the parts of a trace read
        back as one (:func:`read_scalars`)."""
        values = np.asarray(values, dtype=float)
        if np.shape(t) != values.shape or values.ndim != 1:
            raise ValueError(f"{entity}: times and values must be 1-D of one length, got {np.shape(t)} and "
                             f"{values.shape}")
        self._writer.scalars(entity, t, values)

    def constant(self, entity: str, t0: float, t1: float, value: float, *, label: str | None = None,
                 series_color: Sequence[int] = LIMIT_COLOR) -> None:
        """A horizontal line at ``value`` from ``t0`` to ``t1`` [s] (a saturation or displacement limit)."""
        self.scalars(entity, np.array([float(t0), float(t1)]), np.array([float(value)] * 2), label=label,
                     series_color=series_color, thinning=False, width=1.0)

    def transforms(self, entity: str, t: np.ndarray, translations: np.ndarray, quaternions_xyzw: np.ndarray) -> None:
        """Per-frame poses of a 3D entity (translation [m], rotation as xyzw quaternions)."""
        translations, quaternions = np.asarray(translations, dtype=float), np.asarray(quaternions_xyzw, dtype=float)
        if translations.shape != (np.size(t), 3) or quaternions.shape != (np.size(t), 4):
            raise ValueError(f"{entity}: {np.size(t)} times need ({np.size(t)}, 3) translations and (.., 4) "
                             f"quaternions, got {translations.shape} and {quaternions.shape}")
        self._writer.transforms(entity, t, translations, quaternions)

    def lines(self, entity: str, t: np.ndarray, starts: np.ndarray, ends: np.ndarray, *,
              radius: float = 0.005, line_color: Sequence[int] = (200, 200, 200)) -> None:
        """A straight line per frame between two moving points (the actuator between its pivots) [m]."""
        strips = np.stack([np.asarray(starts, dtype=float), np.asarray(ends, dtype=float)], axis=1)
        if strips.shape != (np.size(t), 2, 3):
            raise ValueError(f"{entity}: {np.size(t)} times need ({np.size(t)}, 3) starts and ends, got "
                             f"{np.shape(starts)} and {np.shape(ends)}")
        self._writer.strips(entity, t, strips, float(radius), tuple(line_color))

    def segments(self, entity: str, t: np.ndarray, starts: np.ndarray, ends: np.ndarray, *,
                 radius: float = 0.005, segment_color: Sequence[int] = (200, 200, 200)) -> None:
        """:meth:`lines` under its former name (a segment per frame, drawn without an arrowhead)."""
        self.lines(entity, t, starts, ends, radius=radius, line_color=segment_color)

    def static(self, entity: str, archetype) -> None:
        """Log static data (geometry, text)."""
        self._writer.static(entity, archetype)

    def text(self, entity: str, markdown: str) -> None:
        """A static markdown document (run summary, configuration)."""
        self.static(entity, rr.TextDocument(markdown, media_type=rr.MediaType.MARKDOWN))

    def summary(self, experiment: str, config: Mapping[str, Any], result, entity: str = "summary") -> None:
        """The run's outcome, metrics and configuration as a markdown document (:func:`summary_markdown`)."""
        self.text(entity, summary_markdown(experiment, config, result))

    def table(self, entity: str, rows: Sequence[Mapping[str, Any]]) -> None:
        """A table for a dataframe view: row i of ``rows`` at step i of the :data:`TABLE_TIMELINE` timeline,
        one column per key (a dataframe view shows one row per step of its timeline)."""
        if not rows:
            return
        names: list[str] = []
        for row in rows:
            names += [n for n in row if n not in names]
        columns = {}
        for name in names:
            cells = [row.get(name) for row in rows]
            numeric = all(isinstance(c, (int, float, np.integer, np.floating)) and not isinstance(c, bool)
                          for c in cells if c is not None)
            # numbers to 4 significant digits, as the printed table (results.json keeps them whole)
            columns[name] = (np.array([np.nan if c is None else float(f"{float(c):.4g}") for c in cells]) if numeric
                             else [("" if c is None else str(c)) for c in cells])
        self._writer.table(entity, len(rows), columns)

    # ------------------------------------------------------------------ lifecycle
    def flush(self) -> None:
        """Make what was sent so far safe from this process's end: handed to the writer process (which
        writes it even if this process then dies), or, written here, flushed to the file."""
        if self.out_of_process:
            self._writer.flush()
        else:
            self.stream.flush()

    def close(self) -> None:
        """Flush and finish the file (idempotent): written from a process of its own, wait for it, and raise
        what failed there (the file keeps what was written). A served recording stays up until
        :meth:`linger`.

        A live viewer that cannot be reached does not hold the run: after :data:`LIVE_FLUSH_TIMEOUT` the
        recording is finished without it (the file is complete either way)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._join_layout()
        finally:
            if self._pending_blueprint:
                self._writer.blueprint(self.blueprint)
                self._pending_blueprint = False
            if self.out_of_process:
                self._writer.close()
            elif self.viewer.live and not self.viewer.serve_web:
                try:
                    self.stream.flush(timeout_sec=LIVE_FLUSH_TIMEOUT)
                except Exception as exc:  # noqa: BLE001 - rerun raises its own timeout error
                    print(f"warning: the live viewer did not take the whole recording ({exc}); "
                          f"the file {self.path} is complete")
                self.stream.disconnect()
            else:
                self.stream.flush()
                if not self.viewer.serve_web:
                    self.stream.disconnect()

    def linger(self) -> None:
        """Keep serving the web viewer until Ctrl-C, then finish (no-op unless serving, Rerun's
        ``script_teardown``)."""
        if not self.viewer.serve_web:
            return
        import signal

        def stop(*_):
            raise KeyboardInterrupt

        self.stream.flush()
        print(f"serving {self.path} at {self.web_url}; Ctrl-C to stop (the file is finished then)")
        previous = signal.signal(signal.SIGTERM, stop)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
            self.stream.disconnect()

    def __enter__(self) -> "Recording":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------- text
def _plain(value):
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    return str(value)


def _cell(value) -> str:
    if isinstance(value, (bool, np.bool_)):
        return "yes" if value else "no"
    if isinstance(value, (float, np.floating)):
        return "-" if not math.isfinite(float(value)) else f"{float(value):.4g}"
    return str(value).replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Rows (column -> value) as a markdown table; numbers to 4 significant digits, NaN as ``-``."""
    if not rows:
        return ""
    columns: list[str] = []
    for row in rows:
        columns += [c for c in row if c not in columns]
    lines = ["| " + " | ".join(_cell(c) for c in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(_cell(row.get(c, "")) for c in columns) + " |" for row in rows]
    return "\n".join(lines)


def summary_markdown(experiment: str, config: Mapping[str, Any], result) -> str:
    """A run's summary: outcome (with the reason of a failure), notes, metrics table and configuration.

    ``result`` is a :class:`milsim.experiments.ExperimentResult` (read by attribute: ``completed``,
    ``reason``, ``table``, ``notes``).
    """
    outcome = "completed" if result.completed else f"**FAILED**: {result.reason}"
    parts = [f"# {experiment}: {outcome}"]
    failed = [row for row in result.table if str(row.get("status", row.get("outcome", "completed"))) != "completed"]
    if failed:
        key = next(iter(failed[0]))
        parts.append("## failed runs\n\n" + "\n".join(
            f"- **{row[key]}**: {row.get('status', row.get('outcome'))}" for row in failed))
    parts.append("## metrics\n\n" + markdown_table(result.table))
    if result.notes:
        parts.append("## notes\n\n" + "\n".join(f"- {n}" for n in result.notes))
    parts.append("## configuration\n\n" + markdown_table(
        [{"option": k, "value": ", ".join(map(str, v)) if isinstance(v, (list, tuple)) else v}
         for k, v in config.items()]))
    return "\n\n".join(parts)


# ---------------------------------------------------------------------- reading back
@dataclass(frozen=True)
class Trace:
    """A scalar trace read back from an .rrd file."""

    entity: str
    t: np.ndarray
    values: np.ndarray


def _chunks(path: str | Path):
    """The chunks of a recording's data store; a file still being written (no footer yet: a recording being
    served) is read whole instead; a file with a layout and no data (a run interrupted before it recorded
    anything) has none."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    if not reader.recordings():
        return []
    try:
        return reader.store().stream().to_chunks()
    except RuntimeError:
        return reader.stream().collect().stream().to_chunks()


def read_entities(path: str | Path) -> dict[str, list[str]]:
    """Entity path -> component column names, for every chunk in the recording."""
    entities: dict[str, list[str]] = {}
    for chunk in _chunks(path):
        batch = chunk.to_record_batch()
        cols = entities.setdefault(chunk.entity_path, [])
        for name in batch.schema.names:
            if name not in cols:
                cols.append(name)
    return entities


def read_scalars(path: str | Path, entities: Iterable[str] | None = None) -> dict[str, Trace]:
    """Read the scalar traces of a recording: entity path -> :class:`Trace` (sorted by time)."""
    wanted = None if entities is None else {"/" + e.lstrip("/") for e in entities}
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in _chunks(path):
        if chunk.is_static:
            continue
        entity = chunk.entity_path
        if wanted is not None and entity not in wanted:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        scalar_cols = [n for n in names if n.endswith("Scalars:scalars")]
        time_cols = [n for n in names if n == TIMELINE or n.endswith(f":{TIMELINE}")]
        if not scalar_cols or not time_cols:
            continue
        times = batch.column(time_cols[0]).to_numpy(zero_copy_only=False)
        if np.issubdtype(times.dtype, np.timedelta64):
            times = times.astype("timedelta64[ns]").astype(np.int64) * 1e-9
        column = batch.column(scalar_cols[0]).to_pylist()
        values = np.array([v[0] if isinstance(v, (list, tuple)) else v for v in column], dtype=float)
        parts.setdefault(entity, []).append((np.asarray(times, dtype=float), values))
    out = {}
    for entity, pieces in parts.items():
        t = np.concatenate([p[0] for p in pieces])
        v = np.concatenate([p[1] for p in pieces])
        order = np.argsort(t, kind="stable")
        out[entity.lstrip("/")] = Trace(entity.lstrip("/"), t[order], v[order])
    return out
