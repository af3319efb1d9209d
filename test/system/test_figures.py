"""`figures` end to end: files, CSVs, and the numbers in them against independent facts.

Independent references used here (never the core's own modal quantities):
- clamped-free wavenumbers β_n L, roots of 1 + cos βL cosh βL = 0 found here;
- tip participations p_n = φ_n(L) ∫φ_n dx / ∫φ_n² dx and the paper's printed p_n^paper =
  φ_n^paper(L) ∫φ_n^paper dx (Eq. 4 shapes, Eq. 16 factor), both by adaptive quadrature here;
- the cantilever's static tip deflection under uniform load, −ρA a L⁴/(8EI);
- linearity/superposition of a linear system, and the free vibration of one mode.
"""
import csv
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

LENGTH, WIDTH, THICKNESS, E, RHO = 0.575, 0.028, 0.001, 197e9, 7850.0
AREA, SECOND_MOMENT = WIDTH * THICKNESS, WIDTH * THICKNESS**3 / 12.0
# Clamped-free roots of cos u + 1/cosh u = 0 (1 + cos βL cosh βL = 0), tabulated 1.875104069,
# 4.694091133, 7.854757438, 10.99554073, 14.13716839, here to full precision.
BETA_L = np.array([brentq(lambda u: np.cos(u) + 1 / np.cosh(u), g - 0.4, g + 0.4, xtol=1e-15)
                   for g in (1.875, 4.694, 7.855, 10.996, 14.137)])
OMEGA = (BETA_L / LENGTH) ** 2 * np.sqrt(E * SECOND_MOMENT / (RHO * AREA))
WINDOW = 10.0  # s, figures.TIME_WINDOW, restated: the paper gives none


def participations():
    """(corrected p_n, paper p_n^paper [m]) for the five modes, by quadrature of the shapes."""
    corrected, paper = [], []
    for u in BETA_L:
        k = u / LENGTH
        r = (np.sinh(u) - np.sin(u)) / (np.cosh(u) + np.cos(u))

        def phi(x, k=k, r=r):
            return np.cosh(k * x) - np.cos(k * x) - r * (np.sinh(k * x) - np.sin(k * x))

        q = (np.sin(u) + np.sinh(u)) / (np.cos(u) + np.cosh(u))

        def printed(x, k=k, q=q):  # Eq. 4 as printed, SI units
            return np.sin(k * x) - np.sinh(k * x) - q * (np.cos(k * x) - np.cosh(k * x))

        opts = dict(epsabs=0.0, epsrel=1e-13, limit=200)
        corrected.append(phi(LENGTH) * quad(phi, 0, LENGTH, **opts)[0]
                         / quad(lambda x: phi(x) ** 2, 0, LENGTH, **opts)[0])
        paper.append(printed(LENGTH) * quad(printed, 0, LENGTH, **opts)[0])
    return np.array(corrected), np.array(paper)


P_CORRECTED, P_PAPER = participations()
P = {"corrected": P_CORRECTED, "paper": P_PAPER}


@pytest.fixture(scope="module")
def figures_dir(figures_run):
    """The folder of the real `figures`, run once for the whole test run in a fresh interpreter
    (conftest.figures_run: the installed executable, defaults, every import logged), and a check
    that it never imported ROS: no rclpy module in the log of its processes."""
    assert figures_run.returncode == 0, figures_run.stderr[-5000:]
    imported = figures_run.imported_modules()
    assert "ftrm_ros.paper.figures" in imported, "no import log: PYTHONPROFILEIMPORTTIME was not honoured"
    assert not {m for m in imported if m == "rclpy" or m.startswith("rclpy.")}, "figures imported rclpy"
    return figures_run.out


def read(path: Path) -> list[dict]:
    with open(path, newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def floats(rows, name):
    return np.array([float(r[name]) for r in rows])


EXPECTED = ["fig3_tip_response.png", "fig3_tip_response.csv", "fig3_summary.csv",
            "fig4_amplitude.png", "fig4_amplitude_epsilon.csv", "fig4_amplitude_gamma.csv",
            "fig5_sigma_gamma.png", "fig5_sigma_gamma.csv",
            "fig6_combinations.png", "fig6_combinations.csv", "fig6_summary.csv",
            "fig7_drive_effect.png", "fig7_drive_effect.csv", "fig7_histories.csv", "summary.json"]


def test_files_exist_pngs_are_small_and_csvs_parse(figures_dir):
    out = figures_dir
    for name in EXPECTED:
        path = out / name
        assert path.is_file() and path.stat().st_size > 0, name
        if name.endswith(".png"):
            assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            assert path.stat().st_size < 400_000, (name, path.stat().st_size)
        if name.endswith(".csv"):
            rows = read(path)
            assert rows, name
            for row in rows[:50]:
                for key, value in row.items():
                    if key not in ("forcing", "drive"):
                        float(value)  # every other cell is a number
    summary = json.loads((out / "summary.json").read_text())
    assert summary["time_window"] == WINDOW
    assert summary["forcings"] == ["corrected", "paper"]  # both by default
    # (The run-time budget of issue 5, 60 s for all figures, is bench/bench_tools.py --check.)


def test_fig4_window_peak_and_stationary_amplitude_peak_at_the_natural_frequencies(figures_dir):
    rows = read(figures_dir / "fig4_amplitude_epsilon.csv")
    for forcing in ("corrected", "paper"):
        part = [r for r in rows if r["forcing"] == forcing]
        eps, peak, stationary = (floats(part, k) for k in ("epsilon", "window_peak", "stationary_amplitude"))
        for n in (0, 1):
            near = np.abs(eps - OMEGA[n]) < 1.5
            spacing = np.max(np.diff(eps[near]))
            # The undamped stationary amplitude is infinite at ω_n: its maximum on the grid is at
            # the grid point nearest ω_n (the fine grid is offset by half a step).
            assert abs(eps[near][np.argmax(stationary[near])] - OMEGA[n]) <= 0.5 * spacing + 1e-9
            # A 10 s window resolves frequency to about 2π/T: the window peak's maximum lies within
            # half of that of ω_n.
            region = np.abs(eps - OMEGA[n]) < 0.25 * (OMEGA[1] - OMEGA[0])
            assert abs(eps[region][np.argmax(peak[region])] - OMEGA[n]) < np.pi / WINDOW
        # Between the resonances the stationary amplitude falls after ω_1 to one minimum, then rises
        # to ω_2: it does not "increase with ε".
        between = (eps > OMEGA[0] + 1) & (eps < OMEGA[1] - 1)
        slope = np.diff(stationary[between])
        lowest = int(np.argmin(stationary[between]))
        assert 0 < lowest < slope.size
        assert np.all(slope[:lowest] < 0) and np.all(slope[lowest:] > 0)
        assert stationary[between][lowest] < 0.2 * stationary[between][0]
        # Stationary amplitude against its closed form with the quadrature p_n (undamped).
        sel = eps > 0
        expected = 1e-3 * eps[sel] ** 2 * np.abs(
            np.sum(P[forcing][None, :] / (OMEGA[None, :] ** 2 - eps[sel, None] ** 2), axis=1))
        np.testing.assert_allclose(stationary[sel], expected, rtol=2e-7)


def test_fig4_disturbance_amplitude_is_exactly_linear_in_gamma(figures_dir):
    rows = read(figures_dir / "fig4_amplitude_gamma.csv")
    for forcing in ("corrected", "paper"):
        for eps in (5.0, 10.0, 15.0):
            part = [r for r in rows if r["forcing"] == forcing and float(r["epsilon"]) == eps]
            gamma = floats(part, "gamma")
            for name in ("disturbance_window_peak", "stationary_amplitude"):
                value = floats(part, name)
                assert value[gamma == 0].max() == 0.0
                ratio = value[gamma > 0] / gamma[gamma > 0]
                np.testing.assert_allclose(ratio, ratio[0], rtol=1e-12)
            # The total (static deflection and initial values included) is not proportional to γ.
            total = floats(part, "total_window_peak")
            assert total[gamma == 0][0] > 0.0


def test_paper_forcing_static_part_is_7_4_percent_larger(figures_dir):
    rows = read(figures_dir / "fig7_drive_effect.csv")
    exact_per_acceleration = -RHO * AREA * LENGTH**4 / (8 * E * SECOND_MOMENT)
    static = {}
    for forcing in ("corrected", "paper"):
        row = next(r for r in rows if r["forcing"] == forcing and r["drive"] == "acceleration"
                   and float(r["value"]) == 0.1 and float(r["epsilon"]) == 0.0)
        static[forcing] = float(row["static_deflection"])
        # Five-mode sum −Σ p_n a/ω_n² with the quadrature participations.
        assert static[forcing] == pytest.approx(-np.sum(P[forcing] * 0.1 / OMEGA**2), rel=1e-8)
        assert float(row["exact_static_deflection"]) == pytest.approx(0.1 * exact_per_acceleration, rel=1e-12)
    # The corrected five-mode model misses 1.47e-5 of the static tip deflection (modes > 5).
    assert static["corrected"] / (0.1 * exact_per_acceleration) - 1.0 == pytest.approx(1.47e-5, abs=1e-6)
    assert static["paper"] / static["corrected"] - 1.0 == pytest.approx(0.074, abs=5e-4)


def test_fig7_disturbance_part_is_the_same_for_every_acceleration_and_velocity(figures_dir):
    out = figures_dir
    rows = read(out / "fig7_drive_effect.csv")
    for drive in ("acceleration", "velocity"):
        for forcing in ("corrected", "paper"):
            for eps in (5.0, 15.0):
                part = [r for r in rows if r["drive"] == drive and r["forcing"] == forcing
                        and float(r["epsilon"]) == eps]
                assert len(part) == 5
                disturbance = floats(part, "disturbance_peak")
                # total − ideal (both with the paper's initial values and drive) = the disturbance
                # alone from rest, whatever a or v: superposition of a linear system.
                np.testing.assert_allclose(disturbance, floats(part, "disturbance_from_rest_peak"),
                                           rtol=0, atol=1e-11)
                np.testing.assert_allclose(disturbance, disturbance[0], rtol=0, atol=1e-11)
                if drive == "velocity":  # Galilean invariance: v never enters s̈
                    total = floats(part, "total_peak")
                    assert np.all(total == total[0])
                else:  # the paper's shrinking "error" is only the ideal response growing with a
                    relative = floats(part, "relative_difference")
                    assert np.all(np.diff(relative) < 0)
                    assert np.all(np.diff(floats(part, "ideal_peak")) > 0)
    hist = read(out / "fig7_histories.csv")
    for forcing in ("corrected", "paper"):
        for drive, lo, hi in (("acceleration", "0.1", "2"), ("velocity", "0.01", "0.2")):
            first = floats(hist, f"{drive}={lo}|eps=5|{forcing}|disturbance_part")
            last = floats(hist, f"{drive}={hi}|eps=5|{forcing}|disturbance_part")
            np.testing.assert_allclose(first, last, rtol=0, atol=2e-9 * np.abs(first).max() + 1e-12)


def test_velocity_drive_without_disturbance_is_the_free_first_mode(figures_dir):
    """v = 0.01 m/s, no disturbance: s̈ = 0, only mode 1 starts (first-mode initial shape)."""
    rows = read(figures_dir / "fig3_tip_response.csv")
    t = floats(rows, "t")
    expected = -1e-3 * np.cos(OMEGA[0] * t) + 1e-3 / OMEGA[0] * np.sin(OMEGA[0] * t)
    for forcing in ("corrected", "paper"):
        np.testing.assert_allclose(floats(rows, f"v=0.01|gamma=0|eps=0|{forcing}"), expected, rtol=0, atol=1e-11)


def test_fig6_near_resonance_beat_and_large_deflection(figures_dir):
    """ε = 15 rad/s is 2.5 % below ω_1: mode 1's disturbance part beats with envelope up to
    p_1 γ ε² (ω_1 + ε)/(ω_1 (ω_1² − ε²)) = p_1 γ ε²/(ω_1 (ω_1 − ε)), reached at t = π/(ω_1 − ε)."""
    out = figures_dir
    rows = read(out / "fig6_summary.csv")
    t_max = np.pi / (OMEGA[0] - 15.0)
    assert t_max == pytest.approx(8.29, abs=0.01) and t_max < WINDOW
    for forcing in ("corrected", "paper"):
        for gamma in (0.001, 0.003):
            envelope = P[forcing][0] * gamma * 225.0 / (OMEGA[0] * (OMEGA[0] - 15.0))
            for drive in ("a=0.1", "v=0.01"):
                row = next(r for r in rows if r["drive"] == drive and r["forcing"] == forcing
                           and float(r["gamma"]) == gamma and float(r["epsilon"]) == 15.0)
                # the rest (initial values ~1 mm, static 0.7 mm and its overshoot, modes ≥ 2) is a few mm
                assert abs(float(row["peak"]) - envelope) < 3e-3
                assert float(row["peak_fraction_of_length"]) > 0.03  # past linear theory's comfort
    summary = json.loads((out / "summary.json").read_text())
    assert summary["eps15_detuning_fraction"] == pytest.approx(15.0 / OMEGA[0] - 1.0, rel=1e-6)
    assert any("eps=15" in w for w in summary["large_deflection_warnings"])


def test_fig5_bands_and_paper_eq30_against_closed_forms(figures_dir):
    rows = read(figures_dir / "fig5_sigma_gamma.csv")
    allowable = 0.01
    for row in rows:
        n, forcing, gamma = int(row["mode"]) - 1, row["forcing"], float(row["gamma"])
        p, w = abs(P[forcing][n]), OMEGA[n]
        assert float(row["omega"]) == pytest.approx(w, rel=1e-9)
        # Eq. 30 as printed in SI: ¼ (m_n/ρA) ω_n γ with m_n/ρA = ∫φ_n^paper dx = 2/β_n.
        assert float(row["paper_eq30_half_width"]) == pytest.approx(0.25 * (2 * LENGTH / BETA_L[n]) * w * gamma,
                                                                    rel=1e-9, abs=1e-15)
        assert float(row["band_half_width_approx"]) == pytest.approx(p * w * gamma / (2 * allowable),
                                                                     rel=1e-7, abs=1e-12)
        if gamma == 0:
            continue
        for edge in ("band_lower_detuning", "band_upper_detuning"):
            sigma = float(row[edge])
            if np.isinf(sigma):
                assert p * gamma >= allowable
                continue
            eps = w + sigma
            amplitude = p * gamma * eps**2 / abs(w**2 - eps**2)
            assert amplitude == pytest.approx(allowable, rel=1e-6)


COMMITTED = Path(__file__).resolve().parents[2] / "figures"


def assert_matches_committed(fresh_path: Path) -> None:
    """A freshly generated CSV has the committed one's columns, rows and text fields exactly and its
    numbers to 1e-9 relative (1e-12 absolute): a stale commit or a formatting change fails, the
    last bits of libm and BLAS results, which differ between CPUs, do not (seen: 1.6708978101508694
    against 1.6708978101508696, and a Floquet exponent 0.004201432350847765 against ...0828217,
    ln|λ|/T of a multiplier next to 1 after a thousand matrix products)."""
    fresh, committed = read(fresh_path), read(COMMITTED / fresh_path.name)
    stale = "figures/ is stale or not reproducible: run `make figures`"
    assert len(fresh) == len(committed) and fresh[0].keys() == committed[0].keys(), stale
    for new_row, old_row in zip(fresh, committed, strict=True):
        for column, value in old_row.items():
            try:
                number = float(value)
            except ValueError:
                assert new_row[column] == value, (stale, column)
                continue
            assert float(new_row[column]) == pytest.approx(number, rel=1e-9, abs=1e-12, nan_ok=True), (stale, column)


def test_committed_fig5_csv_regenerates_and_pngs_carry_no_metadata(figures_dir, tmp_path):
    """`make figures` regenerates the committed outputs: Fig. 5's CSV from the fixture's fresh run
    matches figures/fig5_sigma_gamma.csv (``assert_matches_committed``: a stale commit, a time stamp
    or a formatting change fails here), and figure5 run again in this process writes the same CSV and PNG bytes. The PNGs hold no text or
    time chunk (no date, no version)."""
    from ftrm_ros.model.modes import build_modal_model
    from ftrm_ros.model.params import BeamParams, ModelParams
    from ftrm_ros.paper import figures

    name = "fig5_sigma_gamma.csv"
    assert_matches_committed(figures_dir / name)
    models = {f: build_modal_model(BeamParams(), ModelParams(forcing=f)) for f in figures.FORCINGS}

    class Bar:
        def update(self, n):
            pass

    figures.figure5(figures.Context(tmp_path, figures.FORCINGS, models, Bar(), "serial"))
    for produced in (name, "fig5_sigma_gamma.png"):
        assert (tmp_path / produced).read_bytes() == (figures_dir / produced).read_bytes(), produced
    for png in sorted(figures_dir.glob("*.png")):
        data = png.read_bytes()
        chunks, at = [], 8
        while at < len(data):
            length = int.from_bytes(data[at:at + 4], "big")
            chunks.append(data[at + 4:at + 8].decode("ascii"))
            at += 12 + length
        assert chunks[0] == "IHDR" and chunks[-1] == "IEND", (png.name, chunks)
        assert not {"tEXt", "iTXt", "zTXt", "tIME"} & set(chunks), (png.name, chunks)
    summary = json.loads((figures_dir / "summary.json").read_text())
    assert not {"run_time_seconds", "seconds_per_figure"} & set(summary)  # no wall-clock times


# --------------------------------------------------------------------------------------------
# Fig. 8: the Ince–Strutt chart of an axial ripple (ftrm_ros/paper/parametric.py, docs/axial.md)
# --------------------------------------------------------------------------------------------

def mode1_geometric_tip():
    """Ĝ_11 = ∫(L − x) φ_1′² dx / ∫φ_1² dx [1/m] (Eq. A2/A3 without tip mass, ρA cancels), by quadrature."""
    k = BETA_L[0] / LENGTH
    r = (np.sinh(BETA_L[0]) - np.sin(BETA_L[0])) / (np.cosh(BETA_L[0]) + np.cos(BETA_L[0]))

    def phi(x):
        return np.cosh(k * x) - np.cos(k * x) - r * (np.sinh(k * x) - np.sin(k * x))

    def slope(x):
        return k * (np.sinh(k * x) + np.sin(k * x) - r * (np.cosh(k * x) - np.cos(k * x)))

    opts = dict(epsabs=0.0, epsrel=1e-13, limit=200)
    return (quad(lambda x: (LENGTH - x) * slope(x) ** 2, 0, LENGTH, **opts)[0]
            / quad(lambda x: phi(x) ** 2, 0, LENGTH, **opts)[0])


def fig8_row(rows, excitation, mean, modes, order, gamma):
    found = [r for r in rows if r["excitation"] == excitation and float(r["mean_acceleration"]) == mean
             and (int(r["mode_m"]), int(r["mode_n"]), int(r["order"])) == (*modes, order)
             and float(r["gamma"]) == gamma]
    assert len(found) == 1, (excitation, mean, modes, order, gamma, len(found))
    return {k: (v if k == "excitation" else float(v)) for k, v in found[0].items()}


def test_fig8_principal_tongue_against_the_single_mode_mathieu_theory(figures_dir):
    """η̈ + (ω² + γε² ĝ cos εt) η = 0 with τ = εt/2 is Mathieu's y'' + (a − 2q cos 2τ) y = 0 with
    a = 4ω²/ε², q = −2γĝ. Its first tongue is 1 − |q| ≲ a ≲ 1 + |q| to first order, i.e.
    ε = 2ω/√(1 ± q): half-width ωq = γ(2ω)²ĝ/(2ω), and μ ≈ qε/4 = γĝω at the center."""
    rows = read(figures_dir / "fig8_ince_strutt.csv")
    g11 = mode1_geometric_tip()
    assert g11 == pytest.approx(2.7320, abs=1e-4)  # docs/axial.md
    w = OMEGA[0]
    for gamma in (1e-4, 1e-3):
        row = fig8_row(rows, "axial", 0.0, (1, 1), 1, gamma)
        q = 2.0 * gamma * g11
        half = w * q
        assert row["center"] == pytest.approx(2 * w, rel=1e-9)
        tolerance = (1e-3 if gamma == 1e-4 else 1e-2) * half  # the next order is q/8 of the half-width
        assert abs(row["lower"] - 2 * w / np.sqrt(1 + q)) <= tolerance
        assert abs(row["upper"] - 2 * w / np.sqrt(1 - q)) <= tolerance
        assert row["exponent_center"] == pytest.approx(gamma * g11 * w, rel=1e-3)
    # The second-order tongue at ω_1 is narrower by orders of magnitude (its width grows like γ²).
    second = fig8_row(rows, "axial", 0.0, (1, 1), 2, 1e-3)
    first = fig8_row(rows, "axial", 0.0, (1, 1), 1, 1e-3)
    assert second["lower"] < w < second["upper"]
    assert second["upper"] - second["lower"] < 1e-3 * (first["upper"] - first["lower"])


def test_fig8_hanging_tongue_is_centred_on_twice_the_fe_loaded_frequency(figures_dir):
    """Hanging (a0 = +g) the principal tongue opens at 2Ω_1(+g), Ω_1(+g) from the independent
    finite-element oracle; its midpoint sits 2Ω·7q²/16 above (Mathieu a_1, b_1 = 1 ± q − q²/8).

    The chart has 5 modes. The full FE (64 elements) gives Ω_1(+g) = 16.2264278, 4e-6 rad/s
    (2.5e-7) below the 5-mode value; the FE projected on its own 5 lowest modes gives the 5-mode
    value to 1e-8 rad/s, and that is the number the midpoint is held to."""
    from ftrm_ros.validation import fe_axial

    fe = fe_axial.assemble_axial(LENGTH, WIDTH, THICKNESS, E, RHO, 64)
    full = fe_axial.static_frequencies(fe, 9.81, 1)[0]
    five = fe_axial.reduce_to_modes(fe, 5).frequencies(9.81)[0]
    assert full == pytest.approx(16.2264, abs=1e-4)
    rows = read(figures_dir / "fig8_ince_strutt.csv")
    q = 2.0 * 1e-4 * mode1_geometric_tip()
    hanging = fig8_row(rows, "axial", 9.81, (1, 1), 1, 1e-4)
    half = 0.5 * (hanging["upper"] - hanging["lower"])
    assert hanging["center"] == pytest.approx(2 * full, rel=5e-7)  # the 5-mode truncation
    assert hanging["center"] == pytest.approx(2 * five, rel=1e-8)
    middle = 0.5 * (hanging["upper"] + hanging["lower"])
    assert abs(middle - 2 * five * (1 + 7 * q**2 / 16)) <= 1e-3 * half
    assert half == pytest.approx(five * q, rel=0.01)  # Ĝ of the loaded mode differs by < 1 %
    for gamma in (1e-4, 1e-3, 3e-3):  # the two principal tongues never overlap up to γ = 3 mm
        flat = fig8_row(rows, "axial", 0.0, (1, 1), 1, gamma)
        assert flat["upper"] < fig8_row(rows, "axial", 9.81, (1, 1), 1, gamma)["lower"]


def test_fig8_transverse_bands_are_the_closed_form_resonance_bands(figures_dir):
    """Transverse ripple: W_n = |p_n|γε²/|ω_n² − ε²| = W* at ε = ω_n √(W*/(W* ± |p_n|γ)), centred on ω_n."""
    rows = read(figures_dir / "fig8_ince_strutt.csv")
    allowable = 0.005
    checked = 0
    for n in range(5):
        for gamma in (0.001, 0.003):
            row = fig8_row(rows, "transverse", 0.0, (n + 1, n + 1), 1, gamma)
            p = abs(P_CORRECTED[n])
            assert row["center"] == pytest.approx(OMEGA[n], rel=1e-9)
            assert row["allowable_amplitude"] == allowable and row["exponent_center"] == 0.0
            assert row["lower"] == pytest.approx(OMEGA[n] * np.sqrt(allowable / (allowable + p * gamma)), rel=1e-7)
            if p * gamma < allowable:
                assert row["upper"] == pytest.approx(OMEGA[n] * np.sqrt(allowable / (allowable - p * gamma)),
                                                     rel=1e-7)
            else:
                assert row["upper"] == np.inf
            checked += 1
    assert checked == 10


@pytest.mark.timeout(240)
def test_committed_fig8_csv_regenerates(figures_dir, figures_serial_run):
    """figures/fig8_ince_strutt.csv matches the fixture's fresh run (``assert_matches_committed``), and
    parametric.figure8 run again in one process (``figures --serial``, conftest.figures_serial_run,
    also what test_tools_cli.py checks; the fixture used worker processes) writes the same CSV
    and PNG bytes."""
    name = "fig8_ince_strutt.csv"
    assert_matches_committed(figures_dir / name)
    assert figures_serial_run.returncode == 0, figures_serial_run.stderr
    for produced in (name, "fig8_ince_strutt.png"):
        assert (figures_serial_run.out / produced).read_bytes() == (figures_dir / produced).read_bytes(), produced
