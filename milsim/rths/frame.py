"""The 3-storey frame: its numerical substructure (the frame less the specimen) and the monolithic
reference (the whole frame), both discretised as the loop samples them.

Two discretisations, one for each timing (:mod:`milsim.rths.timing`):

- ``"reference"``, as ``vRTHS_MDOF_SimRT_PI.slx`` computes it: the NUMERICAL SUBSTRUCTURE's State-Space
  block (SID 519) is continuous, driven by the ground acceleration of the record's From File block
  (linear interpolation between samples) and by the held output of the Unit Delay (SID 521) on the
  force. Sampled exactly: first-order hold (FOH) on ag between ticks, zero-order hold on the force,
  output x_t[k] = C x(t_k) (:func:`foh_matrices`). The monolithic reference is ``lsim`` of the whole
  frame on the same samples of ag (F3_simulation_PI.m), FOH for a record as smooth as these.
- ``"milsim-zero-delay"``, milsim's earlier timing: ZOH with ag[k-1] over [t_k-1, t_k) and the force
  of tick k, in update-then-output form (the force enters the numerical part without delay).
"""

from __future__ import annotations

import control
import numpy as np
import scipy.linalg
import scipy.signal

from milsim.lti import DiscreteSS

from .data import TICK, BuildingCase
from .plant import Specimen

__all__ = ["reference_system", "numerical_substructure", "numerical_substructures", "monolithic_reference",
           "frame_system", "foh_matrices", "DISCRETISATIONS"]

#: The numerical substructure's two discretisations (module docstring).
DISCRETISATIONS = ("reference", "milsim-zero-delay")

def _frame_matrices(case: BuildingCase, specimen: Specimen | None):
    m, c, k = case.M.copy(), case.C.copy(), case.K.copy()
    if specimen is not None:
        m[0, 0] -= specimen.mass
        c[0, 0] -= specimen.damping
        k[0, 0] -= specimen.stiffness
    return m, c, k


def frame_system(case: BuildingCase, specimen: Specimen | None):
    """First-order form of the frame (less ``specimen``, if given): ``(A, B_ag, B_f, C)`` with state
    (x, x'), inputs ag [m/s^2] and the floor-1 force f [N], outputs the floors' x [m] (module docstring of
    :mod:`milsim.rths`)."""
    mn, cn, kn = _frame_matrices(case, specimen)
    n = mn.shape[0]
    minv = np.linalg.inv(mn)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-minv @ kn, -minv @ cn]])
    b_ag = np.concatenate([np.zeros(n), -minv @ case.M @ np.ones(n)])[:, None]
    b_f = np.concatenate([np.zeros(n), -minv[:, 0]])[:, None]
    c = np.hstack([np.eye(n), np.zeros((n, n))])
    return a, b_ag, b_f, c


def reference_system(case: BuildingCase) -> control.StateSpace:
    """The whole frame, M x'' + C x' + K x = -M iota ag: input 'ag', outputs 'x1', 'x2', 'x3' [m]."""
    a, b_ag, _, c = frame_system(case, None)
    return control.ss(a, b_ag, c, np.zeros((3, 1)), inputs="ag", outputs=["x1", "x2", "x3"], name="reference")


def foh_matrices(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact sampling of x' = A x + B u(t) with u linear between samples: ``(Phi, Gamma, Lambda)`` with

        x[k+1] = Phi x[k] + Gamma u[k] + Lambda (u[k+1] - u[k])

    (Phi = e^(A dt), Gamma = int_0^dt e^(A s) ds B, Lambda = 1/dt int_0^dt e^(A (dt - s)) s ds B), from one
    matrix exponential of the system augmented by u and its slope."""
    n, m = b.shape
    block = np.zeros((n + 2 * m, n + 2 * m))
    block[:n, :n], block[:n, n:n + m] = a, b
    block[n:n + m, n + m:] = np.eye(m)
    e = scipy.linalg.expm(block * dt)
    return e[:n, :n], e[:n, n:n + m], e[:n, n + m:] / dt


def _foh_block(a, b_foh, b_zoh, c, dt):
    """State-space (A, B, C, D) of the FOH-sampled system (inputs: the FOH ones, then the ZOH ones) in the
    coordinates xi[k] = x[k] - Lambda u[k], where it needs no future input:
    xi[k+1] = Phi xi[k] + (Phi Lambda + Gamma - Lambda) u[k] + Gamma_z w[k], y[k] = C xi[k] + C Lambda u[k]."""
    phi, gamma, lam = foh_matrices(a, b_foh, dt)
    bd = [phi @ lam + gamma - lam]
    dd = [c @ lam]
    if b_zoh is not None:
        _, gamma_z, _ = foh_matrices(a, b_zoh, dt)
        bd.append(gamma_z)
        dd.append(np.zeros((c.shape[0], b_zoh.shape[1])))
    return phi, np.hstack(bd), c, np.hstack(dd)


def _reference_block(ad, bd, cd, dd, tick: float) -> DiscreteSS:
    """The ``"reference"`` numerical substructure from its FOH-sampled (A, B) and its (C, D) with the x_t row
    (floor 1, what the controller gets) above the floors' rows."""
    return DiscreteSS(ad, bd, cd, dd, tick, ("ag", "f"), ("x_t", "x1", "x2", "x3"), name="numerical",
                      method="foh on ag, zoh on f")


def numerical_substructure(case: BuildingCase, specimen: Specimen, tick: float = TICK,
                           discretisation: str = "reference") -> DiscreteSS:
    """The numerical substructure (module docstring of :mod:`milsim.rths`), sampled at ``tick``.

    ``"reference"``: ``step(ag[k], w[k])`` returns x_t at t_k, which the held force w integrated over
    [t_k-1, t_k) (so the force of tick k acts on x_t[k+1]); outputs ``x_t`` (floor 1, what the controller
    gets), ``x1``, ``x2``, ``x3`` (the floors, as the reference records them in ``Num_resp``).
    ``"milsim-zero-delay"``: ``step(ag[k-1], f[k])`` advances the state over [t_k-1, t_k) and returns
    x_t[k]; outputs ``x1``, ``x2``, ``x3``.
    """
    if discretisation not in DISCRETISATIONS:
        raise ValueError(f"discretisation must be one of {', '.join(DISCRETISATIONS)}, got {discretisation!r}")
    a, b_ag, b_f, c = frame_system(case, specimen)
    if discretisation == "reference":
        ad, bd, cd, dd = _foh_block(a, b_ag, b_f, c, tick)
        return _reference_block(ad, bd, np.vstack([cd[:1], cd]), np.vstack([dd[:1], dd]), tick)
    block = DiscreteSS.from_lti(control.ss(a, np.hstack([b_ag, b_f]), c, np.zeros((3, 2))), tick, method="zoh",
                                inputs=("ag", "f"), outputs=("x1", "x2", "x3"), name="numerical")
    return DiscreteSS(block.A, block.B, block.C @ block.A, block.C @ block.B, tick, block.inputs, block.outputs,
                      name="numerical", method="zoh, update-then-output")


def numerical_substructures(case: BuildingCase, specimens, tick: float = TICK,
                            discretisation: str = "reference") -> list[DiscreteSS]:
    """:func:`numerical_substructure` of each of ``specimens``, the same matrices bit for bit. The
    ``"reference"`` discretisation forms the frames' inverses, products and matrix exponentials over the
    whole stack at once (a sweep's setup samples hundreds of perturbed specimens; ``tests/test_rths_batch.py``
    checks the bits against :func:`numerical_substructure`); the other one samples them one by one."""
    if discretisation not in DISCRETISATIONS:
        raise ValueError(f"discretisation must be one of {', '.join(DISCRETISATIONS)}, got {discretisation!r}")
    specimens = list(specimens)
    if discretisation != "reference" or not specimens:
        return [numerical_substructure(case, sp, tick, discretisation) for sp in specimens]
    frames = [_frame_matrices(case, sp) for sp in specimens]
    mn, cn, kn = (np.stack([f[j] for f in frames]) for j in range(3))
    count, n = mn.shape[0], mn.shape[1]
    minv = np.linalg.inv(mn)
    # frame_system's A, B_ag and B_f of every specimen (its operations, on the stack)
    a = np.zeros((count, 2 * n, 2 * n))
    a[:, :n, n:] = np.eye(n)
    a[:, n:, :n], a[:, n:, n:] = -minv @ kn, -minv @ cn
    b_ag = -minv @ case.M @ np.ones(n)
    b_f = -minv[:, :, 0]
    c = np.hstack([np.eye(n), np.zeros((n, n))])
    # foh_matrices of (A, B_ag) and of (A, B_f): one input each, so blocks of 2n + 2
    size = 2 * n + 2
    blocks = np.zeros((2, count, size, size))
    for j, b in enumerate((b_ag, b_f)):
        blocks[j, :, :2 * n, :2 * n] = a
        blocks[j, :, n:2 * n, 2 * n] = b
        blocks[j, :, 2 * n, 2 * n + 1] = 1.0
    e = scipy.linalg.expm(blocks * tick)
    phi, gamma, lam = e[0, :, :2 * n, :2 * n], e[0, :, :2 * n, 2 * n:2 * n + 1], e[0, :, :2 * n, 2 * n + 1:] / tick
    gamma_z = e[1, :, :2 * n, 2 * n:2 * n + 1]
    bd = np.concatenate([phi @ lam + gamma - lam, gamma_z], axis=2)
    dd = np.concatenate([c @ lam, np.zeros((count, n, 1))], axis=2)
    cd = np.vstack([c[:1], c])
    dd = np.concatenate([dd[:, :1], dd], axis=1)
    return [_reference_block(phi[i], bd[i], cd, dd[i], tick) for i in range(count)]


def simulate_block(a, b, c, d, u: np.ndarray) -> np.ndarray:
    """y[k] = C x[k] + D u[k], x[k+1] = A x[k] + B u[k] from x[0] = 0 for a single input ``u`` (N,):
    (N, ny), mode by mode (A diagonalised; each mode a first-order recursion run by ``lfilter``)."""
    u = np.asarray(u, dtype=float)
    lam, v = np.linalg.eig(a)
    if np.linalg.cond(v) > 1e8:  # nearly defective: the plain recursion
        x = np.zeros(a.shape[0])
        out = np.empty((u.size, c.shape[0]))
        for k in range(u.size):
            out[k] = c @ x + d[:, 0] * u[k]
            x = a @ x + b[:, 0] * u[k]
        return out
    g = np.linalg.solve(v, b[:, 0])
    modes = np.empty((a.shape[0], u.size), dtype=complex)
    for i, (pole, gain) in enumerate(zip(lam, g)):
        modes[i] = scipy.signal.lfilter([0.0, gain], [1.0, -pole], u.astype(complex))
    return ((c @ v) @ modes).real.T + np.outer(u, d[:, 0])


def monolithic_reference(case: BuildingCase, ag: np.ndarray, tick: float = TICK,
                         discretisation: str = "reference") -> np.ndarray:
    """Response of the whole frame to ``ag`` [m/s^2] at every tick: (N, 3) [m].

    ``"reference"``: FOH between the samples (``lsim`` of F3_simulation_PI.m on a smooth record);
    ``"milsim-zero-delay"``: ZOH, ag[k] held over [t_k, t_k+1), as that timing's numerical part.
    """
    if discretisation not in DISCRETISATIONS:
        raise ValueError(f"discretisation must be one of {', '.join(DISCRETISATIONS)}, got {discretisation!r}")
    a, b_ag, _, c = frame_system(case, None)
    ag = np.asarray(ag, dtype=float)
    if discretisation == "reference":
        ad, bd, cd, dd = _foh_block(a, b_ag, None, c, tick)
        return simulate_block(ad, bd, cd, dd, ag)
    block = DiscreteSS.from_lti(reference_system(case), tick, method="zoh", inputs=("ag",),
                                outputs=("x1", "x2", "x3"), name="reference")
    return simulate_block(block.A, block.B, block.C, np.zeros((3, 1)), ag)
