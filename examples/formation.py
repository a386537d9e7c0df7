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
# # A formation of thrust-propelled vehicles
#
# The thesis's Chapter 7 leaves formations as future work.  se3drake's answer keeps
# Figure 4.1 per vehicle and changes only stage 1: each vehicle's translational
# controller is the nested saturation (5.1) applied to the *sums of relative errors* to
# its neighbours in a graph (Ren and Beard's consensus with a pinned reference), and each
# keeps its own attitude extraction and tracker.  This notebook flies the shipped
# triangle (a leader and two followers with three different trackers), checks the design
# on the graph's spectrum, linearises the N-vehicle loop on SO(3)$^N$, replays it in
# Meshcat, and finds how much delay the radio links of a line of three can take.
#
# A notebook kept as a percent-format script: `python examples/formation.py` runs it;
# `pip install jupytext` and `jupytext --to notebook examples/formation.py` makes it a
# notebook.  `SE3DRAKE_EXAMPLES_QUICK=1` shortens the runs; files go to
# `$SE3DRAKE_EXAMPLES_OUT` or a temporary folder.

# %%
import html
import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

import se3drake as s
from se3drake.scenarios.formation import make_graph
from se3drake.studies.formation_analysis import delay_margin_formation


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
OUT = OUT / "formation"
OUT.mkdir(parents=True, exist_ok=True)


def show(fig, name):
    """Inline in Jupyter; saved as OUT/name.png by a full script run."""
    if NOTEBOOK:
        plt.show()
    else:
        if not QUICK:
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


T = 4.0 if QUICK else 20.0          # simulated seconds (the file's 20 s)

# %% [markdown]
# ## 1. The triangle: who listens to whom
#
# `diagrams/formation/triangle_leader_follower.yaml`: vehicle 0 leads (it alone is pinned
# to the target $x_d = (0, 0, -2)$, 2 m up since $z$ is down) and starts upside down;
# vehicles 1 and 2 listen to the leader.  The three are different vehicles with different
# stage-2 trackers: (4.6)+(5.3) on rotation matrices, the quaternion tracker (4.8) on a
# quaternion plant, and Lee, Leok and McClamroch's geometric tracker.
#
# Linearised, vehicle $i$'s translational error obeys (5.1)'s linear part on the graph:
# per eigenvalue $\lambda$ of $L + B$ (Laplacian plus pinning) and per axis,
# $s^2 + (K_2 + K_1/K_2)\lambda s + K_1 \lambda = 0$; Ren's condition asks
# $\mathrm{Re}\,\lambda > 0$.

# %%
sc = s.load_scenario("formation/triangle_leader_follower")
for i, v in enumerate(sc.vehicles):
    print(f"vehicle {i}: {v.vehicle.mass:g} kg, {v.vehicle.representation}, "
          f"{type(v.tracker).__name__}, offset {v.offset}")
graph = make_graph(sc)                      # an s.Graph
K1, K2 = sc.formation.K1[0], sc.formation.K2[0]
kp, kd = K1, K2 + K1 / K2
lam = graph.eigenvalues()
print("L + B =\n", graph.matrix())
pf = sorted({complex(np.round(z, 4)) for lm in lam for z in np.roots([1, kd * lm, kp * lm])},
            key=abs)
print("eigenvalues of L + B:", np.round(lam.real, 4), "(Ren's condition: Re > 0); formation "
      "poles per axis:", ", ".join(f"{z.real:g}" if z.imag == 0 else f"{z:.4g}" for z in pf))

# %% [markdown]
# The same on a graph of your own, in Python: a ring of four pinned with a small
# $\kappa$ everywhere (leaderless consensus, as in `square_consensus.yaml`).  The slowest
# formation pole sets how long the team takes to assemble.  A weak pinning makes it
# slow ($\lambda_{\min} = \kappa$); a stiff graph does not make it fast: for a large
# $\lambda$ one root tends to $-K_1/(K_2 + K_1/K_2)$, the translational law's own limit.

# %%
ring = [[0, 1], [1, 2], [2, 3], [3, 0]]
for kappa in (0.25, 0.5, 1.0, 2.0):
    lam_r = s.Graph.consensus(4, ring, kappa=kappa, symmetric=True).eigenvalues()
    slow = max((z for lm in lam_r for z in np.roots([1, kd * lm, kp * lm])), key=lambda z: z.real)
    print(f"ring of 4, kappa {kappa:4g}: eigenvalues {np.round(np.sort(lam_r.real), 3)}, "
          f"slowest pole {slow.real:.3f}{slow.imag:+.3f}j")

# %% [markdown]
# ## 2. Simulate the triangle
#
# A formation file runs like any scenario (`s.simulate`, compiled backend).  Its result
# holds every vehicle: `x` is (samples, vehicles, 3).  The summary has the formation
# error (the largest distance of a vehicle to its place) and the closest approach of any
# two vehicles.

# %%
run = s.simulate(sc, duration=T, progress=False)
sm = run.summary
print(f"{sm['status']}: final formation error {sm['final_formation_error_m']:.4f} m "
      f"(from {sm['initial_formation_error_m']:.2f} m), closest approach "
      f"{sm['min_separation_m']:.2f} m between {sm['min_separation_pair']} at "
      f"{sm['min_separation_time_s']:.2f} s")

xd = np.array(sc.target.position)
places = xd + np.array([v.offset for v in sc.vehicles])
fig, ax = plt.subplots(1, 2, layout="constrained", figsize=(11, 4))
for i in range(run.x.shape[1]):
    line, = ax[0].plot(run.x[:, i, 0], run.x[:, i, 1], label=f"vehicle {i}")
    ax[0].plot(*run.x[0, i, :2], "o", c=line.get_color(), mfc="none")
    ax[0].plot(*places[i, :2], "*", c=line.get_color(), ms=12)
    ax[1].semilogy(run.t, np.linalg.norm(run.x[:, i] - places[i], axis=1), label=f"vehicle {i}")
ax[0].set_xlabel("x1 (m)")
ax[0].set_ylabel("x2 (m)")
ax[0].invert_yaxis()                    # seen from above, with z down
ax[0].set_aspect("equal")
ax[0].set_title("top view: start (o) and place (*)")
ax[1].set_xlabel("t (s)")
ax[1].set_ylabel("distance to its place (m)")
ax[1].legend()
show(fig, "triangle")

# %% [markdown]
# ## 3. Linearise on SO(3)$^N$
#
# `s.linearize` on a formation linearises the whole N-vehicle diagram at the formation's
# hover and reduces it to the tangent space of SO(3)$^N$ (and $S^3$ for the quaternion
# vehicle).  The prediction is the union of the point-mass formation's poles above and
# each vehicle's linearised attitude error dynamics.

# %%
lin = s.linearize(sc)
gap = max(np.min(np.abs(lin.predicted_eigenvalues - z)) for z in lin.eigenvalues)
print(f"{lin.verdict}; {len(lin.eigenvalues)} eigenvalues on the manifold "
      f"({len(lin.spurious_eigenvalues)} normal to it, set apart); spectral abscissa "
      f"{lin.spectral_abscissa:.4f} 1/s; the prediction matched to {gap:.1e}")

# %% [markdown]
# ## 4. The Meshcat replay
#
# `write(folder, meshcat=True)` writes what `se3drake simulate --meshcat` writes for a
# formation: `trajectory.csv` with per-vehicle columns, `summary.json`, `formation.png`
# and `animation.html`, every vehicle with its own trail.

# %%
summary = run.write(OUT / "triangle", meshcat=True, plots=not QUICK, force=True)
print("wrote", ", ".join(summary["files"]))
show_replay(OUT / "triangle" / "animation.html")

# %% [markdown]
# ## 5. Delayed links
#
# In `line_with_link_delay.yaml` what a vehicle hears of a neighbour is sampled every
# 50 ms and arrives 50 ms late (one `SampleAndHoldDelay` per broadcasting vehicle),
# inside a two-way ring.
# The sampled-data loop's exact one-period map (Drake's `DiscreteTimeApproximation` of
# the linearised loop cut at the holds) gives the spectral radius against the delay; the
# largest stable delay is where it first reaches 1.  (This is what `se3drake delay-margin`
# runs on a formation file; the Python verb `s.delay_margin` takes position loops only, so
# the study function is called directly.)

# %%
line = s.load_scenario("formation/line_with_link_delay")
dm = delay_margin_formation(line, simulate=False, max_delay=None if not QUICK else 0.2)
mg = dm["margin"]
print(f"link delay margin {1e3 * dm['max_stable_delay_s']:.1f} ms "
      f"({dm['max_stable_delay_s'] / line.link_delay.delay:.1f} x the file's "
      f"{1e3 * line.link_delay.delay:.0f} ms); spectral radius at the file's delay "
      f"{dm['spectral_radius_at_scenario_delay']:.4f}")

fig, ax = plt.subplots(layout="constrained", figsize=(6, 3.5))
ax.plot(1e3 * np.asarray(mg["delays_s"]), mg["spectral_radius"], ".-")
ax.axhline(1.0, c="k", lw=0.5)
ax.axvline(1e3 * dm["max_stable_delay_s"], ls=":", c="r", label="margin")
ax.set_xlabel("link delay (ms)")
ax.set_ylabel("spectral radius of the period map")
ax.legend()
show(fig, "link_delay")

# %% [markdown]
# The same from the command line:
#
#     se3drake simulate formation/triangle_leader_follower --meshcat --out out/triangle
#     se3drake linearize formation/triangle_leader_follower --out out/triangle_lin
#     se3drake delay-margin formation/line_with_link_delay --out out/line_dm
