"""The benchmark's physical substructure as its reference model computes it: the CONTROL PLANT subsystem of
``vRTHS_MDOF_SimRT_PI.slx`` (SID 619) with its actuator capacity, as a
:class:`milsim.physical.PhysicalSubstructure` (:class:`ControlPlant`).

Blocks (block paths of ``vRTHS_MDOF_SimRT_PI.slx``; parameters from ``F1_input_file.m``)::

    CONTROL PLANT/ACTUATOR MODEL (SID 713), input y_gc = u [m], output the actuator force:
      Gain3 (718)                    gain * u
      Sum2 (719)                     e = gain u - x              (x: the specimen displacement X_int)
      Servo-valve dynamics (721)     q = a1_beta0 / (s^2 + beta1 s + beta2) e
      Gain1 (717), Derivative (716)  csi = d(a2 x)/dt            (control-structure interaction)
      Sum3 (720)                     q - csi
      Actuator dynamics (722)        F_act = 1 / (s + a3) (q - csi)
      Saturation (928)               F = clip(F_act, -8900, 8900) N   (the author's addition, README note 2)
    CONTROL PLANT/EXPERIMENTAL SUBSTRUCTURE (724)   x = F / (m_e s^2 + c_e s + k_e)
    CONTROL PLANT/FEEDBACK FORCE (525)              f = KE x + CE Dx + ME DDx, Dx and DDx by two
                                                    Derivative blocks (531, 532) in series

The gain multiplies the command inside the inner loop, so x itself is the specimen displacement the
sensors read (``SENSORS``, gains 1) and F the force on it; u -> x is the benchmark's
``gain * feedback(Gs * feedback(Ga * Gest, Gcsi), 1)`` (:func:`milsim.rths.plant_transfer_function`).

How each block is computed here (options of :class:`ControlPlant`):

- ``solver='exact'`` (the default): the continuous blocks, with csi = a2 x' exactly, as one linear system
  sampled exactly under the held command (ZOH: the D/A's output is constant over a tick), so the only
  discretisation error is the float rounding of the transition matrices (1e-16 relative). With the
  capacity's saturation the system is piecewise linear: each tick is stepped exactly in the mode
  (free, or F held at +-8900 N) it starts in, and a tick whose mode changes is stepped again in
  ``substeps`` exact sub-steps, each in the mode it starts in (the switch is placed to T/substeps).
- ``solver='ode4'``: the reference's own integration, Simulink's fixed-step ``ode4`` (classical
  Runge-Kutta at the tick, F3_simulation_PI.m) with the Derivative block 716 as Simulink computes it,
  (u(t) - u(t_prev)) / (t - t_prev) from the last major step: at a tick the backward difference of the
  two last ticks, inside a step the secant from the tick. This numerical derivative inside the
  continuous loop lowers the damping of the plant's 67 Hz pole pair, and the plant itself becomes
  unstable near 3 kHz (open loop; the PI loop stays stable down to about 1 kHz).
- ``force='derivative'`` (the reference): the FEEDBACK FORCE's Derivative blocks at the ticks (Simulink's
  major steps): Dx = (x_k - x_k-1) / T, DDx = (Dx_k - Dx_k-1) / T, zero initial outputs; the inertia
  term lags a tick, the damping term half a tick. ``force='exact'``: f = F, the force the actuator
  applies (the earlier milsim timing).
- ``capacity_mode='check'`` (the default): the test stops when |F_act| exceeds the capacity at a tick
  (the benchmark's ``F4_evaluation.m`` check, "The actuator capacity was exceeded."), through
  :meth:`fault`; ``'saturate'``: the Saturation block 928 clips the force, as the author's model does.
  A saturated loop that has gone unstable runs on with a bounded force, so under saturation
  :meth:`fault` also stops a test whose force has been clipped at more than half of the ticks of the
  last quarter second (:data:`SATURATION_WINDOW`): a quarter second is about a period of the frame's
  first mode (3.6 Hz), whose peaks an earthquake clips for a few milliseconds each; an actuator clipped
  over most of a whole period no longer follows its command.
"""

from __future__ import annotations

import collections
import math

import numpy as np
import scipy.linalg

from milsim.lti import DiscreteSS
from milsim.physical import Observable

from .plant import DIVERGENCE_LIMIT, PlantParameters

__all__ = ["CAPACITY", "CAPACITY_MODES", "FORCE_SENSING", "SOLVERS", "SATURATION_WINDOW", "plant_matrices",
           "exact_block", "exact_blocks", "ControlPlant"]

#: The benchmark's actuator capacity [N]: ACTUATOR MODEL/Saturation (SID 928) of vRTHS_MDOF_SimRT_PI.slx and
#: the (commented) check at the end of F4_evaluation_PI.m.
CAPACITY = 8900.0
#: What happens at the capacity: stop the test (the check), or clip the force (the Saturation block).
CAPACITY_MODES = ("check", "saturate")
#: How the load cell's force is formed (module docstring).
FORCE_SENSING = ("derivative", "exact")
#: How the continuous blocks are integrated (module docstring).
SOLVERS = ("exact", "ode4")

#: Under ``capacity_mode='saturate'``: (window [s], fraction of its ticks) with the force clipped that stops
#: the test (module docstring).
SATURATION_WINDOW = (0.25, 0.5)

#: State of the plant, in this order: the servo-valve's two states (controllable form, q = a1_beta0 s1),
#: the actuator force F_act [N], the specimen displacement x [m] and velocity v [m/s].
STATES = ("s1", "s2", "F_act", "x", "v")


def plant_matrices(params: PlantParameters, *, saturated: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """The continuous plant, state :data:`STATES`, as ``(A, B)`` with inputs (u [m], F_hold [N]).

    Free (``saturated=False``): the specimen is driven by F_act, and the F_hold column is zero. Saturated:
    the specimen is driven by the held force F_hold (+-capacity) while F_act evolves on (the Saturation
    block 928 has no effect on the actuator's own state)."""
    ts, sp = params.transfer, params.specimen
    m, c, k = sp.mass, sp.damping, sp.stiffness
    a = np.array([
        [0.0, 1.0, 0.0, 0.0, 0.0],
        [-ts.b2, -ts.b1, 0.0, -1.0, 0.0],          # s2' = -beta2 s1 - beta1 s2 + (gain u - x)
        [ts.a1_b0, 0.0, -ts.a3, 0.0, -ts.a2],      # F_act' = q - a3 F_act - a2 v
        [0.0, 0.0, 0.0, 0.0, 1.0],
        [0.0, 0.0, 0.0 if saturated else 1.0 / m, -k / m, -c / m],
    ])
    b = np.zeros((5, 2))
    b[1, 0] = ts.gain
    if saturated:
        b[4, 1] = 1.0 / m
    return a, b


def _zoh(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n], block[:n, n:] = a, b
    e = scipy.linalg.expm(block * dt)
    return e[:n, :n], e[:n, n:]


def _exact_block(ad: np.ndarray, bd: np.ndarray, tick: float, name: str) -> DiscreteSS:
    # x and F_act at t_k+1 straight from the state at t_k and u_k (update, then output)
    c = np.zeros((2, 5))
    c[0, 3], c[1, 2] = 1.0, 1.0
    return DiscreteSS(ad, bd, c @ ad, c @ bd, tick, ("u",), ("x", "F_act"), name=name,
                      method="zoh, update-then-output")


def exact_block(params: PlantParameters, tick: float, name: str = "control plant") -> DiscreteSS:
    """The block :class:`ControlPlant` steps with ``solver='exact'`` and ``capacity_mode='check'``: input u [m],
    outputs (x [m], F_act [N]) at t_k+1 from the state at t_k (update, then output), the plant sampled exactly
    under the held command. The same matrices, bit for bit, without the plant's other state and its scalar
    stepper (:mod:`milsim.rths_batch` steps many such blocks at once)."""
    a, b = plant_matrices(params)
    ad, bd = _zoh(a, b[:, :1], float(tick))
    return _exact_block(ad, bd, float(tick), name)


def exact_blocks(plants, tick: float, name: str = "control plant") -> list[DiscreteSS]:
    """:func:`exact_block` of each of ``plants`` (PlantParameters), the same matrices bit for bit, with the
    matrix exponentials formed over the whole stack at once (a sweep's setup discretises hundreds of perturbed
    plants; ``tests/test_rths_batch.py`` checks the bits against :func:`exact_block`)."""
    tick = float(tick)
    if not plants:
        return []
    pairs = [plant_matrices(p) for p in plants]
    n = pairs[0][0].shape[0]
    block = np.zeros((len(pairs), n + 1, n + 1))
    for i, (a, b) in enumerate(pairs):
        block[i, :n, :n], block[i, :n, n:] = a, b[:, :1]
    e = scipy.linalg.expm(block * tick)
    return [_exact_block(e[i, :n, :n], e[i, :n, n:], tick, name) for i in range(len(pairs))]


def _choice(label: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ValueError(f"{label} must be one of {', '.join(allowed)}, got {value!r}")
    return value


class ControlPlant:
    """The benchmark's CONTROL PLANT (module docstring): command u [m] in, the specimen displacement x [m]
    and the load cell's force f [N] out, with the actuator capacity.

    Implements :class:`milsim.physical.PhysicalSubstructure`; declares the observable ``F``, the force
    the actuator applies to the specimen (``Force_act``, the To Workspace block 763, after the Saturation),
    read with (f, x) at the tick.

    Parameters
    ----------
    params : PlantParameters
    tick : float
        Control tick [s] (the reference's fixed step ``dt_rths``).
    force : {'derivative', 'exact'}
    solver : {'exact', 'ode4'}
    capacity : float
        Actuator capacity [N], > 0 (:data:`CAPACITY`).
    capacity_mode : {'check', 'saturate'}
    divergence_limit : float
        |x| [m] above which :meth:`fault` stops the test.
    substeps : int
        Exact sub-steps of a tick whose saturation mode changes (``solver='exact'``), >= 2.
    """

    def __init__(self, params: PlantParameters, tick: float, *, force: str = "derivative", solver: str = "exact",
                 capacity: float = CAPACITY, capacity_mode: str = "check", divergence_limit: float = DIVERGENCE_LIMIT,
                 substeps: int = 32, name: str = "control plant"):
        if not (math.isfinite(tick) and tick > 0):
            raise ValueError(f"tick must be a finite time > 0 s, got {tick!r}")
        if not (math.isfinite(capacity) and capacity > 0):
            raise ValueError(f"actuator capacity must be a finite force > 0 N, got {capacity!r}")
        if isinstance(substeps, bool) or int(substeps) != substeps or substeps < 2:
            raise ValueError(f"substeps must be an integer >= 2, got {substeps!r}")
        self.params = params
        self.tick = float(tick)
        self.name = name
        self.force = _choice("force", force, FORCE_SENSING)
        self.solver = _choice("solver", solver, SOLVERS)
        self.capacity_mode = _choice("capacity_mode", capacity_mode, CAPACITY_MODES)
        self.capacity = float(capacity)
        self.divergence_limit = float(divergence_limit)
        self.substeps = int(substeps)
        sp = params.specimen
        self._ke, self._ce, self._me = sp.stiffness, sp.damping, sp.mass
        self._observed = [0.0]  # F at the current tick
        self.observables = {"F": Observable("F", "N", "force the actuator applies to the specimen (Force_act, "
                                                      "after the capacity's saturation)", "state", 0, "sense",
                                            self._observed)}
        self.recorded = ("F",)
        a, b = plant_matrices(params)
        self._a_free, self._b_free = a, b
        self._a_sat, self._b_sat = plant_matrices(params, saturated=True)
        ad, bd = _zoh(a, b[:, :1], self.tick)
        self._ad, self._bd = ad, bd[:, 0]
        self._fast = self.solver == "exact" and self.capacity_mode == "check"
        window, fraction = SATURATION_WINDOW
        self._window = max(1, int(round(window / self.tick)))
        self._window_limit = fraction * self._window
        if self._fast:
            self._stepper = _exact_block(ad, bd, self.tick, name).stepper()
        elif self.solver == "exact":
            h = self.tick / self.substeps
            self._steps = {}
            for mode, (am, bm) in ((0, (a, b)), (1, (self._a_sat, self._b_sat))):
                self._steps[mode] = (_zoh(am, bm, self.tick), _zoh(am, bm, h))
        self.reset()

    # ----------------------------------------------------------------- the PhysicalSubstructure protocol
    def reset(self) -> None:
        if self._fast:
            self._stepper.reset()
        self._y = np.zeros(5)
        self._u = 0.0
        self._x = self._x1 = 0.0     # x at t_k and t_k-1
        self._dx = 0.0               # Derivative 531's output at t_k (zero initial output)
        self._f = 0.0
        self._f_act = 0.0
        self._csi_x1 = 0.0           # a2 x at the last major step (Derivative 716's memory)
        self._started = False        # Derivative 716 gives 0 at the first step (zero initial output)
        self._observed[0] = 0.0
        self._saturated_ticks = 0
        self._peak = 0.0
        self._clipped = collections.deque()  # ticks (indices) in the window that ended clipped
        self._ticks = 0

    def sense(self) -> tuple[float, float]:
        return self._f, self._x

    def actuate(self, z1c: float) -> None:
        self._u = z1c

    def advance(self) -> None:
        x_old = self._x
        if self._fast:
            x, f_act = self._stepper.step(self._u)
            f_applied = f_act
        else:
            if self.solver == "exact":
                self._step_exact()
            else:
                self._step_ode4()
            x, f_act = float(self._y[3]), float(self._y[2])
            f_applied = self._clip(f_act)
            if f_applied != f_act:
                self._saturated_ticks += 1
                self._clipped.append(self._ticks)
            while self._clipped and self._clipped[0] <= self._ticks - self._window:
                self._clipped.popleft()
            self._ticks += 1
        self._x1, self._x = x_old, x
        self._f_act = f_act
        self._observed[0] = f_applied
        a = abs(f_act)
        if a > self._peak:
            self._peak = a
        if self.force == "exact":
            self._f = f_applied
        else:  # FEEDBACK FORCE (525): KE*x + CE*x' + ME*x'' with Derivative blocks 531, 532 at the ticks
            dx = (x - x_old) / self.tick
            ddx = (dx - self._dx) / self.tick
            self._dx = dx
            self._f = self._ke * x + self._ce * dx + self._me * ddx

    def fault(self) -> str | None:
        if not abs(self._x) < self.divergence_limit:
            return f"divergence ({self.name} displacement {self._x!r} m beyond {self.divergence_limit} m)"
        if self.capacity_mode == "check" and not abs(self._f_act) <= self.capacity:
            return (f"actuator capacity exceeded: |F| = {abs(self._f_act):.0f} N > {self.capacity:.0f} N "
                    "(the benchmark's actuator)")
        if self.capacity_mode == "saturate" and len(self._clipped) > self._window_limit:
            window, fraction = SATURATION_WINDOW
            return (f"divergence: the actuator force was held at its {self.capacity:.0f} N capacity over more than "
                    f"{fraction:.0%} of the last {window:g} s (the loop no longer follows its command)")
        return None

    def counters(self) -> dict[str, float]:
        """``saturated_ticks`` (ticks ending with the force clipped) and ``peak_force`` (max |F_act| [N])."""
        return {"saturated_ticks": float(self._saturated_ticks), "peak_force": float(self._peak)}

    # ----------------------------------------------------------------- integration
    def _clip(self, f: float) -> float:
        if self.capacity_mode != "saturate":
            return f
        lim = self.capacity
        return lim if f > lim else (-lim if f < -lim else f)

    def _mode(self, y: np.ndarray) -> tuple[int, float]:
        """(0, 0) while the force is inside the capacity, else (1, the held force +-capacity)."""
        f = y[2]
        if self.capacity_mode == "saturate" and abs(f) > self.capacity:
            return 1, math.copysign(self.capacity, f)
        return 0, 0.0

    def _step_exact(self) -> None:
        y, inputs = self._y, np.empty(2)
        inputs[0] = self._u
        mode, hold = self._mode(y)
        (ad, bd), _ = self._steps[mode]
        inputs[1] = hold
        new = ad @ y + bd @ inputs
        if self._mode(new)[0] != mode:  # the force crosses the capacity during the tick
            new = y
            for _ in range(self.substeps):
                mode, hold = self._mode(new)
                _, (ad, bd) = self._steps[mode]
                inputs[1] = hold
                new = ad @ new + bd @ inputs
        self._y = new

    def _step_ode4(self) -> None:
        """One classical Runge-Kutta step of the plant as Simulink's ode4 runs the reference model, with the
        Derivative block 716 from the last major step."""
        ts, sp = self.params.transfer, self.params.specimen
        h = self.tick
        a1b0, a2, a3, b1, b2, gain = ts.a1_b0, ts.a2, ts.a3, ts.b1, ts.b2, ts.gain
        m, c, k = sp.mass, sp.damping, sp.stiffness
        clip = self._clip
        ge = gain * self._u
        s1, s2, fa, x, v = (float(value) for value in self._y)
        csi_x = a2 * x
        csi = (csi_x - self._csi_x1) / h if self._started else 0.0  # the major step's output at t_k
        self._csi_x1 = csi_x
        self._started = True

        def rates(s1, s2, fa, x, v, csi):
            return s2, -b2 * s1 - b1 * s2 + (ge - x), a1b0 * s1 - csi - a3 * fa, v, (clip(fa) - c * v - k * x) / m

        k1 = rates(s1, s2, fa, x, v, csi)
        y2 = [s1 + 0.5 * h * k1[0], s2 + 0.5 * h * k1[1], fa + 0.5 * h * k1[2], x + 0.5 * h * k1[3],
              v + 0.5 * h * k1[4]]
        k2 = rates(*y2, (a2 * y2[3] - csi_x) / (0.5 * h))
        y3 = [s1 + 0.5 * h * k2[0], s2 + 0.5 * h * k2[1], fa + 0.5 * h * k2[2], x + 0.5 * h * k2[3],
              v + 0.5 * h * k2[4]]
        k3 = rates(*y3, (a2 * y3[3] - csi_x) / (0.5 * h))
        y4 = [s1 + h * k3[0], s2 + h * k3[1], fa + h * k3[2], x + h * k3[3], v + h * k3[4]]
        k4 = rates(*y4, (a2 * y4[3] - csi_x) / h)
        self._y = np.array([y0 + h / 6.0 * (p + 2.0 * q + 2.0 * r + s)
                            for y0, p, q, r, s in zip((s1, s2, fa, x, v), k1, k2, k3, k4)])
