"""``milsim sweep SPEC.toml --out DIR [--scheduler ADDRESS] [--chunk N] [--workers N]``: many cases of an
experiment (see :mod:`milsim.sweep`).

Writes ``DIR/results.parquet`` (one row per case), prints a summary per compensator, draws PNG figures in
``DIR/figures/`` and records the cases the spec names in ``DIR/recordings/``. A rerun with the same spec
resumes; Ctrl-C loses only the chunks in flight (exit status 130). ``milsim sweep --keys NAME`` lists the
override keys an experiment accepts.
"""

from __future__ import annotations

import sys

#: Exit status after Ctrl-C (128 + SIGINT), as a shell reports it.
INTERRUPTED = 130


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep", help="run many cases of an experiment from a TOML spec (Parquet, summary, figures)",
        description="Run the cases of a sweep spec (TOML): one Parquet row per case, a summary per compensator, "
                    "figures and recordings of chosen cases. Resumable; local or on a Dask cluster.")
    parser.add_argument("spec", nargs="?", help="sweep spec (TOML), e.g. examples/robustness.toml")
    parser.add_argument("--out", help="output folder (default: runs/sweep-<spec name>)")
    parser.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, tcp://HOST:PORT (default: local)")
    parser.add_argument("--chunk", type=int, help="cases per chunk (default: the spec's chunk)")
    parser.add_argument("--workers", type=int, default=1,
                        help="local worker processes without --scheduler (default 1: this process)")
    parser.add_argument("--runner", default="auto",
                        help="how chunks run: auto (default: chirp cases in lockstep on mujoco.batch, vRTHS cases "
                             "as vectorised plants, the rest case by case) or default (every case alone through "
                             "the experiment's own code); both give the same rows")
    parser.add_argument("--keys", metavar="EXPERIMENT", help="list the override keys EXPERIMENT accepts and exit")
    parser.add_argument("--no-figures", action="store_true", help="do not draw the PNG figures")
    parser.set_defaults(func=run)


def _list_keys(name: str) -> int:
    from milsim import experiments
    from milsim import sweep

    keys = sweep.override_keys(name, experiments.get)
    print(f"{name}: override keys (kind, nominal, unit, range)")
    for key, info in keys.items():
        rng = info.range.text if info.range is not None else "-"
        print(f"  {key:<32} {info.kind:<7} {info.nominal!r:<24} {info.unit or '-':<8} {rng}")
    return 0


def run(args) -> int:
    try:
        return _run(args)
    except KeyboardInterrupt as exc:
        message = str(exc) if str(exc) else "interrupted"
        print(f"milsim sweep: {message}", file=sys.stderr)
        return INTERRUPTED


def _run(args) -> int:
    import time
    from pathlib import Path

    if args.keys:
        return _list_keys(args.keys)
    if not args.spec:
        raise ValueError("give a sweep spec (SPEC.toml), or --keys EXPERIMENT to list the keys")
    if args.workers < 1:
        raise ValueError(f"--workers must be an integer >= 1, got {args.workers}")
    if args.scheduler and args.workers != 1:
        raise ValueError("--workers applies without --scheduler; a cluster has its own workers")
    if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "inproc://", "ucx://")):
        raise ValueError(f"--scheduler must be an address such as tcp://HOST:PORT, got {args.scheduler!r}")

    from milsim import experiments
    from milsim import sweep
    from milsim.report import format_table
    from milsim.sweep.summary import select_cases, summarise

    start = time.perf_counter()
    spec = sweep.load_spec(args.spec, lambda name: sweep.override_keys(name, experiments.get), sweep.EXPERIMENTS)
    if args.chunk is not None:
        spec = spec.with_chunk(args.chunk)
    out = Path(args.out) if args.out else Path("runs") / f"sweep-{Path(args.spec).stem}"
    adapter = sweep.adapter(spec.experiment, experiments.get)
    known = (*adapter.metrics, *adapter.headline)
    if spec.record.worst and spec.record.metric not in known:
        raise ValueError(f"record.metric must be a metric of {spec.experiment}: one of "
                         f"{', '.join(dict.fromkeys(known))}; got {spec.record.metric!r}")
    from milsim.sweep.runner import RUNNERS

    if args.runner not in RUNNERS:
        raise ValueError(f"--runner must be one of {', '.join(RUNNERS)}, got {args.runner!r}")
    runner = RUNNERS[args.runner](experiments.get, str((out / "cache").resolve()))
    print(f"sweep {spec.experiment}: {spec.cases} cases ({spec.samples} samples x {spec.grid_size} grid "
          f"combinations), chunks of {spec.chunk}, spec hash {spec.hash}; output {out}", flush=True)
    result = sweep.run_sweep(spec, out, runner, metrics=adapter.metrics, scheduler=args.scheduler,
                             workers=args.workers)
    rows = result.rows
    fallback = spec.fixed.get(adapter.group, _default(adapter, adapter.group))
    table = summarise(rows, adapter.group, adapter.accuracy, adapter.saturation, adapter.peak_drive, fallback)
    text = format_table(table)
    (out / "summary.txt").write_text(text + "\n")
    print(text)
    if not args.no_figures:
        from milsim.sweep.figures import write_figures

        figures = write_figures(rows, spec, adapter.group, adapter.headline, out / "figures", fallback)
        print(f"{len(figures)} figures in {out / 'figures'}")
    # a recorded case is re-run alone through the experiment's own code path, whichever runner ran the sweep
    recorder = sweep.DefaultRunner(experiments.get, str((out / "cache").resolve()))
    chosen = select_cases(rows, adapter.group, spec.record.metric, spec.record.worst, spec.record.cases, fallback)
    for index in chosen:
        path = out / "recordings" / f"case-{index:06d}.rrd"
        again = recorder.record_case(spec, index, path)
        same = _same_row(again, rows[index] if rows[index]["case"] == index else None)
        print(f"recorded case {index} ({again['status']}): {path}" + ("" if same else
              "  NOTE: the recorded rerun's metrics differ from the sweep's row"))
        print(f"  rerun alone: {adapter.rerun(spec.case(index)[1])}")
    wall = time.perf_counter() - start
    print(f"\n{spec.cases} cases ({result.ran} run now, {result.skipped} already on disk) in {wall:.1f} s; "
          f"results {result.path}")
    return 0


def _default(adapter, key: str):
    defaults = adapter.module.default_config()
    return getattr(defaults, key, None) if not isinstance(defaults, dict) else defaults.get(key)


#: How far a recorded rerun's metric may lie from the sweep's row and still be the same (issue 13: a case's
#: result equals its run alone bit for bit or within 1e-12 relative; the vRTHS rows' NRMS errors come from one
#: pass of sums in the reduced loop, numpy's two-pass std alone: 1.6e-14 apart measured).
SAME_ROW_RTOL = 1e-12


def _same_row(a: dict, b: dict | None) -> bool:
    """Whether the recorded rerun's row ``a`` is the sweep's row ``b``: every value equal, floats within
    :data:`SAME_ROW_RTOL` relative (NaN equal to NaN), the wall time aside."""
    import math

    if b is None:
        return False
    for key, value in a.items():
        if key == "wall_time_s":
            continue
        other = b.get(key)
        if isinstance(value, float) and isinstance(other, float):
            if math.isnan(value) and math.isnan(other):
                continue
            if math.isclose(value, other, rel_tol=SAME_ROW_RTOL, abs_tol=0.0):
                continue
            return False
        if value != other:
            return False
    return True
