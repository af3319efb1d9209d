"""Physics-core benchmark: the exact modal stepper against its targets and against solve_ivp.

What it measures (the project's issue): "one 10 s run at dt = 1 ms with 5 modes, and a sweep of
10,000 (ε, γ) cases of the same run. Targets on one core of this 2-core machine: a single run
≥ 10⁴× faster than real time, the sweep in ≤ 10 s, peak memory of the sweep ≤ 2 GB (chunk it).
Compare in the same run against scipy.integrate.solve_ivp (RK45, rtol 1e-9) on the same modal
ODE and print the speed ratio and the accuracy of both against the closed form."

1. Single run, the paper case (a = 0.1 m/s², γ = 1 mm, ε = 15 rad/s, w(L,0) = −1 mm,
   ẇ(L,0) = +1 mm/s in mode 1), undamped and ζ = 0.01, 10 s at dt = 1 ms, 5 modes:
   - set-up time (build_modal_model + ModalStepper), cold (first call) and warm (median);
   - ``ModalStepper.run`` (the batch path, a blocked scan, with and without η̇), median (and
     best) of 50 runs, beside the per-mode complex ``lfilter`` path it replaced (the fallback for
     heavily damped modes) timed in the same run,
     model, stepper and inputs built outside the timed region; real-time factor = 10 s / median;
     minor page faults per run (freed work arrays that glibc hands back to the kernel and the next
     run faults in again: a large, history-dependent share of a run on this VM);
   - the one-step path the real-time node uses: a Python loop of 10,000 ``ModalStepper.step``
     calls, µs per step;
   - solve_ivp (RK45, rtol 1e-9, atol 1e-12) on the same 5-mode ODE, median of 3; the max tip
     error of both methods against the closed form (``mode_response`` summed over the modes),
     and the speed ratio.
1b. Scaling: ``ModalStepper.run`` against one complex ``lfilter`` per mode (the path it replaced)
   for 5, 10 and 20 modes × 10⁵ steps and 20 modes × 10⁶ steps (dt = 0.1 ms), best of 5.
2. Sweep of 100 × 100 (ε, γ) cases (ε over 0–300 rad/s, γ over 0.1–5 mm), each the same 10 s
   run, summarised to peak |w(L)| and RMS w(L) (no trajectory is kept). The harmonic part of each
   case is run through the same exact discretisation as ``ModalStepper.run`` (same Φ, same
   first-order-hold gains, harmonic gains H(ε) from a batched ``expm`` of the same augmented
   matrix as ``stepper.harmonic_gains``), as one ``lfilter`` per mode over a (cases × time) chunk;
   the part common to all cases (a, initial state) is one ``simulate`` run added by superposition.
   - "direct": every case filtered (works for any list of (ε, γ) pairs);
   - "γ-superposition": the response is exactly linear in γ, so only one unit-γ response per
     distinct ε is filtered and w = w_base + γ u_ε (works whenever cases share ε, as on a grid).
   A handful of cases are validated against ``simulate`` (whole trajectory, peak and RMS).
   Wall time, CPU time (one process, BLAS threads pinned to 1), peak RSS, chunk size.

Run from the repository root:
    export AMENT_PREFIX_PATH=$PWD/.venv
    .venv/bin/python bench/bench_core.py [--quick] [--json out.json] [--chunk 64] [--malloc-tune]
BLAS/OpenMP thread counts default to 1 (one core); OPENBLAS_CORETYPE is left as found. The machine
is shared: the load average is printed, and the best of the repeats beside the median.
"""
from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.linalg import expm  # noqa: E402
from scipy.signal import lfilter  # noqa: E402

from ftrm_ros.model.closed_form import mode_response  # noqa: E402
from ftrm_ros.model.modes import build_modal_model  # noqa: E402
from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion  # noqa: E402
from ftrm_ros.model.params import BeamParams, Damping, ModelParams  # noqa: E402
from ftrm_ros.model.simulate import InitialConditions, simulate, time_grid  # noqa: E402
from ftrm_ros.model.stepper import ModalStepper  # noqa: E402

# The paper case (docs/model.md "The system").
ACCELERATION = 0.1        # m/s²
AMPLITUDE = 1e-3          # γ [m]
FREQUENCY = 15.0          # ε [rad/s]
DURATION = 10.0           # s
DT = 1e-3                 # s
NUM_MODES = 5
ZETAS = (0.0, 0.01)
# The sweep grid.
SWEEP_FREQUENCIES = (0.0, 300.0)     # rad/s
SWEEP_AMPLITUDES = (1e-4, 5e-3)      # m
# Targets of the issue.
TARGET_RTF = 1e4
TARGET_SWEEP_S = 10.0
TARGET_SWEEP_BYTES = 2 * 1024**3
#: Length of the angle-addition blocks of the sweep's sin/cos (see ``SweepKernel``).
TRIG_BLOCK = 128


#: CPU seconds of the last ``median_time`` calls (wall time is what the targets are about, but on a
#: shared machine the CPU time shows what one core needs).
LAST_CPU_TIMES: list[float] = []


def median_time(fn, repeat: int) -> tuple[float, list[float]]:
    times, cpu = [], []
    for _ in range(repeat):
        start, start_cpu = time.perf_counter(), time.process_time()
        fn()
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    LAST_CPU_TIMES[:] = cpu
    return float(np.median(times)), times


def minor_faults() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_minflt


def tune_malloc() -> bool:
    """Raise glibc's mmap and trim thresholds so freed work arrays are reused, not re-faulted."""
    import ctypes
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:  # pragma: no cover - not glibc
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3
    return bool(libc.mallopt(m_mmap_threshold, 256 * 2**20)) and bool(libc.mallopt(m_trim_threshold, 2**31 - 1))


def max_rss_bytes() -> int:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024  # Linux: kB


def paper_model(zeta: float):
    return build_modal_model(BeamParams(), ModelParams(num_modes=NUM_MODES, damping=Damping(zeta)))


def paper_motion(amplitude: float = AMPLITUDE, frequency: float = FREQUENCY) -> StageMotion:
    return StageMotion(ConstantAcceleration(ACCELERATION), HarmonicDisturbance(amplitude, frequency))


def closed_form_tip(model, t, x0, amplitude=AMPLITUDE, frequency=FREQUENCY) -> np.ndarray:
    """w(L,t) = Σ_n η_n from ``mode_response`` (the oracle)."""
    return sum(mode_response(model.omega[i], model.zeta[i], model.tip_participation[i], t,
                             acceleration=ACCELERATION, amplitude=amplitude, frequency=frequency,
                             eta0=x0[i, 0], eta_dot0=x0[i, 1]) for i in range(model.num_modes))


# --------------------------------------------------------------------------------------------
# 1. Single run
# --------------------------------------------------------------------------------------------

def per_mode_filter(stepper, x0, t, acc_start, acc_end):
    """The batch path before the blocked scan (still its fallback for heavily damped modes): one
    complex first-order ``lfilter`` per mode, on every mode; (η, η̇) like ``ModalStepper.run``."""
    n = stepper.num_modes
    eta, eta_dot = np.empty((n, t.size)), np.empty((n, t.size))
    eta[:, 0], eta_dot[:, 0] = x0[:, 0], x0[:, 1]
    stepper._run_complex(np.arange(n), x0, stepper._input_basis(t, acc_start, acc_end), eta, eta_dot, lfilter)
    return eta, eta_dot


def bench_single(zeta: float, repeat: int, step_repeat: int, ivp_repeat: int) -> dict:
    harmonics = paper_motion().harmonics
    # Set-up: model + stepper. The first call in the process is cold (Gauss nodes, imports).
    setup_times = []
    for _ in range(max(5, repeat // 2)):
        start = time.perf_counter()
        model = paper_model(zeta)
        stepper = ModalStepper(model.omega, model.zeta, model.tip_participation, DT, harmonics)
        setup_times.append(time.perf_counter() - start)
    motion = paper_motion()
    t = time_grid(DURATION, stepper.dt)
    _, _, acc_start = motion.profile.evaluate(t, "right")
    _, _, acc_end = motion.profile.evaluate(t, "left")
    x0 = InitialConditions().modal_state(model)

    def batch():
        return stepper.run(x0, t, acc_start, profile_acc_end=acc_end)

    def batch_eta_only():
        return stepper.run(x0, t, acc_start, velocity=False, profile_acc_end=acc_end)

    batch()  # warm-up
    faults0 = minor_faults()
    run_median, run_times = median_time(batch, repeat)
    run_cpu_median = float(np.median(LAST_CPU_TIMES))
    run_faults = (minor_faults() - faults0) / repeat
    run_eta_median, run_eta_times = median_time(batch_eta_only, repeat)

    # The previous batch path, kept as the fallback for heavily damped modes: one complex
    # first-order lfilter per mode (same numbers; timed here in the same run for the ratio).
    def filtered():
        return per_mode_filter(stepper, x0, t, acc_start, acc_end)

    filtered()
    filter_median, _ = median_time(filtered, repeat)
    filter_eta, filter_eta_dot = filtered()
    eta, eta_dot = batch()
    tip = eta.sum(axis=0)
    same_as_simulate = float(np.abs(simulate(motion, DURATION, DT, modal_model=model).tip_deflection - tip).max())

    # The one-step path: what the real-time node calls, once per tick.
    nstep = 10_000

    def loop():
        x = x0.copy()
        for k in range(nstep):
            x = stepper.step(x, t[k], acc_start[k], acc_end[k + 1])
        return x

    step_median, _ = median_time(loop, step_repeat)
    x_loop = loop()
    # Relative to the largest |η| and |η̇| of the run.
    step_vs_batch = float(max(np.abs(x_loop[:, 0] - eta[:, nstep]).max() / np.abs(eta).max(),
                              np.abs(x_loop[:, 1] - eta_dot[:, nstep]).max() / np.abs(eta_dot).max()))
    scan_vs_filter = float(max(np.abs(filter_eta - eta).max() / np.abs(eta).max(),
                               np.abs(filter_eta_dot - eta_dot).max() / np.abs(eta_dot).max()))

    # Oracle and the generic integrator on the same 5-mode ODE.
    ref = closed_form_tip(model, t, x0)
    omega, zeta_n, p = model.omega, model.zeta, model.tip_participation
    n = model.num_modes
    g_eps2 = AMPLITUDE * FREQUENCY**2

    def rhs(time_, y):
        acc = ACCELERATION - g_eps2 * np.sin(FREQUENCY * time_)
        return np.concatenate([y[n:], -2.0 * zeta_n * omega * y[n:] - omega**2 * y[:n] - p * acc])

    y0 = np.concatenate([x0[:, 0], x0[:, 1]])
    sols = []

    def ivp():
        sol = solve_ivp(rhs, (t[0], t[-1]), y0, method="RK45", rtol=1e-9, atol=1e-12, t_eval=t)
        sols.append(sol)
        return sol

    ivp_median, _ = median_time(ivp, ivp_repeat)
    ivp_cpu_median = float(np.median(LAST_CPU_TIMES))
    sol = sols[-1]
    if not sol.success:  # pragma: no cover
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    ivp_tip = sol.y[:n].sum(axis=0)
    scale = float(np.abs(ref).max())
    return {
        "zeta": zeta,
        "nsteps": int(t.size - 1),
        "setup_cold_s": setup_times[0],
        "setup_warm_s": float(np.median(setup_times[1:])),
        "run_median_s": run_median,
        "run_min_s": float(min(run_times)),
        "run_repeats": repeat,
        "rtf": DURATION / run_median,
        "rtf_best": DURATION / min(run_times),
        "run_cpu_median_s": run_cpu_median,
        "rtf_cpu": DURATION / run_cpu_median,
        "run_minor_faults": run_faults,
        "filter_median_s": filter_median,
        "rtf_filter": DURATION / filter_median,
        "speed_ratio_filter_over_run": filter_median / run_median,
        "scan_vs_filter_max_diff": scan_vs_filter,
        "run_eta_only_median_s": run_eta_median,
        "run_eta_only_min_s": float(min(run_eta_times)),
        "rtf_eta_only": DURATION / run_eta_median,
        "step_us": step_median / nstep * 1e6,
        "step_rtf": (nstep * DT) / step_median,
        "step_vs_batch_max_diff": step_vs_batch,
        "run_vs_simulate_max_diff_m": same_as_simulate,
        "tip_peak_m": scale,
        "stepper_err_m": float(np.abs(tip - ref).max()),
        "stepper_err_rel": float(np.abs(tip - ref).max()) / scale,
        "ivp_median_s": ivp_median,
        "ivp_repeats": ivp_repeat,
        "ivp_cpu_median_s": ivp_cpu_median,
        "speed_ratio_cpu": ivp_cpu_median / run_cpu_median,
        "ivp_nfev": int(sol.nfev),
        "ivp_err_m": float(np.abs(ivp_tip - ref).max()),
        "ivp_err_rel": float(np.abs(ivp_tip - ref).max()) / scale,
        "speed_ratio_ivp_over_run": ivp_median / run_median,
    }


# --------------------------------------------------------------------------------------------
# 2. Sweep
# --------------------------------------------------------------------------------------------

def harmonic_unit_gains(omega, zeta, participation, frequencies, dt) -> np.ndarray:
    """H (num_modes, U, 2, 2) for γ = 1 and each ε of ``frequencies`` (U,).

    The same augmented 4×4 system and balanced scaling as ``stepper.harmonic_gains``, as one
    batched ``expm`` (bit-identical to the per-matrix calls where checked). H is linear in γ (the
    coupling block is off the block diagonal), so a case's gain is γ·H(ε). ε = 0 gives H = 0, as
    in the stepper.
    """
    n, u = omega.size, frequencies.size
    om, ze, p = omega[:, None], zeta[:, None], participation[:, None]
    aug = np.zeros((n, u, 4, 4))
    aug[:, :, 0, 1] = om
    aug[:, :, 1, 0] = -om
    aug[:, :, 1, 1] = -2.0 * ze * om
    aug[:, :, 1, 2] = p * frequencies[None, :] ** 2 / om
    aug[:, :, 2, 3] = frequencies[None, :]
    aug[:, :, 3, 2] = -frequencies[None, :]
    gains = expm(aug * dt)[..., :2, 2:].copy()
    gains[..., 1, :] *= om[:, :, None]
    return gains


class SweepKernel:
    """The tip deflection of many (ε, γ) cases of one model on one grid, chunk by chunk.

    Per mode the exact step is x_{k+1} = Φ x_k + g0 s̈0_k + g1 s̈0_{k+1} + γ H(ε) (sin θ_k, cos θ_k),
    θ_k = ε t_k (``ModalStepper``). Its η row is the IIR filter y_k + a1 y_{k−1} + a2 y_{k−2} = e_k
    (``ModalStepper.run``); for the harmonic part from rest e_k = f0_{k−1} − Φ11 f0_{k−2} + Φ01 f1_{k−2},
    which with θ_{k−2} = θ_{k−1} − ε dt is P sin θ_{k−1} + Q cos θ_{k−1} for two numbers P, Q per
    (mode, case). The sin/cos are formed by angle addition on blocks of ``TRIG_BLOCK`` steps
    (θ = ε t_block + ε j dt), so e of a whole chunk is one batched (nb×2)(2×B) product per mode,
    no N-long transcendental call at all; then one ``lfilter`` per mode over (cases × time).
    The case-independent part (the profile s̈0 and the initial state) is one run on the batch path,
    added by superposition.
    """

    def __init__(self, model, t: np.ndarray, base_tip: np.ndarray | None):
        self.model = model
        self.t = t
        self.dt = float(t[1] - t[0])
        self.nsteps = t.size
        stepper = ModalStepper(model.omega, model.zeta, model.tip_participation, self.dt)
        phi = stepper.transition
        self.phi = phi
        self.den = np.stack([np.ones(model.num_modes), -(phi[:, 0, 0] + phi[:, 1, 1]),
                             phi[:, 0, 0] * phi[:, 1, 1] - phi[:, 0, 1] * phi[:, 1, 0]], axis=1)
        self.base_tip = base_tip
        length = self.nsteps - 2                           # e_k for k = 2 … N−1
        self.block = min(TRIG_BLOCK, max(length, 1))
        self.nblocks = -(-length // self.block)
        # θ_{k−1} for k = 2 + bB + j is ε (t_{1+bB} + j dt).
        self.block_start_index = 1 + self.block * np.arange(self.nblocks)
        self.block_offset = np.arange(self.block) * self.dt

    def gains(self, frequencies: np.ndarray) -> np.ndarray:
        return harmonic_unit_gains(self.model.omega, self.model.zeta, self.model.tip_participation,
                                   frequencies, self.dt)

    def tip(self, frequencies: np.ndarray, amplitudes: np.ndarray, unit_gains: np.ndarray,
            out: np.ndarray | None = None) -> np.ndarray:
        """w(L, t) of each case, shape (cases, N); ``unit_gains`` (n, cases, 2, 2) = H(ε_c) at γ = 1."""
        c = frequencies.size
        n_all, length, nb, bl = self.nsteps, self.nsteps - 2, self.nblocks, self.block
        w = np.empty((c, n_all)) if out is None else out[:c]
        if self.base_tip is None:
            w[:] = 0.0
        else:
            w[:] = self.base_tip[None, :]
        eps = frequencies[:, None]
        start = eps * (self.block_start_index * self.dt)[None, :]          # (c, nb)
        offset = eps * self.block_offset[None, :]                          # (c, B)
        sin_a, cos_a = np.sin(start), np.cos(start)
        # (cos εjdt, sin εjdt) stacked for the batched product: (c, 2, B).
        rot = np.stack([np.cos(offset), np.sin(offset)], axis=1)
        delta = frequencies * self.dt
        cd, sd = np.cos(delta), np.sin(delta)
        theta0 = frequencies * self.t[0]
        s0, c0 = np.sin(theta0), np.cos(theta0)
        uv = np.empty((c, nb, 2))
        e = np.empty((c, nb, bl))
        for i in range(self.model.num_modes):
            h = unit_gains[i] * amplitudes[:, None, None]                  # (c, 2, 2): rows η, η̇
            phi = self.phi[i]
            # f0_k = h00 s_k + h01 c_k, f1_k = h10 s_k + h11 c_k;
            # e_k = f0_{k−1} + A s_{k−2} + B c_{k−2}, A = Φ01 h10 − Φ11 h00, B = Φ01 h11 − Φ11 h01.
            coef_a = phi[0, 1] * h[:, 1, 0] - phi[1, 1] * h[:, 0, 0]
            coef_b = phi[0, 1] * h[:, 1, 1] - phi[1, 1] * h[:, 0, 1]
            p_ = h[:, 0, 0] + coef_a * cd + coef_b * sd
            q_ = h[:, 0, 1] - coef_a * sd + coef_b * cd
            # P sin(α+β) + Q cos(α+β) = (P sin α + Q cos α) cos β + (P cos α − Q sin α) sin β.
            uv[:, :, 0] = p_[:, None] * sin_a + q_[:, None] * cos_a
            uv[:, :, 1] = p_[:, None] * cos_a - q_[:, None] * sin_a
            np.matmul(uv, rot, out=e)
            # From rest: y_0 = 0, y_1 = f0_0; the filter state after them.
            y1 = h[:, 0, 0] * s0 + h[:, 0, 1] * c0
            zi = np.stack([-self.den[i, 1] * y1, -self.den[i, 2] * y1], axis=1)
            y, _ = lfilter([1.0], self.den[i], e.reshape(c, nb * bl), axis=-1, zi=zi)
            w[:, 1] += y1
            w[:, 2:] += y[:, :length]
        return w


def summarise(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Peak |w| and RMS w over time, per row."""
    peak = np.maximum(w.max(axis=1), -w.min(axis=1))
    rms = np.sqrt(np.einsum("ij,ij->i", w, w) / w.shape[1])
    return peak, rms


def sweep_cases(n_eps: int, n_gamma: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    eps_grid = np.linspace(*SWEEP_FREQUENCIES, n_eps)
    gamma_grid = np.linspace(*SWEEP_AMPLITUDES, n_gamma)
    eps, gamma = np.meshgrid(eps_grid, gamma_grid, indexing="ij")
    return eps.ravel(), gamma.ravel(), eps_grid, gamma_grid


def run_sweep_direct(model, t, eps, gamma, chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """Every case filtered: works for any list of (ε, γ) pairs."""
    base = simulate(StageMotion(ConstantAcceleration(ACCELERATION)), DURATION, DT, modal_model=model).tip_deflection
    kernel = SweepKernel(model, t, base)
    unique_eps, inverse = np.unique(eps, return_inverse=True)
    unit = kernel.gains(unique_eps)                                       # (n, U, 2, 2)
    peak = np.empty(eps.size)
    rms = np.empty(eps.size)
    buffer = np.empty((chunk, t.size))
    for lo in range(0, eps.size, chunk):
        hi = min(lo + chunk, eps.size)
        w = kernel.tip(eps[lo:hi], gamma[lo:hi], unit[:, inverse[lo:hi]], out=buffer)
        peak[lo:hi], rms[lo:hi] = summarise(w)
    return peak, rms


def run_sweep_superposed(model, t, eps, gamma, chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """w = w_base + γ u_ε: one unit-γ response per distinct ε, exact by linearity in γ."""
    base = simulate(StageMotion(ConstantAcceleration(ACCELERATION)), DURATION, DT, modal_model=model).tip_deflection
    kernel = SweepKernel(model, t, None)
    unique_eps, inverse = np.unique(eps, return_inverse=True)
    unit_gains = kernel.gains(unique_eps)
    peak = np.empty(eps.size)
    rms = np.empty(eps.size)
    unit_tip = np.empty((chunk, t.size))
    block = np.empty((chunk, t.size))
    order = np.argsort(inverse, kind="stable")
    bounds = np.searchsorted(inverse[order], np.arange(unique_eps.size + 1))
    for lo in range(0, unique_eps.size, chunk):
        hi = min(lo + chunk, unique_eps.size)
        u = kernel.tip(unique_eps[lo:hi], np.ones(hi - lo), unit_gains[:, lo:hi], out=unit_tip)
        for j in range(lo, hi):
            cases = order[bounds[j]:bounds[j + 1]]
            for clo in range(0, cases.size, chunk):
                sel = cases[clo:clo + chunk]
                w = block[:sel.size]
                np.multiply(gamma[sel, None], u[j - lo][None, :], out=w)
                w += base[None, :]
                peak[sel], rms[sel] = summarise(w)
    return peak, rms


def validation_indices(eps, gamma, model) -> list[int]:
    """A handful of cases: ε = 0, nearest ω1, nearest ω3, the largest ε, two others."""
    picks = {int(np.argmin(np.abs(eps - 0.0) + np.abs(gamma - gamma.max()))),
             int(np.argmin(np.abs(eps - model.omega[0]) + np.abs(gamma - gamma.max()))),
             int(np.argmin(np.abs(eps - model.omega[2]) + np.abs(gamma - np.median(gamma)))),
             int(np.argmin(np.abs(eps - eps.max()) + np.abs(gamma - gamma.min()))),
             int(np.argmin(np.abs(eps - FREQUENCY) + np.abs(gamma - AMPLITUDE))),
             eps.size // 3 + 7 if eps.size > 20 else eps.size // 2}
    return sorted(picks)


def validate_sweep(model, t, eps, gamma, peak, rms, indices) -> dict:
    """Sweep kernel vs ``simulate`` on a few cases: whole trajectory, peak and RMS."""
    base = simulate(StageMotion(ConstantAcceleration(ACCELERATION)), DURATION, DT, modal_model=model).tip_deflection
    kernel = SweepKernel(model, t, base)
    sel = np.asarray(indices)
    w = kernel.tip(eps[sel], gamma[sel], kernel.gains(eps[sel]))
    rows = []
    for k, idx in enumerate(sel):
        ref = simulate(paper_motion(float(gamma[idx]), float(eps[idx])), DURATION, DT, modal_model=model,
                       initial=InitialConditions()).tip_deflection
        ref_peak, ref_rms = summarise(ref[None, :])
        rows.append({
            "eps": float(eps[idx]), "gamma": float(gamma[idx]), "peak_m": float(ref_peak[0]),
            "traj_max_diff_m": float(np.abs(w[k] - ref).max()),
            "traj_max_diff_rel": float(np.abs(w[k] - ref).max() / ref_peak[0]),
            "peak_rel_diff": float(abs(peak[idx] - ref_peak[0]) / ref_peak[0]),
            "rms_rel_diff": float(abs(rms[idx] - ref_rms[0]) / ref_rms[0]),
        })
    return {"cases": rows,
            "max_traj_diff_m": max(r["traj_max_diff_m"] for r in rows),
            "max_traj_diff_rel": max(r["traj_max_diff_rel"] for r in rows),
            "max_summary_rel_diff": max(max(r["peak_rel_diff"], r["rms_rel_diff"]) for r in rows)}


def chunk_traced_peak(model, t, chunk: int) -> int:
    """tracemalloc peak [bytes] of one chunk of the direct sweep (the working set it adds)."""
    base = np.zeros(t.size)
    kernel = SweepKernel(model, t, base)
    eps = np.linspace(1.0, 300.0, chunk)
    gamma = np.full(chunk, 1e-3)
    unit = kernel.gains(eps)
    tracemalloc.start()
    buffer = np.empty((chunk, t.size))
    summarise(kernel.tip(eps, gamma, unit, out=buffer))
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return int(peak)


def bench_scaling(cases: list[tuple[int, int]], repeat: int) -> list[dict]:
    """``ModalStepper.run`` against one complex ``lfilter`` per mode for more modes and longer runs.

    ζ = 0.01, dt = 0.1 ms (so 20 modes stay scanned), a = 0.1 m/s² plus the paper's harmonic;
    best of ``repeat`` (warm), both in this process, plus the scan's largest relative difference.
    """
    rows = []
    for n, steps in cases:
        model = build_modal_model(BeamParams(), ModelParams(num_modes=n, damping=Damping(0.01)))
        stepper = ModalStepper(model.omega, model.zeta, model.tip_participation, 1e-4, paper_motion().harmonics)
        t = np.arange(steps + 1) * 1e-4
        acc = np.full(t.size, ACCELERATION)
        x0 = InitialConditions().modal_state(model)

        scan = stepper.run(x0, t, acc)
        ref = per_mode_filter(stepper, x0, t, acc, acc)
        scan_s = min(median_time(lambda: stepper.run(x0, t, acc), repeat)[1])
        filter_s = min(median_time(lambda: per_mode_filter(stepper, x0, t, acc, acc), repeat)[1])
        diff = max(float(np.abs(a - b).max() / np.abs(b).max()) for a, b in zip(scan, ref))
        rows.append({"modes": n, "steps": steps, "scan_s": scan_s, "filter_s": filter_s,
                     "speedup": filter_s / scan_s, "max_rel_diff": diff})
        del scan, ref
    return rows


def bench_sweep(zeta: float, n_eps: int, n_gamma: int, chunk: int, check_superposed: bool) -> dict:
    model = paper_model(zeta)
    t = time_grid(DURATION, DT)
    eps, gamma, _, _ = sweep_cases(n_eps, n_gamma)
    rss_before = max_rss_bytes()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    peak, rms = run_sweep_direct(model, t, eps, gamma, chunk)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    rss_after = max_rss_bytes()
    out = {
        "zeta": zeta, "cases": int(eps.size), "grid": [n_eps, n_gamma], "chunk": chunk,
        "samples_per_case": int(t.size),
        "direct_wall_s": wall, "direct_cpu_s": cpu,
        "direct_ns_per_case_sample": wall / (eps.size * t.size) * 1e9,
        "rss_before_bytes": rss_before, "rss_peak_bytes": rss_after,
        "chunk_traced_peak_bytes": chunk_traced_peak(model, t, chunk),
        "peak_max_m": float(peak.max()), "peak_max_at": [float(eps[peak.argmax()]), float(gamma[peak.argmax()])],
        "cases_over_5pct_L": int(np.sum(peak > 0.05 * model.beam.length)),
    }
    if check_superposed:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        peak_s, rms_s = run_sweep_superposed(model, t, eps, gamma, chunk)
        out["superposed_wall_s"] = time.perf_counter() - wall0
        out["superposed_cpu_s"] = time.process_time() - cpu0
        out["superposed_vs_direct_rel"] = float(max(np.abs(peak_s - peak).max() / peak.max(),
                                                    np.abs(rms_s - rms).max() / rms.max()))
    out["validation"] = validate_sweep(model, t, eps, gamma, peak, rms, validation_indices(eps, gamma, model))
    return out


# --------------------------------------------------------------------------------------------
# Report
# --------------------------------------------------------------------------------------------

def ok(flag: bool) -> str:
    return "PASS" if flag else "FAIL"


def fmt_time(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} µs"
    if seconds < 1.0:
        return f"{seconds * 1e3:8.3f} ms"
    return f"{seconds:8.3f} s "


def print_report(result: dict) -> None:
    env = result["environment"]
    print("=" * 96)
    print("ftrm_ros physics-core benchmark" + ("  (--quick: reduced)" if result["quick"] else ""))
    print(f"python {env['python']}  numpy {env['numpy']}  scipy {env['scipy']}  cpus {env['cpus']}  "
          f"BLAS threads {env['OPENBLAS_NUM_THREADS']}  OPENBLAS_CORETYPE={env['OPENBLAS_CORETYPE']}")
    print(f"load average at start {env['loadavg_start']}, at end {env['loadavg_end']} (a shared machine: "
          f"medians include other users' load); malloc tuned: {env['malloc_tuned']}")
    print(f"case: a = {ACCELERATION} m/s², γ = {AMPLITUDE * 1e3:g} mm, ε = {FREQUENCY:g} rad/s, "
          f"w(L,0) = −1 mm, ẇ(L,0) = +1 mm/s (mode 1), {DURATION:g} s at dt = {DT * 1e3:g} ms, {NUM_MODES} modes")
    print("=" * 96)
    print("1. Single run")
    head = f"  {'':44s}" + "".join(f"{'ζ = ' + format(r['zeta'], 'g'):>24s}" for r in result["single"])
    print(head)

    def row(label, key, fmt, target=None):
        cells = "".join(f"{fmt(r[key]):>24s}" for r in result["single"])
        tail = "" if target is None else "   " + "  ".join(ok(target(r[key])) for r in result["single"])
        print(f"  {label:44s}{cells}{tail}")

    row("set-up cold (model + stepper, 1st call)", "setup_cold_s", fmt_time)
    row("set-up warm (median)", "setup_warm_s", fmt_time)
    row("ModalStepper.run (η, η̇), median", "run_median_s", fmt_time)
    row("  real-time factor (target ≥ 1e4)", "rtf", lambda v: f"{v:10.0f}×", lambda v: v >= TARGET_RTF)
    row("  best of the repeats", "run_min_s", fmt_time)
    row("  real-time factor of the best", "rtf_best", lambda v: f"{v:10.0f}×", lambda v: v >= TARGET_RTF)
    row("  CPU time per run, median", "run_cpu_median_s", fmt_time)
    row("  real-time factor on CPU time", "rtf_cpu", lambda v: f"{v:10.0f}×", lambda v: v >= TARGET_RTF)
    row("  minor page faults per run", "run_minor_faults", lambda v: f"{v:10.0f}")
    row("per-mode complex lfilter (previous path)", "filter_median_s", fmt_time)
    row("  real-time factor", "rtf_filter", lambda v: f"{v:10.0f}×")
    row("  speed ratio filter / run (same run)", "speed_ratio_filter_over_run", lambda v: f"{v:10.2f}×")
    row("  max rel diff to run (η, η̇)", "scan_vs_filter_max_diff", lambda v: f"{v:10.1e}")
    row("ModalStepper.run (η only), median", "run_eta_only_median_s", fmt_time)
    row("  real-time factor", "rtf_eta_only", lambda v: f"{v:10.0f}×", lambda v: v >= TARGET_RTF)
    row("ModalStepper.step, Python loop", "step_us", lambda v: f"{v:8.2f} µs/step")
    row("  real-time factor (at dt = 1 ms)", "step_rtf", lambda v: f"{v:10.1f}×")
    row("  one-step vs batch after 10 s, max rel diff", "step_vs_batch_max_diff", lambda v: f"{v:10.1e}")
    row("run vs simulate() tip, max |Δ| [m]", "run_vs_simulate_max_diff_m", lambda v: f"{v:10.1e}")
    row("peak |w(L)| (closed form) [m]", "tip_peak_m", lambda v: f"{v:10.4g}")
    row("stepper  max |w − w_cf| [m]", "stepper_err_m", lambda v: f"{v:10.2e}")
    row("         relative to peak", "stepper_err_rel", lambda v: f"{v:10.2e}")
    row("solve_ivp RK45 rtol 1e-9 atol 1e-12, median", "ivp_median_s", fmt_time)
    row("  function evaluations", "ivp_nfev", lambda v: f"{v:10d}")
    row("  max |w − w_cf| [m]", "ivp_err_m", lambda v: f"{v:10.2e}")
    row("  relative to peak", "ivp_err_rel", lambda v: f"{v:10.2e}")
    row("  CPU time, median", "ivp_cpu_median_s", fmt_time)
    row("speed ratio solve_ivp / run (wall)", "speed_ratio_ivp_over_run", lambda v: f"{v:10.0f}×")
    row("speed ratio solve_ivp / run (CPU)", "speed_ratio_cpu", lambda v: f"{v:10.0f}×")
    print("-" * 96)
    print("1b. Scaling: ModalStepper.run vs one complex lfilter per mode (ζ = 0.01, dt = 0.1 ms, best of the repeats)")
    for r in result.get("scaling", []):
        print(f"  {r['modes']:3d} modes × {r['steps']:>9,d} steps   scan {fmt_time(r['scan_s']):>10s}   "
              f"per-mode filter {fmt_time(r['filter_s']):>10s}   speed-up {r['speedup']:5.2f}×   "
              f"max rel diff {r['max_rel_diff']:.1e}")
    print("-" * 96)
    print("2. Sweep: ε over 0–300 rad/s × γ over 0.1–5 mm, each a 10 s run, summarised to peak & RMS w(L)")
    for s in result["sweep"]:
        print(f"  ζ = {s['zeta']:g}: {s['cases']} cases ({s['grid'][0]} ε × {s['grid'][1]} γ), "
              f"{s['samples_per_case']} samples each, chunk {s['chunk']} cases")
        print(f"    direct (every case filtered)   wall {s['direct_wall_s']:7.3f} s   cpu {s['direct_cpu_s']:7.3f} s   "
              f"{s['direct_ns_per_case_sample']:.2f} ns/(case·sample)   target ≤ {TARGET_SWEEP_S:g} s: "
              f"wall {ok(s['direct_wall_s'] <= TARGET_SWEEP_S * s['cases'] / 10_000)}, "
              f"cpu {ok(s['direct_cpu_s'] <= TARGET_SWEEP_S * s['cases'] / 10_000)}"
              + ("" if s["cases"] == 10_000 else " (scaled to the case count)"))
        if "superposed_wall_s" in s:
            print(f"    γ-superposition (per ε)        wall {s['superposed_wall_s']:7.3f} s   cpu {s['superposed_cpu_s']:7.3f} s   "
                  f"max rel diff to direct {s['superposed_vs_direct_rel']:.1e}")
        print(f"    peak RSS {s['rss_peak_bytes'] / 2**20:8.1f} MiB (before sweep {s['rss_before_bytes'] / 2**20:.1f} MiB; "
              f"one chunk traced {s['chunk_traced_peak_bytes'] / 2**20:.1f} MiB)   target ≤ 2 GiB: "
              f"{ok(s['rss_peak_bytes'] <= TARGET_SWEEP_BYTES)}")
        print(f"    largest peak |w(L)| {s['peak_max_m']:.4g} m at ε = {s['peak_max_at'][0]:.4g} rad/s, "
              f"γ = {s['peak_max_at'][1] * 1e3:.3g} mm; {s['cases_over_5pct_L']} cases exceed 5 % of L "
              "(edge of linear theory, docs/model.md item 6)")
        v = s["validation"]
        print(f"    validation vs simulate(), {len(v['cases'])} cases: max |Δw| {v['max_traj_diff_m']:.2e} m "
              f"({v['max_traj_diff_rel']:.1e} of peak), peak/RMS max rel diff {v['max_summary_rel_diff']:.1e}")
        for c in v["cases"]:
            print(f"      ε = {c['eps']:8.3f} rad/s  γ = {c['gamma'] * 1e3:6.3f} mm  peak {c['peak_m']:10.4g} m  "
                  f"|Δw| {c['traj_max_diff_m']:.1e} m  Δpeak {c['peak_rel_diff']:.1e}  ΔRMS {c['rms_rel_diff']:.1e}")
    print("=" * 96)
    print(f"total benchmark time {result['total_s']:.1f} s")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--quick", action="store_true", help="reduced run (small sweep, fewer repetitions)")
    parser.add_argument("--json", metavar="PATH", help="also write the results as JSON to PATH")
    parser.add_argument("--chunk", type=int, default=64, help="cases per chunk of the sweep (default 64)")
    parser.add_argument("--sweep-zeta", type=float, nargs="+", default=list(ZETAS),
                        help="damping ratios to sweep (default: 0 0.01)")
    parser.add_argument("--no-superposed", action="store_true", help="skip the γ-superposition sweep")
    parser.add_argument("--malloc-tune", action="store_true",
                        help="raise glibc's mmap/trim thresholds first (no page-fault churn from freed arrays)")
    args = parser.parse_args(argv)
    if args.chunk < 1:
        parser.error("--chunk must be >= 1")

    start = time.perf_counter()
    tuned = tune_malloc() if args.malloc_tune else False
    loadavg_start = [round(x, 2) for x in os.getloadavg()]
    quick = args.quick
    repeat, step_repeat, ivp_repeat = (20, 1, 1) if quick else (50, 3, 3)
    n_eps, n_gamma = (25, 20) if quick else (100, 100)
    result = {
        "quick": quick,
        "environment": {
            "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
            "cpus": os.cpu_count(), "machine": platform.machine(),
            "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS"),
            "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
            "loadavg_start": loadavg_start, "malloc_tuned": tuned,
        },
        "targets": {"rtf": TARGET_RTF, "sweep_s": TARGET_SWEEP_S, "sweep_bytes": TARGET_SWEEP_BYTES},
        "single": [], "sweep": [],
    }
    for zeta in ZETAS:
        print(f"single run, ζ = {zeta:g} …", file=sys.stderr, flush=True)
        result["single"].append(bench_single(zeta, repeat, step_repeat, ivp_repeat))
    for zeta in args.sweep_zeta:
        print(f"sweep, ζ = {zeta:g} …", file=sys.stderr, flush=True)
        result["sweep"].append(bench_sweep(zeta, n_eps, n_gamma, args.chunk, not args.no_superposed))
    # After the sweeps, whose peak-RSS figure is the process's maximum (these runs hold ~1 GB).
    print("scaling …", file=sys.stderr, flush=True)
    scaling_cases = [(5, 100_000), (10, 100_000), (20, 100_000)] + ([] if quick else [(20, 1_000_000)])
    result["scaling"] = bench_scaling(scaling_cases, 3 if quick else 5)
    result["total_s"] = time.perf_counter() - start
    result["environment"]["loadavg_end"] = [round(x, 2) for x in os.getloadavg()]
    print_report(result)
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(result, fh, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
