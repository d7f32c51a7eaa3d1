"""``milsim run NAME [--option value ...] [--config FILE.toml] [--out DIR]``: run an experiment headless.

The options are generated from the experiment's typed config (:mod:`milsim.experiments.configs`,
:mod:`milsim.config`): ``milsim run NAME --help-config`` lists them with their defaults, units, ranges and
help, without importing the experiment. The config is the defaults, then ``--config FILE.toml`` (top-level
``key = value`` lines; an unknown key is an error naming it), then the command line's options; an option
given twice is an error.

``--override KEY=VALUE`` (repeatable) takes the keys of a sweep (:mod:`milsim.sweep.overrides`), so that any
case of a sweep can be rerun alone and recorded: an experiment option (``--override C=4500`` is ``--C 4500``),
or, for the experiments with a rig (``chirp``, ``step``, ``envelope-check``, ``engine-mount``), a rig key
``plugin.<attribute>`` or ``body.<name>.mass|ixx|iyy|izz`` (``rths-benchmark``: its plant keys ``plant.*``,
``specimen.*``, set on every plant), which goes to the experiment's ``override`` option
(over a ``--config`` file's, key by key); the rig checks the key and its range before any simulation.

Everything is checked before any simulation, so a typo never costs a rig characterisation: the options
(types, ranges, frequencies against the tick's Nyquist frequency, durations against memory), then the
experiment's own ``validate`` (its compensators resolved: a name that does not resolve, or a compensator
file that cannot be read, is a usage error; an improper or unstable compensator is rejected), the live
viewer options and the output folder.

The experiment prints a summary table and writes its Rerun recording (``NAME.rrd``) and ``results.json`` to
``--out/NAME/`` (:mod:`milsim.outputs`: written whole, locked, never at the cost of an earlier run's results;
a run that did not complete goes beside an earlier one). Exit status (:mod:`milsim.cli`): 0 the test
completed (a comparison: every test ran to its verdict), 1 it aborted, failed after its simulation or its
compensator was rejected, 2 a usage error, 130 interrupted.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from milsim.commands import COMMANDS, Parser, UsageError

#: Exit statuses (:mod:`milsim.cli`).
COMPLETED, FAILED, INTERRUPTED = 0, 1, 130
#: A value that starts with '-' but is a number or a list of numbers (argparse would take it for an option).
_NEGATIVE = re.compile(r"^-[\d.][\d.eE+\-,]*$|^-(inf|nan)", re.IGNORECASE)


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "run", help=COMMANDS["run"], allow_abbrev=False,
        description="Run an experiment; --option value pairs override its default config "
                    "(`milsim run NAME --help-config` lists them), after a --config FILE.toml if given. "
                    "Exit status: 0 the test completed, 1 it aborted or its compensator was rejected, 2 usage error.")
    parser.add_argument("name", help="experiment name (milsim list)")
    parser.add_argument("--out", default="runs", help="output folder (default: runs/); the run goes to OUT/NAME/")
    parser.add_argument("--config", metavar="FILE.toml", help="options as top-level key = value lines of a TOML "
                                                              "file; command-line options override them")
    parser.add_argument("--help-config", action="store_true", help="list the experiment's options and exit")
    parser.set_defaults(func=run, _accepts_extra=True)


# ============================================================================= the config
def _experiment_parser(name: str, config_class: type) -> Parser:
    """The parser of one experiment's options and the live-viewer options."""
    from milsim.config import add_arguments
    from milsim.recording import add_viewer_args

    parser = Parser(prog=f"milsim run {name}", allow_abbrev=False, add_help=False)
    add_arguments(parser, config_class)
    add_viewer_args(parser)
    return parser


def _join_negative_values(extra: list[str], parser: argparse.ArgumentParser) -> list[str]:
    """``--option -1e-3`` as ``--option=-1e-3``: argparse takes a value such as ``-1e-3`` or ``-0.02,0.008``
    for an option, and would report the option's value missing."""
    takes_value = {s for a in parser._actions for s in a.option_strings if a.nargs != 0}
    out: list[str] = []
    i = 0
    while i < len(extra):
        token = extra[i]
        if token in takes_value and i + 1 < len(extra) and _NEGATIVE.match(extra[i + 1]):
            out.append(f"{token}={extra[i + 1]}")
            i += 2
        else:
            out.append(token)
            i += 1
    return out


def _take_overrides(extra: list[str]) -> tuple[list[str], list[str]]:
    """``(the other arguments, the --override texts in order)``: ``--override KEY=VALUE`` may be repeated."""
    rest, texts = [], []
    i = 0
    while i < len(extra):
        token = extra[i]
        if token == "--override":
            if i + 1 >= len(extra):
                raise UsageError("--override takes KEY=VALUE (e.g. plugin.beta=1.2e9)")
            texts.append(extra[i + 1])
            i += 2
            continue
        if token.startswith("--override="):
            texts.append(token[len("--override="):])
        else:
            rest.append(token)
        i += 1
    return rest, texts


def _apply_overrides(name: str, config_class: type, texts: list[str], given: dict, base) -> dict:
    """``given`` with the ``--override`` texts: experiment options as if given as options, rig keys into
    the config's ``override`` (over ``base``'s, key by key)."""
    from milsim.config import spec_of, specs

    from milsim.sweep.overrides import is_rig_key, parse_assignment

    table = specs(config_class)
    rig: dict[str, str] = {}
    for text in texts:
        try:
            key, value = parse_assignment(text)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        if is_rig_key(key):
            if "override" not in table:
                raise UsageError(f"--override {key}: {name} has no rig to override; its keys are its options "
                                 f"(`milsim run {name} --help-config`)")
            if key in rig:
                raise UsageError(f"--override {key} is given twice; give it once")
            rig[key] = value
            continue
        option = key.replace("-", "_")
        if option not in table or option == "override":
            import difflib

            close = difflib.get_close_matches(option, list(table), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise UsageError(f"--override {key}: {name} has no option {key!r}{hint}; rig keys read "
                             f"plugin.<attribute>, body.<name>.<field>, plant.<parameter> or specimen.<parameter>")
        if option in given:
            raise UsageError(f"--override {key}: option {key!r} is given twice; give it once")
        given[option] = spec_of(config_class, option).parse(value)
    if rig:
        earlier = [t for t in base.override if t.partition("=")[0].strip() not in rig]
        given["override"] = (*earlier, *(f"{k}={v}" for k, v in rig.items()))
    return given


def parse_config(name: str, config_class: type, extra: list[str], config_file: str | None = None):
    """``(config, namespace)`` of ``milsim run NAME``'s options ``extra``, over ``config_file`` if given.

    Raises
    ------
    UsageError
        For an unknown option, a bad value (naming the option and its range), an option given twice, or a
        config file that cannot be read, is not TOML or has an unknown key.
    """
    from milsim.config import ConfigError, from_arguments, specs

    extra, overrides = _take_overrides(list(extra))
    parser = _experiment_parser(name, config_class)
    namespace, unknown = parser.parse_known_args(_join_negative_values(extra, parser))
    if unknown:
        token = unknown[0]
        if token.startswith("-"):
            option = token.split("=", 1)[0]
            import difflib

            known = [s.option for s in specs(config_class).values()]
            close = difflib.get_close_matches(option, known, n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise UsageError(f"unknown option {option} for {name}{hint}; `milsim run {name} --help-config` "
                             f"lists its options")
        raise UsageError(f"unexpected argument {token!r}: options are --option value")
    try:
        config = config_class.from_toml(config_file) if config_file else config_class()
        given = from_arguments(namespace, config_class)
        if overrides:
            given = _apply_overrides(name, config_class, overrides, given, config)
        return (config.replace(**given) if given else config), namespace
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def _validate(module, config) -> str | None:
    """Run the experiment's own checks (compensators resolved, rig limits) before any simulation.

    Returns the reason a compensator was rejected (improper, unstable), None if all is well.

    Raises
    ------
    UsageError
        For a value the experiment refuses, or a compensator that does not resolve (unknown name, a file
        that cannot be read or parsed).
    """
    from milsim.compensators import CompensatorError, CompensatorSpecError

    validate = getattr(module, "validate", None)
    if validate is None:
        return None
    try:
        validate(config)
    except CompensatorSpecError as exc:
        raise UsageError(str(exc)) from None
    except CompensatorError as exc:
        return str(exc)
    except (ValueError, TypeError, KeyError) as exc:
        raise UsageError(str(exc).strip("'\"")) from None
    return None


def _check_output(out: str) -> None:
    """Refuse, in one line and before any work, an ``--out`` that cannot hold the run: a file in the way,
    or a folder that cannot be created or written (the run folder itself is :mod:`milsim.outputs`')."""
    import os

    root = Path(out)
    if root.exists() and not root.is_dir():
        raise UsageError(f"--out {out!r} is a file, not a folder")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out!r}: cannot create the folder: {exc.strerror or exc}") from None
    if not os.access(root, os.W_OK | os.X_OK):
        raise UsageError(f"--out {out!r}: the folder is not writable")


# ============================================================================= the run
def run(args, extra: list[str] | None = None) -> int:
    from milsim import experiments
    from milsim.config import describe

    try:
        entry = experiments.entry(args.name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.help_config:
        if extra:
            raise UsageError(f"--help-config takes no options, got {' '.join(extra)}")
        print(describe(entry.config, title=f"{args.name}: {entry.description}"))
        return COMPLETED
    config, namespace = parse_config(args.name, entry.config, extra or [], args.config)

    from milsim.recording import prepare_writers, viewer_options

    try:
        viewer = viewer_options(namespace)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if not viewer.live:
        prepare_writers()  # the recording's writer server starts while the experiment is validated and set up
    module = experiments.get(args.name)
    rejected = _validate(module, config)
    if rejected is not None:
        print(f"milsim run {args.name}: compensator rejected: {rejected}", file=sys.stderr)
        return FAILED
    _check_output(args.out)
    return _execute(args.name, module, config, args.out, viewer)


def _execute(name: str, module, config, out: str, viewer) -> int:
    """Run the experiment into ``out/name`` (:func:`milsim.outputs.execute`: staged, locked, moved into place
    whole); print its table and outcome; the exit status of the outcome."""
    from milsim.outputs import execute
    from milsim.report import format_table

    outcome = execute(name, module, config, out, viewer=viewer)
    if outcome.outcome == "interrupted":  # Ctrl-C: one line
        print(f"milsim run {name}: interrupted; partial recording {outcome.recording}, results {outcome.results}",
              file=sys.stderr)
        return INTERRUPTED
    if outcome.result is not None:
        print(format_table(outcome.result.table))
        for note in outcome.result.notes:
            print(note)
    status = "completed" if outcome.outcome == "completed" else f"{outcome.outcome.upper()} ({outcome.reason})"
    print(f"\n{name}: {status}; recording {outcome.recording}, results {outcome.results}")
    return {"completed": COMPLETED, "interrupted": INTERRUPTED}.get(outcome.outcome, FAILED)
