"""Stability reports at the hover equilibrium, right on the manifold.

    se3drake linearize SCENARIO.yaml [--out DIR]

1. The equilibrium: ``x = xbar``, ``v = 0``, the attitude the extraction returns at
   hover (``R(-m g e3, xbar)``, or ``Q(-m g e3, xbar)`` with its sign), ``Omega = 0``.
   It is checked to be one (the closed-loop vector field vanishes there).
2. Drake's ``Linearize`` of the whole diagram, through the AutoDiffXd conversion of
   every block (exact derivatives, no finite differences): ``d(dx)/dt = A dx`` in
   the coordinates of the embedding (9 numbers for R, 4 for Q).
3. The reduction to the tangent space.  At a point of SO(3) the tangent space is
   ``{Rbar S(w)}`` (3 directions of the 9), at a unit quaternion ``{Qbar * (0, w)/2}``
   (3 of 4).  The manifold is invariant, so with the basis ``B = [T N]`` (T tangent,
   N normal) ``B^-1 A B = [[A_t, *], [0, A_n]]``.  The eigenvalues of ``A_t`` are the
   stability information; those of ``A_n`` only say how the embedding's normal
   directions (``R^T R - I``, ``|Q|^2 - 1``) decay, which the true system never
   leaves: they are listed apart as spurious (here ``-k_manifold``).
4. Modes: damping ratio, natural frequency, time constant, and where each mode
   lives (the share of its eigenvector in position, velocity, attitude and angular
   velocity).
5. A check against the design: at hover the loop in error coordinates is block
   triangular (the attitude error obeys (4.7) alone and drives the translational
   error), so the spectrum must be the union of the translational design's poles
   (per axis ``s^2 + k_d s + k_p`` from the law's linearisation) and the
   linearised attitude stabiliser's (``J s^2 + K_Omega s + K`` with
   ``K = K_R diag(A - a_i)`` for (5.3), ``K = K_Q/2 I`` for the quaternion PD,
   ``K = k_R I`` for Lee et al.'s tracker).
"""

import copy
from types import SimpleNamespace

import numpy as np
from pydrake.systems.primitives import Linearize

from se3drake.blocks.estimation.complementary_filter import ComplementaryFilter, MeasuredState
from se3drake.blocks.reference.analytic import Hover
from se3drake.blocks.vehicle.actuator import hover_control
from se3drake.core.errors import InputError
from se3drake.core.geometry import hat, quat_multiply
from se3drake.run.simulate import build
from se3drake.scenarios.tracking import (Scenario, hover_torque_offset, model_offset,
                                         target_function, unheld_torque_offset, validate)
from se3drake.studies.stability_integrals import prediction_words, set_integrals
from se3drake.scenarios.validation import _walk


#: |Re lambda| below this is "marginal" (1/s).
MARGINAL_TOL = 1e-7


#: the scenario blocks whose numbers enter the linearisation (for naming the culprit
#: when a matrix of it is not finite).
_LINEAR_KEYS = ("vehicle", "translational", "extraction", "tracker", "estimator",
                "actuator", "drag", "controller_model", "target_position")


def _extreme_number(scenario, keys=_LINEAR_KEYS):
    """(key path, value) of the number of the blocks ``keys`` farthest from 1 in
    magnitude (the largest |log10 |v||), or None."""
    import math

    best = None
    for key in keys:
        for path, v in _walk(getattr(scenario, key, None), key):
            v = float(v)
            if v == 0.0 or not math.isfinite(v):
                continue
            score = abs(math.log10(abs(v)))
            if best is None or score > best[0]:
                best = (score, path, v)
    return None if best is None else best[1:]


def check_finite(M, what, scenario, keys=_LINEAR_KEYS):
    """``M`` if every entry is finite, else an InputError naming the scenario's most
    extreme number among ``keys`` (a gain or parameter so large, or so small, that a
    product of the linearisation overflows double precision: each number is finite,
    which :func:`se3drake.scenarios.validation.check_numbers` checked, their product is not)."""
    M = np.asarray(M)
    if np.all(np.isfinite(M)):
        return M
    hit = _extreme_number(scenario, keys)
    culprit = (f"{hit[0]} = {hit[1]:g}" if hit is not None else
               ", ".join(k for k in keys if getattr(scenario, k, None) is not None))
    raise InputError(f"{culprit}: {what} is not finite (inf or NaN in double precision: a "
                     "product of the scenario's numbers overflows, though each is finite); "
                     "give gains and parameters of a physical size")


def equilibrium_state(scenario: Scenario, plant, extraction_law):
    """Native state of the hover equilibrium (see module doc)."""
    return hover_state(target_function(scenario)(0.0), plant, extraction_law)


def hover_state(xbar, plant, extraction_law):
    """(native state, native attitude) of hover at ``xbar``: v = 0, the extraction's
    hover attitude (its quaternion, with its sign, for a quaternion plant), Omega = 0."""
    xbar = np.asarray(xbar, dtype=float)
    if plant.representation == "quaternion":
        att = extraction_law.hover_quaternion(xbar)
    else:
        att = extraction_law.hover_attitude(xbar)
    return plant.make_state(xbar, np.zeros(3), att, np.zeros(3)), att


def so3_bases(R):
    """(T, N) at ``R`` in SO(3) (9 numbers, row-major): ``T = [R S(e_i)]`` (3 tangent
    directions), ``N = [R S_ij]`` with the 6 symmetric ``S_ij`` (normal directions)."""
    R = np.asarray(R, dtype=float).reshape(3, 3)
    Ea = np.column_stack([(R @ hat(e)).reshape(9) for e in np.eye(3)])
    sym = []
    for i in range(3):
        for j in range(i, 3):
            S = np.zeros((3, 3))
            S[i, j] = S[j, i] = 1.0
            sym.append((R @ S).reshape(9))
    return Ea, np.column_stack(sym)


def tangent_bases(plant, attitude):
    """(T, N): bases of the tangent space and its normal complement at the equilibrium."""
    n = plant.num_states
    na = n - 9
    rep = plant.representation
    if rep == "rotation_matrix":
        Ea, Na = so3_bases(attitude)
    elif rep == "quaternion":
        Q = np.asarray(attitude, dtype=float)
        Ea = np.column_stack([0.5 * quat_multiply(Q, np.concatenate(([0.0], e)))
                              for e in np.eye(3)])
        Na = Q.reshape(4, 1)
    else:
        Ea = np.eye(3)
        Na = np.zeros((3, 0))
    T = np.zeros((n, 12))
    T[0:6, 0:6] = np.eye(6)
    T[6:6 + na, 6:9] = Ea
    T[6 + na:n, 9:12] = np.eye(3)
    N = np.zeros((n, Na.shape[1]))
    N[6:6 + na, :] = Na
    return T, N


def state_layout(diagram, context):
    """{subsystem: slice of the diagram's continuous state} for every subsystem with
    continuous states (found by writing markers into each subsystem's context)."""
    n = context.num_continuous_states()
    saved = context.get_continuous_state_vector().CopyToVector()
    out = {}
    for sys in diagram.GetSystems():
        sub = sys.GetMyMutableContextFromRoot(context)
        k = sub.num_continuous_states()
        if k == 0:
            continue
        context.SetContinuousState(np.zeros(n))
        sub.SetContinuousState(np.arange(1.0, k + 1.0))
        x = context.get_continuous_state_vector().CopyToVector()
        idx = [int(np.flatnonzero(x == j + 1.0)[0]) for j in range(k)]
        if idx != list(range(idx[0], idx[0] + k)):
            raise RuntimeError(f"state_layout: {sys.get_name()}'s states are not contiguous")
        out[sys] = slice(idx[0], idx[0] + k)
    context.SetContinuousState(saved)
    return out


def loop_bases(loop, context, attitude, estimate=None):
    """(T, N, groups) for a whole loop's continuous state at the equilibrium.

    The plant's block is :func:`tangent_bases`; the complementary filter's ``R_hat``
    (first 9 of its 12 states) gets :func:`so3_bases` at ``estimate`` and its
    ``b_hat`` the identity; every other state (actuator: rotor speeds, ...) is
    Euclidean.  ``groups`` lists (name, tangent indices) for :func:`modes`.
    """
    layout = state_layout(loop.diagram, context)
    n = context.num_continuous_states()
    Ts, Ns, groups = [], [], []
    k = 0
    for sys, sl in sorted(layout.items(), key=lambda kv: kv[1].start):
        m = sl.stop - sl.start
        if sys is loop.plant:
            Tp, Np = tangent_bases(loop.plant, attitude)
            names = [(nm, range(k + a, k + b)) for nm, (a, b) in
                     (("position", (0, 3)), ("velocity", (3, 6)), ("attitude", (6, 9)),
                      ("angular_velocity", (9, 12)))]
        elif estimate is not None and sys is loop.estimator and m == 12:
            Ea, Na = so3_bases(estimate)
            Tp = np.zeros((12, 6))
            Tp[0:9, 0:3] = Ea
            Tp[9:12, 3:6] = np.eye(3)
            Np = np.zeros((12, 6))
            Np[0:9, :] = Na
            names = [("attitude_estimate", range(k, k + 3)),
                     ("bias_estimate", range(k + 3, k + 6))]
        else:
            Tp, Np = np.eye(m), np.zeros((m, 0))
            names = [({loop.translational: "integral", loop.tracker: "attitude_integral"}
                      .get(sys, sys.get_name()), range(k, k + m))]
        Tf = np.zeros((n, Tp.shape[1]))
        Tf[sl, :] = Tp
        Nf = np.zeros((n, Np.shape[1]))
        Nf[sl, :] = Np
        Ts.append(Tf)
        Ns.append(Nf)
        groups += [(nm, list(r)) for nm, r in names]
        k += Tp.shape[1]
    return np.hstack(Ts), np.hstack(Ns), groups


def reduce_to_tangent(A, T, N):
    """(A_t, A_n, invariance residual) from ``B^-1 A B`` with ``B = [T N]``."""
    B = np.hstack([T, N])
    M = np.linalg.solve(B, A @ B)
    k = T.shape[1]
    return M[:k, :k], M[k:, k:], float(np.max(np.abs(M[k:, :k]), initial=0.0))


GROUPS = (("position", slice(0, 3)), ("velocity", slice(3, 6)),
          ("attitude", slice(6, 9)), ("angular_velocity", slice(9, 12)))


def modes(A_t, groups=GROUPS):
    """List of dicts, one per eigenvalue of A_t, slowest first.  ``groups``: (name,
    indices or slice) of the tangent coordinates (default: the plant's 12)."""
    lam, V = np.linalg.eig(A_t)
    out = []
    for i in np.argsort(-lam.real):
        z = lam[i]
        w = np.abs(V[:, i]) ** 2
        share = {name: float(np.sum(w[sl]) / np.sum(w)) for name, sl in groups}
        wn = float(abs(z))
        out.append({
            "eigenvalue": [float(z.real), float(z.imag)],
            "natural_frequency_radps": wn,
            "damping_ratio": float(-z.real / wn) if wn > 0 else None,
            "time_constant_s": float(-1.0 / z.real) if z.real < 0 else None,
            "lives_in": [k for k, v in sorted(share.items(), key=lambda kv: -kv[1])
                         if v > 0.01],
            "share": share,
        })
    return out


def predicted_poles(scenario: Scenario, J):
    """The block-by-block prediction of module doc point 5 (complex array), with the
    complementary filter's error poles when the scenario has one; None for a loop
    without a prediction (an actuator with its own dynamics, an unknown tracker).
    InputError naming the culprit (:func:`check_finite`) when a gain so large that the
    design's matrices overflow."""
    with np.errstate(over="ignore", invalid="ignore"):     # checked: check_finite
        return _predicted_poles(scenario, J)


def _predicted_poles(scenario: Scenario, J):
    if getattr(scenario, "actuator", None) is not None:
        return None
    law = scenario.translational
    kp, kd = law.linear_gains()
    poles = []
    drag = getattr(scenario, "drag", None)
    if hasattr(law, "linear_matrix"):       # integral action: (e, e_v, z) per axis
        C = None
        if drag is not None and np.any(np.asarray(drag.rotor_drag, dtype=float) != 0):
            Rbar = np.asarray(scenario.extraction.check().hover_attitude(
                np.asarray(scenario.target_position, dtype=float)), float).reshape(3, 3)
            C = Rbar @ np.diag(np.asarray(drag.rotor_drag, dtype=float)) @ Rbar.T \
                / float(scenario.vehicle.mass)
        rho, delta = model_offset(scenario)
        poles += list(np.linalg.eigvals(law.linear_matrix(rho, delta, C)))
    elif drag is not None and np.any(np.asarray(drag.rotor_drag, dtype=float) != 0):
        # Linear rotor drag at hover, -Rbar D Rbar^T v / m (the quadratic term and the
        # thrust scaling are flat at v = 0): e'' = -kp e - (kd + Rbar D Rbar^T / m) e'.
        # Exact for the point mass; the loop's horizontal poles also feel the drag the
        # translational jet does not model (its Omega_d lags the true one), which the
        # reported deviation shows when the attitude loop is slow.
        Rbar = np.asarray(scenario.extraction.check().hover_attitude(
            np.asarray(scenario.target_position, dtype=float)), dtype=float).reshape(3, 3)
        C = Rbar @ np.diag(np.asarray(drag.rotor_drag, dtype=float)) @ Rbar.T \
            / float(scenario.vehicle.mass)
        A = np.block([[np.zeros((3, 3)), np.eye(3)], [-np.diag(kp), -np.diag(kd) - C]])
        poles += list(np.linalg.eigvals(A))
    else:
        for j in range(3):
            poles += list(np.roots([1.0, kd[j], kp[j]]))
    check_finite(poles, "the translational design's linearised poles", scenario,
                 ("translational", "vehicle", "drag"))
    st = scenario.tracker.check()
    if not hasattr(st, "linear_gains"):
        return None
    # J s^2 + K_Omega s + K per tracker: (5.3) K_R diag(A - a_i); Wen's K_Q/2 (the
    # printed sign: -K_Q/2, a negative stiffness); Lee's k_R (e_R = theta + O(theta^2));
    # the Euler tracker's K3.
    K, kO = st.linear_gains()
    D = np.asarray(kO, dtype=float) * np.eye(3)
    Jinv = np.linalg.inv(J)
    Aatt = np.block([[np.zeros((3, 3)), np.eye(3)], [-Jinv @ K, -Jinv @ D]])
    if getattr(st, "integral", None) is not None:     # (theta, theta', zeta~)
        Aatt = st.integral.linear_matrix(J, K, kO, st.error_gain(), hover_torque_offset(scenario))
    check_finite(Aatt, "the linearised attitude error dynamics J^-1 (K, K_Omega)", scenario,
                 ("tracker", "vehicle"))
    poles += list(np.linalg.eigvals(Aatt))
    if isinstance(scenario.estimator, ComplementaryFilter):
        poles += 3 * list(scenario.estimator.error_poles())
    return np.array(poles, dtype=complex)


def _match(a, b):
    """Max distance between two multisets of complex numbers (greedy matching)."""
    b = list(b)
    worst = 0.0
    for z in sorted(a, key=lambda z: (z.real, z.imag)):
        k = int(np.argmin([abs(z - w) for w in b]))
        worst = max(worst, abs(z - b[k]))
        b.pop(k)
    return worst


def _gyro_bias(scenario):
    s = scenario.sensors
    return np.zeros(3) if s is None else np.asarray(s.gyro_bias, dtype=float)


def linearizable(scenario):
    """None if :func:`linearize_scenario` analyses this loop, else why not."""
    if getattr(scenario, "sample_and_hold", None) is not None:
        return ("has sample_and_hold: a sampled-data loop, analysed by `se3drake "
                "delay-margin` (se3drake.studies.delay_margin)")
    cm = getattr(scenario, "controller_model", None)
    if cm is not None and any(getattr(cm, k) is not None and
                              np.any(np.asarray(getattr(cm, k), dtype=float)
                                     != np.asarray(getattr(scenario.vehicle, k), dtype=float))
                              for k in ("mass", "gravity")):
        law = scenario.translational
        if not hasattr(law, "equilibrium_integral"):
            return ("the controller's model of mass or gravity (controller_model) differs "
                    "from the vehicle's: hover at the target is not an equilibrium (the loop "
                    "settles with an offset; see final_position_error_m of `se3drake "
                    "simulate`)")
        try:                # integral action holds the thrust error at the target
            law.equilibrium_integral(model_offset(scenario)[1])
        except ValueError as e:
            return (f"the controller's model of mass or gravity (controller_model) differs "
                    f"from the vehicle's and the integral cannot hold it with no offset: {e}")
    if unheld_torque_offset(scenario) is not None:
        return unheld_torque_offset(scenario)
    ref = getattr(scenario, "reference", None)
    if ref is not None and not isinstance(ref, Hover):
        return (f"tracks a moving reference (!{type(ref).__name__}): a tracking loop has "
                "no equilibrium to linearise about (its error dynamics are time-varying); "
                "linearise the same loop with a hover reference (no 'reference:' key, or "
                "!Hover) instead")
    est = getattr(scenario, "estimator", None)
    if est is not None and not isinstance(est, (ComplementaryFilter, MeasuredState)):
        return f"has an estimator of unknown kind {type(est).__name__}"
    if isinstance(est, MeasuredState) and np.any(_gyro_bias(scenario) != 0):
        return ("reads the raw biased gyro (MeasuredState, gyro_bias "
                f"{_gyro_bias(scenario).tolist()}): Omega_y = b != 0 at rest enters the "
                "torque, so hover is not an equilibrium")
    return None


def analysis_scenario(scenario: Scenario):
    """(copy of the scenario without noise sources, list of what was removed).

    Noise is not part of the equilibrium: the sensors become exact (noise bounds 0,
    the constant gyro bias kept) and the random wrench is dropped.
    """
    sc = copy.deepcopy(scenario)
    removed = []
    if getattr(sc, "wind", None) is not None:
        removed.append(f"the wind (!{type(sc.wind).__name__}; hover in still air is the "
                       "equilibrium, the drag's damping stays)")
        sc.wind = None
    if getattr(sc, "disturbance", None) is not None:
        sc.disturbance = None
        removed.append("disturbance (random wrench)")
    s = getattr(sc, "sensors", None)
    if s is not None and sc.estimator is not None and (s.attitude_noise > 0 or s.gyro_noise > 0):
        removed.append(f"sensor noise (attitude_noise {s.attitude_noise}, gyro_noise "
                       f"{s.gyro_noise})")
        s.attitude_noise = 0.0
        s.gyro_noise = 0.0
    return sc, removed


def hover_control_of(plant):
    return hover_control(plant.mass, plant.gravity)


def set_equilibrium(scenario: Scenario, loop, context):
    """Write the hover equilibrium into a root context of ``loop.diagram``.

    The plant: :func:`equilibrium_state`; an actuator's states:
    ``model.equilibrium_state(m g, 0, 0, 0)``; a complementary filter:
    ``R_hat = Rbar``, ``b_hat = b`` (the scenario's gyro bias).  Returns a dict with
    ``plant_state``, ``attitude`` (native), ``rotation`` (Rbar), ``actuator_state``
    and ``estimate`` (R_hat or None).
    """
    info = set_hover(loop, context, equilibrium_state(scenario, loop.plant,
                                                      loop.extraction.law),
                     _gyro_bias(scenario))
    return set_integrals(scenario, loop, context, info)


def set_hover(loop, context, state, gyro_bias):
    """Write the hover ``state`` = (plant state, native attitude) into ``context``, with
    the actuator's and the filter's equilibrium (``b_hat = gyro_bias``); the dict of
    :func:`set_equilibrium`."""
    plant = loop.plant
    x0, att = state
    plant.GetMyContextFromRoot(context).SetContinuousState(x0)
    Rbar = plant.rotation_from_state(x0)
    info = {"plant_state": x0, "attitude": att, "rotation": Rbar,
            "actuator_state": None, "estimate": None, "bias_estimate": None}
    act = getattr(loop, "actuator", None)
    if act is not None and act.n_state:
        s0 = np.asarray(act.model.equilibrium_state(hover_control_of(plant)), dtype=float)
        act.set_actuator_state(act.GetMyContextFromRoot(context), s0)
        info["actuator_state"] = s0
    est = loop.estimator
    if est is not None and hasattr(est, "set_estimate"):
        b = np.asarray(gyro_bias, dtype=float)
        est.set_estimate(est.GetMyContextFromRoot(context), Rbar, b)
        info["estimate"], info["bias_estimate"] = Rbar, b
    return info


def linearize_scenario(scenario: Scenario, equilibrium_tol=1e-8):
    """The stability report of a scenario's closed loop at hover (a dict)."""
    validate(scenario)
    why = linearizable(scenario)
    if why is not None:
        raise ValueError(f"{scenario.name}: not analysed: {why}")
    sc, removed = analysis_scenario(scenario)
    loop = build(sc, log=False)
    ctx = loop.diagram.CreateDefaultContext()
    eq = set_equilibrium(sc, loop, ctx)
    out = _linearized_report(scenario.name, loop, ctx, eq,
                             lambda M, what: check_finite(M, what, scenario),
                             lambda: predicted_poles(sc, loop.plant.inertia), equilibrium_tol)
    if out["predicted_eigenvalues"] is not None:
        out["prediction"] = prediction_words(out["prediction"], sc)
    if removed:
        out["removed_for_analysis"] = removed
    if eq["estimate"] is not None:
        out["filter_error_poles"] = [[float(z.real), float(z.imag)]
                                     for z in sc.estimator.error_poles()]
    return out


def linearize_loop(loop, equilibrium_tol=1e-8, name=None):
    """The stability report (the dict of :func:`linearize_scenario`, same keys) of a
    :class:`~se3drake.loops.position_loop.PositionLoop` built in Python, at hover at its
    target: the plant at ``loop.translational.target_position``, v = 0, the extraction's
    hover attitude (its quaternion for a quaternion plant), Omega = 0; an actuator at
    its hover equilibrium, a complementary filter at ``R_hat = Rbar``, ``b_hat = 0``."""
    if getattr(loop, "diagram", None) is None:
        raise ValueError("linearize_loop: the loop has no diagram (built into a caller's "
                         "builder); build it with build_position_loop(...) alone")
    for attr, why in (("sample_and_hold", "has a sample-and-hold: a sampled-data loop "
                       "(se3drake.studies.delay_margin)"),
                      ("reference", "tracks a reference: no equilibrium to linearise "
                       "about; linearise the regulation loop (no reference)")):
        if getattr(loop, attr, None) is not None:
            raise ValueError(f"linearize_loop: not analysed: the loop {why}")
    tr = loop.translational
    if getattr(tr, "target_input", False) or not hasattr(tr, "target_position"):
        raise ValueError("linearize_loop: the translational stage takes its target from an "
                         "input port; build the loop with a fixed target_position")
    name = name or loop.diagram.get_name()
    xbar = np.asarray(tr.target_position, dtype=float)
    ctx = loop.diagram.CreateDefaultContext()
    eq = set_hover(loop, ctx, hover_state(xbar, loop.plant, loop.extraction.law), np.zeros(3))

    def check(M, what):
        M = np.asarray(M)
        if not np.all(np.isfinite(M)):
            raise InputError(f"{name}: {what} is not finite (inf or NaN in double "
                             "precision); give gains and parameters of a physical size")
        return M

    est_law = getattr(getattr(loop, "estimator", None), "law", None)
    has_drag = loop.diagram.HasSubsystemNamed("drag")
    shim = SimpleNamespace(
        actuator=loop.actuator, translational=tr.law, extraction=loop.extraction.law,
        tracker=loop.tracker.stabilizer, drag=None, target_position=xbar,
        vehicle=SimpleNamespace(mass=loop.plant.mass),
        estimator=est_law if isinstance(est_law, ComplementaryFilter) else None)
    known = (not has_drag and (loop.estimator is None or shim.estimator is not None)
             and hasattr(tr.law, "linear_gains"))
    out = _linearized_report(name, loop, ctx, eq, check,
                             lambda: predicted_poles(shim, loop.plant.inertia) if known
                             else None, equilibrium_tol)
    if eq["estimate"] is not None and shim.estimator is not None:
        out["filter_error_poles"] = [[float(z.real), float(z.imag)]
                                     for z in shim.estimator.error_poles()]
    return out


def _linearized_report(name, loop, ctx, eq, check, predict, equilibrium_tol):
    """The report of :func:`linearize_scenario` (without ``removed_for_analysis`` and
    ``filter_error_poles``) of ``loop`` at the equilibrium ``eq`` written in ``ctx``
    (:func:`set_hover`); ``check(M, what)``: ``M`` if finite, else an InputError;
    ``predict()``: the design's poles or None."""
    diagram, plant = loop.diagram, loop.plant
    x0, att = eq["plant_state"], eq["attitude"]
    with np.errstate(over="ignore", invalid="ignore"):     # checked: check_finite
        f = diagram.EvalTimeDerivatives(ctx).CopyToVector()
    check(f, "the closed loop's vector field at hover")
    if np.max(np.abs(f)) > equilibrium_tol:
        raise ValueError(
            f"{name}: the hover state is not an equilibrium of the closed loop "
            f"(max |dx/dt| = {np.max(np.abs(f)):.3g}); state {x0.tolist()}")
    with np.errstate(over="ignore", invalid="ignore"):
        lin = Linearize(diagram, ctx, equilibrium_check_tolerance=equilibrium_tol)
    A = check(lin.A(), "the linearisation at hover (Drake Linearize's A)")
    T, N, groups = loop_bases(loop, ctx, att, eq["estimate"])
    with np.errstate(over="ignore", invalid="ignore"):     # checked: check_finite
        A_t, A_n, resid = reduce_to_tangent(A, T, N)
    check(np.concatenate([A_t.ravel(), A_n.ravel()]),
          "the linearisation at hover reduced to the tangent space")
    lam = np.linalg.eigvals(A_t)
    spur = np.linalg.eigvals(A_n) if A_n.size else np.array([])
    alpha = float(np.max(lam.real))
    if alpha < -MARGINAL_TOL:
        verdict = "asymptotically stable"
    elif alpha <= MARGINAL_TOL:
        verdict = "marginal"
    else:
        verdict = "unstable"
    pred = predict()
    md = modes(A_t, groups)
    slow = md[0]
    has_filter = eq["estimate"] is not None
    equilibrium = {
        "position": x0[0:3].tolist(), "velocity": [0.0, 0.0, 0.0],
        "attitude_native": np.asarray(att).reshape(-1).tolist(),
        "rotation_matrix": plant.rotation_from_state(x0).tolist(),
        "angular_velocity": [0.0, 0.0, 0.0],
        "max_abs_state_derivative": float(np.max(np.abs(f))),
    }
    if has_filter:
        equilibrium["attitude_estimate"] = eq["estimate"].tolist()
        equilibrium["bias_estimate"] = eq["bias_estimate"].tolist()
    if eq["actuator_state"] is not None:
        equilibrium["actuator_state"] = eq["actuator_state"].tolist()
    for key in ("integral", "attitude_integral"):
        if eq.get(key) is not None:
            equilibrium[key] = eq[key].tolist()
    out = {
        "scenario": name,
        "representation": plant.representation,
        "equilibrium": equilibrium,
        "tangent_dimension": int(T.shape[1]),
        "embedding_dimension": int(A.shape[0]),
        "eigenvalues": [[float(z.real), float(z.imag)] for z in
                        sorted(lam, key=lambda z: (-z.real, z.imag))],
        "spurious_eigenvalues": [[float(z.real), float(z.imag)] for z in
                                 sorted(spur, key=lambda z: (-z.real, z.imag))],
        "spurious_reason": (
            "eigenvalues of the embedding's directions normal to the manifold "
            "(R^T R - I or |Q|^2 - 1" + (", and R_hat^T R_hat - I of the filter"
                                         if has_filter else "")
            + "), which solutions of the vehicle never leave; they "
            "come from the " + ("plant's and the filter's" if has_filter else "plant's")
            + " manifold stabilisation (-k_manifold) and say nothing "
            "about the stability of the closed loop" if spur.size else
            "none: Euler angles are a chart, the state has no normal directions"),
        "tangent_invariance_residual": resid,
        "stable": verdict == "asymptotically stable",
        "verdict": verdict,
        "spectral_abscissa": alpha,
        "slowest_time_constant_s": slow["time_constant_s"],
        "modes": md,
        "predicted_eigenvalues": (None if pred is None else
                                  [[float(z.real), float(z.imag)] for z in
                                   sorted(pred, key=lambda z: (-z.real, z.imag))]),
        "prediction_max_deviation": None if pred is None else float(_match(lam, pred)),
        "prediction": ("none for this loop (an actuator with its own dynamics or a tracker "
                       "without a linear design)" if pred is None else
                       "union of the translational law's linearised poles per axis "
                       "(s^2 + k_d s + k_p) and the linearised attitude error dynamics "
                       "(4.7), J s^2 + K_Omega s + K"
                       + (", and the complementary filter's error poles per axis "
                          "(s^2 + k_P s + k_I)" if has_filter else "")),
    }
    neutral = [m for m in md if abs(m["eigenvalue"][0]) <= MARGINAL_TOL
               and abs(m["eigenvalue"][1]) <= MARGINAL_TOL
               and m["share"].get("actuator", 0.0) > 0.99]
    rest = [m for m in md if m not in neutral]
    if verdict == "marginal" and neutral and all(m["eigenvalue"][0] < -MARGINAL_TOL
                                                 for m in rest):
        out["vehicle_verdict"] = "asymptotically stable"
        out["marginal_reason"] = (
            f"{len(neutral)} zero eigenvalue(s) living only in the actuator states: a "
            "continuum of equilibria (e.g. a satellite's reaction-wheel momenta, which no "
            "loop controls: any constant momentum is an equilibrium); every mode of the "
            "vehicle decays")
    return out
