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
# # Gains for a Crazyflie, from its vehicle file
#
# The thesis's gains (Section 5.4.1: $K_R = 200$ N m, $K_\Omega = 8$ N m s) were chosen
# for its Table 5.1 vehicle, 2 kg with $J = 1.2416$ kg m$^2$ per axis.  A Bitcraze
# Crazyflie 2.0 weighs 27 g and has $J \approx 1.7 \times 10^{-5}$ kg m$^2$: five orders
# of magnitude less inertia.  This notebook loads the Crazyflie's vehicle file, shows why
# the thesis's gains do not fit it, scales them with the inertia, simulates and
# linearises the result, and compares it with the shipped `vehicles/hover_crazyflie`.
#
# A notebook kept as a percent-format script: `python examples/crazyflie_gains.py` runs
# it; `pip install jupytext` and `jupytext --to notebook examples/crazyflie_gains.py`
# (or opening it from Jupyter with jupytext installed) makes it a notebook.
# `SE3DRAKE_EXAMPLES_QUICK=1` shortens the runs; files go to `$SE3DRAKE_EXAMPLES_OUT` or
# a temporary folder.

# %%
import copy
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
OUT = OUT / "crazyflie_gains"
OUT.mkdir(parents=True, exist_ok=True)


def show(fig, name):
    """Inline in Jupyter; saved as OUT/name.png by a full script run."""
    if NOTEBOOK:
        plt.show()
    else:
        if not QUICK:
            fig.savefig(OUT / f"{name}.png", dpi=80)
        plt.close(fig)


T = 3.0 if QUICK else 8.0           # simulated seconds per run (the hover file's 8 s)

# %% [markdown]
# ## 1. The vehicle file
#
# `diagrams/vehicles/crazyflie.yaml` holds the published numbers, each with its source
# in a comment (`se3drake show-scenario vehicles/hover_crazyflie` prints a scenario that
# includes it).  Besides mass and inertia it has the rotors (Section 2.2's quadrotor
# model: thrust $\gamma \Omega_r^2$, drag torque $b \Omega_r^2$, arm $d$) and their
# motor-torque limit, hence the thrust and torque the vehicle can produce.

# %%
vf = s.load_vehicle("crazyflie")            # a shipped vehicle file, by name
m, Jcf, rot, g = vf.mass, vf.inertia, vf.actuator, vf.gravity
T_rotor = rot["gamma"] * rot["max_motor_torque"] / rot["b"]   # steady thrust at the limit
tau_rp = rot["d"] * T_rotor                                   # one rotor full, its opposite idle
print(f"Crazyflie: m = {m * 1e3:.0f} g, diag J = {np.round(np.diag(Jcf) * 1e6, 2)} e-6 kg m^2")
print(f"  thrust at most 4 x {T_rotor:.4f} = {4 * T_rotor:.3f} N against m g = {m * g:.3f} N "
      f"(thrust/weight {4 * T_rotor / (m * g):.2f})")
print(f"  roll/pitch torque at most d T_max = {tau_rp:.2e} N m")

# %% [markdown]
# ## 2. Why the thesis's gains do not fit
#
# Linearised at hover, the attitude error dynamics of the tracker (4.6)-(4.7) with the
# stabiliser (5.3) decouple per body axis $i$:
#
# $$J_i \ddot\theta_i + K_\Omega \dot\theta_i + K_R (\mathrm{tr} A - a_i)\, \theta_i = 0,
# \qquad \omega_{n,i} = \sqrt{\frac{K_R (\mathrm{tr}A - a_i)}{J_i}}, \quad
# \zeta_i = \frac{K_\Omega}{2\sqrt{K_R (\mathrm{tr}A - a_i) J_i}}$$
#
# with $A = \mathrm{diag}(a_1, a_2, a_3) = \mathrm{diag}(0.9, 1, 1.1)$.  The two-stage
# design of Figure 4.1 relies on a separation of time scales: the translational loop
# (5.1), linearised $\ddot e = -K_1 e - (K_2 + K_1/K_2)\dot e$ (poles at $-1$ for the
# thesis's $K_1 = K_2 = 1$; the hover file uses $-2$), slower than the attitude loop, and
# the attitude loop slower than the actuators (here the rotor-speed loop, about
# $-80$ 1/s: a 12.5 ms time constant).

# %%
A = np.array([0.9, 1.0, 1.1])
c = A.sum() - A
J_THESIS = 1.2416
KR, KOMEGA = 200.0, 8.0


def attitude_design(KR, KOmega, J):
    """(natural frequency, damping, poles) per body axis of J s^2 + KOmega s + KR c."""
    rows = []
    for ci, Ji in zip(c, J):
        wn = np.sqrt(KR * ci / Ji)
        rows.append((wn, KOmega / (2 * np.sqrt(KR * ci * Ji)), np.roots([Ji, KOmega, KR * ci])))
    return rows


def report(title, rows):
    print(title)
    for axis, (wn, zeta, p) in zip(("roll", "pitch", "yaw"), rows):
        pp = ", ".join(f"{z.real:.4g}" + (f" ± {abs(z.imag):.4g}j" if abs(z.imag) > 0 else "")
                       for z in (p if abs(p[0].imag) == 0 else p[:1]))
        print(f"  {axis:5s} omega_n {wn:10.1f} rad/s  zeta {zeta:7.3f}  poles {pp}")


report("thesis vehicle (Table 5.1), thesis gains:", attitude_design(KR, KOMEGA, [J_THESIS] * 3))
report("Crazyflie, thesis gains:", attitude_design(KR, KOMEGA, np.diag(Jcf)))
print(f"torque the thesis's law asks for a 0.1 rad error: K_R (trA - a_2) 0.1 = "
      f"{KR * c[1] * 0.1:.0f} N m, {KR * c[1] * 0.1 / tau_rp:.0f} times what the rotors give")

# %% [markdown]
# On the Crazyflie the thesis's gains make the attitude loop massively overdamped
# ($\zeta \approx 50$): one pole at $-K_\Omega/J \approx -5 \times 10^5$ 1/s, thousands of
# times faster than the rotors can follow, and a torque demand four orders of magnitude
# beyond the motors.  Linearisation alone does not see this: Drake's `Linearize` of the
# whole loop with the rotors (the shipped hover scenario with only the tracker's gains
# replaced) is "asymptotically stable", because a linearisation knows nothing of the
# motor-torque limit.  A simulation does: every motor saturates and the vehicle tips over.

# %%
hover = s.load_scenario("vehicles/hover_crazyflie")   # the shipped loop, rotors and drag in it


def with_tracker(sc, KR, KOmega):
    out = copy.deepcopy(sc)
    out.tracker = s.ModifiedTrace(KR=KR, KOmega=KOmega, a=list(A))
    return out


thesis_gains = with_tracker(hover, KR, KOMEGA)
lin = s.linearize(thesis_gains)
print(f"thesis gains, linearised: {lin.verdict}; fastest pole {lin.eigenvalues.real.min():.3g} 1/s")
bad = s.simulate(thesis_gains, duration=0.5, progress=False)
clip = min(bad.summary["clipped_fraction"].values())
print(f"thesis gains, simulated 0.5 s: tilt up to {bad.summary['max_tilt_deg']:.0f} deg, "
      f"torque asked up to {bad.summary['max_torque_Nm']:.0f} N m; every motor at its torque "
      f"limit {100 * clip:.0f} % of the time")

# %% [markdown]
# ## 3. Scale the gains with the inertia
#
# Dividing the characteristic polynomial by $J$,
# $s^2 + (K_\Omega/J) s + K_R(\mathrm{tr}A - a_i)/J$, shows that
#
# $$K_R' = K_R \frac{J'}{J}, \qquad K_\Omega' = K_\Omega \frac{J'}{J}$$
#
# keep $\omega_n$ and $\zeta$ of the attitude error dynamics exactly: the Crazyflie's
# attitude loop then responds as the thesis's vehicle's does.  $J'$: the mean of the
# roll and pitch inertias (the yaw axis, with its larger $J_{zz}$, ends up slower).

# %%
J_cf = 0.5 * (Jcf[0, 0] + Jcf[1, 1])
scale = J_cf / J_THESIS
KR_s, KOMEGA_s = KR * scale, KOMEGA * scale
print(f"J'/J = {scale:.3e}: K_R' = {KR_s:.3e} N m, K_Omega' = {KOMEGA_s:.3e} N m s")
report("Crazyflie, scaled gains:", attitude_design(KR_s, KOMEGA_s, np.diag(Jcf)))
hv = hover.tracker
report(f"Crazyflie, the hover file's gains (K_R = {hv.KR:g}, K_Omega = {hv.KOmega:g}):",
       attitude_design(hv.KR, hv.KOmega, np.diag(Jcf)))

# %% [markdown]
# ## 4. Linearise on the manifold
#
# `s.linearize` reduces Drake's `Linearize` of the closed loop to the tangent space of
# SO(3).  Without the rotors (`actuator = None`: the tracker's torque applied directly)
# and without drag, the eigenvalues are the design above (the translational double poles
# at $-2$ of the hover file's (5.1) and the attitude pairs), and `predicted_eigenvalues`
# says so.  With the rotors in the loop, their 12.5 ms lag takes phase at the attitude
# loop's crossover: the scaled thesis design, lightly damped to begin with
# ($\zeta = 0.18$), loses most of its damping.  That is why the hover file redesigns the
# attitude loop at $\omega_n = 15$ rad/s, $\zeta = 0.8$.

# %%
scaled = with_tracker(hover, KR_s, KOMEGA_s)
ideal = copy.deepcopy(scaled)
ideal.actuator, ideal.drag = None, None
cases = {"scaled thesis gains, ideal torque": ideal,
         "scaled thesis gains, with rotors": scaled,
         "hover file, with rotors": hover}
lins = {name: s.linearize(sc) for name, sc in cases.items()}
for name, lin in lins.items():
    z = lin.eigenvalues[lin.eigenvalues.imag > 1e-6]          # the oscillatory modes
    w = z[np.argmin(-z.real / np.abs(z))]                     # the least damped one
    print(f"{name:34s} {lin.verdict}, spectral abscissa {lin.spectral_abscissa:.3f} 1/s; "
          f"least damped mode {w.real:.2f} ± {w.imag:.2f}j (zeta {-w.real / abs(w):.3f})")
    if lin.predicted_eigenvalues is not None:
        gap = max(np.min(np.abs(lin.predicted_eigenvalues - z)) for z in lin.eigenvalues)
        print(f"{'':34s} the design's prediction matched to {gap:.1e}")

fig, ax = plt.subplots(layout="constrained", figsize=(7, 4))
for (name, lin), mk in zip(lins.items(), "o+x"):
    z = lin.eigenvalues[lin.eigenvalues.real > -150]
    ax.plot(z.real, z.imag, mk, label=name, mfc="none")
ax.axvline(0, c="k", lw=0.5)
ax.set_xlabel("Re (1/s)")
ax.set_ylabel("Im (rad/s)")
ax.set_title("Crazyflie at hover: closed-loop poles (Re > -150 shown)")
ax.legend(fontsize=8)
show(fig, "poles")

# %% [markdown]
# ## 5. Simulate: the scaled gains against the hover file
#
# Both loops start upright at rest at (1, -1, 0) m and fly to a hover 1 m up, with the
# rotor-speed dynamics and the vehicle file's rotor drag in the loop.

# %%
runs = {"scaled thesis gains": s.simulate(scaled, duration=T, progress=False),
        "hover file": s.simulate(hover, duration=T, progress=False)}
xbar = np.array(hover.target_position)
for name, r in runs.items():
    sm = r.summary
    settle = f"{sm['settling_time_s']:.2f} s" if sm["settling_time_s"] is not None else "not yet"
    print(f"{name:20s} final error {sm['final_position_error_m']:.2e} m, settled {settle}, "
          f"max tilt {sm['max_tilt_deg']:.1f} deg, max torque {sm['max_torque_Nm']:.2e} N m, "
          f"clipped up to {100 * max(sm['clipped_fraction'].values()):.2f} %")

fig, ax = plt.subplots(1, 3, layout="constrained", figsize=(12, 3.5))
for name, r in runs.items():
    ax[0].plot(r.t, np.linalg.norm(r.x - xbar, axis=1), label=name)
    ax[1].plot(r.t, np.degrees(np.arccos(np.clip(r.R[:, 2, 2], -1, 1))), label=name)
    ax[2].plot(r.t, r.u[:, 1] * 1e3, label=name)
ax[2].axhline(tau_rp * 1e3, ls=":", c="k", label="d T_max")
ax[2].axhline(-tau_rp * 1e3, ls=":", c="k")
for a, lab in zip(ax, ("|x - xbar| (m)", "tilt (deg)", "roll torque asked (mN m)")):
    a.set_xlabel("t (s)")
    a.set_ylabel(lab)
ax[0].legend()
ax[2].legend(fontsize=8)
show(fig, "runs")

# %% [markdown]
# Both settle; the scaled thesis gains ring (the light damping of the linearisation) and
# tilt the vehicle further.
#
# ## 6. Let the tuner choose
#
# `s.tune` chooses the translational gains and K_R, K_Omega that minimise the mean
# position error and effort over the scenario's start and random attitudes, with the
# exact gradient (forward sensitivities of the compiled loop) and inside the laws'
# conditions (Section 5.1's `M1 < M2/2`, a thrust floor): every gain it returns passes
# the laws' own checks.  It starts here from the scaled thesis gains; the held-out runs
# (other random attitudes) are the honest before/after.

# %%
tuned = s.tune(scaled, samples=1 if QUICK else 15, held_out=2 if QUICK else 8,
               iterations=2 if QUICK else 8, duration=T, progress=False)
comp = tuned.data["comparison"]
for label in ("before", "after"):
    h = comp[label]["held_out_runs"]
    print(f"{label:6s} held-out mean cost {h['mean_cost']:.4g}, settled {h['settled']}/"
          f"{h['runs']}, verdict {comp[label]['verdict']}")
print({k: round(v, 4) for k, v in tuned.gains.items()})
lin = s.linearize(tuned.scenario)
print(f"tuned loop: {lin.verdict}, spectral abscissa {lin.spectral_abscissa:.3f} 1/s")

# %% [markdown]
# The same study from the command line:
#
#     se3drake linearize vehicles/hover_crazyflie --out out/cf_lin
#     se3drake simulate vehicles/hover_crazyflie --out out/cf --meshcat
#     se3drake tune vehicles/hover_crazyflie --samples 15 --out out/cf_tune
