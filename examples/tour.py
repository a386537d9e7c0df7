# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # A tour of se3drake
#
# The two-stage position controller of Roza (2012), Figure 4.1, as Drake systems: build
# the loop, simulate it, swap the attitude tracker, linearise it on the state manifold,
# plot it, and replay it in Meshcat.
#
# This file is a Jupyter notebook kept as a plain-Python script in jupytext's percent
# format: it runs as `python examples/tour.py`, diffs as code, and opens as a notebook
# with `pip install jupytext` (then open it from Jupyter, or convert it once with
# `jupytext --to notebook examples/tour.py`).  `SE3DRAKE_EXAMPLES_QUICK=1` shortens
# every run (the test suite runs it so); files go to `$SE3DRAKE_EXAMPLES_OUT`, or a fresh
# temporary folder, never into the repository.
#
# Conventions (`se3drake/core/geometry.py`): inertial z axis down, gravity $+g e_3$,
# thrust $T = -u_1 R e_3$, $R$ body to inertial, angular velocity $\Omega$ in the body
# frame, quaternions scalar first.

# %%
import html
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import se3drake as s


def in_notebook():
    """True inside a Jupyter kernel (IPython with a kernel), False in a plain script."""
    try:
        from IPython import get_ipython
    except ImportError:
        return False
    shell = get_ipython()
    return shell is not None and getattr(shell, "kernel", None) is not None


NOTEBOOK = in_notebook()
if not NOTEBOOK:
    plt.switch_backend("Agg")          # a script: no display, figures saved to OUT

QUICK = os.environ.get("SE3DRAKE_EXAMPLES_QUICK", "") not in ("", "0")
OUT = Path(os.environ.get("SE3DRAKE_EXAMPLES_OUT") or tempfile.mkdtemp(prefix="se3drake_"))
OUT = OUT / "tour"
OUT.mkdir(parents=True, exist_ok=True)


def show(fig, name):
    """Inline in Jupyter; saved as OUT/name.png by a script."""
    if NOTEBOOK:
        plt.show()
    else:
        fig.savefig(OUT / f"{name}.png", dpi=80)
        plt.close(fig)


def show_replay(page, height=460):
    """A Meshcat replay (a self-contained HTML page) inline in Jupyter."""
    if NOTEBOOK:
        from IPython.display import HTML, display
        text = html.escape(Path(page).read_text(encoding="utf-8"), quote=True)
        display(HTML(f'<div><iframe srcdoc="{text}" style="width:100%;height:{height}px;'
                     'border:0"></iframe></div>'))
    print(f"Meshcat replay: {page} (opens offline in a browser)")


def poles(z, n=None):
    """Complex numbers as short text, conjugate pairs once."""
    out = []
    for w in np.asarray(z)[:n]:
        real = abs(w.imag) <= 1e-6 * max(1.0, abs(w))
        if w.imag < 0 and not real:
            continue
        out.append(f"{w.real:.3f}" if real else f"{w.real:.3f} ± {w.imag:.3f}j")
    return ", ".join(out)


T = 1.0 if QUICK else 15.0          # simulated seconds per run
print(f"se3drake {s.__version__}; runs of {T:g} s; files in {OUT}")

# %% [markdown]
# ## 1. The loop of Figure 4.1
#
# Four Drake `LeafSystem`s, each declared for `float`, `AutoDiffXd` and `Expression`:
#
# * the vehicle, (2.9)-(2.10): $\dot x = v$, $m \dot v = m g e_3 - u_1 R e_3$,
#   $\dot R = R S(\Omega)$, $J \dot\Omega = -\Omega \times J\Omega + \tau$;
# * stage 1, the translational controller: the nested saturation (5.1) gives the desired
#   thrust $T_d$ with its first two time derivatives, exact along the loop (Remark 4.3.2);
# * the attitude extraction (Section 5.2, (4.4)-(4.5)): $u_1$, $R_d$, $\Omega_d$,
#   $\dot\Omega_d$ from $T_d$ and a heading;
# * stage 2, the attitude tracker (4.6) with the modified-trace stabiliser (5.3).
#
# `build_position_loop` connects them (`examples/build_by_hand.py` does the same with a
# `DiagramBuilder`).  Gains: the thesis's Section 5.4.1, vehicle: Table 5.1.

# %%
J = np.diag([1.2416] * 3)           # Table 5.1, kg m^2
MASS = 2.0                          # kg


def position_loop(tracker, extraction=None, representation="rotation_matrix"):
    """The loop of Figure 4.1 with a fresh plant (a Drake system belongs to one diagram)."""
    extraction = extraction or s.RotationExtraction(s.ConstantHeading([1, 0, 0]))
    plant = s.VehiclePlant(mass=MASS, inertia=J, representation=representation)
    translational = s.NestedSaturation(M1=[2, 2, 2], M2=[5, 5, 5])          # (5.1), Table 5.2
    return s.build_position_loop(plant, translational, extraction, tracker,
                                 target_position=[0, 0, 0])


thesis = position_loop(s.ModifiedTrace(KR=200, KOmega=8))                 # (4.6) with (5.3)
print("systems:", ", ".join(sub.get_name() for sub in thesis.diagram.GetSystems()))

# %% [markdown]
# ## 2. Simulate: case 2 of Section 5.4 (Figure 5.2)
#
# The vehicle starts at rest at (1, 1, 1) m, upside down ($R = \mathrm{diag}(1, -1, -1)$),
# and flies to the hover point at the origin.  `s.simulate` takes the loop, a duration and
# the initial state, runs Drake's `Simulator` and returns the trajectory: `t`, `x`, `v`,
# `R` (N x 3 x 3), `Omega`, `u` = ($u_1$, $\tau$), and a `summary`.

# %%
UPSIDE_DOWN = np.diag([1.0, -1.0, -1.0])
run = s.simulate(thesis, duration=T, initial=dict(position=[1, 1, 1], attitude=UPSIDE_DOWN),
                 progress=False)
print(f"status {run.status}; {len(run.t)} samples; final x = {np.round(run.x[-1], 4)} m")
print(f"final |x - xbar| = {run.summary['final_position_error_m']:.4f} m; "
      f"max thrust {run.summary['max_thrust_N']:.2f} N, "
      f"max torque {run.summary['max_torque_Nm']:.1f} N m")

# %% [markdown]
# ## 3. Plots inline
#
# Position, distance to the target, tilt (the angle between the body and inertial $z$
# axes, $\arccos(e_3^T R e_3)$: 0 level, 180° upside down) and thrust.  Plain matplotlib
# on the result's arrays; `se3drake simulate` draws the thesis's own figures
# (`write(folder)`, Section 6).


# %%
def tilt_deg(R):
    """Angle between the body z axis and the inertial z axis (0: level, 180: upside down)."""
    return np.degrees(np.arccos(np.clip(R[:, 2, 2], -1.0, 1.0)))


fig, ax = plt.subplots(2, 2, layout="constrained", figsize=(10, 6), sharex=True)
for i, name in enumerate(("x1", "x2", "x3 (down)")):
    ax[0, 0].plot(run.t, run.x[:, i], label=name)
ax[0, 0].set_ylabel("position (m)")
ax[0, 0].legend()
ax[0, 1].semilogy(run.t, np.linalg.norm(run.x, axis=1))
ax[0, 1].set_ylabel("|x - xbar| (m)")
ax[1, 0].plot(run.t, tilt_deg(run.R))
ax[1, 0].set_ylabel("tilt (deg)")
ax[1, 1].plot(run.t, run.u[:, 0])
ax[1, 1].axhline(MASS * 9.81, ls=":", c="k", label="m g")
ax[1, 1].set_ylabel("thrust u1 (N)")
ax[1, 1].legend()
for a in ax[1]:
    a.set_xlabel("t (s)")
fig.suptitle("Figure 5.2's case: upside down at (1, 1, 1) m")
show(fig, "case2")

# %% [markdown]
# ## 4. Swap the tracker
#
# Any stage can be replaced by another with the same ports.  Stage 2 here three ways:
#
# * the thesis's tracker (4.6) with (5.3), on rotation matrices;
# * Lee, Leok and McClamroch's geometric tracker (2010), the same gains;
# * the quaternion tracker (4.8) with the Wen-Kreutz-Delgado law (Theorem 4.3.4), on a
#   quaternion plant with the quaternion extraction ($Q = (0, 1, 0, 0)$ is upside down).

# %%
loops = {
    "thesis (4.6)+(5.3)": (thesis, UPSIDE_DOWN),
    "Lee geometric": (position_loop(s.LeeGeometric(KR=200, KOmega=8)), UPSIDE_DOWN),
    "quaternion (4.8)": (position_loop(s.QuaternionPD(KQ=160, KOmega=30),
                                       s.QuaternionExtraction(), "quaternion"),
                         np.array([0.0, 1.0, 0.0, 0.0])),
}
runs = {}
for name, (loop, attitude) in loops.items():
    runs[name] = r = (run if loop is thesis else
                      s.simulate(loop, duration=T, progress=False,
                                 initial=dict(position=[1, 1, 1], attitude=attitude)))
    err = np.linalg.norm(r.x, axis=1)
    out = np.nonzero(err >= 0.05)[0]             # settled: within 5 cm from then on
    settled = (f"settled at {r.t[out[-1] + 1]:.2f} s" if out[-1] + 1 < len(r.t)
               else "not settled yet")
    print(f"{name:20s} final error {err[-1]:.4f} m, {settled}, "
          f"max torque {r.summary['max_torque_Nm']:.0f} N m")

fig, ax = plt.subplots(1, 2, layout="constrained", figsize=(10, 3.5))
for name, r in runs.items():
    ax[0].semilogy(r.t, np.linalg.norm(r.x, axis=1), label=name)
    ax[1].plot(r.t, tilt_deg(r.R), label=name)
ax[0].set_ylabel("|x - xbar| (m)")
ax[1].set_ylabel("tilt (deg)")
for a in ax:
    a.set_xlabel("t (s)")
ax[0].legend()
show(fig, "trackers")

# %% [markdown]
# ## 5. Linearise on the manifold
#
# `s.linearize` applies Drake's `Linearize` (automatic differentiation through the very
# same systems) at hover and reduces the Jacobian to the tangent space of SO(3) (or
# $S^3$): the state is embedded in $\mathbb{R}^{18}$ (or $\mathbb{R}^{13}$), so the raw
# Jacobian has spurious eigenvalues normal to the manifold, which are listed apart.
# `predicted_eigenvalues` are the design's poles, block by block: (5.1) linearised,
# $\ddot e = -K_1 e - (K_2 + K_1/K_2)\dot e$, a double pole at $-1$ per axis, and the
# attitude error dynamics of (4.6)-(4.7) with (5.3), per body axis
# $J s^2 + K_\Omega s + K_R(\mathrm{tr}A - a_i) = 0$.

# %%
lins = {}
for name, (loop, _) in loops.items():
    lins[name] = lin = s.linearize(loop)
    print(f"{name:20s} {lin.verdict}, spectral abscissa {lin.spectral_abscissa:.3f} 1/s")
    print(f"{'':20s} eigenvalues: {poles(lin.eigenvalues)}")
    if lin.predicted_eigenvalues is not None:
        gap = max(np.min(np.abs(lin.predicted_eigenvalues - z)) for z in lin.eigenvalues)
        print(f"{'':20s} design prediction matched to {gap:.1e}")

a, KR, KOmega = np.array([0.9, 1.0, 1.1]), 200.0, 8.0
wn = np.sqrt(KR * (a.sum() - a) / J[0, 0])
print("(5.3) per axis: natural frequency", np.round(wn, 2), "rad/s, damping",
      np.round(KOmega / (2 * J[0, 0] * wn), 3))

fig, ax = plt.subplots(layout="constrained", figsize=(6, 4))
for (name, lin), marker in zip(lins.items(), "oxs"):
    ax.plot(lin.eigenvalues.real, lin.eigenvalues.imag, marker, label=name, mfc="none")
ax.axvline(0, c="k", lw=0.5)
ax.set_xlabel("Re (1/s)")
ax.set_ylabel("Im (rad/s)")
ax.set_title("closed-loop poles at hover, on the manifold")
ax.legend()
show(fig, "poles")

# %% [markdown]
# ## 6. The same loop from a scenario file, its outputs and the Meshcat replay
#
# Every shipped scenario has a name (`se3drake scenarios` lists them).  A scenario runs on
# the compiled backend by default (the loop traced to C once, cached in
# `~/.cache/se3drake`); it agrees with the Python loop above.  `write(folder)` writes what
# `se3drake simulate --out folder` writes; `meshcat=True` adds `animation.html`, a
# replay that plays offline in a browser, shown inline here.

# %%
F = "thesis/fig5_2_rotation_upside_down"
sc = s.load_scenario(F)
res = s.simulate(sc, duration=T, progress=False)
print(f"{F}: {res.summary['status']}, backend {res.summary['backend']}, "
      f"final error {res.summary['final_position_error_m']:.4f} m "
      f"(the Python loop: {run.summary['final_position_error_m']:.4f} m)")
summary = res.write(OUT / "fig5_2", meshcat=True, plots=not QUICK, force=True)
print("wrote", ", ".join(summary["files"]))

# %%
show_replay(OUT / "fig5_2" / "animation.html")

# %% [markdown]
# Next: `examples/crazyflie_gains.py` (gains for a real vehicle from its file),
# `examples/montecarlo_and_robustness.py` (almost-global stability, parameter
# uncertainty), `examples/formation.py` (N vehicles, Chapter 7).
