"""Convergence of the finite-element oracle (ftrm_ros.validation.fe_beam), paper beam.

Prints (1) the relative error of the first five clamped-free frequencies against
ω_n = β_n² √(EI/ρA) versus the number of elements, with observed orders; (2) the tip-history
error versus the Newmark step for the paper case s̈ = a − γ ε² sin εt (a = 0.1 m/s², γ = 1 mm,
ε = 5 rad/s, w(L,0) = −1 mm, ẇ(L,0) = 1 mm/s, 2 s), the finest step as reference; (3) the same
against the number of elements; (4) the share of the static tip deflection carried by the modes
beyond the first n, which bounds what an n-mode model can agree to. Cross-check tolerances
should be set from these numbers. Run: .venv/bin/python bench/fe_convergence.py
"""
import time as wallclock
from collections.abc import Callable

import numpy as np
from scipy.optimize import brentq

from ftrm_ros.validation import fe_beam

LENGTH, WIDTH, THICKNESS, YOUNGS_MODULUS, DENSITY = 0.575, 0.028, 0.001, 197e9, 7850.0
AREA, SECOND_MOMENT = WIDTH * THICKNESS, WIDTH * THICKNESS**3 / 12.0
ACCELERATION, DISTURBANCE_AMPLITUDE, DISTURBANCE_FREQUENCY = 0.1, 0.001, 5.0
TIP_DEFLECTION0, TIP_VELOCITY0, DURATION = -0.001, 0.001, 2.0
OUTPUT_STEP = 2e-3
N_MODES = 5


def paper_beam(n_elements: int) -> fe_beam.FEModel:
    return fe_beam.assemble(LENGTH, WIDTH, THICKNESS, YOUNGS_MODULUS, DENSITY, n_elements)


def base_acceleration(t: np.ndarray) -> np.ndarray:
    return ACCELERATION - DISTURBANCE_AMPLITUDE * DISTURBANCE_FREQUENCY**2 * np.sin(
        DISTURBANCE_FREQUENCY * t
    )


def paper_tip_history(n_elements: int, substeps: int) -> np.ndarray:
    time = np.arange(round(DURATION / OUTPUT_STEP) + 1) * OUTPUT_STEP
    return fe_beam.simulate(paper_beam(n_elements), time, base_acceleration,
                            TIP_DEFLECTION0, TIP_VELOCITY0, substeps=substeps)


def clamped_free_frequencies() -> np.ndarray:
    guesses = (np.arange(1, N_MODES + 1) - 0.5) * np.pi
    beta_l = [brentq(lambda u: np.cos(u) + 1.0 / np.cosh(u), g - 0.5, g + 0.5, xtol=1e-15)
              for g in guesses]
    return (np.array(beta_l) / LENGTH) ** 2 * np.sqrt(
        YOUNGS_MODULUS * SECOND_MOMENT / (DENSITY * AREA))


def frequency_table() -> None:
    exact = clamped_free_frequencies()
    print("(1) relative frequency error ω_FE/ω − 1 (observed order vs the previous row)")
    print("   exact ω [rad/s]: " + "  ".join(f"{w:.6f}" for w in exact))
    print("  N  " + "".join(f"{'mode ' + str(k + 1):>20}" for k in range(N_MODES)))
    previous = None
    for n_elements in (4, 8, 16, 32, 64):
        error = fe_beam.natural_frequencies(paper_beam(n_elements), N_MODES) / exact - 1.0
        orders = np.log2(previous / error) if previous is not None else np.full(N_MODES, np.nan)
        cells = "".join(f"{e:11.3e} ({o:4.2f})" for e, o in zip(error, orders))
        print(f"{n_elements:3d}  {cells}")
        previous = error
    print("  (mode 1 beyond 32 elements: round-off floor ~eps·N⁴ of the stiffness entries)")


def print_history_errors(label: Callable[[int], str], runs: dict[int, np.ndarray], reference: np.ndarray,
                         refinement_ratio: float) -> None:
    scale = np.max(np.abs(reference))
    previous = None
    for key, tip in runs.items():
        error = np.max(np.abs(tip - reference))
        order = (f"{np.log(previous / error) / np.log(refinement_ratio):5.2f}"
                 if previous else "  -  ")
        print(f"  {label(key)}  max|Δw(L)| = {error:.3e} m  ({error / scale:.2e} of max|w(L)|)"
              f"  order {order}")
        previous = error


def time_step_table(n_elements: int) -> None:
    reference_substeps = 128
    print(f"\n(2) tip-history error vs Newmark dt, paper case, N = {n_elements}, "
          f"reference dt = {OUTPUT_STEP / reference_substeps:.4g} s")
    reference = paper_tip_history(n_elements, reference_substeps)
    print(f"  max|w(L)| = {np.max(np.abs(reference)):.6e} m, w(L, 2 s) = {reference[-1]:.9e} m")
    runs = {substeps: paper_tip_history(n_elements, substeps) for substeps in (1, 2, 4, 8, 16)}
    first_frequency = clamped_free_frequencies()[0]
    print_history_errors(lambda s: f"dt = {OUTPUT_STEP / s:9.4g} s (ω1·dt = "
                                   f"{first_frequency * OUTPUT_STEP / s:.4f})",
                         runs, reference, 2.0)
    print("  (order < 2: the s̈ step at t = 0 excites modes 2…20, whose Newmark phase error is\n"
          "   still saturated at these dt; mode 1 alone converges at order 2, modes 2–5 from\n"
          "   dt ≈ 1e-4 s)")


def element_table(substeps: int) -> None:
    print(f"\n(3) tip-history error vs number of elements, dt = {OUTPUT_STEP / substeps:.4g} s, "
          "reference N = 64")
    reference = paper_tip_history(64, substeps)
    runs = {n_elements: paper_tip_history(n_elements, substeps) for n_elements in (4, 8, 16, 32)}
    print_history_errors(lambda n: f"N = {n:3d}", runs, reference, 2.0)


def truncation_table(n_elements: int) -> None:
    model = paper_beam(n_elements)
    omega = fe_beam.natural_frequencies(model, N_MODES + 1)
    participation = fe_beam.tip_participation(model, N_MODES + 1)
    static_tip = DENSITY * AREA * LENGTH**4 / (8.0 * YOUNGS_MODULUS * SECOND_MOMENT)  # per m/s²
    print("\n(4) FE tip participation p_n and the static-tip share left to modes > n "
          f"(N = {n_elements})")
    share_left = 1.0 - np.cumsum(participation / omega**2) / static_tip
    for n in range(N_MODES + 1):
        print(f"  n = {n + 1}: ω = {omega[n]:11.5f} rad/s  p = {participation[n]:+.6f}  "
              f"share of static tip beyond n: {share_left[n]:+.3e}")


def main() -> None:
    start = wallclock.perf_counter()
    frequency_table()
    time_step_table(n_elements=32)
    element_table(substeps=16)
    truncation_table(n_elements=64)
    print(f"\n[{wallclock.perf_counter() - start:.1f} s]")


if __name__ == "__main__":
    main()
