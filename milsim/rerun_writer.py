"""The Rerun side of milsim's recordings: the columns they send, and the process that writes them.

:class:`milsim.recording.Recording` checks what it is given and hands it to a writer (:class:`Writer`), the
one place that builds Rerun data. A recording streamed to a live viewer keeps its writer in its own process.
Every other recording has its writer in the writer server (:class:`WriterServer`). This is a process
beside the recording's, started at the first recording (or ahead of it, by :func:`prepare_writers`). It is
a fresh interpreter that has imported this module and writes each recording on a thread of its own. The
recording's process pickles each send and hands it to a thread that sends it down the recording's connection
(:class:`ProcessWriter`): the 31 s chirp's 46 streamed sends cost 1.5-2.7 ms of the loop's thread in all.

Why: what a recording costs is nearly all Rerun's own per-row work. A 30 s chirp at 1 kHz sends 11 traces
of 31 000 rows. Rerun 0.41 stores each row with a 16-byte row id, an 8-byte time and a 4-byte offset beside
its 8-byte value, and LZ4-compresses them. That is 80-100 ms of CPU for the run. Written from the
recording's own process, a quarter to a third of it ran on the thread that sends, which is the thread that
runs the loop. In the writer server all of it runs on the
machine's other core, while the loop runs; the experiment waits only for the last sends when the
recording closes. ``milsim bench --only chirp`` measures it (``recording_over_loop``,
``recording_writer_cpu_s``).

Nothing is lost and no failure passes. Rerun runs in strict mode in the server, so a send it cannot carry
out raises. The error is reported when the recording closes, and the sends after it are still written. A
writer whose recording's process dies (its connection ends) finishes the file with everything it was
sent. :meth:`milsim.recording.Recording.flush` waits until what was sent is with the writer. The server
runs in a session of its own, out of reach of a terminal's Ctrl-C, because the experiment decides what a
Ctrl-C means. A writer answers before anything is sent to it. If no writer answers (a server that cannot
start), the whole recording is still queued in the recording's process and is written from there when it
closes, with a warning. A server that died is started again at the next recording, and the recording it was
writing fails to close, saying so.

Column builders: the row offsets and styles are built once (:func:`_series_style`, :func:`_scalar_column`),
and line strips are built as one arrow array (:func:`_strip_column`).
"""

from __future__ import annotations

import functools
import pickle
import threading
import time
from pathlib import Path
from typing import Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

#: The one timeline of milsim recordings: simulated time [s].
TIMELINE = "time"
#: The row index of tables (the compare table), a timeline of its own for the dataframe view.
TABLE_TIMELINE = "table_row"


def time_index(t: np.ndarray) -> rr.TimeColumn:
    """The ``time`` index for times [s], rounded to whole nanoseconds (Rerun would truncate them)."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return rr.TimeColumn(TIMELINE, duration=ns.astype("timedelta64[ns]"))


_SCALARS = rr.Scalars.descriptor_scalars()


@functools.lru_cache(maxsize=16)
def _unit_offsets(n: int) -> np.ndarray:
    offsets = np.arange(n + 1, dtype=np.int32)
    offsets.setflags(write=False)
    return offsets


def _scalar_column(values: np.ndarray) -> rr.ComponentColumn:
    """``rr.Scalars.columns(scalars=values)`` (one scalar a row) with the row offsets built once per length:
    the same column at a quarter of the cost, which matters at a dozen 31 000-sample traces a run."""
    return rr.ComponentColumn(_SCALARS, rr.components.ScalarBatch(values), offsets=_unit_offsets(values.size))


_TRANSLATION = rr.Transform3D.descriptor_translation()
_QUATERNION = rr.Transform3D.descriptor_quaternion()
_STRIPS = rr.LineStrips3D.descriptor_strips()
_STRIP_TYPE = rr.components.LineStrip3DBatch._ARROW_DATATYPE


class _ArrowBatch:
    """An arrow array as a component batch (what :class:`rerun.ComponentColumn` reads of one)."""

    def __init__(self, array):
        self._array = array

    def as_arrow_array(self):
        return self._array


def _strip_column(strips: np.ndarray) -> rr.ComponentColumn:
    """``rr.LineStrips3D.columns(strips=...)`` for one strip of 2 points a row, ``strips`` (n, 2, 3) [m], built
    as one arrow array (Rerun's own path converts the strips one by one in Python, 6 us each)."""
    import pyarrow as pa

    n = strips.shape[0]
    points = pa.FixedSizeListArray.from_arrays(pa.array(np.ascontiguousarray(strips, dtype=np.float32).ravel()), 3)
    array = pa.ListArray.from_arrays(pa.array(np.arange(0, 2 * n + 1, 2, dtype=np.int32)), points).cast(_STRIP_TYPE)
    return rr.ComponentColumn(_STRIPS, _ArrowBatch(array), offsets=_unit_offsets(n))


@functools.lru_cache(maxsize=1024)
def _style_cached(key: tuple) -> rr.SeriesLines:
    style = dict(key)
    if "colors" in style:
        style["colors"] = [list(style["colors"])]
    return rr.SeriesLines.from_fields(**style)


def _series_style(**style) -> rr.SeriesLines:
    """A series' static style, built once per distinct style: building one costs about 1 ms (its strings go
    through pyarrow), as much as sending 5000 samples, and every run logs the same dozen."""
    if "colors" in style:
        style["colors"] = tuple(style["colors"][0])
    return _style_cached(tuple(sorted(style.items())))


class Writer:
    """The Rerun side of a recording: every call that builds Rerun data, on one ``rr.RecordingStream``.

    A :class:`milsim.recording.Recording` validates its arguments and hands them here, in its own process (a
    live viewer) or, through :class:`ProcessWriter`, in a process of its own. A time array of ``None`` means
    the one of the previous call (:class:`ProcessWriter` sends a block's times once for its traces)."""

    def __init__(self, stream: rr.RecordingStream):
        self.stream = stream
        self._index_cache: tuple[np.ndarray, rr.TimeColumn] | None = None

    def _index(self, t: np.ndarray | None) -> rr.TimeColumn:
        # traces of one run share their time array: its index is built once (the cache keeps t alive, so
        # the identity test cannot be fooled by a reused id)
        if t is not None and (self._index_cache is None or self._index_cache[0] is not t):
            self._index_cache = (t, time_index(t))
        return self._index_cache[1]

    def style(self, entity: str, style: dict) -> None:
        self.stream.log(entity, _series_style(**style), static=True)

    def scalars(self, entity: str, t: np.ndarray | None, values: np.ndarray) -> None:
        rr.send_columns(entity, indexes=[self._index(t)], columns=[_scalar_column(values)], recording=self.stream)

    def transforms(self, entity: str, t: np.ndarray | None, translations: np.ndarray,
                   quaternions: np.ndarray) -> None:
        # rr.Transform3D.columns(translation=..., quaternion=...) with the row offsets built once (_scalar_column)
        offsets = _unit_offsets(translations.shape[0])
        rr.send_columns(entity, indexes=[self._index(t)],
                        columns=[rr.ComponentColumn(_TRANSLATION, rr.components.Translation3DBatch(translations),
                                                    offsets=offsets),
                                 rr.ComponentColumn(_QUATERNION, rr.components.RotationQuatBatch(quaternions),
                                                    offsets=offsets)],
                        recording=self.stream)

    def strips(self, entity: str, t: np.ndarray | None, strips: np.ndarray, radius: float,
               line_color: Sequence[int]) -> None:
        self.stream.log(entity, rr.LineStrips3D.from_fields(radii=[radius], colors=[list(line_color)]), static=True)
        rr.send_columns(entity, indexes=[self._index(t)], columns=[_strip_column(strips)], recording=self.stream)

    def static(self, entity: str, archetype) -> None:
        self.stream.log(entity, archetype, static=True)

    def table(self, entity: str, rows: int, columns: dict) -> None:
        rr.send_columns(entity, indexes=[rr.TimeColumn(TABLE_TIMELINE, sequence=np.arange(rows))],
                        columns=rr.AnyValues.columns(**columns), recording=self.stream)

    def blueprint(self, blueprint: rrb.Blueprint) -> None:
        rr.send_blueprint(blueprint, make_active=True, make_default=True, recording=self.stream)


#: What a writer sends first, once it is running: the recording's process sends nothing before it.
READY = b"ready"
#: How long [s] a recording waits for its writer to answer before it is written from its own process instead
#: (a fresh server imports Rerun in about 1 s here).
START_TIMEOUT = 60.0


def _write(connection) -> None:
    """A recording's writer in the writer server (:class:`ProcessWriter`): open the file, carry out the
    commands until the recording closes, or until its process is gone (the end of the connection), then
    finish the file and reply ``("ok", cpu_s)`` (the server's CPU time over the recording's life, Rerun's
    threads included) or ``("error", message)``. A command that fails is reported at the end; the commands
    after it are still carried out, so nothing sent is lost to one bad call."""
    cpu = time.process_time()
    error: str | None = None
    stream = None
    try:
        connection.send_bytes(READY)  # the recording's process sends nothing until a writer is there
        path, application_id, recording_id = pickle.loads(connection.recv_bytes())
        stream = rr.RecordingStream(application_id, recording_id=recording_id, send_properties=False)
        stream.save(path)
        writer = Writer(stream)
        while True:
            try:
                message = connection.recv_bytes()
            except EOFError:  # the recording's process ended without closing it: keep what it sent
                break
            if not message:
                break
            name, args = pickle.loads(message)
            try:
                getattr(writer, name)(*args)
            except Exception as exc:  # noqa: BLE001 - reported when the recording closes
                if error is None:
                    error = f"{name}({args[0]!r}): {type(exc).__name__}: {exc}"
    except Exception as exc:  # noqa: BLE001 - the file could not be opened
        error = error or f"{type(exc).__name__}: {exc}"
    finally:
        if stream is not None:
            stream.flush()
            stream.disconnect()
    try:
        connection.send(("ok", time.process_time() - cpu) if error is None else ("error", error))
    except OSError:
        pass


def _serve(control_fd: int) -> None:
    """The writer server (:class:`WriterServer`): a thread for each connection the recording's process sends,
    until that process is gone; then it finishes the recordings still open and ends.

    It runs in a session of its own and ignores Ctrl-C: the experiment decides what a Ctrl-C means (the run
    stops, and what it recorded is kept), so a recording is written until it closes. Rerun runs strict here:
    a send it cannot carry out raises, and the recording's :meth:`milsim.recording.Recording.close` raises it,
    where Rerun would otherwise only warn."""
    import signal
    import socket
    from multiprocessing.connection import Connection

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    rr.set_strict_mode(True)
    control = socket.socket(fileno=control_fd)
    _warm()
    writers: list[threading.Thread] = []
    while True:
        try:
            message, fds, _, _ = socket.recv_fds(control, 1, 1)
        except OSError:
            break
        if not message or not fds:
            break
        writers = [w for w in writers if w.is_alive()]
        writers.append(threading.Thread(target=_write, args=(Connection(fds[0]),), name="milsim-writer"))
        writers[-1].start()
    for writer in writers:
        writer.join()


def _warm() -> None:
    """Build once what a process's first recording would build on its first sends (arrow types, the common
    styles), before that recording comes: 60-70 ms of a fresh process, here off the recording's way."""
    t = np.arange(2) * 1e-3
    time_index(t)
    _scalar_column(t)
    _strip_column(np.zeros((2, 2, 3)))
    rr.components.Translation3DBatch(np.zeros((2, 3)))
    rr.components.RotationQuatBatch(np.zeros((2, 4)))
    rr.TextDocument("", media_type=rr.MediaType.MARKDOWN)
    rr.LineStrips3D.from_fields(radii=[0.005], colors=[[200, 200, 200]])
    for policy in (None, "off", "minmax"):  # the aggregation policies of milsim.recording.UNTHINNED
        _series_style(names="z1 (mm)", colors=[[200, 200, 200]],
                      **({} if policy is None else {"aggregation_policy": policy}))


class WriterServer:
    """The process that writes the recordings of a process that records (one per such process, started at
    its first recording or by :func:`prepare_writers`): a fresh interpreter that has imported this module
    (Rerun is about 1 s of it) and writes each recording on a thread of its own, sharing nothing with the
    recording's process but the recording's connection."""

    _lock = threading.Lock()
    _current: "WriterServer | None" = None

    def __init__(self):
        import json
        import socket
        import subprocess
        import sys

        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        code = ("import json, sys; sys.path[:] = json.loads(sys.argv[1]); "
                "from milsim.rerun_writer import _serve; _serve(int(sys.argv[2]))")
        # a session of its own: out of the terminal's foreground process group, which a Ctrl-C reaches
        self.process = subprocess.Popen([sys.executable, "-c", code, json.dumps(sys.path), str(theirs.fileno())],
                                        pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL,
                                        stdout=subprocess.DEVNULL, start_new_session=True)
        theirs.close()
        self.control = ours

    @classmethod
    def running(cls) -> "WriterServer":
        """The current server, started if there is none or it has gone (call with :attr:`_lock` held)."""
        if cls._current is None or cls._current.process.poll() is not None:
            cls._current = cls()
        return cls._current

    @classmethod
    def connect(cls):
        """A connection to a new writer (a ``multiprocessing.connection.Connection``); a server that has
        gone is started again."""
        import socket
        from multiprocessing.connection import Connection

        with cls._lock:
            for attempt in (0, 1):
                server = cls.running()
                ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
                try:
                    socket.send_fds(server.control, [b"w"], [theirs.fileno()])
                except OSError:
                    ours.close()
                    cls._current = None
                    if attempt:
                        raise
                    continue
                finally:
                    theirs.close()
                return Connection(ours.detach())


def writers_possible() -> bool:
    """Whether recordings can be written from a process of their own here: a platform whose sockets pass
    descriptors between processes (Unix)."""
    import socket

    return hasattr(socket, "AF_UNIX") and hasattr(socket, "send_fds")


def prepare_writers() -> None:
    """Start the writer server on a thread, so that its import of Rerun overlaps the caller's own work (the
    command line calls this as it starts a command that records)."""
    if writers_possible():
        threading.Thread(target=_prepare, name="milsim-writer-server", daemon=True).start()


def _prepare() -> None:
    with WriterServer._lock:
        WriterServer.running()


class _Queued:
    """A :class:`ProcessWriter`'s queue as the connection :func:`_write` reads (the recording written from
    its own process when no writer process could be started)."""

    def __init__(self, messages):
        self.messages, self.reply = messages, None

    def recv_bytes(self) -> bytes:
        import queue

        try:
            return self.messages.get_nowait()
        except queue.Empty:
            raise EOFError from None

    def send(self, reply) -> None:
        self.reply = reply

    def send_bytes(self, data: bytes) -> None:
        pass  # the ready signal: no one waits for it here


class ProcessWriter:
    """:class:`Writer` in a process of its own (:class:`WriterServer`): each call is pickled on the caller's
    thread (the data as it is at the call, as ``rr.send_columns`` takes it) and sent by a thread of this
    process, so that neither the writer's start nor a full socket holds the caller; :meth:`close` waits for
    the file to be finished and raises what failed in the writer."""

    def __init__(self, path: Path, application_id: str, recording_id: str):
        import queue

        self.path = path
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        # absolute: the server keeps the working folder it started in, which this process may have left
        self._queue.put(pickle.dumps((str(Path(path).absolute()), application_id, recording_id)))
        self._last_t: np.ndarray | None = None
        self._connection = None
        self._send_error: BaseException | None = None
        self._start_error: BaseException | None = None
        # messages put, and handed to the connection (the writer's, or the kernel's buffer, from then on)
        self._queued, self._delivered = 1, 0
        self._delivery = threading.Condition()
        self.cpu_s: float | None = None
        self._sender = threading.Thread(target=self._send, name="milsim-recording", daemon=True)
        self._sender.start()

    def _send(self) -> None:
        try:
            connection = WriterServer.connect()
            # a server that could not start (its import failed) never answers: its connection ends instead;
            # one that does not answer in time is left (it finds the connection closed, and writes nothing)
            if not connection.poll(START_TIMEOUT):
                connection.close()
                raise TimeoutError(f"no writer answered within {START_TIMEOUT:g} s")
            if connection.recv_bytes() != READY:
                raise RuntimeError("the writer server answered out of turn")
        except BaseException as exc:  # noqa: BLE001 - nothing was sent: close writes the queue from here
            self._start_error = exc
            with self._delivery:
                self._delivery.notify_all()
            return
        self._connection = connection
        try:
            while True:
                message = self._queue.get()
                self._connection.send_bytes(message)
                with self._delivery:
                    self._delivered += 1
                    self._delivery.notify_all()
                if not message:
                    break
        except BaseException as exc:  # noqa: BLE001 - raised by close, on the recording's thread
            self._send_error = exc
            with self._delivery:
                self._delivery.notify_all()

    def flush(self) -> None:
        """Wait until every message put so far is handed to the writer's connection: from then on it is
        written even if this process dies."""
        target = self._queued
        with self._delivery:
            while self._delivered < target and self._send_error is None and self._sender.is_alive():
                self._delivery.wait(0.1)
        if self._start_error is not None:
            return  # no writer process: the messages stay in this process, and close writes them here
        if self._delivered < target:
            raise RuntimeError(f"the writer of the recording {self.path} is gone"
                               + (f" ({type(self._send_error).__name__}: {self._send_error})"
                                  if self._send_error else ""))

    def _t(self, t: np.ndarray) -> np.ndarray | None:
        if t is self._last_t:
            return None
        self._last_t = t
        return t

    def _put(self, name: str, *args) -> None:
        self._queue.put(pickle.dumps((name, args), protocol=pickle.HIGHEST_PROTOCOL))
        self._queued += 1

    def style(self, entity, style):
        self._put("style", entity, style)

    def scalars(self, entity, t, values):
        self._put("scalars", entity, self._t(t), values)

    def transforms(self, entity, t, translations, quaternions):
        self._put("transforms", entity, self._t(t), translations, quaternions)

    def strips(self, entity, t, strips, radius, line_color):
        self._put("strips", entity, self._t(t), strips, radius, line_color)

    def static(self, entity, archetype):
        self._put("static", entity, archetype)

    def table(self, entity, rows, columns):
        self._put("table", entity, rows, columns)

    def blueprint(self, blueprint):
        self._put("blueprint", blueprint)

    def close(self) -> None:
        self._queue.put(b"")
        self._sender.join()
        connection, reply = self._connection, None
        if self._start_error is not None:
            # the writer server could not be started or reached: nothing was sent, so the whole recording is
            # still in the queue, and is written from this process instead of being lost
            import sys

            print(f"warning: the recording's writer process could not start ({type(self._start_error).__name__}: "
                  f"{self._start_error}); {self.path} is written from this process", file=sys.stderr)
            here = _Queued(self._queue)
            _write(here)
            reply = here.reply
        elif connection is not None:
            try:
                reply = connection.recv()  # the writer replies once the file is finished, or is gone (EOF)
            except (EOFError, OSError):
                pass
            connection.close()
        if reply is None:
            raise RuntimeError(f"the writer of the recording {self.path} ended without finishing it"
                               + (f" ({type(self._send_error).__name__}: {self._send_error})" if self._send_error
                                  else "") + "; the file holds what it had written")
        if reply[0] == "error":
            raise RuntimeError(f"the recording {self.path} was written with an error: {reply[1]}")
        self.cpu_s = reply[1]
