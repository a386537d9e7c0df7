"""The C of the compiled integrator: Drake's ``runge_kutta3`` and the Simulator's step
loop around a compiled loop's generated functions (:mod:`se3drake.run.batch` drives it).

It is appended to every generated library (:func:`runner_source`), so the stepper calls
``derivatives`` directly and the loop's own ``project`` after each step.  What it
reproduces, read from Drake's sources (``systems/analysis/runge_kutta3_integrator.cc``,
``integrator_base.cc``, ``simulator.cc``, ``leaf_system.cc``), operation for operation:

* **the step** (``RungeKutta3Integrator::DoStep``): Kutta's third-order tableau
  (c = 0, 1/2, 1; a21 = 1/2, a31 = -1, a32 = 2; b = 1/6, 2/3, 1/6), each stage's state
  summed as ``VectorBase::DoPlusEqScaled`` does on a Diagram's state (the scaled terms
  added up from zero, then to the state: ``x0 + (0 + k0 h/2)``, ``x0 + ((0 - k0 h) +
  ka 2h)``, ``x0 + (((0 + k0 h/6) + ka 4(h/6)) + kb h/6)``), the error estimate
  ``|x0 + h ka - x1|`` (the explicit midpoint against the third-order result);
* **the error control** (``IntegratorBase::StepOnceErrorControlledAtMost`` and
  ``CalcAdjustedStepSize``): the infinity norm of the error, the accuracy in use
  (at most 0.1), the error order 3, Simbody's constants (safety 0.9, shrink at least
  0.9 and at most 10x, grow at most 5x and only past 1.2x), the 0.95 / 1.001 rules
  that snap a step to the next event, the first step ``max_step / 10``, the working
  minimum step ``max(1e-14, 1e-14 t)`` and its exception;
* **the step limits** (``IntegrateNoFurtherThanTime``): the next publish time, the
  ``AdvanceTo`` boundary, the maximum step with its 1.01 stretch toward an event (never
  past a boundary), and time snapped to the target when the step reached it;
* **the Simulator's loop** (``Simulator::AdvanceTo``): the per-step unrestricted update
  (the loop's manifold projections) at the start of every step, also the first and the
  first after a boundary; a periodic publish at the next ``k p`` after t (``ceil(t / p) p``, or one period on; a
  ``LogVectorOutput`` with a period; ``LeafSystem``'s next sample time) or a publish
  after every step (period 0), each one row of the log; the monitor after every step.

The monitor is :class:`~se3drake.run.watch.RunWatch`'s check, every
:data:`~se3drake.run.watch.CHECK_EVERY` steps and at every boundary, in its order:
the position finite, the divergence bound, the wall-clock budget, the step budget, the
log-memory budget.  The messages are written in Python from the codes below.

``cfg`` (doubles, set by :mod:`se3drake.run.batch`)::

    0 accuracy in use      1 max step            2 initial step target
    3 error order          4 publish period (0: every step)
    5 position offset in x (-1: no divergence check)    6..8 target position
    9 divergence bound     10 stop on divergence 11 wall-clock budget (s, inf)
    12 watch step budget (inf)                   13 step budget at boundaries (inf)
    14 bytes of a log row (every sink)           15 log-memory budget (bytes)
    16 number of logged functions F, then F function indices (each adds its outputs
       to a row, after t and the whole-state entries below)
    then W and W state indices (entries of x logged in a row after t, before the
    functions' outputs), then L and L state indices (the entries checked finite
    between boundaries: the plant's state), then
    P: with ``pause``, return only once P wall seconds have passed since the call
       began, at the next boundary or watch check (0: at every boundary; the steps do
       not depend on it: a run resumed between two steps goes on as if it had not
       returned)
    G: the function whose first three outputs are the divergence check's target at
       the check's time (a moving reference x_d(t)), or -1 (the constant 6..8)

``st`` (the run's state, kept between calls so a run is resumed)::

    0 t   1 ideal next step (NaN: none yet)   2 steps   3 watch steps
    4 next boundary index   5 rows logged    6 watch mask   7 wall seconds so far
    8 diverged at (NaN)     9 divergence error at that time

Return codes (``st`` and ``x`` hold the time and the state of the event)::

    0 every boundary reached           1 a generated function failed (st[10] its
      index, st[11] its return code; x is the stage's state, st[0] the stage's time)
    2 the step is below the working minimum (st[12] that minimum)
    3 the position stopped being finite      4 past the divergence bound (st[9])
    5 the wall-clock budget               6 the step budget (watch)
    7 the log-memory budget               8 the state stopped being finite (boundary)
    9 more steps than the boundary budget 10 the log is full (call again, more room)
    11 a boundary reached, returned as asked (``pause``; with P > 0 possibly between
       two steps of a chunk)
"""

from __future__ import annotations

from typing import Sequence

#: the runner's declaration, for cffi.
RUNNER_DECL = ("int se3_run(const double* cfg, const double* bounds, int nb, double* st, "
               "double* x, double* z, double* work, double* log, long log_cap, "
               "int pause);\n")

#: st entries (see the module doc).
ST_SIZE = 16

_HEADER = r"""
/* ---- se3drake.run.batch_c: Drake's runge_kutta3 and Simulator step loop ---- */
#include <time.h>
#include <string.h>

typedef int (*se3_fn_t)(const double*, double*, double*);
"""

#: the step limits both compiled integrators share (this one and :mod:`se3drake.run.
#: stiff_c`, whose C includes it): Drake's next sample time and the target of a step.
STEP_LIMITS_C = r"""
/* LeafSystem's GetNextSampleTime: the first offset + k p after t */
static double se3_next_sample(double offset, double period, double t) {
  if (t < offset) return offset;
  const double k = (double)(long long)ceil((t - offset) / period);
  double next = offset + k * period;
  if (next <= t) next = offset + (k + 1.0) * period;
  return next;
}

/* IntegrateNoFurtherThanTime(te, boundary): the next timed event te, the AdvanceTo
   boundary, the maximum step (stretched by 1.01 toward an event, never past a
   boundary); *timed: the step, if it reaches its target, ends at the event te */
static double se3_step_target(double t, double te, double boundary, double max_step,
                              int* timed) {
  int reached_boundary = 0;
  double target = INFINITY;
  *timed = 0;
  if (te < target) { target = te; *timed = 1; }
  if (boundary < target) { target = boundary; *timed = 0; reached_boundary = 1; }
  const double max_time = t + max_step;
  if ((reached_boundary && max_time < target) ||
      (!reached_boundary && t + max_step * 1.01 < target)) {
    target = max_time;
    *timed = 0;
  }
  return target;
}

/* the run watch's state entries (cfg's list after the logged functions and the whole
   state) all finite: checked between two AdvanceTo calls */
static int se3_watched_finite(const double* cfg, int nfun, int nwhole, const double* x) {
  const int L = (int)cfg[18 + nfun + nwhole];
  const double* sidx = cfg + 19 + nfun + nwhole;
  for (int i = 0; i < L; ++i)
    if (!isfinite(x[(int)sidx[i]])) return 0;
  return 1;
}
"""

_RUNNER = r"""
/* Hooks of an augmented run (forward sensitivities, :mod:`se3drake.run.sensitivity_c`
   defines them before this runner; empty here): the projection's derivative after the
   per-step projection, the stage states 1 and 2 of the step being tried, and the step
   accepted (from t0, x0 with the size h). */
#ifndef SE3_AUG_STEP
#define SE3_AUG_PROJECT(xx)
#define SE3_AUG_SAVE(stage, xx)
#define SE3_AUG_STEP(tt0, hh, xx0)
#endif

static double se3_wall(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* std::min / std::max as Drake calls them (the first argument unless the second is
   strictly smaller / larger). */
static double se3_min(double a, double b) { return (b < a) ? b : a; }
static double se3_max(double a, double b) { return (a < b) ? b : a; }

/* One evaluation of function k at (t, x) into y; its return code. */
static int se3_eval(int k, double t, const double* x, int n, double* z, double* y,
                    double* g) {
  z[0] = t;
  memcpy(z + 1, x, sizeof(double) * (size_t)n);
  return se3_functions[k](z, y, g);
}

/* The watch's check (RunWatch.check): 0 or the return code of a stop.  ``tf``: the
   function giving the target at t (-1: the constant cfg[6..8]), evaluated into y. */
static int se3_check(const double* cfg, double* st, const double* x, double t,
                     double wall0, int tf, double* z, double* y, double* g) {
  const int pos = (int)cfg[5];
  if (cfg[12] - st[3] < 64.0) st[6] = 0.0;   /* near the step budget: every step */
  if (pos >= 0 && isnan(st[8])) {
    const double* p = x + pos;
    if (!(isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2]))) return 3;
    const double* q = cfg + 6;
    if (tf >= 0) {
      if (se3_eval(tf, t, x, SE3_NUM_STATES, z, y, g)) { y[0] = y[1] = y[2] = NAN; }
      q = y;
    }
    const double a = p[0] - q[0], b = p[1] - q[1], c = p[2] - q[2];
    const double e = sqrt(a * a + b * b + c * c);
    if (e > cfg[9]) {
      st[8] = t;
      st[9] = e;
      if (cfg[10] != 0.0) return 4;
    }
  } else if (pos >= 0) {
    const double* p = x + pos;
    if (!(isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2]))) return 3;
  }
  if (st[7] + (se3_wall() - wall0) > cfg[11]) return 5;
  if (st[3] >= cfg[12]) return 6;
  if (st[5] * cfg[14] > cfg[15]) return 7;
  return 0;
}

int se3_run(const double* cfg, const double* bounds, int nb, double* st, double* x,
            double* z, double* work, double* log, long log_cap, int pause) {
  const int n = SE3_NUM_STATES;
  const double accuracy = cfg[0], max_step = cfg[1], period = cfg[4];
  const double inv_order = 1.0 / cfg[3];
  const int nfun = (int)cfg[16];
  const double* funs = cfg + 17;
  const int nwhole = (int)cfg[17 + nfun];
  const double* whole = cfg + 18 + nfun;
  double* k0 = work;
  double* ka = work + n;
  double* kb = work + 2 * n;
  double* x0 = work + 3 * n;
  double* err = work + 4 * n;
  double* y = work + 5 * n;       /* outputs of a logged function (at most 4n) */
  double g[1] = {0.0};
  int row_size = 1 + nwhole;
  for (int f = 0; f < nfun; ++f) row_size += se3_function_sizes[(int)funs[f]];
  const int nfinite = (int)cfg[18 + nfun + nwhole];
  const double pause_every = cfg[19 + nfun + nwhole + nfinite];
  const int tf = (int)cfg[20 + nfun + nwhole + nfinite];
  const double wall0 = se3_wall();
  int code = 0;

#define SE3_FAIL(fn, rc, tt, xx) do { st[0] = (tt); st[10] = (fn); st[11] = (rc); \
    st[13] = g[0]; if ((xx) != x) memcpy(x, (xx), sizeof(double) * (size_t)n); \
    code = 1; goto done; } while (0)

  /* the publish at Initialize (t = 0): the first row */
  if (st[5] == 0.0 && st[2] == 0.0 && (long)st[4] == 0) {
    if (log_cap < 1) { code = 10; goto done; }
    double* row = log;
    row[0] = st[0];
    for (int i = 0; i < nwhole; ++i) row[1 + i] = x[(int)whole[i]];
    int at = 1 + nwhole;
    for (int f = 0; f < nfun; ++f) {
      const int k = (int)funs[f];
      const int rc = se3_eval(k, st[0], x, n, z, y, g);
      if (rc) SE3_FAIL(k, rc, st[0], x);
      memcpy(row + at, y, sizeof(double) * (size_t)se3_function_sizes[k]);
      at += se3_function_sizes[k];
    }
    st[5] = 1.0;
  }

  for (int b = (int)st[4]; b < nb; ++b) {
    const double boundary = bounds[b];
    while (1) {
      double t = st[0];
      if ((long)st[5] >= log_cap) { code = 10; goto done; }
      /* the per-step unrestricted update: the manifold projections */
      project(x);
      SE3_AUG_PROJECT(x);
      /* IntegrateNoFurtherThanTime(publish, update = inf, boundary) */
      const double publish = period > 0.0 ? se3_next_sample(0.0, period, t) : INFINITY;
      int timed;
      const double target = se3_step_target(t, publish, boundary, max_step, &timed);
      const double h_max = target - t;
      /* StepOnceErrorControlledAtMost(h_max) */
      const double t0 = t;
      memcpy(x0, x, sizeof(double) * (size_t)n);
      double attempt = isnan(st[1]) ? cfg[2] : st[1];
      int at_minimum = 0, succeeded = 0;
      do {
        int limited = 0;
        if (h_max < 0.95 * attempt) {
          limited = 1;
          attempt = h_max;
        } else if (h_max < 1.001 * attempt) {
          attempt = h_max;
        }
        attempt = se3_min(attempt, max_step);
        const double h = attempt;
        /* RungeKutta3Integrator::DoStep(h) */
        int rc = se3_eval(0, t0, x0, n, z, k0, g);
        if (rc) SE3_FAIL(0, rc, t0, x0);
        const double ha = h / 2;
        for (int i = 0; i < n; ++i) {
          double v = 0.0;
          v += k0[i] * ha;
          x[i] = x0[i] + v;
        }
        SE3_AUG_SAVE(1, x);
        rc = se3_eval(0, t0 + h / 2, x, n, z, ka, g);
        if (rc) SE3_FAIL(0, rc, t0 + h / 2, x);
        const double t1 = t0 + h;
        const double mh = -h, h2 = 2 * h;
        for (int i = 0; i < n; ++i) {
          double v = 0.0;
          v += k0[i] * mh;
          v += ka[i] * h2;
          x[i] = x0[i] + v;
        }
        SE3_AUG_SAVE(2, x);
        rc = se3_eval(0, t1, x, n, z, kb, g);
        if (rc) SE3_FAIL(0, rc, t1, x);
        const double h6 = h / 6.0, h46 = 4 * h6;
        double norm = 0.0;
        int nan_seen = 0;
        for (int i = 0; i < n; ++i) {
          double v = 0.0;
          v += k0[i] * h6;
          v += ka[i] * h46;
          v += kb[i] * h6;
          v = x0[i] + v;
          x[i] = v;
          double e = x0[i];
          e += h * ka[i];
          e += -1.0 * v;
          e = fabs(e);
          err[i] = e;
          if (isnan(e)) nan_seen = 1;
          else if (e > norm) norm = e;
        }
        t = t1;
        /* CalcAdjustedStepSize(norm, h, &at_minimum) */
        double next;
        if (nan_seen || isinf(norm)) {
          next = 0.1 * h;
          succeeded = 0;
        } else {
          if (norm == 0.0) next = 5.0 * h;
          else next = 0.9 * h * pow(accuracy / norm, inv_order);
          if (next > h) {
            at_minimum = 0;
            if (next < 1.2 * h) next = h;
          }
          if (next < h && at_minimum) {
            succeeded = 1;
            next = h;
            goto adjusted;
          }
          if (next < h) {
            if (norm <= accuracy) next = h;
            else next = se3_min(next, 0.9 * h);
          }
          next = se3_min(next, 5.0 * h);
          next = se3_max(next, 0.1 * h);
          next = se3_min(next, max_step);
          {
            const double working_min = se3_max(1e-14, t * 1e-14);
            if (next < working_min && next < h) {
              st[0] = t;
              st[12] = working_min;
              code = 2;
              goto done;
            }
            next = se3_max(next, working_min);
            if (next == working_min) {
              at_minimum = 1;
              if (next < h) { succeeded = 0; goto adjusted; }
            }
          }
          succeeded = next >= h;
        }
      adjusted:
        if (succeeded) {
          if (!limited) st[1] = next;
        } else {
          attempt = next;
          t = t0;
          memcpy(x, x0, sizeof(double) * (size_t)n);
        }
      } while (!succeeded);
      SE3_AUG_STEP(t0, attempt, x0);
      const int full_step = (attempt == h_max);
      if (full_step || t >= target) t = target;
      else timed = 0;
      st[0] = t;
      st[2] += 1.0;
      /* the publishes of this step: every step (period 0) or the timed one */
      if (period <= 0.0 || timed) {
        double* row = log + (long)st[5] * row_size;
        row[0] = t;
        for (int i = 0; i < nwhole; ++i) row[1 + i] = x[(int)whole[i]];
        int at = 1 + nwhole;
        for (int f = 0; f < nfun; ++f) {
          const int k = (int)funs[f];
          const int rc = se3_eval(k, t, x, n, z, y, g);
          if (rc) SE3_FAIL(k, rc, t, x);
          memcpy(row + at, y, sizeof(double) * (size_t)se3_function_sizes[k]);
          at += se3_function_sizes[k];
        }
        st[5] += 1.0;
      }
      /* the monitor */
      st[3] += 1.0;
      if (!(((long)st[3]) & (long)st[6])) {
        code = se3_check(cfg, st, x, t, wall0, tf, z, y, g);
        if (code) goto done;
        /* pause_every > 0: also between two steps of a long chunk (resumed exactly) */
        if (pause && pause_every > 0.0 && t < boundary && se3_wall() - wall0 >= pause_every) {
          code = 11;
          goto done;
        }
      }
      if (t >= boundary) break;
    }
    st[4] = b + 1;
    /* between AdvanceTo calls: the state finite, the step budget, the watch */
    if (!se3_watched_finite(cfg, nfun, nwhole, x)) { code = 8; goto done; }
    if (st[2] > cfg[13]) { code = 9; goto done; }
    code = se3_check(cfg, st, x, st[0], wall0, tf, z, y, g);
    if (code) goto done;
    if (pause && b + 1 < nb && se3_wall() - wall0 >= pause_every) { code = 11; goto done; }
  }
  code = 0;
done:
  st[7] += se3_wall() - wall0;
  return code;
#undef SE3_FAIL
}
"""


def runner_source(function_names: Sequence[str], sizes: Sequence[int], n: int,
                  augment: str = "") -> str:
    """The runner's C for a library whose functions are ``function_names`` (the first
    is ``derivatives``) with ``sizes`` outputs each, on ``n`` continuous states;
    ``augment``: C defining the runner's hooks (``SE3_AUG_*``, an augmented run), put
    before it."""
    return (_HEADER
            + f"#define SE3_NUM_STATES {int(n)}\n"
            + f"static se3_fn_t const se3_functions[] = {{{', '.join(function_names)}}};\n"
            + "static const int se3_function_sizes[] = {"
            + ", ".join(str(int(s)) for s in sizes) + "};\n"
            + STEP_LIMITS_C + augment + _RUNNER)
