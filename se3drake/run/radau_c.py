"""The C of the stiff compiled integrator's scheme: RADAU5, the 3-stage Radau IIA method
(:mod:`se3drake.run.stiff_c` puts it in the step loop; :mod:`se3drake.run.stiff` drives it).

Hairer & Wanner's RADAU5 (Solving Ordinary Differential Equations II, IV.8, and their
Fortran ``radau5.f``), for a full Jacobian and an identity mass matrix, one step at a time:

* the 3-stage Radau IIA collocation method (order 5, stiffly accurate, L-stable), its
  stage equations solved by simplified Newton iterations on the stage increments
  transformed by ``T^-1 A^-1 T = diag(gamma, [[alpha, -beta], [beta, alpha]])``: one
  real and one complex n x n LU factorisation (of ``gamma/h I - J`` and
  ``(alpha + i beta)/h I - J``, partial pivoting) per step size and Jacobian;
* the Jacobian by forward differences (``delta_j = sqrt(eps max(1e-5, |x_j|))``, n
  derivative evaluations at the step's start), kept while Newton converges fast: it is
  computed again after a step whose contraction rate ``theta`` passed ``thet``, and
  before a rejected step is retried unless it was computed at that step;
* the factorisations kept while the step size is: RADAU5's rule (a new step between 1
  and 1.2 times the factorised one keeps the factorised one) and an event-limited step
  within 1e-9 of it (the rounding of event times);
* the starting values extrapolated from the last accepted step's collocation polynomial,
  the Newton stop ``faccon |dW| <= fnewt`` and RADAU5's rate and divergence tests (at
  most ``nit`` iterations; a failure halves the step, a slow rate shrinks it);
* RADAU5's error estimate ``(gamma/h I - J)^-1 (f(x0) + (d1 z1 + d2 z2 + d3 z3)/h)``
  (filtered once more through ``f(x0 + err)`` at the first step and after a rejection),
  its RMS norm weighted by ``atol + rtol |x0|``, and its step control ``hnew = h /
  max(1/8, min(5, err^(1/4) / fac))``, ``fac = min(0.9, 0.9 (1 + 2 nit) / (newt + 2 nit))``
  (no predictive controller: the step loop limits most steps to its events).

Within a step of the loop the method tries the error control's ideal step limited as
Drake limits it (``IntegratorBase::StepOnceErrorControlledAtMost``: below 0.95 of the
ideal the step is limited and the ideal kept, unless the limited step's own error asks
for less; below 1.001 it is stretched), retries until a step is accepted, and stops with
Drake's "minimum step" error when a retried step falls below Drake's working minimum
``max(1e-14, 1e-14 t)``.  A step limited to at most ``tiny max(1, t)`` (the rounding gap
between two event times of different periods, about 1e-17 s) is an explicit Euler step.

The ``st`` entries it uses (from 16; batch_c's layout below): 16 the factorised step
(0: none), 17 J valid, 18 J computed at this step, 19 theta, 20 faccon, 21 the last
accepted Radau step (0: no polynomial yet), 22 before the first accepted step, then the
counts 23 derivative evaluations, 24 Jacobians, 25 factorisations, 26 rejected attempts,
27 Newton iterations, 28 Euler steps.
"""

from __future__ import annotations

def work_size(n: int, biggest: int) -> int:
    """Doubles of the work buffer for ``n`` states and a largest generated-function
    output of ``biggest`` entries: J, the two factorisations (the complex one in two
    parts), the pivots and 15 vectors of n, that output and a margin."""
    return 4 * n * n + 17 * n + biggest + 8


RADAU_SOURCE = r"""
/* ---- se3drake.run.radau_c: RADAU5 (3-stage Radau IIA), one step at a time ---- */

#define SE3S_UROUND 2.220446049250313e-16

/* LU with partial pivoting (rows swapped whole), pivots stored as doubles. */
static int se3s_lu(int n, double* a, double* ip) {
  for (int k = 0; k < n; ++k) {
    int p = k;
    double m = fabs(a[k * n + k]);
    for (int i = k + 1; i < n; ++i)
      if (fabs(a[i * n + k]) > m) { m = fabs(a[i * n + k]); p = i; }
    ip[k] = p;
    if (m == 0.0) return k + 1;
    if (p != k)
      for (int j = 0; j < n; ++j) {
        const double s = a[k * n + j]; a[k * n + j] = a[p * n + j]; a[p * n + j] = s;
      }
    const double inv = 1.0 / a[k * n + k];
    for (int i = k + 1; i < n; ++i) {
      const double l = a[i * n + k] * inv;
      a[i * n + k] = l;
      if (l != 0.0)
        for (int j = k + 1; j < n; ++j) a[i * n + j] -= l * a[k * n + j];
    }
  }
  return 0;
}

static void se3s_lu_solve(int n, const double* a, const double* ip, double* b) {
  for (int k = 0; k < n; ++k) {
    const int p = (int)ip[k];
    if (p != k) { const double s = b[k]; b[k] = b[p]; b[p] = s; }
  }
  for (int i = 0; i < n; ++i) {
    double s = b[i];
    for (int j = 0; j < i; ++j) s -= a[i * n + j] * b[j];
    b[i] = s;
  }
  for (int i = n - 1; i >= 0; --i) {
    double s = b[i];
    for (int j = i + 1; j < n; ++j) s -= a[i * n + j] * b[j];
    b[i] = s / a[i * n + i];
  }
}

/* The same in complex arithmetic, real and imaginary parts apart. */
static int se3s_lu_c(int n, double* ar, double* ai, double* ip) {
  for (int k = 0; k < n; ++k) {
    int p = k;
    double m = fabs(ar[k * n + k]) + fabs(ai[k * n + k]);
    for (int i = k + 1; i < n; ++i) {
      const double v = fabs(ar[i * n + k]) + fabs(ai[i * n + k]);
      if (v > m) { m = v; p = i; }
    }
    ip[k] = p;
    if (m == 0.0) return k + 1;
    if (p != k)
      for (int j = 0; j < n; ++j) {
        double s = ar[k * n + j]; ar[k * n + j] = ar[p * n + j]; ar[p * n + j] = s;
        s = ai[k * n + j]; ai[k * n + j] = ai[p * n + j]; ai[p * n + j] = s;
      }
    const double pr = ar[k * n + k], pi = ai[k * n + k], den = pr * pr + pi * pi;
    const double ir = pr / den, ii = -pi / den;
    for (int i = k + 1; i < n; ++i) {
      const double xr = ar[i * n + k], xi = ai[i * n + k];
      const double lr = xr * ir - xi * ii, li = xr * ii + xi * ir;
      ar[i * n + k] = lr;
      ai[i * n + k] = li;
      if (lr != 0.0 || li != 0.0)
        for (int j = k + 1; j < n; ++j) {
          const double ur = ar[k * n + j], ui = ai[k * n + j];
          ar[i * n + j] -= lr * ur - li * ui;
          ai[i * n + j] -= lr * ui + li * ur;
        }
    }
  }
  return 0;
}

static void se3s_lu_solve_c(int n, const double* ar, const double* ai, const double* ip,
                           double* br, double* bi) {
  for (int k = 0; k < n; ++k) {
    const int p = (int)ip[k];
    if (p != k) {
      double s = br[k]; br[k] = br[p]; br[p] = s;
      s = bi[k]; bi[k] = bi[p]; bi[p] = s;
    }
  }
  for (int i = 0; i < n; ++i) {
    double sr = br[i], si = bi[i];
    for (int j = 0; j < i; ++j) {
      const double lr = ar[i * n + j], li = ai[i * n + j];
      sr -= lr * br[j] - li * bi[j];
      si -= lr * bi[j] + li * br[j];
    }
    br[i] = sr; bi[i] = si;
  }
  for (int i = n - 1; i >= 0; --i) {
    double sr = br[i], si = bi[i];
    for (int j = i + 1; j < n; ++j) {
      const double ur = ar[i * n + j], ui = ai[i * n + j];
      sr -= ur * br[j] - ui * bi[j];
      si -= ur * bi[j] + ui * br[j];
    }
    const double pr = ar[i * n + i], pi = ai[i * n + i], den = pr * pr + pi * pi;
    br[i] = (sr * pr + si * pi) / den;
    bi[i] = (si * pr - sr * pi) / den;
  }
}

/* RADAU5's constants: nodes, the error estimate's d_i / 3, the transformation T and its
   inverse, the eigenvalues of A^-1 (gamma; alpha +- i beta). */
static const double R5_C1 = 0.15505102572168219018, R5_C2 = 0.64494897427831780982;
static const double R5_DD1 = -10.048809399827415, R5_DD2 = 1.3821427331607485,
                    R5_DD3 = -0.33333333333333333;
static const double R5_U1 = 3.6378342527444962, R5_ALPH = 2.6810828736277523,
                    R5_BETA = 3.0504301992474105;
static const double R5_T11 = 9.1232394870892942792e-02, R5_T12 = -0.14125529502095420843,
    R5_T13 = -3.0029194105147424492e-02, R5_T21 = 0.24171793270710701896,
    R5_T22 = 0.20412935229379993199, R5_T23 = 0.38294211275726193779,
    R5_T31 = 0.96604818261509293619;
static const double R5_TI11 = 4.3255798900631553510, R5_TI12 = 0.33919925181580986954,
    R5_TI13 = 0.54177053993587487119, R5_TI21 = -4.1787185915519047273,
    R5_TI22 = -0.32768282076106238708, R5_TI23 = 0.47662355450055045196,
    R5_TI31 = -0.50287263494578687595, R5_TI32 = 2.5719269498556054292,
    R5_TI33 = -0.59603920482822492497;

typedef struct {
  int n;
  double *J, *E1, *E2r, *E2i, *ip1, *ip2;
  double *z1, *z2, *z3, *f1, *f2, *f3, *k1, *k2, *k3, *f0, *scal, *tmp, *y;
  double *z;
  const se3s_lib_t* L;
  double g[1];
} se3s_radau_t;

static void se3s_radau_bind(se3s_radau_t* R, const se3s_lib_t* L, int n, double* work,
                            double* z) {
  const int nn = n * n;
  R->n = n; R->z = z; R->L = L; R->g[0] = 0.0;
  R->J = work; R->E1 = work + nn; R->E2r = work + 2 * nn; R->E2i = work + 3 * nn;
  double* v = work + 4 * nn;
  R->ip1 = v; R->ip2 = v + n; R->z1 = v + 2 * n; R->z2 = v + 3 * n; R->z3 = v + 4 * n;
  R->f1 = v + 5 * n; R->f2 = v + 6 * n; R->f3 = v + 7 * n; R->k1 = v + 8 * n;
  R->k2 = v + 9 * n; R->k3 = v + 10 * n; R->f0 = v + 11 * n; R->scal = v + 12 * n;
  R->tmp = v + 13 * n; R->y = v + 17 * n;      /* tmp: 4n (stage states, perturbations) */
}

/* a failed evaluation: st records it as batch_c's runner does (x gets the stage's state) */
static int se3s_stiff_fail(double* st, int k, int rc, double t, const double* xs, double* x,
                          int n, const double* g) {
  st[0] = t; st[10] = k; st[11] = rc; st[13] = g[0];
  if (xs != x) memcpy(x, xs, sizeof(double) * (size_t)n);
  return 1;
}

#define SE3S_F(tt, xx, out) do { \
    const int rc_ = se3s_eval(R->L, 0, (tt), (xx), n, R->z, (out), R->g); st[23] += 1.0; \
    if (rc_) return se3s_stiff_fail(st, 0, rc_, (tt), (xx), x, n, R->g); } while (0)

/* Factorise gamma/h I - J and (alpha + i beta)/h I - J; 0 or a singular pivot. */
static int se3s_radau_factor(se3s_radau_t* R, double h, double* st) {
  const int n = R->n, nn = n * n;
  const double fac1 = R5_U1 / h, alphn = R5_ALPH / h, betan = R5_BETA / h;
  for (int i = 0; i < nn; ++i) {
    R->E1[i] = -R->J[i];
    R->E2r[i] = -R->J[i];
    R->E2i[i] = 0.0;
  }
  for (int i = 0; i < n; ++i) {
    R->E1[i * n + i] += fac1;
    R->E2r[i * n + i] += alphn;
    R->E2i[i * n + i] = betan;
  }
  st[25] += 1.0;
  st[16] = h;
  if (se3s_lu(n, R->E1, R->ip1) || se3s_lu_c(n, R->E2r, R->E2i, R->ip2)) {
    st[16] = 0.0;
    return 1;
  }
  return 0;
}

/* One error-controlled Radau step from (t0, x0 = x) of at most h_max: 0 (x the new
   state, *taken the step), 1 (a function failed, st records it) or 2 (minimum step). */
static int se3s_radau_step(se3s_radau_t* R, const double* cfg, const double* scfg, double* st,
                          double t0, double* x, double* x0, double h_max, double* taken) {
  const int n = R->n;
  const double max_step = cfg[1], rtol = scfg[0], atol = scfg[1], thet = scfg[2];
  const double fnewt = scfg[3];
  const int nit = (int)scfg[4];
  double* J = R->J;
  double* tmp = R->tmp;
  memcpy(x0, x, sizeof(double) * (size_t)n);
  SE3S_F(t0, x0, R->f0);
  double h = isnan(st[1]) ? cfg[2] : st[1];
  int limited = 0;
  if (h_max < 0.95 * h) { limited = 1; h = h_max; }
  else if (h_max < 1.001 * h) h = h_max;
  h = se3s_min(h, max_step);
  if (h == h_max && h <= scfg[5] * se3s_max(1.0, fabs(t0))) {
    /* the gap between two event times: an explicit Euler step */
    for (int i = 0; i < n; ++i) x[i] = x0[i] + h * R->f0[i];
    st[28] += 1.0;
    *taken = h;
    return 0;
  }
  for (int i = 0; i < n; ++i) R->scal[i] = atol + rtol * fabs(x0[i]);
  int reject = 0;
  st[18] = 0.0;                         /* J not computed at this x0 yet */
  while (1) {
    if (st[17] == 0.0) {
      /* forward-difference Jacobian at (t0, x0) */
      for (int j = 0; j < n; ++j) {
        const double saved = x0[j];
        const double delt = sqrt(SE3S_UROUND * se3s_max(1e-5, fabs(saved)));
        memcpy(tmp, x0, sizeof(double) * (size_t)n);
        tmp[j] = saved + delt;
        SE3S_F(t0, tmp, R->f1);
        for (int i = 0; i < n; ++i) J[i * n + j] = (R->f1[i] - R->f0[i]) / delt;
      }
      st[17] = 1.0; st[18] = 1.0; st[16] = 0.0;
      st[24] += 1.0;
    }
    if (st[16] == 0.0 || fabs(h - st[16]) > 1e-9 * st[16]) {
      if (se3s_radau_factor(R, h, st)) goto newton_failed;
    }
    {
      const double fac1 = R5_U1 / st[16], alphn = R5_ALPH / st[16], betan = R5_BETA / st[16];
      /* starting values */
      if (st[21] > 0.0) {
        const double c3q = h / st[21], c1q = R5_C1 * c3q, c2q = R5_C2 * c3q;
        const double c1m1 = R5_C1 - 1.0, c2m1 = R5_C2 - 1.0;
        for (int i = 0; i < n; ++i) {
          const double a1 = R->k1[i], a2 = R->k2[i], a3 = R->k3[i];
          const double y1 = c1q * (a1 + (c1q - c2m1) * (a2 + (c1q - c1m1) * a3));
          const double y2 = c2q * (a1 + (c2q - c2m1) * (a2 + (c2q - c1m1) * a3));
          const double y3 = c3q * (a1 + (c3q - c2m1) * (a2 + (c3q - c1m1) * a3));
          R->z1[i] = y1; R->z2[i] = y2; R->z3[i] = y3;
          R->f1[i] = R5_TI11 * y1 + R5_TI12 * y2 + R5_TI13 * y3;
          R->f2[i] = R5_TI21 * y1 + R5_TI22 * y2 + R5_TI23 * y3;
          R->f3[i] = R5_TI31 * y1 + R5_TI32 * y2 + R5_TI33 * y3;
        }
      } else {
        for (int i = 0; i < n; ++i)
          R->z1[i] = R->z2[i] = R->z3[i] = R->f1[i] = R->f2[i] = R->f3[i] = 0.0;
      }
      /* simplified Newton iterations */
      int newt = 0;
      double faccon = pow(se3s_max(st[20], SE3S_UROUND), 0.8);
      double theta = fabs(thet), dynold = 0.0, thqold = 0.0;
      double* s1 = tmp;
      double* s2 = tmp + n;
      double* s3 = tmp + 2 * n;
      while (1) {
        if (newt >= nit) goto newton_failed;
        for (int i = 0; i < n; ++i) {
          s1[i] = x0[i] + R->z1[i];
          s2[i] = x0[i] + R->z2[i];
          s3[i] = x0[i] + R->z3[i];
        }
        SE3S_F(t0 + R5_C1 * h, s1, R->z1);
        SE3S_F(t0 + R5_C2 * h, s2, R->z2);
        SE3S_F(t0 + h, s3, R->z3);
        for (int i = 0; i < n; ++i) {
          const double a1 = R->z1[i], a2 = R->z2[i], a3 = R->z3[i];
          double w1 = R5_TI11 * a1 + R5_TI12 * a2 + R5_TI13 * a3;
          double w2 = R5_TI21 * a1 + R5_TI22 * a2 + R5_TI23 * a3;
          double w3 = R5_TI31 * a1 + R5_TI32 * a2 + R5_TI33 * a3;
          const double q2 = -R->f2[i], q3 = -R->f3[i];
          R->z1[i] = w1 - R->f1[i] * fac1;
          R->z2[i] = w2 + q2 * alphn - q3 * betan;
          R->z3[i] = w3 + q3 * alphn + q2 * betan;
        }
        se3s_lu_solve(n, R->E1, R->ip1, R->z1);
        se3s_lu_solve_c(n, R->E2r, R->E2i, R->ip2, R->z2, R->z3);
        ++newt;
        st[27] += 1.0;
        double dyno = 0.0;
        for (int i = 0; i < n; ++i) {
          const double d = R->scal[i];
          const double a = R->z1[i] / d, b = R->z2[i] / d, c = R->z3[i] / d;
          dyno += a * a + b * b + c * c;
        }
        dyno = sqrt(dyno / (3 * n));
        if (isnan(dyno)) goto newton_failed;
        if (newt > 1 && newt < nit) {
          const double thq = dyno / dynold;
          theta = (newt == 2) ? thq : sqrt(thq * thqold);
          thqold = thq;
          if (theta < 0.99) {
            faccon = theta / (1.0 - theta);
            const double dyth = faccon * dyno * pow(theta, nit - 1 - newt) / fnewt;
            if (dyth >= 1.0) {
              const double qnewt = se3s_max(1e-4, se3s_min(20.0, dyth));
              h *= 0.8 * pow(qnewt, -1.0 / (4.0 + nit - 1 - newt));
              goto retry;
            }
          } else {
            goto newton_failed;
          }
        }
        dynold = se3s_max(dyno, SE3S_UROUND);
        for (int i = 0; i < n; ++i) {
          const double a = R->f1[i] + R->z1[i], b = R->f2[i] + R->z2[i],
                       c = R->f3[i] + R->z3[i];
          R->f1[i] = a; R->f2[i] = b; R->f3[i] = c;
          R->z1[i] = R5_T11 * a + R5_T12 * b + R5_T13 * c;
          R->z2[i] = R5_T21 * a + R5_T22 * b + R5_T23 * c;
          R->z3[i] = R5_T31 * a + b;
        }
        if (faccon * dyno <= fnewt) break;
      }
      st[19] = theta;
      st[20] = faccon;
      /* the error estimate */
      double* e = s1;
      double* f2 = s2;
      for (int i = 0; i < n; ++i) {
        f2[i] = (R5_DD1 * R->z1[i] + R5_DD2 * R->z2[i] + R5_DD3 * R->z3[i]) / h;
        e[i] = f2[i] + R->f0[i];
      }
      se3s_lu_solve(n, R->E1, R->ip1, e);
      double err = 0.0;
      for (int i = 0; i < n; ++i) { const double a = e[i] / R->scal[i]; err += a * a; }
      err = se3s_max(sqrt(err / n), 1e-10);
      if (err >= 1.0 && (st[22] != 0.0 || reject)) {
        for (int i = 0; i < n; ++i) s3[i] = x0[i] + e[i];
        SE3S_F(t0, s3, R->f1);
        for (int i = 0; i < n; ++i) e[i] = R->f1[i] + f2[i];
        se3s_lu_solve(n, R->E1, R->ip1, e);
        err = 0.0;
        for (int i = 0; i < n; ++i) { const double a = e[i] / R->scal[i]; err += a * a; }
        err = se3s_max(sqrt(err / n), 1e-10);
      }
      if (isnan(err)) err = 1e10;
      const double fac = se3s_min(0.9, 0.9 * (1 + 2 * nit) / (newt + 2 * nit));
      const double quot = se3s_max(0.125, se3s_min(5.0, pow(err, 0.25) / fac));
      double hnew = h / quot;
      if (err < 1.0) {
        /* accepted */
        for (int i = 0; i < n; ++i) {
          const double y1 = R->z1[i], y2 = R->z2[i], y3 = R->z3[i];
          x[i] = x0[i] + y3;
          R->k1[i] = (y2 - y3) / (R5_C2 - 1.0);
          const double ak = (y1 - y2) / (R5_C1 - R5_C2);
          const double a3 = (ak - y1 / R5_C1) / R5_C2;
          R->k2[i] = (ak - R->k1[i]) / (R5_C1 - 1.0);
          R->k3[i] = R->k2[i] - a3;
        }
        st[21] = h;
        st[22] = 0.0;
        hnew = se3s_min(hnew, max_step);
        if (reject) hnew = se3s_min(hnew, h);
        /* keep the factorised step when the new one is 1 to 1.2 times it */
        if (theta <= thet && hnew >= st[16] && hnew <= 1.2 * st[16]) hnew = st[16];
        if (!limited) st[1] = hnew;
        else if (hnew < h) st[1] = hnew;        /* a limited step that asks for less */
        else if (isnan(st[1])) st[1] = se3s_max(hnew, cfg[2]);
        if (theta > thet) st[17] = 0.0;          /* a new Jacobian at the next step */
        *taken = h;
        return 0;
      }
      /* rejected on the error */
      st[26] += 1.0;
      if (st[22] != 0.0) h *= 0.1;
      else h = hnew;
      goto retry;
    }
  newton_failed:
    st[26] += 1.0;
    h *= 0.5;
  retry:
    reject = 1;
    limited = 0;
    if (st[18] == 0.0) st[17] = 0.0;     /* J not fresh: recompute it */
    {
      const double working_min = se3s_max(1e-14, t0 * 1e-14);
      if (h < working_min) {
        st[0] = t0;
        st[12] = working_min;
        memcpy(x, x0, sizeof(double) * (size_t)n);
        return 2;
      }
    }
    st[1] = h;
  }
}
#undef SE3S_F
"""
