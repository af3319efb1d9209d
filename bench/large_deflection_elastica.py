"""Large-deflection check: the linear modal model against a geometrically exact Cosserat rod.

Optional benchmark, not a test and not a dependency of ftrm_ros. It needs PyElastica, which is
not in the project's venv; run it from a separate one, e.g.

    python3 -m venv /tmp/elastica && /tmp/elastica/bin/pip install pyelastica numpy scipy
    PYTHONPATH=. /tmp/elastica/bin/python bench/large_deflection_elastica.py --gamma 0.001 0.003  # ~4 min
    .venv/bin/python bench/large_deflection_elastica.py --plot-only     # the PNG, from the CSV

What it does (docs/model.md item 6: near resonance the tip reaches 5–12 % of L, the edge of linear
theory). The paper's arm is a Cosserat rod (PyElastica: bending, shear, stretch, finite rotations,
no small-deflection assumption) clamped to the slider. The slider's motion s(t) = ½at² + γ sin εt
is imposed in the slider's frame, where it is exactly a uniform inertial load −m_i s̈(t) on every
node along the direction of travel (a translating frame adds no other fictitious force); the clamp
is then fixed. w(L, t) is the transverse position of the tip node, as in the linear model.

A Cosserat rod also resolves shear and rotary inertia, whose time scale for the real 1 mm strip is
(h/L)² ≈ 3e-6 of the bending one and would force ~1e-7 s explicit steps. The rod here therefore
has the paper's length and the paper's ρA and EI (so the same bending dynamics) but a fictitious
solid circular section of radius R = 10 mm (density and modulus chosen to match ρA and EI): still
slender (R/L = 1.7 %), so its shear and rotary-inertia corrections (~(βR/2)² ≈ 3e-4) stay far below
the geometric nonlinearity being measured (~(w/L)² ≈ 1 %), and dt = 1e-5 s is stable.

To separate geometric nonlinearity from discretisation and those small corrections, the rod is run
twice: at the full load, and at 1/1000 of it (a linear response, scaled back by 1000). Reported:

- rod (full) vs rod (small, ×1000): the deviation of linear theory due to large deflection;
- rod (small, ×1000) vs the modal model: the two models' linear agreement (not nonlinearity);
- rod (full) vs the modal model: the total difference a user would see.

Both start from rest (w = ẇ = 0; the paper's ±1 mm initial values are left out so that only the
drive matters) and have no damping, like the paper.
"""
from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

LENGTH, WIDTH, THICKNESS, YOUNGS_MODULUS, DENSITY = 0.575, 0.028, 0.001, 197e9, 7850.0
MASS_PER_LENGTH = DENSITY * WIDTH * THICKNESS                      # ρA [kg/m]
FLEXURAL_RIGIDITY = YOUNGS_MODULUS * WIDTH * THICKNESS**3 / 12.0   # EI [N m²]
ROD_RADIUS = 0.01  # fictitious solid circular section [m], see the module docstring
SMALL_LOAD_FACTOR = 1e-3


def stage_acceleration(acceleration: float, gamma: float, epsilon: float):
    """s̈(t) = a − γ ε² sin εt (Eq. 18 differentiated twice)."""
    return lambda t: acceleration - gamma * epsilon**2 * np.sin(epsilon * t)


def run_rod(acceleration: float, gamma: float, epsilon: float, duration: float, dt: float,
            n_elements: int, sample_step: float) -> tuple[np.ndarray, np.ndarray]:
    """PyElastica Cosserat rod in the slider frame; returns (t, w(L, t)) sampled every sample_step."""
    import elastica as ea

    area = np.pi * ROD_RADIUS**2
    second_moment = np.pi * ROD_RADIUS**4 / 4.0
    density = MASS_PER_LENGTH / area
    modulus = FLEXURAL_RIGIDITY / second_moment
    s_ddot = stage_acceleration(acceleration, gamma, epsilon)

    class Simulator(ea.BaseSystemCollection, ea.Constraints, ea.Forcing, ea.CallBacks):
        pass

    class SliderFrameInertia(ea.NoForces):
        """−m_i s̈(t) ê_y on every node: the translating slider frame's only fictitious force."""

        def apply_forces(self, system, time=np.float64(0.0)):  # noqa: B008 - PyElastica's signature
            system.external_forces[1, :] -= system.mass * s_ddot(float(time))

    class TipRecorder(ea.CallBackBaseClass):
        def __init__(self, step_skip: int, store: dict):
            super().__init__()
            self.every, self.store = step_skip, store

        def make_callback(self, system, time, current_step: int):
            if current_step % self.every == 0:
                self.store["t"].append(float(time))
                self.store["w"].append(float(system.position_collection[1, -1]))

    sim = Simulator()
    rod = ea.CosseratRod.straight_rod(
        n_elements, start=np.zeros(3), direction=np.array([1.0, 0.0, 0.0]), normal=np.array([0.0, 0.0, 1.0]),
        base_length=LENGTH, base_radius=ROD_RADIUS, density=density, youngs_modulus=modulus,
        shear_modulus=modulus / (2.0 * 1.3))
    sim.append(rod)
    sim.constrain(rod).using(ea.OneEndFixedBC, constrained_position_idx=(0,), constrained_director_idx=(0,))
    sim.add_forcing_to(rod).using(SliderFrameInertia)
    store: dict = {"t": [], "w": []}
    steps = int(round(duration / dt))
    skip = int(round(sample_step / dt))
    sim.collect_diagnostics(rod).using(TipRecorder, step_skip=skip, store=store)
    sim.finalize()
    ea.integrate(ea.PositionVerlet(), sim, duration, steps, progress_bar=False)
    return np.asarray(store["t"]), np.asarray(store["w"])


def first_frequency(t: np.ndarray, w: np.ndarray, guess: float) -> tuple[float, float]:
    """(ω, mean) of w ≈ c0 + c1 cos ωt + c2 sin ωt, least squares over ω within ±10 % of guess."""
    from scipy.optimize import minimize_scalar

    def residual(omega: float) -> float:
        basis = np.stack([np.ones_like(t), np.cos(omega * t), np.sin(omega * t)], axis=1)
        coeff, res, *_ = np.linalg.lstsq(basis, w, rcond=None)
        return float(np.sum((basis @ coeff - w) ** 2))

    best = minimize_scalar(residual, bounds=(0.9 * guess, 1.1 * guess), method="bounded",
                           options={"xatol": 1e-10})
    basis = np.stack([np.ones_like(t), np.cos(best.x * t), np.sin(best.x * t)], axis=1)
    return float(best.x), float(np.linalg.lstsq(basis, w, rcond=None)[0][0])


def run_modal(acceleration: float, gamma: float, epsilon: float, t: np.ndarray) -> np.ndarray:
    """The project's linear modal model (corrected forcing, 5 modes), from rest, on the grid t."""
    from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion
    from ftrm_ros.model.simulate import InitialConditions, simulate

    step = t[1] - t[0]
    trajectory = simulate(StageMotion(ConstantAcceleration(acceleration), HarmonicDisturbance(gamma, epsilon)),
                          t[-1], step, initial=InitialConditions(0.0, 0.0))
    return np.interp(t, trajectory.t, trajectory.tip_deflection)


def plot(csv_path: Path) -> int:
    """figures/large_deflection_elastica.png from the CSV: rod vs its linear self vs the modal model."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    t = np.array([float(r["t_rod"]) for r in rows])
    gammas = sorted({k.split("|")[0] for k in rows[0] if k != "t_rod"})
    fig, axes = plt.subplots(len(gammas), 1, figsize=(11, 3.2 * len(gammas)), squeeze=False)
    for ax, key in zip(axes[:, 0], gammas):
        column = lambda name: 1e3 * np.array([float(r[f"{key}|{name}"]) for r in rows])  # noqa: E731
        ax.plot(t, column("modal_linear_scaled_time"), color="0.6", lw=2.2, label="modal model (linear), τ = ω_1 t")
        ax.plot(t, column("rod_small_scaled"), color="tab:blue", lw=0.9, label="Cosserat rod at 1/1000 load, ×1000")
        ax.plot(t, column("rod"), color="tab:red", lw=0.9, label="Cosserat rod, full load (geometrically exact)")
        gamma_mm = 1e3 * float(key.split("=")[1])
        ax.set_title(f"ε = 15 rad/s (2.5 % below ω_1), a = 0.1 m/s², γ = {gamma_mm:g} mm, from rest", fontsize=9)
        ax.set_xlabel("t [s] (rod time)")
        ax.set_ylabel("w(L, t) [mm]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    fig.subplots_adjust(left=0.08, right=0.99, bottom=0.08, top=0.94, hspace=0.45)
    out = csv_path.with_suffix(".png")
    import io

    from PIL import Image
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100)
    buffer.seek(0)
    with Image.open(buffer) as image:  # 128-colour palette, as ftrm_ros.paper.figures does
        image.convert("RGB").quantize(colors=128).save(out, optimize=True)
    print(f"wrote {out}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--epsilon", type=float, default=15.0, help="ε [rad/s] of the modal model")
    parser.add_argument("--gamma", type=float, nargs="+", default=[0.001], help="γ [m], one comparison each")
    parser.add_argument("--acceleration", type=float, default=0.1, help="a [m/s²]")
    parser.add_argument("--duration", type=float, default=10.0, help="[s]")
    parser.add_argument("--dt", type=float, default=1.5e-5, help="PyElastica step [s] (4e-5 is unstable)")
    parser.add_argument("--elements", type=int, default=40)
    parser.add_argument("--out", default="figures/large_deflection_elastica.csv", help="CSV of the histories")
    parser.add_argument("--plot-only", action="store_true",
                        help="only draw --out's CSV into a PNG beside it (needs matplotlib, not PyElastica)")
    args = parser.parse_args(argv)
    if args.plot_only:
        return plot(Path(args.out))
    from ftrm_ros.model.modes import build_modal_model, exact_static_tip_deflection
    from ftrm_ros.model.params import BeamParams

    sample = 1e-3
    omega_1 = float(build_modal_model(BeamParams()).omega[0])
    print(f"rod: {args.elements} elements, dt = {args.dt:g} s, {args.duration:g} s; "
          f"a = {args.acceleration:g} m/s², from rest, no damping; modal ω_1 = {omega_1:.5f} rad/s")
    start = time.perf_counter()
    # (1) The rod's own first frequency, from a small step response (linear regime).
    step = 1e-4
    t_free, w_free = run_rod(step, 0.0, 0.0, 2.5, args.dt, args.elements, sample)
    omega_rod, mean = first_frequency(t_free, w_free, omega_1)
    static = exact_static_tip_deflection(BeamParams(), step)
    print(f"rod ω_1 = {omega_rod:.5f} rad/s ({100 * (omega_rod / omega_1 - 1):+.2f} % vs modal), static tip "
          f"{100 * (mean / static - 1):+.2f} % vs −ρAaL⁴/8EI: PyElastica's clamp acts about 0.7 element in, "
          f"an O(1/N) error of its linear response  [{time.perf_counter() - start:.0f} s]")
    # (2) Drive the rod at the same relative detuning from its own ω_1 as ε is from the modal ω_1.
    epsilon_rod = args.epsilon * omega_rod / omega_1
    print(f"rod driven at ε = {epsilon_rod:.5f} rad/s: ε/ω_1 = {args.epsilon / omega_1:.5f} for both models")
    histories: dict[str, np.ndarray] = {}
    t = None
    for gamma in args.gamma:
        begin = time.perf_counter()
        t, full = run_rod(args.acceleration, gamma, epsilon_rod, args.duration, args.dt, args.elements, sample)
        _, small = run_rod(SMALL_LOAD_FACTOR * args.acceleration, SMALL_LOAD_FACTOR * gamma, epsilon_rod,
                           args.duration, args.dt, args.elements, sample)
        small = small / SMALL_LOAD_FACTOR
        if not (np.all(np.isfinite(full)) and np.max(np.abs(full)) < LENGTH):
            print(f"γ = {gamma:g}: the rod run diverged (dt too large?)")
            return 1
        # The modal model at ε, compared in the scaled time τ = ω_1 t of each model.
        t_modal = t * omega_rod / omega_1
        modal_grid = np.arange(int(np.ceil(t_modal[-1] / sample)) + 2) * sample
        linear_on_rod_time = np.interp(t_modal, modal_grid, run_modal(args.acceleration, gamma, args.epsilon,
                                                                      modal_grid))
        linear = linear_on_rod_time
        peak_small, peak_full = np.max(np.abs(small)), np.max(np.abs(full))
        nonlinear = np.max(np.abs(full - small)) / peak_small
        agreement = np.max(np.abs(small - linear_on_rod_time)) / np.max(np.abs(linear))
        print(f"γ = {1e3 * gamma:g} mm: peak |w(L)| modal {1e3 * np.max(np.abs(linear)):.2f} mm "
              f"({100 * np.max(np.abs(linear)) / LENGTH:.1f} % of L); rod linear (small×1000) "
              f"{1e3 * peak_small:.2f} mm; rod full {1e3 * peak_full:.2f} mm ({100 * peak_full / LENGTH:.1f} % of L)")
        print(f"  geometric nonlinearity, rod full vs rod small×1000: peak {100 * (peak_full / peak_small - 1):+.2f} %,"
              f" max|Δw(L,t)| = {100 * nonlinear:.2f} % of the peak")
        print(f"  linear agreement, rod small×1000 vs modal (τ = ω_1 t):   max|Δw| = {100 * agreement:.2f} % of the peak"
              f"   [{time.perf_counter() - begin:.0f} s]")
        key = f"gamma={gamma:g}"
        histories[f"{key}|rod"] = full
        histories[f"{key}|rod_small_scaled"] = small
        histories[f"{key}|modal_linear_scaled_time"] = linear_on_rod_time
    if args.out:
        path = Path(args.out)
        path.parent.mkdir(parents=True, exist_ok=True)
        stride = 4
        with open(path, "w", newline="", encoding="utf-8") as handle:
            writer = csv.writer(handle, lineterminator="\n")
            writer.writerow(["t_rod", *histories])
            for k in range(0, t.size, stride):
                writer.writerow([f"{t[k]:.6g}", *(f"{h[k]:.9g}" for h in histories.values())])
        print(f"wrote {path}")
    print(f"total {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
