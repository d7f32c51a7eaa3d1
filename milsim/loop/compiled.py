"""The compiled tick: the loop's schedule written as one Python function for one run's options.

:func:`compile_plan` writes the source of the tick loop for a :class:`~milsim.loop.plan.Plan` and compiles
it (once per distinct source). Only the options in use appear in it, so a run pays nothing for the ones
it does not use; what it does use is inlined:

- the physical substructure's tick when it gives one (:class:`milsim.physical.TickCode`): its sense,
  actuate and advance statements and its fault predicate, instead of four method calls;
- observables as ``buffer[index]`` reads of memoryviews bound once;
- the numerical substructure and the compensator when they are scalar steppers of a
  :class:`milsim.lti.DiscreteSS` (:class:`milsim.lti.ScalarStepper`): their recursion as the same
  expressions the stepper itself runs, over local variables (the state is written back at the end);
  other steppers (adaptive compensators) are called;
- delays as a swap (one tick) or a FIFO, converters as plain functions;
- the row of a tick stored into preallocated float64 columns through memoryviews (no Python object kept
  per value, so the tick touches little new memory);
- every object the tick uses bound once, as a local variable of the compiled function.

Streaming (a run that records while it steps, :func:`milsim.loop.run_loop`'s ``on_block``): the ticks run
in blocks, an inner loop over each block's ticks inside an outer loop over the blocks, and the callback is
called between two blocks with the number of ticks done; a run without a callback is the plain single loop,
so it pays nothing for it (not even a test a tick).

The reference interpreter (:mod:`milsim.loop.reference`) computes the same ticks plainly; both give the
same bits. :func:`tick_source` returns the source, to read what a run executes.
"""

from __future__ import annotations

import functools
from collections import deque

import numpy as np

from milsim.lti import ScalarStepper

from .plan import DEMAND_LIMIT, DIVERGENCE, INTERRUPTED, Plan
from .interrupts import catching as _catching

__all__ = ["compile_plan", "tick_source", "Program"]

_PREFIX = "p_"  # names of the physical substructure's tick code
_INDENT = " " * 8


def _inlined(block) -> bool:
    return type(block) is ScalarStepper


def _terms(coefficients, names) -> list[str]:
    """The products of a row of a matrix with the named values, zeros skipped, as
    :class:`milsim.lti.ScalarStepper` writes them (``c*x`` with ``repr(c)``), except that a factor of
    exactly 1 or -1 is left out (``x``, ``-x``): the same value, bit for bit, one multiplication less."""
    out = []
    for c, name in zip(coefficients, names):
        c = float(c)
        if c == 0.0:
            continue
        out.append(name if c == 1.0 else (f"-{name}" if c == -1.0 else f"{c!r}*{name}"))
    return out


def _stepper_code(stepper: ScalarStepper, prefix: str, inputs: list[str], outputs: list[str]) -> tuple[list, list]:
    """The statements of one step of a scalar stepper over local names: the same sums of products, in the
    same order, as :class:`milsim.lti.ScalarStepper` evaluates (so the same floating-point operations)."""
    block = stepper.block
    xs = [f"{prefix}x{i}" for i in range(block.nstates)]
    lines = []
    for i, out in enumerate(outputs):
        terms = _terms(block.C[i], xs) + _terms(block.D[i], inputs)
        lines.append(f"{out} = {' + '.join(terms) or '0.0'}")
    if xs:
        updates = []
        for i in range(block.nstates):
            terms = _terms(block.A[i], xs) + _terms(block.B[i], inputs)
            updates.append(" + ".join(terms) or "0.0")
        lines.append(f"{', '.join(xs)} = {', '.join(updates)}")
    return lines, xs


class Program:
    """A compiled tick loop: ``run(z0, n, n_z1) -> (columns, pose_ticks, pose_states, reason)``, the columns
    an array (len(plan.columns), ticks run).

    A program compiled with ``streaming`` runs its ticks in blocks and takes ``run(..., on_block=f,
    block_ticks=B)``: ``f(columns, stop)`` is called after every whole block of ``B`` ticks, with the full
    (len(plan.columns), ticks) array and the ticks done (its rows up to ``stop`` are final)."""

    def __init__(self, source: str, bindings: dict, states: dict, width: int, streaming: bool = False):
        self.source = source
        self.streaming = streaming
        self._width = width
        self._states = states  # stepper -> the local names of its state
        namespace = dict(bindings)
        exec(_code(source), namespace)  # noqa: S102 - source generated here from names and floats
        self._run = namespace["run"]

    def run(self, z0: list, n: list, n_z1: list | None, on_block=None, block_ticks: int = 0):
        columns = np.empty((self._width, len(z0)))
        views = tuple(memoryview(c) for c in columns)
        if self.streaming:
            if on_block is None or block_ticks < 1:
                raise ValueError("a streaming program needs on_block and block_ticks >= 1")
            size = len(z0)
            blocks = [(b, min(b + block_ticks, size)) for b in range(0, size, block_ticks)]
            ticks, pose_t, pose_q, reason, finals = self._run(z0, n, n_z1, views, blocks,
                                                              lambda stop: on_block(columns, stop))
        else:
            ticks, pose_t, pose_q, reason, finals = self._run(z0, n, n_z1, views)
        for (stepper, _), values in zip(self._states.items(), finals):
            stepper.reset(values)  # leave the stepper where the inlined recursion ended
        return columns[:, :ticks], pose_t, pose_q, reason


@functools.lru_cache(maxsize=256)
def _code(source: str):
    return compile(source, "<milsim.loop tick>", "exec")


def _delay(name: str, ticks: int, value: str, out: str, bindings: dict, setup: list, body: list) -> None:
    """``out`` = ``value`` delayed by ``ticks`` (zeros before the first value)."""
    line = f"dl_{name}"
    if ticks == 1:
        setup.append(f"{line} = 0.0")
        body.append(f"{out}, {line} = {line}, {value}")
    else:
        setup.append(f"{line} = deque_({[0.0] * ticks!r})")
        setup.append(f"{line}_push, {line}_pop = {line}.append, {line}.popleft")
        body.append(f"{line}_push({value})")
        body.append(f"{out} = {line}_pop()")
    bindings["deque_"] = deque


def _convert_then_delay(name: str, var: str, out: str, plan: Plan, bindings: dict, setup: list,
                        body: list) -> str:
    """Signal ``name``'s converter applied to ``var`` in place, then its delay into ``out``; returns the
    variable that holds the result (``var`` when the signal has no delay)."""
    if name in plan.converters:
        body.append(f"{var} = conv_{name}({var})")
    if name in plan.delays:
        _delay(name, plan.delays[name], var, out, bindings, setup, body)
        return out
    return var


def tick_source(plan: Plan, streaming: bool = False) -> str:
    """The source of the compiled tick loop of ``plan`` (in blocks with ``streaming``)."""
    return _write(plan, streaming)[0]


def compile_plan(plan: Plan, streaming: bool = False) -> Program:
    """Compile ``plan``'s tick loop (module docstring); ``streaming`` runs it in blocks with a callback
    between them (:class:`Program`)."""
    source, bindings, states = _write(plan, streaming)
    return Program(source, bindings, states, len(plan.columns), streaming)


def _write(plan: Plan, streaming: bool = False):
    phys = plan.physical
    bindings: dict = {}
    setup: list[str] = []   # statements before the first tick (inside run)
    body: list[str] = []    # statements of one tick
    states: dict = {}
    code = phys.tick_code(_PREFIX) if hasattr(phys, "tick_code") else None
    if code is not None:
        bindings.update(code.bindings)
    else:
        bindings.update(sense=phys.sense, actuate=phys.actuate, advance=phys.advance)
    bindings["fault"] = phys.fault

    # 1. sense
    body += (code.sense.format(f="f", z1="z1").splitlines() if code is not None else ["f, z1 = sense()"])
    for i, o in enumerate(plan.sense_observables):
        bindings[f"ob{i}"] = o.buffer
        body.append(f"s_{o.name} = ob{i}[{int(o.index)}]")
    # 2. the fed-back force w and the measured displacement z1m
    conv = plan.converters
    for name in conv:
        bindings[f"conv_{name}"] = conv[name]
    body.append("w = f + nk")
    _convert_then_delay("f", "w", "w", plan, bindings, setup, body)
    z1m = "z1"
    if plan.displacement_noise:
        body.append("z1m = z1 + nzk")
        z1m = "z1m"
    if "z1" in conv:
        body.append(f"z1m = conv_z1({z1m})")
        z1m = "z1m"
    if "z1" in plan.delays:
        _delay("z1", plan.delays["z1"], z1m, "z1m", bindings, setup, body)
        z1m = "z1m"
    if plan.force_corrector is not None:  # w corrected towards the desired displacement (LoopConfig)
        bindings["correct_f"] = plan.force_corrector.step
        setup.append("fc_z1d = 0.0")
        body.append(f"w = correct_f(w, {z1m}, fc_z1d)")
    # 3. the numerical substructure (z0 is delayed before the loop: it is known in advance)
    num_out = list(plan.numerical_outputs)
    num_targets = ["z1d"] + [f"y_{name}" for name in num_out[1:]]
    if _inlined(plan.numerical):
        lines, xs = _stepper_code(plan.numerical, "ns_", ["z0k", "w"], num_targets)
        body += lines
        if xs:
            states[plan.numerical] = xs
    else:
        bindings["step_s"] = plan.numerical.step
        body.append(f"{', '.join(num_targets)} = step_s(z0k, w)")
    z1d_in = _convert_then_delay("z1d", "z1d", "z1d_in", plan, bindings, setup, body)
    if plan.force_corrector is not None:
        body.append("fc_z1d = z1d")  # the z1d sent (after its A/D), for the next tick's correction
    # 4. the compensator
    comp_out = list(plan.compensator_outputs)
    comp_targets = ["z1c"] + [f"y_{name}" for name in comp_out[1:]]
    if _inlined(plan.compensator) and not plan.measured and plan.compensator is not plan.numerical:
        lines, xs = _stepper_code(plan.compensator, "cs_", [z1d_in], comp_targets)
        body += lines
        if xs:
            states[plan.compensator] = xs
    else:
        bindings["step_c"] = plan.compensator.step
        args = f"{z1d_in}, {z1m}" if plan.measured else z1d_in
        body.append(f"{', '.join(comp_targets)} = step_c({args})")
    demand = _convert_then_delay("z1c", "z1c", "z1c_out", plan, bindings, setup, body)
    # 5. actuate, 6. advance
    if code is not None:
        body += code.actuate.format(z1c=demand).splitlines()
        body += code.advance.splitlines()
    else:
        body += [f"actuate({demand})", "advance()"]
    # record the row
    local = {"f": "f", "z1": "z1", "z1d": "z1d", "z1c": "z1c", "w": "w", "z1m": z1m}
    local.update({name: f"y_{name}" for name in num_out[1:] + comp_out[1:]})
    local.update({o.name: f"s_{o.name}" for o in plan.sense_observables})
    offset = len(plan.sense_observables)
    for i, o in enumerate(plan.advance_observables):
        bindings[f"ob{offset + i}"] = o.buffer
        local[o.name] = f"ob{offset + i}[{int(o.index)}]"
    body += [f"col{i}[k] = {local[c]}" for i, c in enumerate(plan.columns)]
    if plan.pose_every:
        bindings["pose_state"] = phys.pose_state
        setup.append("next_pose = 0")
        body += ["if k == next_pose:", "    pose_t.append(k)", "    pose_q.append(pose_state())",
                 f"    next_pose += {int(plan.pose_every)}"]
    # the checks: divergence of the demand, the physical substructure's faults, the monitors
    bindings["DIVERGENCE"] = DIVERGENCE
    body += [f"if not {-DEMAND_LIMIT!r} < z1c < {DEMAND_LIMIT!r}:", "    reason = DIVERGENCE", "    break"]
    if code is not None:
        body += [f"if {code.fault}:", "    reason = fault()", "    if reason is not None:", "        break"]
    else:
        body += ["reason = fault()", "if reason is not None:", "    break"]
    for i, (name, monitor) in enumerate(plan.monitors):
        if hasattr(monitor, "inline"):  # a monitor that writes its check as statements (milsim.monitors)
            value = tuple(local[n] for n in name) if isinstance(name, tuple) else local[name]
            more, lines, checks = monitor.inline(f"mn{i}_", value)
            bindings.update(more)
            setup += lines
            body += checks
            continue
        bindings[f"mon{i}"] = monitor.check
        args = ", ".join(local[n] for n in name) if isinstance(name, tuple) else local[name]
        body += [f"reason = mon{i}({args})", "if reason is not None:", "    break"]

    # the function
    init = []
    for stepper, xs in states.items():
        bindings[f"init_{xs[0]}"] = [float(v) for v in stepper.state]
        init.append(f"{', '.join(xs)}{',' if len(xs) == 1 else ''} = init_{xs[0]}")
    finals = ", ".join(f"[{', '.join(xs)}]" for xs in states.values())
    loop_vars = "k, z0k, nk, nzk" if plan.displacement_noise else "k, z0k, nk"
    if streaming:
        inputs = ("zip(range(b0, b1), z0[b0:b1], n[b0:b1], n_z1[b0:b1])" if plan.displacement_noise
                  else "zip(range(b0, b1), z0[b0:b1], n[b0:b1])")
    else:
        inputs = "zip(range(len(z0)), z0, n, n_z1)" if plan.displacement_noise else "zip(range(len(z0)), z0, n)"
    # every binding becomes a keyword default of run: a local variable of the tick (the fastest lookup)
    columns = ", ".join(f"col{i}" for i in range(len(plan.columns)))
    args = "z0, n, n_z1, columns, blocks, on_block" if streaming else "z0, n, n_z1, columns"
    lines = [f"def run({args}, *, {', '.join(f'{name}={name}' for name in bindings)}):",
             f"    {columns}, = columns", "    pose_t = []", "    pose_q = []", "    reason = None", "    k = -1"]
    lines += ["    " + s for s in init + setup]
    # Ctrl-C inside an interrupt scope ends the run at the interrupted tick (a tick that did not finish
    # is not counted); outside one it propagates (catching() is False). A try costs nothing per tick.
    bindings["catching"] = _catching
    bindings["INTERRUPTED"] = INTERRUPTED
    if streaming:
        lines.append("    streamed = 0")
    lines.append("    try:")
    if streaming:
        # a stop breaks the inner loop and skips its else, which hands a whole block to the callback; the
        # ticks handed over count as done even if Ctrl-C lands in the callback
        lines += ["        for b0, b1 in blocks:", f"            for {loop_vars} in {inputs}:"]
        lines += ["    " + _INDENT + "    " + s for s in body]
        lines += ["            else:", "                streamed = b1", "                on_block(b1)",
                  "                continue", "            break"]
    else:
        lines.append(f"        for {loop_vars} in {inputs}:")
        lines += ["    " + _INDENT + s for s in body]
    lines += ["    except KeyboardInterrupt:", "        if not catching():", "            raise",
              "        reason = INTERRUPTED", "        k = k - 1 if k >= 0 else -1"]
    if streaming:
        lines += ["        if k + 1 < streamed:", "            k = streamed - 1"]
    lines.append(f"    return k + 1, pose_t, pose_q, reason, ({finals}{',' if len(states) == 1 else ''})")
    return "\n".join(lines) + "\n", bindings, states
