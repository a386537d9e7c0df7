"""The C of the stiff compiled integrator: the Simulator's step loop around
:mod:`se3drake.run.radau_c`'s RADAU5 step, with sample-and-hold delay lines as discrete
state (:mod:`se3drake.run.stiff` drives it).

:func:`stiff_source` is one C file for every loop: it is compiled once into a library
of its own (kept in the cache by its hash, :func:`se3drake.run.compiled_build.build_library`),
not appended to the loops' libraries (whose compilation it would double for a small
loop), and it calls a loop's generated functions and ``project`` through the pointers of
a ``se3s_lib_t`` (:data:`STIFF_DECL`) that :mod:`se3drake.run.stiff` takes from the
loop's library.

**The step loop** is Drake's ``Simulator::AdvanceTo`` as :mod:`se3drake.run.batch_c`
reproduces it, with the holds' events added: at the start of every step the per-step
unrestricted update (the loop's projections), then the discrete updates due (Drake's
order); the step stops at the next timed event (``LeafSystem``'s next sample time
``offset + k period`` of every logger publish and hold event; the earliest of all, and
every event at that exact time is due), at the ``AdvanceTo`` boundary and at the maximum
step (with its 1.01 stretch toward an event, never past a boundary); a step that reached
the event time publishes the loggers due (the end-of-step publish: before the update, so
a row at an update time shows the value before it) and marks the discrete updates for
the start of the next step.  Events due at t = 0 (offset 0) are handled as
``Simulator::Initialize`` does: the publish at once, the updates at the first step.
Then the monitor (:class:`~se3drake.run.watch.RunWatch`'s check, every
:data:`~se3drake.run.watch.CHECK_EVERY` steps and at every boundary, batch_c's codes).

**A hold** (:class:`~se3drake.blocks.sample_and_hold.SampleAndHoldDelay`, ``delay =
q period + r``) is its q + 1 samples (newest first) and its output register.  Its
sample event (period, offset 0) pushes u; its release (offset r) copies sample q to the
register; with r = 0 one event does both (the register from the pushed buffer).  u is
the compiled output that feeds it, evaluated at the event's (t, x) with every hold's
output as it was before the update (Drake computes simultaneous updates from the old
state); the register is the loop's input in ``z``.

``cfg`` (doubles, :mod:`se3drake.run.stiff`; batch_c's layout)::

    0 accuracy in use      1 max step            2 initial step target
    3 (unused)             4 publish period (0: every step)
    5 position offset in x (-1: no divergence check)    6..8 target position
    9 divergence bound     10 stop on divergence 11 wall-clock budget (s, inf)
    12 watch step budget (inf)                   13 step budget at boundaries (inf)
    14 bytes of a log row (every sink)           15 log-memory budget (bytes)
    16 F and F logged function indices, W and W logged state indices, L and L state
       indices checked finite between boundaries, then P (with ``pause``: return at a
       boundary once P wall seconds have passed; 0: at every one) and G (the function
       whose first three outputs are the divergence check's target; -1: 6..8)

``scfg``::

    0 rtol (RADAU5's transformed)  1 atol (likewise)  2 thet  3 fnewt  4 nit
    5 tiny (relative)              6 H, the number of holds
    7 + 8 j: hold j: size, q, period, r (0: one event), its input function, its
      output's slot in z, its offset in dst, 0

``dst`` per hold: pending sample, pending release, the buffer ((q + 1) size), the
register (size), room for a new sample (size).

``st``: batch_c's 0..13 (0 t, 1 the ideal next step (NaN: none yet), 2 steps, 3 watch
steps, 4 next boundary index, 5 rows logged, 6 watch mask, 7 wall seconds, 8..9 where
the divergence bound was passed, 10..13 a failed function's index, code, min step, guard
value), radau_c's 16..28, 29 initialised.  Return codes are batch_c's.
"""

from __future__ import annotations

from se3drake.run.batch_c import STEP_LIMITS_C
from se3drake.run.radau_c import RADAU_SOURCE

#: the library's declarations, for cffi.
STIFF_DECL = """
typedef int (*se3s_fn_t)(const double*, double*, double*);
typedef void (*se3s_proj_t)(double*);
typedef struct { const se3s_fn_t* f; const int* size; int n; se3s_proj_t project; } se3s_lib_t;
int se3_stiff_run(const se3s_lib_t* L, const double* cfg, const double* bounds, int nb,
                  double* st, double* x, double* z, double* work, double* log, long log_cap,
                  int pause, const double* scfg, double* dst);
"""

#: st entries (see the module doc) and the indices of radau_c's counts.
ST_SIZE = 32
ST_FEVALS, ST_JACOBIANS, ST_FACTORISATIONS, ST_REJECTED, ST_NEWTON, ST_EULER = range(23, 29)
ST_FACCON, ST_FIRST, ST_INITIALISED = 20, 22, 29
#: scfg entries before the holds, and per hold.
SCFG_HEAD, SCFG_HOLD = 7, 8

_PRELUDE = r"""
/* ---- se3drake.run.stiff_c: the stiff compiled integrator ---- */
#include <math.h>
#include <string.h>
#include <time.h>

typedef int (*se3s_fn_t)(const double*, double*, double*);
typedef void (*se3s_proj_t)(double*);
/* a loop's library: its generated functions (derivatives first), their output sizes,
   the number of continuous states and the per-step projection */
typedef struct { const se3s_fn_t* f; const int* size; int n; se3s_proj_t project; } se3s_lib_t;

static double se3s_wall(void) {
  struct timespec ts;
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* std::min / std::max as Drake calls them */
static double se3s_min(double a, double b) { return (b < a) ? b : a; }
static double se3s_max(double a, double b) { return (a < b) ? b : a; }

static int se3s_eval(const se3s_lib_t* L, int k, double t, const double* x, int n, double* z,
                     double* y, double* g) {
  z[0] = t;
  memcpy(z + 1, x, sizeof(double) * (size_t)n);
  return L->f[k](z, y, g);
}

/* The watch's check (RunWatch.check, as batch_c's): 0 or the code of a stop.  tf: the
   function giving the divergence check's target at t (-1: cfg[6..8]). */
static int se3s_check(const se3s_lib_t* L, const double* cfg, double* st, const double* x,
                      double t, double wall0, int tf, double* z, double* y, double* g) {
  const int pos = (int)cfg[5];
  if (cfg[12] - st[3] < 64.0) st[6] = 0.0;   /* near the step budget: every step */
  if (pos >= 0) {
    const double* p = x + pos;
    if (!(isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2]))) return 3;
    if (isnan(st[8])) {
      const double* q = cfg + 6;
      if (tf >= 0) {
        if (se3s_eval(L, tf, t, x, L->n, z, y, g)) { y[0] = y[1] = y[2] = NAN; }
        q = y;
      }
      const double a = p[0] - q[0], b = p[1] - q[1], c = p[2] - q[2];
      const double e = sqrt(a * a + b * b + c * c);
      if (e > cfg[9]) {
        st[8] = t;
        st[9] = e;
        if (cfg[10] != 0.0) return 4;
      }
    }
  }
  if (st[7] + (se3s_wall() - wall0) > cfg[11]) return 5;
  if (st[3] >= cfg[12]) return 6;
  if (st[5] * cfg[14] > cfg[15]) return 7;
  return 0;
}
"""


def stiff_source() -> str:
    """The stiff runner's C (one library for every loop)."""
    return _PRELUDE + STEP_LIMITS_C + RADAU_SOURCE + _LOOP


_LOOP = r"""
/* the holds' discrete updates marked due: every input first (the state before the
   updates), then the releases (from the old buffers) and the samples */
static int se3s_holds_update(const se3s_lib_t* L, const double* scfg, double* dst,
                             double* st, double t, double* x, int n, double* z, double* y,
                             double* g) {
  const int H = (int)scfg[6];
  for (int j = 0; j < H; ++j) {
    const double* hc = scfg + 7 + 8 * j;
    double* d = dst + (int)hc[6];
    if (d[0] == 0.0) continue;
    const int k = (int)hc[4], size = (int)hc[0];
    const int rc = se3s_eval(L, k, t, x, n, z, y, g);
    if (rc) return se3s_stiff_fail(st, k, rc, t, x, x, n, g);
    memcpy(d + 2 + (size_t)size * (size_t)((int)hc[1] + 1) + size, y,
           sizeof(double) * (size_t)size);            /* the sample, after the register */
  }
  for (int j = 0; j < H; ++j) {
    const double* hc = scfg + 7 + 8 * j;
    double* d = dst + (int)hc[6];
    const int size = (int)hc[0], q = (int)hc[1];
    double* buf = d + 2;
    double* reg = buf + size * (q + 1);
    double* u = reg + size;
    const int slot = (int)hc[5];
    if (hc[3] > 0.0) {
      if (d[1] != 0.0) memcpy(reg, buf + size * q, sizeof(double) * (size_t)size);
      if (d[0] != 0.0) {
        memmove(buf + size, buf, sizeof(double) * (size_t)(size * q));
        memcpy(buf, u, sizeof(double) * (size_t)size);
      }
    } else if (d[0] != 0.0) {
      memmove(buf + size, buf, sizeof(double) * (size_t)(size * q));
      memcpy(buf, u, sizeof(double) * (size_t)size);
      memcpy(reg, buf + size * q, sizeof(double) * (size_t)size);
    }
    d[0] = d[1] = 0.0;
    memcpy(z + slot, reg, sizeof(double) * (size_t)size);
  }
  return 0;
}

/* the time of the earliest hold event after t */
static double se3s_holds_next(const double* scfg, double t) {
  const int H = (int)scfg[6];
  double te = INFINITY;
  for (int j = 0; j < H; ++j) {
    const double* hc = scfg + 7 + 8 * j;
    te = se3s_min(te, se3_next_sample(0.0, hc[2], t));
    if (hc[3] > 0.0) te = se3s_min(te, se3_next_sample(hc[3], hc[2], t));
  }
  return te;
}

/* mark the hold events whose next time after t0 is te */
static void se3s_holds_mark(const double* scfg, double* dst, double t0, double te) {
  const int H = (int)scfg[6];
  for (int j = 0; j < H; ++j) {
    const double* hc = scfg + 7 + 8 * j;
    double* d = dst + (int)hc[6];
    if (se3_next_sample(0.0, hc[2], t0) == te) d[0] = 1.0;
    if (hc[3] > 0.0 && se3_next_sample(hc[3], hc[2], t0) == te) d[1] = 1.0;
  }
}

static int se3s_stiff_row(const se3s_lib_t* L, const double* cfg, double* st, double t,
                          double* x, int n, double* z, double* y, double* g, double* row) {
  const int nfun = (int)cfg[16];
  const double* funs = cfg + 17;
  const int nwhole = (int)cfg[17 + nfun];
  const double* whole = cfg + 18 + nfun;
  row[0] = t;
  for (int i = 0; i < nwhole; ++i) row[1 + i] = x[(int)whole[i]];
  int at = 1 + nwhole;
  for (int f = 0; f < nfun; ++f) {
    const int k = (int)funs[f];
    const int rc = se3s_eval(L, k, t, x, n, z, y, g);
    if (rc) return se3s_stiff_fail(st, k, rc, t, x, x, n, g);
    memcpy(row + at, y, sizeof(double) * (size_t)L->size[k]);
    at += L->size[k];
  }
  return 0;
}

int se3_stiff_run(const se3s_lib_t* L, const double* cfg, const double* bounds, int nb,
                  double* st, double* x, double* z, double* work, double* log, long log_cap,
                  int pause, const double* scfg, double* dst) {
  const int n = L->n;
  const double max_step = cfg[1], period = cfg[4];
  const int nfun = (int)cfg[16];
  const int nwhole = (int)cfg[17 + nfun];
  const int nfinite = (int)cfg[18 + nfun + nwhole];
  const double pause_every = cfg[19 + nfun + nwhole + nfinite];
  const int tf = (int)cfg[20 + nfun + nwhole + nfinite];
  int row_size = 1 + nwhole;
  for (int f = 0; f < nfun; ++f) row_size += L->size[(int)cfg[17 + f]];
  se3s_radau_t RR;
  se3s_radau_t* R = &RR;
  se3s_radau_bind(R, L, n, work, z);
  double* x0 = R->tmp + 3 * n;
  double* y = R->y;
  const double wall0 = se3s_wall();
  int code = 0;
  const int H = (int)scfg[6];
  /* the holds' registers are the loop's inputs */
  for (int j = 0; j < H; ++j) {
    const double* hc = scfg + 7 + 8 * j;
    const int size = (int)hc[0], q = (int)hc[1];
    memcpy(z + (int)hc[5], dst + (int)hc[6] + 2 + size * (q + 1),
           sizeof(double) * (size_t)size);
  }
  if (st[29] == 0.0) {
    /* Initialize: the publish at t = 0, the timed updates due at t = 0 */
    if (log_cap < 1) { code = 10; goto done; }
    if (se3s_stiff_row(L, cfg, st, st[0], x, n, z, y, R->g, log)) { code = 1; goto done; }
    st[5] = 1.0;
    for (int j = 0; j < H; ++j) {
      const double* hc = scfg + 7 + 8 * j;
      dst[(int)hc[6]] = 1.0;             /* the sample at offset 0 */
    }
    st[29] = 1.0;
  }
  for (int b = (int)st[4]; b < nb; ++b) {
    const double boundary = bounds[b];
    while (1) {
      double t = st[0];
      if ((long)st[5] >= log_cap) { code = 10; goto done; }
      if (L->project) L->project(x);
      if (H && se3s_holds_update(L, scfg, dst, st, t, x, n, z, y, R->g)) { code = 1; goto done; }
      /* the next timed event: the publish, the holds' events */
      double publish = INFINITY;
      if (period > 0.0) publish = se3_next_sample(0.0, period, t);
      const double held = H ? se3s_holds_next(scfg, t) : INFINITY;
      const double te = se3s_min(publish, held);
      int timed;
      const double target = se3_step_target(t, te, boundary, max_step, &timed);
      const double h_max = target - t;
      double taken = 0.0;
      const int rc = se3s_radau_step(R, cfg, scfg, st, t, x, x0, h_max, &taken);
      if (rc) { code = rc; goto done; }
      const double t0 = t;
      t = t0 + taken;
      if (taken == h_max || t >= target) t = target;
      else timed = 0;
      st[0] = t;
      st[2] += 1.0;
      if (timed && H) se3s_holds_mark(scfg, dst, t0, te);
      if (period <= 0.0 || (timed && publish == te)) {
        if (se3s_stiff_row(L, cfg, st, t, x, n, z, y, R->g, log + (long)st[5] * row_size)) {
          code = 1; goto done;
        }
        st[5] += 1.0;
      }
      st[3] += 1.0;
      if (!(((long)st[3]) & (long)st[6])) {
        code = se3s_check(L, cfg, st, x, t, wall0, tf, z, y, R->g);
        if (code) goto done;
      }
      if (t >= boundary) break;
    }
    st[4] = b + 1;
    if (!se3_watched_finite(cfg, nfun, nwhole, x)) { code = 8; goto done; }
    if (st[2] > cfg[13]) { code = 9; goto done; }
    code = se3s_check(L, cfg, st, x, st[0], wall0, tf, z, y, R->g);
    if (code) goto done;
    if (pause && b + 1 < nb && se3s_wall() - wall0 >= pause_every) { code = 11; goto done; }
  }
  code = 0;
done:
  st[7] += se3s_wall() - wall0;
  return code;
}
"""
