"""Fig. 8: the Ince–Strutt chart of the paper's beam under an axial ripple, beside today's transverse
resonance bands (docs/axial.md, REPRODUCTION.md "The paper's Eq. 30 and the true parametric boundaries").

The paper's beam (L = 0.575 m, b = 28 mm, h = 1 mm, E = 197 GPa, ρ = 7850 kg/m³), 5 modes, corrected
forcing, no damping. Two excitations by a carriage ripple of displacement amplitude γ and
frequency ε are compared on the same ε axis:

- **axial** (along the arm): u = γ sin εt, so a_ax = a0 + γε² sin εt (docs/axial.md Eq. A3,
  ``kind="displacement"``), for the horizontal arm (a0 = 0) and the arm hanging under gravity
  (a0 = +g). It multiplies the deflection: a Hill system, unstable (μ > 0) inside tongues that
  open at ε = (Ω_m + Ω_n)/k. Shown: the principal tongues 2Ω_n (k = 1), the second-order tongues
  Ω_n (k = 2) for n = 1, 2, and the sum-combination tongue Ω_1 + Ω_2 (k = 1), i.e. every tongue
  of order ≤ 2 below EPS_LIMITS[1] (the next are Ω_3 = 270 rad/s and up). Colour: the largest
  characteristic exponent μ [1/s] (docs/axial.md Eq. A4).
- **transverse** (across the arm, the paper's and model.md's excitation): s = γ sin εt forces the
  beam directly. Nothing becomes unstable (μ = 0); the stationary tip amplitude of mode n exceeds
  W* = TRANSVERSE_ALLOWABLE inside a resonance band around ω_n (``stability.band_edges``).

How it is computed (``ince_strutt_data``): at the largest γ each tongue comes from
``floquet.tongue`` (scan, then brentq on the signed stability indicator). Going down in γ, the
edges are continued: the tongue at the smaller γ lies inside the one above, so each new edge is
bracketed by the old edge (indicator ≤ 0) and the old midpoint (indicator > 0) and solved by
brentq to the same 1e-13·center as ``tongue``. If a bracket fails, ``tongue`` is called again,
and a tongue it cannot find, or one with μT < RESOLUTION = 1e-6 at its midpoint (the indicator
there, ρ − 1 ≈ (μT)²/2, is near rounding: the k = 2 tongues at γ = 0.1 mm, ~1e-7 rad/s wide),
is reported as NaN. Every edge agrees with ``floquet.tongue`` called at its own γ to 1e-10·center
(measured); the continuation only saves its 33-point scan. μ is evaluated on COLOUR_POINTS points between
the edges of each row (it is 0 on the edges by definition): a per-tongue mesh, not a grid over the
whole plane. About 20 s on one idle core, half that on two (``workers``; the ``figures`` CLI
uses every core unless ``--serial``).

CSV (``fig8_ince_strutt.csv``, floats as ``repr``), one row per tongue or band and γ:
excitation (axial | transverse), mean_acceleration a0 [m/s²], mode_m, mode_n, order k, gamma [m],
center [rad/s] ((Ω_m + Ω_n)/k under a0; ω_n for a band), lower, upper [rad/s] (edges; NaN: not
resolved; inf: a band without an upper edge), exponent_center μ(center) [1/s] (0 for bands), and
allowable_amplitude (W* for bands, 0 for tongues).
"""
from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import brentq

from ftrm_ros.model.axial import AxialModel, build_axial_model
from ftrm_ros.model.floquet import HillSystem, characteristic_exponent, stability_indicator, tongue
from ftrm_ros.model.modes import ModalModel
from ftrm_ros.model.stability import band_edges
from ftrm_ros.tools.sweep import _workers_skip_main_script, single_threaded_blas, write_csv

GRAVITY = 9.81
#: The axial means a0 [m/s²] of the chart: the horizontal arm and the arm hanging under gravity.
MEANS = {"horizontal": 0.0, "hanging": GRAVITY}
#: Displacement amplitudes γ [m] of the tongue edges (0: the tongue's tip at its center).
GAMMAS = (0.0, 1e-4, 5e-4, 1e-3, 1.5e-3, 2e-3, 2.5e-3, 3e-3)
#: The tongues ((m, n), k), 1-based modes: principal 2Ω_n, combination Ω_1 + Ω_2, second order Ω_n.
TONGUES = (((1, 1), 1), ((2, 2), 1), ((1, 2), 1), ((1, 1), 2), ((2, 2), 2))
#: W* [m] of the transverse resonance bands.
TRANSVERSE_ALLOWABLE = 0.005
#: γ [m] of the transverse bands (closed form, so finer).
TRANSVERSE_GAMMAS = tuple(np.round(np.linspace(0.0, 0.003, 61), 12))
#: Interior points of each tongue row where μ is evaluated for the colour.
COLOUR_POINTS = 5
#: Steps from inside a tongue to the previous edge when continuing an edge to a smaller γ.
MARCH_STEPS = 8
#: Smallest μT at a tongue's midpoint for its edges to count as resolved (else NaN).
RESOLUTION = 1e-6
#: ε range of the overview panels [rad/s] (log axis).
EPS_LIMITS = (10.0, 250.0)
COLUMNS = ["excitation", "mean_acceleration", "mode_m", "mode_n", "order", "gamma", "center", "lower",
           "upper", "exponent_center", "allowable_amplitude"]


@dataclass(frozen=True)
class TongueChart:
    """One tongue over GAMMAS: edges, μ at the center, and the colour mesh (arrays over γ)."""

    mean: float              # a0 [m/s²]
    modes: tuple[int, int]
    order: int
    center: float            # (Ω_m + Ω_n)/k under a0 [rad/s]
    gamma: np.ndarray        # (G,) [m]
    lower: np.ndarray        # (G,) [rad/s], NaN where not resolved
    upper: np.ndarray        # (G,)
    exponent_center: np.ndarray  # (G,) μ(center) [1/s]
    mesh_epsilon: np.ndarray     # (G, COLOUR_POINTS + 2) ε nodes, edges included [rad/s]
    mesh_exponent: np.ndarray    # (G, COLOUR_POINTS + 2) μ at the nodes [1/s] (0 on the edges)


@dataclass(frozen=True)
class InceStruttData:
    """Everything Fig. 8 shows: the tongues per a0, and the transverse bands per mode."""

    tongues: tuple[TongueChart, ...]
    band_gamma: np.ndarray   # (B,) [m]
    band_omega: np.ndarray   # (n,) ω_n [rad/s]
    band_lower: np.ndarray   # (n, B) [rad/s], NaN: no band
    band_upper: np.ndarray   # (n, B), inf: no upper edge
    loaded_omega1: dict[str, float]   # Ω_1 hanging (+g) and standing (−g) [rad/s]
    buckling_parameter: float          # ρA a_cr L³/EI

    def tongue(self, mean: float, modes: tuple[int, int], order: int) -> TongueChart:
        """The chart of one tongue (KeyError-like ValueError if it is not in TONGUES × MEANS)."""
        for t in self.tongues:
            if (t.mean, t.modes, t.order) == (mean, tuple(modes), order):
                return t
        raise ValueError(f"no tongue {modes}, k = {order} at a0 = {mean!r} in the chart")


def _indicator(system: HillSystem, mean: float, gamma: float):
    return lambda eps: stability_indicator(system, mean, gamma * eps * eps, eps)


def _march(f, inside: float, bound: float, tol: float) -> float | None:
    """The first crossing of f from ``inside`` (f > 0) towards ``bound`` (f ≤ 0), or None.

    MARCH_STEPS equal steps, then brentq on the first bracket: not one wide bracket, since the
    undamped indicator touches 0 from below where two multiplier pairs of the same Krein sign
    collide (floquet.stability_indicator), and brentq may stop at such a point.
    """
    probes = inside + (bound - inside) * np.arange(1, MARCH_STEPS + 1) / MARCH_STEPS
    last = inside
    for probe in probes:
        if f(probe) <= 0.0:
            lo, hi = sorted((last, probe))
            return brentq(f, lo, hi, xtol=tol, rtol=4 * np.finfo(float).eps)
        last = probe
    return None


def _continued(system: HillSystem, mean: float, gamma: float, center: float,
               previous: tuple[float, float]) -> tuple[float, float] | None:
    """Edges at γ from the edges at the next larger γ, or None when the brackets do not hold."""
    lo, hi = previous
    if not (0.0 < lo < hi < math.inf):
        return None
    f = _indicator(system, mean, gamma)
    inside = next((e for e in (0.5 * (lo + hi), center) if f(e) > 0.0), None)
    if inside is None:
        return None
    tol = 1e-13 * center
    lower, upper = _march(f, inside, lo, tol), _march(f, inside, hi, tol)
    return None if lower is None or upper is None else (lower, upper)


def tongue_edges(system: HillSystem, mean: float, modes: tuple[int, int], order: int,
                 gammas=GAMMAS) -> tuple[float, np.ndarray, np.ndarray]:
    """(center, lower, upper) of the tongue near (Ω_m + Ω_n)/k for every γ (displacement ripple).

    From the largest γ down: ``floquet.tongue`` first, then continuation by brentq inside the
    previous edges (module docstring); γ = 0 gives lower = upper = center, an unresolved tongue NaN.
    """
    static = system.static_frequencies(mean)
    center = float((static[modes[0] - 1] + static[modes[1] - 1]) / order)
    gam = np.asarray(gammas, dtype=float)
    lower, upper = np.full(gam.shape, np.nan), np.full(gam.shape, np.nan)
    previous = None
    for i in np.argsort(-gam, kind="stable"):
        if gam[i] == 0.0:
            lower[i] = upper[i] = center
            continue
        edges = None if previous is None else _continued(system, mean, gam[i], center, previous)
        if edges is None:
            found = tongue(system, mean, float(gam[i]), modes, order)
            edges = None if found is None else (found.lower, found.upper)
        if edges is not None and _resolved(system, mean, float(gam[i]), edges):
            lower[i], upper[i] = edges
            previous = edges
    return center, lower, upper


def _resolved(system: HillSystem, mean: float, gamma: float, edges: tuple[float, float]) -> bool:
    """μT ≥ RESOLUTION at the midpoint: the indicator inside, ρ − 1 ≈ (μT)²/2, is above rounding."""
    mid = 0.5 * (edges[0] + edges[1])
    if not math.isfinite(mid):
        return True
    mu = characteristic_exponent(system, mean, gamma * mid * mid, mid)
    return mu * 2.0 * math.pi / mid >= RESOLUTION


def _chart(system: HillSystem, mean: float, modes: tuple[int, int], order: int) -> TongueChart:
    """Edges, μ(center) and the colour mesh of one tongue over GAMMAS."""
    center, lower, upper = tongue_edges(system, mean, modes, order)
    gam = np.asarray(GAMMAS, dtype=float)
    s = np.linspace(0.0, 1.0, COLOUR_POINTS + 2)
    lo, hi = np.where(np.isnan(lower), center, lower), np.where(np.isnan(upper), center, upper)
    mesh = lo[:, None] + (hi - lo)[:, None] * s[None, :]
    mu = np.zeros(mesh.shape)
    for i, g in enumerate(gam):
        if g > 0 and hi[i] > lo[i]:
            mu[i, 1:-1] = [characteristic_exponent(system, mean, g * e * e, e) for e in mesh[i, 1:-1]]
    exponent = np.array([characteristic_exponent(system, mean, g * center**2, center) if g > 0 else 0.0
                         for g in gam])
    return TongueChart(mean=mean, modes=tuple(modes), order=order, center=center, gamma=gam, lower=lower,
                       upper=upper, exponent_center=exponent, mesh_epsilon=mesh, mesh_exponent=mu)


def _charts(system: HillSystem, tasks, workers: int) -> list[TongueChart]:
    if workers <= 1:
        return [_chart(system, *task) for task in tasks]
    with _workers_skip_main_script(), ProcessPoolExecutor(max_workers=min(workers, len(tasks)),
                                                          initializer=single_threaded_blas) as pool:
        futures = [pool.submit(_chart, system, *task) for task in tasks]
        return [f.result() for f in futures]


def ince_strutt_data(axial: AxialModel | None = None, workers: int = 1) -> InceStruttData:
    """Fig. 8's data for ``axial`` (default: the paper's beam, 5 modes, undamped, corrected).

    ``workers`` > 1 computes the tongues in that many processes (one BLAS thread each); each
    tongue is computed alone from its parameters, so the result does not depend on it.
    """
    axial = build_axial_model() if axial is None else axial
    system = HillSystem.from_axial(axial)
    tasks = [(mean, modes, order) for mean in MEANS.values() for modes, order in TONGUES]
    tongues = tuple(_charts(system, tasks, workers))
    modal: ModalModel = axial.modal
    gam = np.asarray(TRANSVERSE_GAMMAS, dtype=float)
    lower = np.full((modal.num_modes, gam.size), np.nan)
    upper = np.full((modal.num_modes, gam.size), np.nan)
    for j, g in enumerate(gam):
        if g > 0:
            lower[:, j], upper[:, j] = band_edges(modal, float(g), TRANSVERSE_ALLOWABLE)
    loaded = {"hanging": float(axial.frequencies(GRAVITY)[0]), "standing": float(axial.frequencies(-GRAVITY)[0])}
    return InceStruttData(tongues=tongues, band_gamma=gam, band_omega=modal.omega.copy(), band_lower=lower,
                          band_upper=upper, loaded_omega1=loaded, buckling_parameter=axial.buckling_parameter())


def csv_rows(data: InceStruttData) -> list[dict[str, Any]]:
    """The CSV's rows (COLUMNS): tongues first (per a0, tongue, γ), then the bands (per mode, γ)."""
    rows = []
    for t in data.tongues:
        for g, lo, hi, mu in zip(t.gamma, t.lower, t.upper, t.exponent_center):
            rows.append({"excitation": "axial", "mean_acceleration": t.mean, "mode_m": t.modes[0],
                         "mode_n": t.modes[1], "order": t.order, "gamma": float(g), "center": t.center,
                         "lower": float(lo), "upper": float(hi), "exponent_center": float(mu),
                         "allowable_amplitude": 0.0})
    for n, omega in enumerate(data.band_omega):
        for g, lo, hi in zip(data.band_gamma, data.band_lower[n], data.band_upper[n]):
            rows.append({"excitation": "transverse", "mean_acceleration": 0.0, "mode_m": n + 1, "mode_n": n + 1,
                         "order": 1, "gamma": float(g), "center": float(omega), "lower": float(lo),
                         "upper": float(hi), "exponent_center": 0.0,
                         "allowable_amplitude": TRANSVERSE_ALLOWABLE})
    return rows


def summary(data: InceStruttData) -> dict[str, Any]:
    """The numbers REPRODUCTION.md quotes, for summary.json."""
    out: dict[str, Any] = {"fig8_loaded_omega1": data.loaded_omega1,
                           "fig8_buckling_parameter": data.buckling_parameter,
                           "fig8_transverse_allowable_amplitude": TRANSVERSE_ALLOWABLE}
    for name, mean in MEANS.items():
        t = data.tongue(mean, (1, 1), 1)
        out[f"fig8_principal_tongue_{name}"] = {
            f"{g:g}": {"lower": float(lo), "upper": float(hi), "exponent_center": float(mu)}
            for g, lo, hi, mu in zip(t.gamma, t.lower, t.upper, t.exponent_center) if g > 0}
    return out


# --------------------------------------------------------------------------------------------
# The figure
# --------------------------------------------------------------------------------------------

_MU_FLOOR, _MU_TOP = 1e-5, 10.0
_LABELS = {((1, 1), 1): "2Ω₁", ((2, 2), 1): "2Ω₂", ((1, 2), 1): "Ω₁+Ω₂", ((1, 1), 2): "Ω₁ (k=2)",
           ((2, 2), 2): "Ω₂ (k=2)"}


def _draw_tongue(ax, t: TongueChart, norm, fill: bool, style: str, shift: float = 0.0, scale: float = 1.0):
    """One tongue in (ε, γ [mm]): μ as Gouraud-shaded colour (``fill``) and its two edges."""
    gamma_mm = np.broadcast_to(1e3 * t.gamma[:, None], t.mesh_epsilon.shape)
    x = (t.mesh_epsilon - shift) * scale
    if fill:
        colour = np.clip(t.mesh_exponent, _MU_FLOOR, _MU_TOP)
        mappable = ax.pcolormesh(x, gamma_mm, colour, shading="gouraud", norm=norm, cmap="viridis")
    else:
        mappable = None
    for edge in (t.lower, t.upper):
        ax.plot((edge - shift) * scale, 1e3 * t.gamma, style, color="k", lw=0.8)
    return mappable


def _overview(ax, data: InceStruttData, mean: float, norm, title: str):
    """An overview panel of the axial tongues at a0 = ``mean`` on the log ε axis."""
    mappable = None
    for t in data.tongues:
        if t.mean == mean:
            mappable = _draw_tongue(ax, t, norm, True, "-") or mappable
            second = t.order > 1  # beside its line, clear of the Ω₁+Ω₂ label
            ax.annotate(_LABELS[(t.modes, t.order)], (t.center, 1e3 * t.gamma[-1]), textcoords="offset points",
                        xytext=(-3, -10) if second else (0, 3), ha="right" if second else "center", fontsize=7)
    ax.set_title(title, fontsize=9)
    return mappable


def _reference_lines(ax, omega: np.ndarray):
    for w in omega:
        for value, style in ((w, ":"), (2.0 * w, "-.")):
            if EPS_LIMITS[0] <= value <= EPS_LIMITS[1]:
                ax.axvline(value, color="0.55", lw=0.7, ls=style)


def _transverse(ax, data: InceStruttData):
    """The transverse resonance bands W_n > W* around ω_n (``stability.band_edges``)."""
    gamma_mm = 1e3 * data.band_gamma
    for n, omega in enumerate(data.band_omega):
        if not EPS_LIMITS[0] <= omega <= EPS_LIMITS[1]:
            continue
        lo = np.where(np.isnan(data.band_lower[n]), omega, data.band_lower[n])
        hi = np.minimum(np.where(np.isnan(data.band_upper[n]), omega, data.band_upper[n]), EPS_LIMITS[1])
        ax.fill_betweenx(gamma_mm, lo, hi, color="tab:orange", alpha=0.35, lw=0)
        ax.plot(lo, gamma_mm, "-", color="tab:orange", lw=1.0)
        ax.plot(hi, gamma_mm, "-", color="tab:orange", lw=1.0)
        ax.annotate(f"ω_{n + 1}", (omega, gamma_mm[-1]), textcoords="offset points", xytext=(0, 3), ha="center",
                    fontsize=7)
    ax.set_title(f"(c) transverse ripple s = γ sin εt (docs/model.md): resonance bands where the stationary "
                 f"W_n > W* = {1e3 * TRANSVERSE_ALLOWABLE:g} mm, centred on ω_n; μ = 0 everywhere", fontsize=9)


def _zoom(ax, data: InceStruttData, key, norm, detuning: bool = False):
    """Both a0 of one tongue: a0 = 0 filled (solid edges), hanging dashed (filled if disjoint)."""
    flat, hanging = (data.tongue(mean, *key) for mean in MEANS.values())
    disjoint = np.nanmax(flat.upper) < np.nanmin(hanging.lower) or np.nanmax(hanging.upper) < np.nanmin(flat.lower)
    for t, style, fill in ((flat, "-", True), (hanging, "--", disjoint)):
        shift, scale = (t.center, 1e3) if detuning else (0.0, 1.0)
        _draw_tongue(ax, t, norm, fill, style, shift, scale)
    label = _LABELS[key]
    ax.set_xlabel(f"ε − {label.split()[0]} under a0 [mrad/s]" if detuning else "ε [rad/s]", fontsize=8)
    ax.set_title(f"{label}: a0 = 0 (solid), hanging a0 = +g (dashed)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.set_ylabel("γ [mm]", fontsize=8)
    ax.grid(alpha=0.3)


def figure8(out: Path, data: InceStruttData | None = None, workers: int = 1) -> dict[str, Any]:
    """Write fig8_ince_strutt.png and fig8_ince_strutt.csv to ``out``; return the summary numbers.

    The PNG goes through figures._save (no metadata), the CSV through sweep.write_csv (repr).
    """
    from matplotlib.colors import LogNorm
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    from ftrm_ros.paper.figures import _plt, _save

    data = ince_strutt_data(workers=workers) if data is None else data
    plt = _plt()
    fig = plt.figure(figsize=(14, 9))
    left = fig.add_gridspec(3, 1, left=0.05, right=0.64, bottom=0.06, top=0.93, hspace=0.32)
    right = fig.add_gridspec(4, 1, left=0.69, right=0.99, bottom=0.06, top=0.93, hspace=0.62)
    ax_a = fig.add_subplot(left[0])
    ax_b = fig.add_subplot(left[1], sharex=ax_a)
    ax_c = fig.add_subplot(left[2], sharex=ax_a)
    norm = LogNorm(_MU_FLOOR, _MU_TOP)
    mappable = _overview(ax_a, data, MEANS["horizontal"], norm,
                         "(a) axial ripple u = γ sin εt, horizontal arm (a0 = 0): a_ax = γε² sin εt, "
                         "tongues at (Ω_m + Ω_n)/k, colour μ")
    _overview(ax_b, data, MEANS["hanging"], norm,
              f"(b) the same, arm hanging under gravity (a0 = +{GRAVITY:g} m/s²): every tongue moves up with Ω_n")
    _transverse(ax_c, data)
    for ax in (ax_a, ax_b, ax_c):
        _reference_lines(ax, data.band_omega)
        ax.set_xscale("log")
        ax.set_xlim(*EPS_LIMITS)
        ax.set_ylim(0.0, 3.3)
        ax.set_ylabel("γ [mm]")
        ax.grid(alpha=0.3, which="both")
    ax_c.set_xticks([10, 15, 20, 30, 50, 100, 150, 200])
    ax_c.xaxis.set_major_formatter(ScalarFormatter())
    ax_c.xaxis.set_minor_formatter(NullFormatter())
    ax_c.set_xlabel("ε [rad/s]   (dotted: ω_n, dash-dot: 2ω_n, unloaded)")
    bar = fig.colorbar(mappable, cax=ax_a.inset_axes([0.44, 0.62, 0.22, 0.06]), orientation="horizontal")
    bar.set_label("μ = max ln|λ| / T [1/s]", fontsize=7)
    bar.ax.tick_params(labelsize=6)
    for row, (key, detuning) in enumerate(((((1, 1), 1), False), (((1, 1), 2), True), (((1, 2), 1), False),
                                           (((2, 2), 1), False))):
        _zoom(fig.add_subplot(right[row]), data, key, norm, detuning)
    fig.suptitle("Fig. 8: axial ripple gives parametric instability tongues near 2Ω_n/k (a, b); transverse "
                 "ripple, the paper's excitation, only resonance bands at ω_n (c). Paper beam, 5 modes, undamped",
                 fontsize=10)
    _save(fig, out / "fig8_ince_strutt.png")
    write_csv(out / "fig8_ince_strutt.csv", csv_rows(data), COLUMNS)
    return summary(data)
