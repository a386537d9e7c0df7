"""The exact one-period map of a linear loop closed through a delayed sample-and-hold.

``dx/dt = A x + B w``, ``y = C x + D w``, with w the output of a
:class:`~se3drake.blocks.sample_and_hold.SampleAndHoldDelay` (period h, delay d) fed by y:
the zero-order-hold pieces (:func:`zoh`, :func:`zoh_expm`), the one-period matrix
(:func:`sampled_data_matrix`) and its spectrum.  Pure linear algebra on given
matrices; :mod:`se3drake.studies.delay_margin` obtains them from a scenario's loop and
searches the delay margin.

1. **One period, exactly.**  Write ``d = q h + r`` (``q = floor(d/h)``, ``0 <= r < h``,
   :func:`~se3drake.blocks.sample_and_hold.delay_split`) and ``s_k = y(k h)`` for the sample
   taken at ``k h``.  The block's output changes at ``j h + d = (j + q) h + r``, to
   ``s_j``.  On the period ``[k h, (k+1) h)`` that gives:

   * on ``[k h, k h + r)``: the last change was at ``(k - 1) h + r``, to ``s_{k-1-q}``;
   * on ``[k h + r, (k+1) h)``: the change at ``k h + r``, to ``s_{k-q}``.

   (For r = 0 the first piece is empty and w = ``s_{k-q}`` on the whole period.)
   w is piecewise constant, so with the zero-order-hold pieces
   ``Phi(tau) = e^{A tau}``, ``Gamma(tau) = int_0^tau e^{A s} ds B``:

       x((k+1) h) = Phi(h) x(k h) + Phi(h - r) Gamma(r) s_{k-1-q} + Gamma(h - r) s_{k-q}.

   ``Phi(r), Gamma(r)`` and ``Phi(h-r), Gamma(h-r)`` are Drake's
   ``DiscreteTimeApproximation`` of the continuous part over r and h - r
   (:func:`zoh`; :func:`zoh_expm` is the same from a matrix exponential, the tests
   check they agree), and ``Phi(h) = Phi(h - r) Phi(r)``.  The sample at ``k h``
   reads the block's input before the update at that instant, when w still holds
   ``s_{k-1-q}``:  ``s_k = C x(k h) + D s_{k-1-q}``.  (D = 0 in these loops; it is
   kept for generality.)

2. **The augmented state** ``z_k = (x(k h), s_{k-1}, ..., s_{k-1-q})`` (the block's
   buffer of q + 1 samples) obeys ``z_{k+1} = M z_k`` with (:func:`sampled_data_matrix`)

       s_k        = C x + D s_{k-1-q}
       x_{k+1}    = Phi(h) x + Phi(h-r) Gamma(r) s_{k-1-q} + Gamma(h-r) [s_k if q = 0 else s_{k-q}]
       buffer'    = (s_k, s_{k-1}, ..., s_{k-q}).

   The loop is asymptotically stable iff the spectral radius of M is < 1.  M depends
   continuously on d (at ``r -> h`` the formula tends to the one with ``q + 1, r = 0``;
   the extra buffer slot adds an eigenvalue 0), so the spectral radius is a
   continuous function of the delay.  Eigenvalues within 1e-9 of the unit circle
   are reported as neutral.  Checks: for d = 0, M is the plain ZOH loop
   ``Phi(h) + Gamma(h) C`` (plus zeros); as h -> 0 its eigenvalues tend to
   ``exp(lambda h)`` of the continuous loop ``A + B C``; the scalar loop
   ``dx/dt = -a x + b w, w = -k x`` has the characteristic polynomial
   ``z^{q+1} (z - Phi(h)) + k (Gamma(h-r) z + Phi(h-r) Gamma(r))`` (tests).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.analysis import DiscreteTimeApproximation
from pydrake.systems.primitives import LinearSystem

from se3drake.blocks.sample_and_hold import delay_split


#: | |z| - 1 | below this is "on the unit circle" (neutral).
NEUTRAL_TOL = 1e-9


def zoh(A, B, tau):
    """(Phi, Gamma) = (e^{A tau}, int_0^tau e^{A s} ds B) by Drake's
    ``DiscreteTimeApproximation`` (zero-order hold); (I, 0) for tau = 0."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    if tau <= 0.0:
        return np.eye(n), np.zeros((n, m))
    sys = LinearSystem(A, B, np.zeros((0, n)), np.zeros((0, m)))
    dsys = DiscreteTimeApproximation(sys, float(tau))
    return np.array(dsys.A()), np.array(dsys.B()).reshape(n, m)


def expm(M):
    """Matrix exponential by scaling and squaring of a Taylor series (exact to
    round-off for the small matrices here; numpy has no expm and scipy is not a
    dependency)."""
    M = np.asarray(M, dtype=float)
    nrm = np.max(np.sum(np.abs(M), axis=1), initial=0.0)
    s = max(0, int(math.ceil(math.log2(nrm / 0.25))) if nrm > 0.25 else 0)
    X = M / 2.0 ** s
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for k in range(1, 30):
        term = term @ X / k
        E = E + term
        if np.max(np.abs(term), initial=0.0) < 1e-18 * max(1.0, np.max(np.abs(E))):
            break
    for _ in range(s):
        E = E @ E
    return E


def zoh_expm(A, B, tau):
    """(Phi, Gamma) from ``expm([[A, B], [0, 0]] tau)`` (the check of :func:`zoh`)."""
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    n, m = B.shape
    Mx = np.zeros((n + m, n + m))
    Mx[:n, :n] = A
    Mx[:n, n:] = B
    E = expm(Mx * float(tau))
    return E[:n, :n], E[:n, n:]


def sampled_data_matrix(A, B, C, D, period, delay, zoh_fn=zoh):
    """M with ``z_{k+1} = M z_k``, ``z_k = (x(k h), s_{k-1}, ..., s_{k-1-q})``.

    The exact one-period map of ``dx/dt = A x + B w``, ``y = C x + D w`` with w the
    output of a SampleAndHoldDelay(period h, delay d) fed by y (module doc).
    Returns (M, q, r).
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    m = B.shape[1]
    C = np.asarray(C, dtype=float).reshape(m, n)
    D = np.asarray(D, dtype=float).reshape(m, m)
    h = float(period)
    q, r = delay_split(h, float(delay))
    Phi_r, Gam_r = zoh_fn(A, B, r)
    Phi_2, Gam_2 = zoh_fn(A, B, h - r)
    Phi_h = Phi_2 @ Phi_r
    G_old = Phi_2 @ Gam_r            # multiplies s_{k-1-q} (held on [kh, kh + r))
    G_new = Gam_2                    # multiplies s_{k-q}   (held on [kh + r, (k+1)h))
    P = q + 1                        # buffer slots: s_{k-1}, ..., s_{k-1-q}
    N = n + m * P
    M = np.zeros((N, N))

    def slot(j):                     # columns of s_{k-j}, j = 1..P
        return slice(n + m * (j - 1), n + m * j)

    # the new sample s_k = C x + D s_{k-1-q}
    S = np.zeros((m, N))
    S[:, :n] = C
    S[:, slot(P)] += D
    # x_{k+1}
    M[:n, :n] = Phi_h
    M[:n, slot(P)] += G_old
    if q == 0:
        M[:n, :] += G_new @ S
    else:
        M[:n, slot(q)] += G_new
    # buffer shift
    M[slot(1), :] = S
    for j in range(2, P + 1):
        M[slot(j), slot(j - 1)] = np.eye(m)
    return M, q, r


def spectrum(M):
    """(eigenvalues sorted by decreasing modulus, spectral radius)."""
    lam = np.linalg.eigvals(M) if M.size else np.zeros(0, dtype=complex)
    lam = lam[np.argsort(-np.abs(lam))]
    return lam, float(np.max(np.abs(lam), initial=0.0))
