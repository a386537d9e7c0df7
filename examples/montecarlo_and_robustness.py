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
# # Monte Carlo and robustness from Python
#
# Theorems 4.3.1 and 4.3.4 claim *almost-global* asymptotic stability of hover: from
# every initial state except a set of measure zero.  No simulation proves that, but a
# Monte Carlo over attitudes drawn uniformly on SO(3) can fail to refute it, and it
# measures what the theorems do not say: how long, how far, how much rotation.  The
# second half asks a question the thesis leaves open (Chapter 7): how much mass error
# and wind the loop takes before it leaves a 0.5 m ball, against closed-form
# predictions from the gains.
#
# A notebook kept as a percent-format script: `python examples/montecarlo_and_robustness.py`
# runs it; `pip install jupytext` and `jupytext --to notebook
# examples/montecarlo_and_robustness.py` makes it a notebook.  `SE3DRAKE_EXAMPLES_QUICK=1`
# runs a handful of short samples (the test suite does); files go to
# `$SE3DRAKE_EXAMPLES_OUT` or a temporary folder.

# %%
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import se3drake as s
from se3drake.studies.robustness_predictions import corrected_offset, steady_offset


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
OUT = OUT / "montecarlo_and_robustness"
OUT.mkdir(parents=True, exist_ok=True)


def show(fig, name):
    """Inline in Jupyter; saved as OUT/name.png by a full script run."""
    if NOTEBOOK:
        plt.show()
    else:
        if not QUICK:
            fig.savefig(OUT / f"{name}.png", dpi=80)
        plt.close(fig)


# samples, simulated seconds, worker processes (None: one per CPU)
MC_SAMPLES, MC_DURATION = (2, 1.5) if QUICK else (200, 25.0)
RB_SAMPLES, RB_DURATION = (2, 0.5) if QUICK else (40, 20.0)
WORKERS = 1 if QUICK else None
print(f"Monte Carlo: {MC_SAMPLES} samples x {MC_DURATION:g} s; robustness: {RB_SAMPLES} "
      f"samples x {RB_DURATION:g} s; files in {OUT}")

# %% [markdown]
# ## 1. Almost-global stability: three loops, attitudes uniform on SO(3)
#
# `s.monte_carlo(scenario, samples, ...)` draws each sample's attitude uniformly on SO(3)
# (a normalised 4-D Gaussian quaternion), its position in $\bar x \pm 2$ m per axis, its
# velocity and body rate in $\pm 1$ per axis, runs them (in parallel with `workers`, or
# on a Dask cluster through `se3drake.studies.montecarlo.run_montecarlo`'s executor), and
# calls a sample converged when it ends within 5 cm and 0.05 rad of hover.  Three loops:
#
# * the rotation-matrix loop, (4.6) with (5.3) (Theorem 4.3.1; Figure 5.2's file);
# * the quaternion loop (4.8) with the Wen-Kreutz-Delgado law (Theorem 4.3.4; Figure
#   5.5's file), which drives $Q$ to one of $\pm Q_d$ chosen by the sign it starts
#   with: it *unwinds*, turning up to $2\pi$ where $\pi$ would do;
# * the same with the `short_way` sign, which always takes the shorter rotation.

# %%
loops = {"rotation (4.6)+(5.3)": "thesis/fig5_2_rotation_upside_down",
         "quaternion (4.8)": "thesis/fig5_5_quaternion_upright",
         "quaternion, short way": "montecarlo/quaternion_short_way"}
mcs = {}
for name, scenario in loops.items():
    mcs[name] = mc = s.monte_carlo(scenario, MC_SAMPLES, seed=1, duration=MC_DURATION,
                                   workers=WORKERS, progress=False)
    st = mc.data["settling_time_s"]
    print(f"{name:22s} converged {mc.data['converged']}/{mc.data['samples']} "
          f"({100 * mc.converged_fraction:.1f} %), settling median "
          f"{st['median'] if st['median'] is not None else '-'} s, "
          f"{mc.data['simulations_per_minute']:.0f} simulations/min")

# %% [markdown]
# Every sample is in `data["results"]`: its initial attitude error $\theta_0$, the
# rotation angle travelled $\int \|\Omega\| dt$, settling time, and so on.  No loop can
# travel less than $\theta_0$ (the dotted line).  The unwinding of the Wen-Kreutz-Delgado
# law shows in the samples whose quaternion starts in the other hemisphere,
# $\eta(0) = Q_d^T Q(0) < 0$: they turn the long way, $2\pi - \theta_0$ (the dashed line)
# and a little more, while the others, and every sample of the short-way law, stay near
# the dotted one.
# The rotation-matrix loop travels more from any start: its attitude loop is lightly
# damped ($\zeta \approx 0.18$, the tour's Section 5) and swings past hover.

# %%
fig, ax = plt.subplots(1, 2, layout="constrained", figsize=(11, 4))
for (name, mc), mk, color in zip(mcs.items(), "o^s", ("C0", "C1", "C2")):
    res = [r for r in mc.data["results"] if r.get("error") is None]
    th0 = np.array([r["initial_attitude_error_rad"] for r in res])
    trav = np.array([r["angle_travelled_rad"] for r in res])
    eta = np.array([np.nan if r["initial_eta"] is None else r["initial_eta"] for r in res])
    long_way = (eta < 0) & ("short" not in name)
    ax[0].plot(th0[~long_way], trav[~long_way], mk, c=color, ms=4, mfc="none", label=name)
    if long_way.any():
        ax[0].plot(th0[long_way], trav[long_way], "v", c=color, ms=4,
                   label=name + ", eta(0) < 0")
    st = [r["settling_time_s"] for r in res if r["settling_time_s"] is not None]
    if st:
        ax[1].hist(st, bins=20, histtype="step", color=color, label=name)
ax[0].plot([0, np.pi], [0, np.pi], "k:", lw=1)
ax[0].plot([0, np.pi], [2 * np.pi, np.pi], "k--", lw=1)
ax[0].set_xlabel("initial attitude error (rad)")
ax[0].set_ylabel("angle travelled (rad)")
ax[1].set_xlabel("settling time (s)")
ax[1].set_ylabel("samples")
ax[0].legend(fontsize=8)
if ax[1].get_legend_handles_labels()[0]:
    ax[1].legend(fontsize=8)
show(fig, "montecarlo")

# %% [markdown]
# `write(folder)` writes what `se3drake montecarlo` writes: `montecarlo.json`,
# `montecarlo.md`, `histograms.png` and, per failure, a scenario file that replays it
# (`s.simulate(folder / "failures" / ...)`).

# %%
rot = mcs["rotation (4.6)+(5.3)"]
rot.write(OUT / "montecarlo_rotation", force=True)
print("wrote", ", ".join(sorted(p.name for p in (OUT / "montecarlo_rotation").iterdir())))
for fail in rot.data["failures"][:1]:
    replay = s.simulate(OUT / "montecarlo_rotation" / fail["replay"], progress=False)
    print(f"replayed failure {fail['index']}: {fail['reason']}; the replay ends "
          f"{replay.summary['final_position_error_m']:.3f} m from the target")

# %% [markdown]
# ## 2. Robustness: mass error and wind
#
# `s.robustness(scenario, samples, vary=[...])` draws the *plant's* parameters uniformly
# in the given ranges while the controller keeps the nominal model, and runs them on the
# Monte Carlo's machinery.  Here: the plant's mass $s\,m_c$ with $s \in [0.96, 1.04]$ and
# a constant wind along $x_1$ up to 4 m/s, acting through a linear rotor drag
# $F = -d (v - w)$, $d = 0.3$ N s/m (the study's default).  Start: Figure 5.1's case
# (upright at rest at (1, 1, 1) m).
#
# **Prediction.**  The loop has no integral action: at rest the translational stage must
# supply the constant force itself, and for (5.1) $\sigma_2(\sigma_1(K_1 e)) = F/m_c$
# leaves the offset $e = (M_1/K_1)\,\mathrm{atanh}((M_2/M_1)\,\mathrm{atanh}(F/(m_c M_2)))$.
# Vertically $F = (s - 1) m_c g$; horizontally $F = d w$, and the attitude tracker adds
# a small bias (the stages differentiate $T_d$ along a model without drag:
# `se3drake.studies.robustness_predictions.corrected_offset`).  A sample should converge
# when the predicted $\sqrt{e_1^2 + e_3^2}$ is under 0.5 m.

# %%
F = "thesis/fig5_1_rotation_upright"
rb = s.robustness(F, RB_SAMPLES, seed=2, duration=RB_DURATION, workers=WORKERS,
                  vary=["mass_scale=0.96,1.04", "wind_speed=0,4"], tolerance=0.5,
                  backend="diagram" if QUICK else None, progress=False)
print(f"{F}: converged {rb.data['converged']}/{rb.data['samples']} "
      f"({100 * rb.converged_fraction:.0f} %) within {rb.data['tolerance_m']} m")

sc = rb.scenario
g, m_c = sc.vehicle.gravity, sc.vehicle.mass
d = rb.spec.rotor_drag[0]


def offset_vertical(mass_scale):
    """Predicted rest offset along x3 (m) for a plant of mass mass_scale * m_c."""
    return steady_offset(sc.translational, (mass_scale - 1.0) * g, axis=2)


def offset_wind(wind):
    """Predicted rest offset along x1 (m) in a wind (m/s) along x1."""
    return corrected_offset(sc, d * wind / m_c, axis=0)


def predicted_offset(mass_scale, wind):
    return float(np.hypot(offset_vertical(mass_scale), offset_wind(wind)))


agree = 0
for r in rb.data["results"]:
    p = r["parameters"]
    predicted = predicted_offset(p["mass_scale"], p["wind_speed"]) < rb.data["tolerance_m"]
    agree += predicted == bool(r["converged"])
print(f"the prediction agrees with {agree} of {len(rb.data['results'])} samples"
      + (" (quick mode: the runs are too short to settle)" if QUICK else ""))

# %%
fig, ax = plt.subplots(layout="constrained", figsize=(6.5, 4.5))
mass_grid, wind_grid = np.linspace(0.96, 1.04, 81), np.linspace(0.0, 4.0, 41)
E = np.hypot(np.array([offset_wind(w) for w in wind_grid])[:, None],
             np.array([offset_vertical(m) for m in mass_grid])[None, :])
ax.contour(mass_grid, wind_grid, np.minimum(E, 5.0), levels=[rb.data["tolerance_m"]],
           colors="k")
for ok, mk, lab in ((True, "o", "converged"), (False, "x", "not converged")):
    pts = np.array([[r["parameters"]["mass_scale"], r["parameters"]["wind_speed"]]
                    for r in rb.data["results"] if bool(r["converged"]) == ok]).reshape(-1, 2)
    ax.plot(pts[:, 0], pts[:, 1], mk, label=lab, mfc="none")
ax.set_xlabel("plant mass / controller's mass")
ax.set_ylabel("wind speed (m/s)")
ax.set_title("inside the line: predicted within 0.5 m")
ax.legend(fontsize=8)
show(fig, "robustness")

# %%
rb.write(OUT / "robustness", force=True)
print("wrote", ", ".join(sorted(p.name for p in (OUT / "robustness").iterdir())))

# %% [markdown]
# The same from the command line (and `analysis/robustness.md`, the report of record,
# for the thresholds found by bisection):
#
#     se3drake montecarlo thesis/fig5_2_rotation_upside_down --samples 200 --out out/mc
#     se3drake robustness thesis/fig5_1_rotation_upright --samples 40 \
#         --vary mass_scale=0.96,1.04 --vary wind_speed=0,4 --out out/rb
