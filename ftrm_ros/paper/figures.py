"""Reproduce the paper's Figs. 3–7 (Liu et al. 2015, Section 3) on the batch path, and go past them.

Fig. 8 (``ftrm_ros.paper.parametric``) goes past the paper: the Ince–Strutt chart of an *axial*
ripple next to the transverse resonance bands, for the corrected model whatever ``--forcing`` says.

``ros2 run ftrm_ros figures [--out DIR] [--forcing corrected|paper|both] [--quiet]`` (or
``python -m ftrm_ros.paper.figures``) writes, for every figure, a PNG and the CSV data behind it, plus
``summary.json`` with the numbers REPRODUCTION.md quotes. No ROS import, no ROS graph: only the
physics core (``ftrm_ros.model``), the sweep runner (``ftrm_ros.tools.sweep``) and matplotlib (Agg).

Every figure shows the corrected model (forcing Γ_n, docs/model.md, solid lines) and the paper's
model as printed (Eq. 16's m_n/ρA, dashed lines) overlaid, unless ``--forcing`` picks one.

What the paper leaves open, and what is used here
-------------------------------------------------
The paper plots w(L, t) "steady-state vibration responses" (Figs. 3, 6, 7) and a "response
amplitude A" (Fig. 4) without stating the time span or what A is. The model has no damping, so
there is no steady state: every run here starts at t = 0 from the paper's initial tip values
w(L,0) = −1 mm, ẇ(L,0) = 1 mm/s (spread in the first-mode shape) and is shown over

- ``TIME_WINDOW`` = 10 s (dt = 1 ms): 24 periods of mode 1, and long enough to contain the first
  beat maximum of the ε = 15 rad/s case, at t = π/|ε − ω_1| = 8.3 s (docs/model.md item 5).

Two amplitude definitions are used, and every CSV says which:

- ``window peak`` A_w = max_{0 ≤ t ≤ TIME_WINDOW} |w(L, t)|: what one reads off a plotted tip
  history (initial conditions, the drive's static deflection and the disturbance together);
- ``stationary amplitude`` A_s(ε) = γ ε² |Σ_n p_n / (ω_n² − ε²)|: the exact amplitude of the
  disturbance-frequency part of w(L, t), the particular solution of Eq. 19 done right
  (docs/model.md "Correct equations"), infinite at ε = ω_n for the undamped model.

The allowable amplitude of the corrected resonance bands (Fig. 5) is W* = 10 mm (1.7 % of L).

Reproducible outputs
--------------------
Every file in ``--out`` is a function of the code and the numerical stack only, so the committed
``figures/`` regenerate bit-identically (``make figures``; ``test_figures.py`` compares one CSV
byte for byte): each run is computed in one process from its parameters alone (the sweep puts rows
back by index, so scheduling, worker count and machine load do not enter), BLAS runs one thread,
CSV floats are written with ``repr`` (exact, shortest round-trip) or a fixed ``.9g`` for the time
histories, ``summary.json`` is sorted and holds no wall-clock times (``--timing FILE`` writes them
elsewhere), and the PNGs carry no metadata (no date, no version; see ``_save``). Another numpy,
scipy, OpenBLAS or CPU kernel may change last digits (and antialiased pixels): regenerate then.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from ftrm_ros.model.modes import ModalModel, build_modal_model, exact_static_tip_deflection
from ftrm_ros.model.motion import ConstantAcceleration, ConstantVelocity, HarmonicDisturbance, Hold, StageMotion
from ftrm_ros.model.params import BeamParams, ModelParams
from ftrm_ros.model.simulate import InitialConditions, Trajectory, simulate
from ftrm_ros.model.stability import LARGE_DEFLECTION_FRACTION, band_edges, band_half_width, paper_eq30_half_width
from ftrm_ros.tools.sweep import _default_workers, single_threaded_blas, sweep, tip_metrics, write_csv

#: Time span of every tip history and window peak [s] (the paper does not state its own).
TIME_WINDOW = 10.0
#: Simulation step [s]; the stepper is exact, so this only sets the sampling of w(L, t).
TIME_STEP = 1e-3
#: Sampling of the time histories in the CSVs and plots [s] (16 samples a period of mode 2).
HISTORY_STEP = 4e-3
#: Allowable stationary tip amplitude W* of the corrected resonance bands (Fig. 5) [m].
ALLOWABLE_AMPLITUDE = 0.01
#: The paper's drives (Section 3) and its disturbance cases (Figs. 3, 6, 7).
PAPER_ACCELERATION = 0.1      # a [m/s²]
PAPER_VELOCITY = 0.01         # v [m/s]
PAPER_GAMMA = 0.001           # γ [m]
FIG3_EPSILON = 5.0            # ε [rad/s] of Fig. 3's disturbed curve (the paper does not say which)
FIG6_CASES = ((0.0, 0.0), (0.001, 5.0), (0.003, 5.0), (0.001, 15.0), (0.003, 15.0))  # (γ, ε)
FIG7_EPSILONS = (0.0, 5.0, 15.0)
FIG7_ACCELERATIONS = (0.1, 0.2, 0.5, 1.0, 2.0)
FIG7_VELOCITIES = (0.01, 0.02, 0.05, 0.1, 0.2)
FIG4_GAMMAS = tuple(np.round(np.linspace(0.0, 0.003, 13), 12))
FIG4_GAMMA_EPSILONS = (5.0, 10.0, 15.0)
#: Fig. 4's ε grid: 0 … EPS_MAX every EPS_COARSE, plus ±EPS_FINE_HALF_WIDTH around ω_1 and ω_2
#: every EPS_FINE (offset by half a step so that no point hits ω_n, where A_s is infinite).
EPS_MAX, EPS_COARSE, EPS_FINE, EPS_FINE_HALF_WIDTH = 130.0, 0.5, 0.025, 1.0
FORCINGS = ("corrected", "paper")
LINESTYLE = {"corrected": "-", "paper": "--"}
LABEL = {"corrected": "corrected (Γ_n)", "paper": "paper Eq. 16 as printed"}
DPI = 100

INITIAL = InitialConditions()  # the paper's w(L,0) = −1 mm, ẇ(L,0) = 1 mm/s, first-mode shape
AT_REST = InitialConditions(0.0, 0.0)


@dataclass
class Context:
    """What every figure function needs: output directory, forcings, models, progress."""

    out: Path
    forcings: tuple[str, ...]
    models: dict[str, ModalModel]
    bar: Any
    backend: str = "processes"

    def simulate(self, motion: StageMotion, forcing: str, initial: InitialConditions = INITIAL) -> Trajectory:
        trajectory = simulate(motion, TIME_WINDOW, TIME_STEP, initial=initial, modal_model=self.models[forcing])
        self.bar.update(1)
        return trajectory


def acceleration_drive(a: float, gamma: float = 0.0, epsilon: float = 0.0) -> StageMotion:
    """s = ½ a t² + γ sin εt (Eq. 18)."""
    return StageMotion(ConstantAcceleration(a), HarmonicDisturbance(gamma, epsilon))


def velocity_drive(v: float, gamma: float = 0.0, epsilon: float = 0.0) -> StageMotion:
    """s = v t + γ sin εt (Eq. 18 with a = 0 and s0 = vt, Section 3)."""
    return StageMotion(ConstantVelocity(v), HarmonicDisturbance(gamma, epsilon))


def stationary_tip_amplitude(model: ModalModel, gamma: float, epsilon: np.ndarray) -> np.ndarray:
    """A_s(ε) = γ ε² |Σ_n p_n/(ω_n² − ε²)| [m] (undamped; the model's own p_n)."""
    eps = np.asarray(epsilon, dtype=float)[..., None]
    with np.errstate(divide="ignore", invalid="ignore"):
        total = np.sum(model.tip_participation / (model.omega**2 - eps**2), axis=-1)
    return gamma * np.asarray(epsilon, dtype=float) ** 2 * np.abs(total)


def stationary_minimum(model: ModalModel, gamma: float) -> tuple[float, float]:
    """(ε, A_s) of the smallest stationary tip amplitude between ω_1 and ω_2.

    Σ p_n/(ω_n² − ε²) tends to −∞ at both ends (p_1 > 0 just above ω_1, p_2 < 0 just below ω_2),
    so the relative tip deflection has no antiresonance there, only a minimum.
    """
    lo, hi = model.omega[0], model.omega[1]
    span = hi - lo
    res = minimize_scalar(lambda e: float(stationary_tip_amplitude(model, gamma, e)),
                          bounds=(lo + 1e-3 * span, hi - 1e-3 * span), method="bounded",
                          options={"xatol": 1e-9})
    return float(res.x), float(res.fun)


def epsilon_grid(model: ModalModel) -> np.ndarray:
    """Fig. 4's ε grid [rad/s] (see EPS_*)."""
    coarse = np.arange(0.0, EPS_MAX + 0.5 * EPS_COARSE, EPS_COARSE)
    k = np.arange(-round(EPS_FINE_HALF_WIDTH / EPS_FINE), round(EPS_FINE_HALF_WIDTH / EPS_FINE))
    fine = [w + (k + 0.5) * EPS_FINE for w in model.omega[:2]]
    grid = np.unique(np.round(np.concatenate([coarse, *fine]), 9))
    return grid[grid <= EPS_MAX]


def history_rows(t: np.ndarray, series: dict[str, np.ndarray]) -> tuple[list[dict], list[str]]:
    """Wide rows t, series… sampled every HISTORY_STEP."""
    stride = int(round(HISTORY_STEP / TIME_STEP))
    columns = ["t", *series]
    rows = [dict(zip(columns, values)) for values in
            zip(t[::stride], *(s[::stride] for s in series.values()))]
    return rows, columns


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> None:
    """PNG at DPI, reduced to a 128-colour palette (line art: 3–4× smaller, no visible loss).

    Deterministic: matplotlib's PNG carries no date, and its only text chunk (Software) is left
    out; the file Pillow writes has IHDR, PLTE, IDAT and IEND only, no metadata at all.
    """
    import io

    from PIL import Image

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})  # PNG: no date either
    _plt().close(fig)
    buffer.seek(0)
    with Image.open(buffer) as image:
        image.convert("RGB").quantize(colors=128).save(path, optimize=True)


def _legend(ax, cases: Sequence[tuple[str, dict]], forcings: Sequence[str], **kwargs) -> None:
    """One legend entry per case (its line style kwargs) plus one per forcing (solid / dashed)."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], **{"color": "k", "lw": 1.2, **style}, label=label) for label, style in cases]
    if len(forcings) > 1 or forcings:
        handles += [Line2D([], [], color="0.35", ls=LINESTYLE[f], lw=1.2, label=LABEL[f]) for f in forcings]
    ax.legend(handles=handles, fontsize=kwargs.pop("fontsize", 7), **kwargs)


# --------------------------------------------------------------------------------------------
# Fig. 3: tip response with and without disturbance
# --------------------------------------------------------------------------------------------

def figure3(ctx: Context) -> dict[str, Any]:
    """Fig. 3: w(L, t) for a = 0.1 m/s² and v = 0.01 m/s, without and with γ = 1 mm, ε = 5 rad/s."""
    plt = _plt()
    drives = {"a=0.1": lambda g, e: acceleration_drive(PAPER_ACCELERATION, g, e),
              "v=0.01": lambda g, e: velocity_drive(PAPER_VELOCITY, g, e)}
    cases = ((0.0, 0.0, "k", "no disturbance"),
             (PAPER_GAMMA, FIG3_EPSILON, "tab:red", f"γ = 1 mm, ε = {FIG3_EPSILON:g} rad/s"))
    series, summary_rows, summary = {}, [], {}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    stride = int(round(HISTORY_STEP / TIME_STEP))
    t = None
    for ax, (drive, make) in zip(axes, drives.items()):
        for gamma, eps, color, _name in cases:
            for forcing in ctx.forcings:
                tr = ctx.simulate(make(gamma, eps), forcing)
                t = tr.t
                key = f"{drive}|gamma={gamma:g}|eps={eps:g}|{forcing}"
                series[key] = tr.tip_deflection
                metrics = tip_metrics(tr.t, tr.tip_deflection, 0.5 * TIME_WINDOW, tr.model.beam.length)
                summary_rows.append({"drive": drive, "gamma": gamma, "epsilon": eps, "forcing": forcing,
                                     **{k: metrics[k] for k in ("peak", "rms", "settled_amplitude")}})
                summary[key] = metrics["peak"]
                ax.plot(tr.t[::stride], 1e3 * tr.tip_deflection[::stride], LINESTYLE[forcing], color=color, lw=1.0)
        for forcing in ctx.forcings:
            static = ctx.models[forcing].static_tip_deflection(PAPER_ACCELERATION if drive == "a=0.1" else 0.0)
            ax.axhline(1e3 * static, color="0.5", lw=0.8, ls=LINESTYLE[forcing])
        ax.set_title(("(a) a = 0.1 m/s²" if drive == "a=0.1" else "(b) v = 0.01 m/s")
                     + ", paper's initial values", fontsize=10)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("w(L, t) [mm]")
        ax.grid(alpha=0.3)
        _legend(ax, [(name, {"color": c}) for _, _, c, name in cases]
                + [("static deflection −Σ p_n a/ω_n²", {"color": "0.5", "lw": 0.8})], ctx.forcings,
                loc="lower right", fontsize=7)
    fig.suptitle("Fig. 3 reproduced: tip deflection relative to the slider, with and without disturbance", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.12, top=0.87, wspace=0.18)  # fixed: tight_layout costs a draw
    _save(fig, ctx.out / "fig3_tip_response.png")
    rows, columns = history_rows(t, series)
    write_csv(ctx.out / "fig3_tip_response.csv", rows, columns, ".9g")
    write_csv(ctx.out / "fig3_summary.csv", summary_rows,
              ["drive", "gamma", "epsilon", "forcing", "peak", "rms", "settled_amplitude"])
    return {"fig3_window_peak": summary}


# --------------------------------------------------------------------------------------------
# Fig. 4: amplitude over ε and over γ
# --------------------------------------------------------------------------------------------

def _fig4_epsilon_panel(ctx: Context, ax) -> tuple[list[dict], dict[str, Any]]:
    """Fig. 4(a): sweep ε (``epsilon_grid``) at γ = 1 mm, a = 0.1 m/s² from the paper's initial values.

    Plots A_w (window peak, blue) and A_s (stationary amplitude, orange, floored at 1e-9 m for the
    log axis) per forcing on ``ax`` and styles it. Returns (CSV rows of fig4_amplitude_epsilon.csv,
    summary with ``fig4_peak_epsilon`` (argmax A_w below (ω_1 + ω_2)/2), ``fig4_peak_near_omega2``
    (argmax above) and ``fig4_stationary_minimum`` ((ε, A_s) from ``stationary_minimum``), keyed by forcing).
    """
    grid = epsilon_grid(ctx.models[ctx.forcings[0]])
    by_eps = sweep({"model.forcing": list(ctx.forcings), "disturbance.frequency": grid}, TIME_WINDOW, TIME_STEP,
                   fixed={"disturbance.amplitude": PAPER_GAMMA, "motion.acceleration": PAPER_ACCELERATION},
                   backend=ctx.backend, progress=ctx.bar)
    eps_rows = []
    summary: dict[str, Any] = {"fig4_peak_epsilon": {}, "fig4_stationary_minimum": {}, "fig4_peak_near_omega2": {}}
    for forcing in ctx.forcings:
        model = ctx.models[forcing]
        part = by_eps.where({"model.forcing": forcing})
        eps = part.column("disturbance.frequency")
        peak = part.column("peak")
        stationary = stationary_tip_amplitude(model, PAPER_GAMMA, eps)
        for e, p, s in zip(eps, peak, stationary):
            eps_rows.append({"forcing": forcing, "epsilon": e, "gamma": PAPER_GAMMA,
                             "acceleration": PAPER_ACCELERATION, "window_peak": p,
                             "stationary_amplitude": s})
        ax.semilogy(eps, 1e3 * peak, LINESTYLE[forcing], color="tab:blue", lw=1.0)
        ax.semilogy(eps, 1e3 * np.maximum(stationary, 1e-9), LINESTYLE[forcing], color="tab:orange", lw=1.0)
        below = eps < 0.5 * (model.omega[0] + model.omega[1])
        summary["fig4_peak_epsilon"][forcing] = float(eps[below][np.argmax(peak[below])])
        summary["fig4_peak_near_omega2"][forcing] = float(eps[~below][np.argmax(peak[~below])])
        summary["fig4_stationary_minimum"][forcing] = stationary_minimum(model, PAPER_GAMMA)
    for w in ctx.models[ctx.forcings[0]].omega[:2]:
        ax.axvline(w, color="0.6", lw=0.8, ls=":")
    ax.set_xlabel("ε [rad/s]   (dotted: ω_1, ω_2)")
    ax.set_ylabel("amplitude [mm]")
    ax.set_ylim(1e-3, 2e3)
    ax.set_title("(a) over ε, γ = 1 mm", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    _legend(ax, [("window peak A_w: max |w(L,t)|, 0–10 s, a = 0.1, initial values", {"color": "tab:blue"}),
                 ("stationary A_s = γε²|Σ p_n/(ω_n² − ε²)|", {"color": "tab:orange"})], ctx.forcings,
            loc="lower right", fontsize=7)
    return eps_rows, summary


def _fig4_gamma_panel(ctx: Context, ax) -> list[dict]:
    """Fig. 4(b): sweep γ ∈ FIG4_GAMMAS for ε ∈ FIG4_GAMMA_EPSILONS, twice.

    Once the disturbance alone from rest (a = 0, zero initial values: A_w exactly linear in γ),
    once the total (a = 0.1 m/s² and the paper's initial values). Plots both per forcing on ``ax``
    (disturbance with markers, γ > 0 only for the log axis; total faint) and styles it. Returns the
    rows of fig4_amplitude_gamma.csv, with A_s(ε) at each γ.
    """
    grid = {"model.forcing": list(ctx.forcings), "disturbance.frequency": list(FIG4_GAMMA_EPSILONS),
            "disturbance.amplitude": list(FIG4_GAMMAS)}
    by_gamma = sweep(grid, TIME_WINDOW, TIME_STEP,
                     fixed={"motion.acceleration": 0.0, "initial.tip_deflection": 0.0, "initial.tip_velocity": 0.0},
                     backend=ctx.backend, progress=ctx.bar)
    total_by_gamma = sweep(grid, TIME_WINDOW, TIME_STEP, fixed={"motion.acceleration": PAPER_ACCELERATION},
                           backend=ctx.backend, progress=ctx.bar)
    gamma_rows = []
    colors = dict(zip(FIG4_GAMMA_EPSILONS, ("tab:green", "tab:purple", "tab:red")))
    for forcing in ctx.forcings:
        model = ctx.models[forcing]
        for eps in FIG4_GAMMA_EPSILONS:
            case = {"model.forcing": forcing, "disturbance.frequency": eps}
            dist, total = by_gamma.where(case), total_by_gamma.where(case)
            gam = dist.column("disturbance.amplitude")
            for g, d, tp in zip(gam, dist.column("peak"), total.column("peak")):
                gamma_rows.append({"forcing": forcing, "epsilon": eps, "gamma": g,
                                   "disturbance_window_peak": d, "total_window_peak": tp,
                                   "stationary_amplitude": float(stationary_tip_amplitude(model, g, eps))})
            shown = gam > 0  # log axis
            ax.plot(1e3 * gam[shown], 1e3 * dist.column("peak")[shown], LINESTYLE[forcing], color=colors[eps],
                    marker="o", ms=3, lw=1.2)
            ax.plot(1e3 * gam, 1e3 * total.column("peak"), LINESTYLE[forcing], color=colors[eps], lw=0.7, alpha=0.6)
    ax.set_yscale("log")
    ax.set_xlabel("γ [mm]")
    ax.set_ylabel("window peak over 0–10 s [mm]")
    ax.set_title("(b) over γ: the disturbance part is exactly linear in γ", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    _legend(ax, [(f"ε = {e:g} rad/s", {"color": c}) for e, c in colors.items()]
            + [("disturbance alone, from rest", {"marker": "o", "ms": 3}),
               ("total: a = 0.1 + initial values", {"lw": 0.7, "alpha": 0.6})], ctx.forcings,
            loc="lower right", fontsize=7)
    return gamma_rows


def figure4(ctx: Context) -> dict[str, Any]:
    """Fig. 4: A_w and A_s over ε (0 … 130 rad/s, fine around ω_1, ω_2) and over γ.

    Writes fig4_amplitude.png, fig4_amplitude_epsilon.csv and fig4_amplitude_gamma.csv to ``ctx.out``;
    returns the summary of ``_fig4_epsilon_panel``.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    eps_rows, summary = _fig4_epsilon_panel(ctx, axes[0])
    gamma_rows = _fig4_gamma_panel(ctx, axes[1])
    fig.suptitle("Fig. 4 reproduced and extended: amplitude over disturbance frequency and amplitude", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.12, top=0.87, wspace=0.18)  # fixed: tight_layout costs a draw
    _save(fig, ctx.out / "fig4_amplitude.png")
    write_csv(ctx.out / "fig4_amplitude_epsilon.csv", eps_rows,
              ["forcing", "epsilon", "gamma", "acceleration", "window_peak", "stationary_amplitude"])
    write_csv(ctx.out / "fig4_amplitude_gamma.csv", gamma_rows,
              ["forcing", "epsilon", "gamma", "disturbance_window_peak", "total_window_peak",
               "stationary_amplitude"])
    return summary


# --------------------------------------------------------------------------------------------
# Fig. 5: σ–γ chart
# --------------------------------------------------------------------------------------------

def exact_band_edges(model: ModalModel, gamma: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """Detunings σ = ε − ω_n of the exact band edges where W_n(ε) = W*, shape (n, len(γ)).

    From ``stability.band_edges`` (for the undamped paper model, ε = ω_n √(W*/(W* ± |p_n|γ)));
    the upper edge is infinite once |p_n| γ ≥ W*, NaN-free: no band gives σ = 0 on both sides.
    """
    lower = np.zeros((model.num_modes, len(gamma)))
    upper = np.zeros((model.num_modes, len(gamma)))
    for k, g in enumerate(np.asarray(gamma, dtype=float)):
        if g > 0:
            lo, hi = band_edges(model, g, tolerance)
            lower[:, k] = np.nan_to_num(lo - model.omega, nan=0.0)
            upper[:, k] = np.nan_to_num(hi - model.omega, nan=0.0, posinf=np.inf)
    return lower, upper


FIG5_COLORS = {"corrected": "tab:blue", "paper": "tab:red"}


def _fig5_eq30_panel(ax, model0: ModalModel, gamma: np.ndarray, n: int) -> np.ndarray:
    """Fig. 5 top row, mode n (0-based): the paper's Eq. 30 lines σ = ±¼ (m_n/ρA)|ω_n|γ, shaded between.

    Eq. 30 does not depend on the forcing, so ``model0`` (the first forcing's model) supplies ω_n.
    Returns the half-widths over ``gamma`` [SI units as printed, m²/s] for the bottom panel.
    """
    from matplotlib.ticker import MaxNLocator

    eq30 = np.array([paper_eq30_half_width(model0, g)[n] for g in gamma])
    ax.plot(eq30, 1e3 * gamma, "k-", lw=1.2)
    ax.plot(-eq30, 1e3 * gamma, "k-", lw=1.2)
    ax.fill_betweenx(1e3 * gamma, -eq30, eq30, color="0.85")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.set_title(f"mode {n + 1}, ω_{n + 1} = {model0.omega[n]:.2f} rad/s: paper's Eq. 30 (forcing-independent)",
                 fontsize=8)
    ax.set_xlabel("σ = ±¼ (m_n/ρA) |ω_n| γ, in SI [m²/s, not rad/s]")
    ax.set_ylabel("γ [mm]")
    ax.grid(alpha=0.3)
    return eq30


def _fig5_band(ax, model: ModalModel, forcing: str, gamma: np.ndarray, n: int) -> list[dict]:
    """Fig. 5 bottom row, mode n, one forcing: the band where W_n(ε) > W* = ALLOWABLE_AMPLITUDE.

    Draws the exact edges (``exact_band_edges``; an infinite upper edge drawn at σ = 1e9, shaded
    between) and the small-detuning ±σ*_n (``band_half_width``, dotted) on ``ax``. Returns the rows
    of fig5_sigma_gamma.csv for this mode and forcing, one per γ (the upper edge may be inf).
    """
    rows = []
    lower, upper = exact_band_edges(model, gamma, ALLOWABLE_AMPLITUDE)
    approx = np.array([band_half_width(model, g, ALLOWABLE_AMPLITUDE)[n] for g in gamma])
    c = FIG5_COLORS[forcing]
    finite_upper = np.where(np.isfinite(upper[n]), upper[n], 1e9)
    ax.fill_betweenx(1e3 * gamma, lower[n], finite_upper, color=c, alpha=0.12)
    ax.plot(lower[n], 1e3 * gamma, LINESTYLE[forcing], color=c, lw=1.3)
    ax.plot(finite_upper, 1e3 * gamma, LINESTYLE[forcing], color=c, lw=1.3)
    ax.plot(approx, 1e3 * gamma, ":", color=c, lw=1.0)
    ax.plot(-approx, 1e3 * gamma, ":", color=c, lw=1.0)
    for g, lo, hi, ap, e30 in zip(gamma, lower[n], upper[n], approx,
                                 [paper_eq30_half_width(model, g)[n] for g in gamma]):
        rows.append({"mode": n + 1, "forcing": forcing, "gamma": g, "omega": model.omega[n],
                     "participation": model.tip_participation[n], "allowable_amplitude": ALLOWABLE_AMPLITUDE,
                     "band_lower_detuning": lo, "band_upper_detuning": hi,
                     "band_half_width_approx": ap, "paper_eq30_half_width": e30})
    return rows


def _fig5_band_axes(ax, ctx: Context, gamma: np.ndarray, n: int, eq30: np.ndarray) -> None:
    """Fig. 5 bottom row, mode n, after the bands: Eq. 30 for scale, the paper's (γ, ε) marks, axes.

    The σ range is ±1.6 × the widest lower band edge at the largest γ over the forcings (at least
    ±12 rad/s for mode 1); the paper's ε = 5 and 15 rad/s are marked (x, γ = 1 and 3 mm) where inside.
    """
    model0 = ctx.models[ctx.forcings[0]]
    ax.plot(eq30, 1e3 * gamma, "k-", lw=1.0)
    span = 1.6 * max(abs(exact_band_edges(ctx.models[f], gamma, ALLOWABLE_AMPLITUDE)[0][n, -1])
                     for f in ctx.forcings)
    span = max(span, 12.0) if n == 0 else span
    for eps in (5.0, 15.0):
        sigma = eps - model0.omega[n]
        if abs(sigma) <= span:
            ax.plot([sigma, sigma], [1.0, 3.0], "kx", ms=6)
            ax.annotate(f"ε = {eps:g}", (sigma, 3.0), textcoords="offset points", xytext=(3, -10), fontsize=7)
    ax.set_xlim(-span, span)
    ax.set_ylim(0, 3.2)
    ax.set_xlabel("σ = ε − ω_n [rad/s]")
    ax.set_ylabel("γ [mm]")
    ax.set_title(f"mode {n + 1}: band where W_n > W* = {1e3 * ALLOWABLE_AMPLITUDE:g} mm"
                 + (" (x: the paper's (γ, ε))" if n == 0 else ""), fontsize=8)
    ax.grid(alpha=0.3)


def figure5(ctx: Context) -> dict[str, Any]:
    """Fig. 5: the paper's Eq. 30 'stability boundaries' and the corrected resonance bands (W*).

    Modes 1–3, γ = 0 … 3 mm (61 points); writes fig5_sigma_gamma.png and fig5_sigma_gamma.csv to
    ``ctx.out`` and returns no summary numbers.
    """
    plt = _plt()
    gamma = np.linspace(0.0, 0.003, 61)
    rows = []
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5))
    model0 = ctx.models[ctx.forcings[0]]
    for n in range(3):
        eq30 = _fig5_eq30_panel(axes[0, n], model0, gamma, n)
        for forcing in ctx.forcings:
            rows += _fig5_band(axes[1, n], ctx.models[forcing], forcing, gamma, n)
        _fig5_band_axes(axes[1, n], ctx, gamma, n, eq30)
    _legend(axes[1, 0], [("exact band edges, W_n(ε) = W*", {"lw": 1.3}),
                         ("small-detuning ±σ*_n = |p_n|ω_nγ/(2W*)", {"ls": ":", "lw": 1.0}),
                         ("paper's Eq. 30 (invisibly thin here)", {"color": "k", "lw": 1.0})]
            + [(f"{LABEL[f]} forcing", {"color": FIG5_COLORS[f]}) for f in ctx.forcings], (),
            loc="lower right", fontsize=6.5)
    fig.suptitle("Fig. 5 reproduced: top, the paper's Eq. 30 lines (no stability boundary: the system is linear "
                 "and directly forced); bottom, the corrected resonance bands", fontsize=9)
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.07, top=0.91, wspace=0.22, hspace=0.32)  # fixed: tight_layout costs a draw
    _save(fig, ctx.out / "fig5_sigma_gamma.png")
    write_csv(ctx.out / "fig5_sigma_gamma.csv", rows,
              ["mode", "forcing", "gamma", "omega", "participation", "allowable_amplitude",
               "band_lower_detuning", "band_upper_detuning", "band_half_width_approx",
               "paper_eq30_half_width"])
    return {}


# --------------------------------------------------------------------------------------------
# Fig. 6: the paper's (γ, ε) combinations for both drives
# --------------------------------------------------------------------------------------------

def figure6(ctx: Context) -> dict[str, Any]:
    """Fig. 6: w(L, t) for (γ, ε) ∈ FIG6_CASES, a = 0.1 m/s² and v = 0.01 m/s."""
    plt = _plt()
    drives = {"a=0.1": lambda g, e: acceleration_drive(PAPER_ACCELERATION, g, e),
              "v=0.01": lambda g, e: velocity_drive(PAPER_VELOCITY, g, e)}
    colors = dict(zip(FIG6_CASES, ("k", "tab:blue", "tab:green", "tab:orange", "tab:red")))
    names = {c: ("no disturbance" if c[1] == 0 else f"γ = {1e3 * c[0]:g} mm, ε = {c[1]:g} rad/s") for c in FIG6_CASES}
    fig, axes = plt.subplots(2, 2, figsize=(12, 7))
    series, summary_rows, peaks = {}, [], {}
    stride = int(round(HISTORY_STEP / TIME_STEP))
    t = None
    for row, (drive, make) in enumerate(drives.items()):
        for gamma, eps in FIG6_CASES:
            ax = axes[row, 1 if eps >= 15.0 else 0]
            for forcing in ctx.forcings:
                tr = ctx.simulate(make(gamma, eps), forcing)
                t = tr.t
                key = f"{drive}|gamma={gamma:g}|eps={eps:g}|{forcing}"
                series[key] = tr.tip_deflection
                m = tip_metrics(tr.t, tr.tip_deflection, 0.5 * TIME_WINDOW, tr.model.beam.length)
                peaks[key] = m["peak"]
                summary_rows.append({"drive": drive, "gamma": gamma, "epsilon": eps, "forcing": forcing,
                                     "peak": m["peak"], "peak_fraction_of_length": m["peak_fraction_of_length"],
                                     "settled_amplitude": m["settled_amplitude"]})
                ax.plot(tr.t[::stride], 1e3 * tr.tip_deflection[::stride], LINESTYLE[forcing],
                        color=colors[(gamma, eps)], lw=0.9)
        for col in range(2):
            ax = axes[row, col]
            ax.set_title(("(a) a = 0.1 m/s²" if row == 0 else "(b) v = 0.01 m/s")
                         + (", ε = 15 rad/s, 2.5 % below ω_1: a beat (period 16.6 s)" if col == 1 else ", ε ≤ 5 rad/s"),
                         fontsize=9)
            ax.set_xlabel("t [s]")
            ax.set_ylabel("w(L, t) [mm]")
            ax.grid(alpha=0.3)
            shown = [c for c in FIG6_CASES if (c[1] >= 15.0) == (col == 1)]
            _legend(ax, [(names[c], {"color": colors[c]}) for c in shown], ctx.forcings,
                    loc="lower left", fontsize=6.5)
    fig.suptitle("Fig. 6 reproduced: the paper's (γ, ε) combinations for both drives", fontsize=10)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.08, top=0.91, wspace=0.18, hspace=0.32)  # fixed: tight_layout costs a draw
    _save(fig, ctx.out / "fig6_combinations.png")
    rows, columns = history_rows(t, series)
    write_csv(ctx.out / "fig6_combinations.csv", rows, columns, ".9g")
    write_csv(ctx.out / "fig6_summary.csv", summary_rows,
              ["drive", "gamma", "epsilon", "forcing", "peak", "peak_fraction_of_length", "settled_amplitude"])
    return {"fig6_window_peak": peaks}


# --------------------------------------------------------------------------------------------
# Fig. 7: acceleration and velocity against the disturbance response
# --------------------------------------------------------------------------------------------

FIG7_COLORS = dict(zip(FIG7_EPSILONS, ("k", "tab:blue", "tab:red")))


def _fig7_row(drive: str, value: float, eps: float, forcing: str, model: ModalModel,
              total: np.ndarray, ideal: np.ndarray, rest: np.ndarray | None) -> dict[str, Any]:
    """One row of fig7_drive_effect.csv from tip histories w(L, t) [m] of one drive value and ε.

    ``total`` with the disturbance, ``ideal`` without (ε = 0), ``rest`` the disturbance alone from
    rest (None for ε = 0, peak 0). Peaks are window peaks; relative_difference is the paper's
    "error" (A_w − A_w,ideal)/A_w,ideal; the static deflections are for the drive's acceleration.
    """
    total_peak = float(np.max(np.abs(total)))
    ideal_peak = float(np.max(np.abs(ideal)))
    drive_acceleration = value if drive == "acceleration" else 0.0
    return {"drive": drive, "value": value, "epsilon": eps, "gamma": PAPER_GAMMA if eps else 0.0,
            "forcing": forcing, "total_peak": total_peak, "ideal_peak": ideal_peak,
            "disturbance_peak": float(np.max(np.abs(total - ideal))),
            "disturbance_from_rest_peak": float(np.max(np.abs(rest))) if rest is not None else 0.0,
            "relative_difference": (total_peak - ideal_peak) / ideal_peak,
            "static_deflection": model.static_tip_deflection(drive_acceleration),
            "exact_static_deflection": exact_static_tip_deflection(model.beam, drive_acceleration)}


def _fig7_runs(ctx: Context, drive: str, values: Sequence[float], forcing: str, rows: list[dict],
               hist: dict[str, np.ndarray], spread: dict[str, float]) -> tuple[dict, np.ndarray]:
    """Simulate Fig. 7 for one drive ("acceleration" or "velocity") and forcing over ``values``.

    For every value and ε ∈ FIG7_EPSILONS: the drive with γ = 1 mm (ε = 0: without), appending a
    ``_fig7_row`` to ``rows``. ``hist`` gets the ε = 5 total and disturbance part of the first and
    last value; ``spread`` the largest |part − disturbance from rest| per (drive, ε, forcing), which
    superposition makes zero up to rounding. Returns ({ε: (total peaks, part peaks, relative)}, t).
    """
    make = acceleration_drive if drive == "acceleration" else velocity_drive
    model = ctx.models[forcing]
    from_rest = {eps: ctx.simulate(StageMotion(Hold(), HarmonicDisturbance(PAPER_GAMMA, eps)), forcing,
                                   AT_REST).tip_deflection for eps in FIG7_EPSILONS if eps > 0}
    curves = {eps: ([], [], []) for eps in FIG7_EPSILONS}
    t = None
    for value in values:
        ideal = ctx.simulate(make(value), forcing)
        t = ideal.t
        for eps in FIG7_EPSILONS:
            total = ideal if eps == 0 else ctx.simulate(make(value, PAPER_GAMMA, eps), forcing)
            part = total.tip_deflection - ideal.tip_deflection
            row = _fig7_row(drive, value, eps, forcing, model, total.tip_deflection, ideal.tip_deflection,
                            from_rest.get(eps))
            rows.append(row)
            for k, name in enumerate(("total_peak", "disturbance_peak", "relative_difference")):
                curves[eps][k].append(row[name])
            if eps == 5.0 and value in (values[0], values[-1]):
                hist[f"{drive}={value:g}|eps=5|{forcing}|total"] = total.tip_deflection
                hist[f"{drive}={value:g}|eps=5|{forcing}|disturbance_part"] = part
            if eps > 0:
                key = f"{drive}|eps={eps:g}|{forcing}"
                spread[key] = max(spread.get(key, 0.0), float(np.max(np.abs(part - from_rest[eps]))))
    return curves, t


def _fig7_plot(axes_row, drive: str, values: Sequence[float], forcing: str, curves: dict,
               hist: dict[str, np.ndarray], t: np.ndarray) -> None:
    """Draw one forcing's Fig. 7 curves on one row of axes (peaks [mm], relative difference [%], ε = 5 histories).

    ``curves`` and ``hist`` as filled by ``_fig7_runs``; histories are drawn every HISTORY_STEP.
    """
    stride = int(round(HISTORY_STEP / TIME_STEP))
    for eps in FIG7_EPSILONS:
        total_peaks, part_peaks, relative = curves[eps]
        axes_row[0].plot(values, 1e3 * np.array(total_peaks), LINESTYLE[forcing], color=FIG7_COLORS[eps],
                         marker="o", ms=3)
        if eps > 0:
            axes_row[0].plot(values, 1e3 * np.array(part_peaks), LINESTYLE[forcing], color=FIG7_COLORS[eps],
                             marker="s", mfc="none", ms=4, lw=0.8)
            axes_row[1].plot(values, 1e2 * np.array(relative), LINESTYLE[forcing], color=FIG7_COLORS[eps],
                             marker="o", ms=3)
    for value, color in ((values[0], "tab:blue"), (values[-1], "tab:orange")):
        axes_row[2].plot(t[::stride], 1e3 * hist[f"{drive}={value:g}|eps=5|{forcing}|total"][::stride],
                         LINESTYLE[forcing], color=color, lw=0.6, alpha=0.7)
        axes_row[2].plot(t[::stride], 1e3 * hist[f"{drive}={value:g}|eps=5|{forcing}|disturbance_part"][::stride],
                         LINESTYLE[forcing], color=color, lw=2.2 if value == values[0] else 1.0)


def _fig7_style(axes_row, r: int, sym: str, unit: str, values: Sequence[float], forcings: Sequence[str]) -> None:
    """Scales, titles, labels, grids and legends of Fig. 7 row r (0: acceleration, 1: velocity)."""
    axes_row[0].set_yscale("log")
    axes_row[0].set_title(f"({'a' if r == 0 else 'b'}) window peak over {sym}: total (o), disturbance part (□)",
                          fontsize=9)
    axes_row[1].set_yscale("log")
    axes_row[1].set_title("the paper's 'error': (A_w − A_w,ideal)/A_w,ideal", fontsize=9)
    axes_row[2].set_title("ε = 5: disturbance part (thick, thin: identical), total (faint)", fontsize=8)
    for c in range(2):
        axes_row[c].set_xscale("log")
        axes_row[c].set_xlabel(f"{sym} [{unit}]")
    axes_row[0].set_ylabel("window peak, 0–10 s [mm]")
    axes_row[1].set_ylabel("relative difference [%]")
    axes_row[2].set_xlabel("t [s]")
    axes_row[2].set_ylabel("w(L, t) [mm]")
    for ax in axes_row:
        ax.grid(alpha=0.3, which="both")
    _legend(axes_row[0], [(f"ε = {e:g} rad/s", {"color": c}) for e, c in FIG7_COLORS.items()], forcings,
            loc="center right", fontsize=6.5)
    _legend(axes_row[2], [(f"{sym} = {values[0]:g} {unit}", {"color": "tab:blue"}),
                          (f"{sym} = {values[-1]:g} {unit}", {"color": "tab:orange"})], forcings,
            loc="lower right", fontsize=6.5)


def figure7(ctx: Context) -> dict[str, Any]:
    """Fig. 7: window peaks over a and v for ε ∈ {0, 5, 15}; total and disturbance part.

    The disturbance part is total(ε) − total(ε = 0) of the same drive (superposition), and is
    checked against the disturbance alone from rest: the system is linear, so it cannot depend on
    a or v at all (docs/model.md item 5). The paper's "error" is the relative difference of the
    window peaks, (A_w − A_w,ideal)/A_w,ideal, which shrinks with a only because A_w,ideal grows.
    Writes fig7_drive_effect.png/.csv and fig7_histories.csv; returns the superposition spread.
    """
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    rows, hist = [], {}
    t = None
    spread: dict[str, float] = {}
    for r, (drive, values) in enumerate((("acceleration", FIG7_ACCELERATIONS), ("velocity", FIG7_VELOCITIES))):
        sym, unit = ("a", "m/s²") if drive == "acceleration" else ("v", "m/s")
        for forcing in ctx.forcings:
            curves, t = _fig7_runs(ctx, drive, values, forcing, rows, hist, spread)
            _fig7_plot(axes[r], drive, values, forcing, curves, hist, t)
        _fig7_style(axes[r], r, sym, unit, values, ctx.forcings)
    fig.suptitle("Fig. 7 reproduced: acceleration and velocity against the disturbance response "
                 "(γ = 1 mm); by superposition the disturbance part never changes", fontsize=10)
    fig.subplots_adjust(left=0.05, right=0.99, bottom=0.07, top=0.91, wspace=0.22, hspace=0.32)  # fixed: tight_layout costs a draw
    _save(fig, ctx.out / "fig7_drive_effect.png")
    write_csv(ctx.out / "fig7_drive_effect.csv", rows,
              ["drive", "value", "epsilon", "gamma", "forcing", "total_peak", "ideal_peak", "disturbance_peak",
               "disturbance_from_rest_peak", "relative_difference", "static_deflection", "exact_static_deflection"])
    hrows, hcols = history_rows(t, hist)
    write_csv(ctx.out / "fig7_histories.csv", hrows, hcols, ".9g")
    return {"fig7_superposition_max_deviation": spread}


# --------------------------------------------------------------------------------------------
# Summary and entry point
# --------------------------------------------------------------------------------------------

def figure8(ctx: Context) -> dict[str, Any]:
    """Fig. 8: the Ince–Strutt chart of an axial ripple beside the transverse bands (paper/parametric.py)."""
    from ftrm_ros.paper import parametric

    return parametric.figure8(ctx.out, workers=1 if ctx.backend == "serial" else _default_workers())


def model_summary(models: dict[str, ModalModel]) -> dict[str, Any]:
    """Frequencies, participations, static deflections and the ε = 15 detuning."""
    beam = next(iter(models.values())).beam
    exact = exact_static_tip_deflection(beam, PAPER_ACCELERATION)
    out: dict[str, Any] = {"omega": models[next(iter(models))].omega.tolist(),
                           "exact_static_tip_deflection_a0.1": exact}
    for forcing, m in models.items():
        static = m.static_tip_deflection(PAPER_ACCELERATION)
        out[f"participation_{forcing}"] = m.tip_participation.tolist()
        out[f"static_tip_deflection_{forcing}"] = static
        out[f"static_ratio_to_exact_{forcing}"] = static / exact
    w1 = out["omega"][0]
    detuning = 15.0 - w1
    out["eps15_detuning"] = detuning
    out["eps15_detuning_fraction"] = detuning / w1
    out["eps15_beat_period"] = 2 * math.pi / abs(detuning)
    out["eps15_first_beat_maximum_time"] = math.pi / abs(detuning)
    for forcing, m in models.items():
        out[f"eps15_stationary_amplitude_{forcing}"] = float(stationary_tip_amplitude(m, PAPER_GAMMA, 15.0))
    return out


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="figures", description=(
        "Reproduce Figs. 3-7 of Liu et al. (2015) and the axial Fig. 8 on the batch path (no ROS graph): PNGs, the CSV "
        "behind each, and summary.json. Time window 10 s from the paper's initial values."))
    parser.add_argument("--out", default="figures", help="output directory (default: figures/)")
    parser.add_argument("--forcing", choices=("corrected", "paper", "both"), default="both",
                        help="which modal forcing to show (default: both, overlaid)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no messages")
    parser.add_argument("--serial", action="store_true", help="do not use worker processes")
    parser.add_argument("--timing", default=None, metavar="FILE",
                        help="write the run times (total and per figure, wall clock) as JSON to FILE; "
                        "they are kept out of --out, whose files regenerate bit-identically")
    return parser.parse_args(argv)


def planned_runs(n_forcings: int, n_eps: int) -> int:
    fig3 = 2 * 2 * n_forcings
    fig4 = n_forcings * (n_eps + len(FIG4_GAMMA_EPSILONS) * len(FIG4_GAMMAS) * 2)
    fig6 = 2 * len(FIG6_CASES) * n_forcings
    fig7 = n_forcings * (2 * (len(FIG7_EPSILONS) - 1) + len(FIG7_ACCELERATIONS) * len(FIG7_EPSILONS)
                         + len(FIG7_VELOCITIES) * len(FIG7_EPSILONS))
    return fig3 + fig4 + fig6 + fig7


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run ftrm_ros figures``; returns the exit status."""
    from tqdm import tqdm

    args = parse_args(argv)
    start = time.perf_counter()
    single_threaded_blas()  # this is a program of its own: see sweep.single_threaded_blas
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    forcings = FORCINGS if args.forcing == "both" else (args.forcing,)
    beam = BeamParams()
    models = {f: build_modal_model(beam, ModelParams(forcing=f)) for f in forcings}
    n_eps = epsilon_grid(models[forcings[0]]).size
    with tqdm(total=planned_runs(len(forcings), n_eps), unit="run", desc="figures",
              disable=args.quiet, file=sys.stderr) as bar:
        ctx = Context(out, forcings, models, bar, "serial" if args.serial else "processes")
        summary: dict[str, Any] = {"time_window": TIME_WINDOW, "time_step": TIME_STEP,
                                   "allowable_amplitude": ALLOWABLE_AMPLITUDE, "forcings": list(forcings),
                                   **model_summary(models)}
        seconds = {}
        for name, make in (("fig3", figure3), ("fig4", figure4), ("fig5", figure5),
                           ("fig6", figure6), ("fig7", figure7), ("fig8", figure8)):
            bar.set_postfix_str(name)
            begin = time.perf_counter()
            summary.update(make(ctx))
            seconds[name] = time.perf_counter() - begin
    warnings = []
    for key, peak in summary.get("fig6_window_peak", {}).items():
        if peak > LARGE_DEFLECTION_FRACTION * beam.length:
            warnings.append(f"{key}: peak |w(L)| = {peak * 1e3:.1f} mm = {100 * peak / beam.length:.1f} % of L "
                            f"(> {100 * LARGE_DEFLECTION_FRACTION:g} %): linear beam theory at its edge")
    summary["large_deflection_warnings"] = warnings
    run_time = time.perf_counter() - start
    with open(out / "summary.json", "w", encoding="utf-8") as handle:
        json.dump(summary, handle, indent=1, sort_keys=True)
    if args.timing:
        with open(args.timing, "w", encoding="utf-8") as handle:
            json.dump({"run_time_seconds": run_time, "seconds_per_figure": seconds}, handle, indent=1)
    if not args.quiet:
        for w in warnings:
            print(f"warning: {w}", file=sys.stderr)
        files = sorted(p.name for p in out.iterdir() if p.suffix in (".png", ".csv", ".json"))
        print(f"figures: wrote {len(files)} files to {out}/ in {run_time:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
