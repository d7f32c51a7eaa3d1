"""The ``milsim`` command line: ``milsim --help``, ``milsim list``, ``milsim run NAME ...`` and the other commands.

Exit status
-----------
Every command follows one convention, so that a script can trust it:

``0``
    The command did what was asked. For ``milsim run NAME`` that means the test ran and **completed**. A
    run that compares (``milsim run chirp --compare``, ``engine-mount --compare``, ``rths-benchmark``, the
    chirp runs of ``envelope-check``) exits 0 when every test in it ran to its verdict: a compensator that
    saturates the valve, hits the end stop or is refused is a *result* of the comparison (a row of its
    table and of ``results.json``, with the reason), not a failure of the run. (``envelope-check``'s own
    relay and sine tests on the rig must complete.) The analyses (``analyse``, ``envelope``,
    ``design``) exit 0 with whatever verdict they reach (unstable, saturates); a sweep exits 0 with its
    failed cases as rows.
``1``
    A test did not complete: ``milsim run NAME`` (without a comparison) aborted (valve saturation, end
    stop, displacement limit, divergence, growth, a monitor), or its compensator was rejected (improper,
    unstable, or unstable once discretised), or the run raised an error after the simulation. The
    recording and ``results.json`` say why; nothing earlier is lost.
``2``
    Usage error: an unknown command, experiment, option or compensator name; a value outside its range (a
    frequency at or above the tick's Nyquist frequency, a duration beyond the memory a run may use); an
    option given twice; a config, compensator or model file that cannot be read or parsed; an output
    place that cannot be written. It is reported in one line on stderr that names the option or file,
    before any simulation (a typo never costs a rig characterisation), and nothing is written.
``3``
    An internal error: a bug in milsim, not bad input. The traceback is printed, then one line.
``130``
    Interrupted (Ctrl-C): one line; a run's partial recording is kept and ``results.json`` says so.

Errors from user input (``ValueError``, and ``OSError``, ``TypeError``, ``KeyError`` where a command parses
a file or a value the user gave) become exit status 2 with one line; any other exception is a bug and keeps
its traceback. ``milsim --help`` and ``milsim list`` import only what they need (the command's own module,
the registries), so they answer at once.

BLAS threads
------------
A command runs OpenBLAS on one thread (``OPENBLAS_NUM_THREADS=1`` unless already set, before numpy loads):
milsim's matrices are small, and its parallel work has threads and processes of its own (``mujoco.batch``,
the kernels' tiles, Dask workers, which inherit the setting). OpenBLAS's worker threads, woken by an
occasional larger call (a least-squares fit over a run's samples), spin after it: a chirp run without a
recording used 0.2 s of CPU on them beside 0.39 s on its own thread, competing for this 2-core machine with
the recording's writer (:mod:`milsim.rerun_writer`) and the kernels' threads.
"""

from __future__ import annotations

import importlib
import os
import sys
import traceback

from milsim.commands import COMMANDS, Parser, UsageError

#: Exit statuses (module docstring); 141 (128 + SIGPIPE, as a shell reports it) when the output's reader closed.
OK, FAILED, USAGE, INTERNAL, INTERRUPTED, BROKEN_PIPE = 0, 1, 2, 3, 130, 141


def build_parser(command: str | None = None) -> Parser:
    """The ``milsim`` parser; only ``command``'s module is imported to build its sub-parser (the others are
    named with their one-line help)."""
    parser = Parser(
        prog="milsim",
        description="Model-in-the-Loop test simulator: a MuJoCo rig with a hydraulic valve plugin, "
                    "numerical substructures, compensators and H-infinity tuning, recorded to Rerun.",
        epilog="exit status: 0 done (the test completed), 1 a test aborted or its compensator was rejected, "
               "2 usage error, 3 internal error, 130 interrupted (see the milsim.cli docstring)")
    parser.add_argument("--version", action="version", version=f"milsim {_version()}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name, text in COMMANDS.items():
        if name == command:
            importlib.import_module(f"milsim.commands.{name}").add_parser(subparsers)
        else:
            subparsers.add_parser(name, help=text, add_help=False)
    return parser


def _version() -> str:
    from milsim import __version__

    return __version__


def _command(argv: list[str]) -> str | None:
    """The sub-command ``argv`` names: its first word that is not an option."""
    for token in argv:
        if not token.startswith("-"):
            return token if token in COMMANDS else None
    return None


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit status (module docstring)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    # BLAS threads (module docstring); no effect once numpy is loaded
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    parser = build_parser(_command(argv))
    args, extra = parser.parse_known_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return USAGE
    prog = f"milsim {args.command}" + (f" {args.name}" if args.command == "run" and getattr(args, "name", None) else "")
    accepts_extra = getattr(args, "_accepts_extra", False)
    if extra and not accepts_extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        status = args.func(args, extra) if accepts_extra else args.func(args)
        return int(status or 0)
    except KeyboardInterrupt:
        print(f"\n{prog}: interrupted", file=sys.stderr)
        return INTERRUPTED
    except BrokenPipeError:
        # the reader of our output went away (`milsim list | head -1`): not an error of the command
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return BROKEN_PIPE
    except (UsageError, ValueError) as exc:
        # bad input (ValueError is the library's error for a bad value): one line, no traceback
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return USAGE
    except OSError as exc:
        # a file or folder the user named cannot be read or written
        print(f"{prog}: error: {_os_error(exc)}", file=sys.stderr)
        return USAGE
    except Exception as exc:  # a bug: keep the traceback, then say so in one line
        traceback.print_exc()
        print(f"{prog}: internal error ({type(exc).__name__}); this is a bug in milsim, not bad input",
              file=sys.stderr)
        return INTERNAL


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _os_error(exc: OSError) -> str:
    """``'runs/x': Permission denied``: an OSError's file and reason, in one line."""
    reason = exc.strerror or _one_line(exc)
    return f"{str(exc.filename)!r}: {reason}" if exc.filename is not None else reason


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
