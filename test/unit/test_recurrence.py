"""ftrm_ros.model.recurrence: the compiled step recurrence of the axially loaded arm, against the
same recurrence in plain Python floats (to the bit: the same sums in the same order) and numpy's
matrix products (to rounding); the modes' complex recurrence against ``scipy.signal.lfilter`` (to
the byte, signed zeros included) and the closed form of a geometric sum; cut into blocks both give
the same bits; bad shapes are refused."""
import numpy as np
import pytest
from scipy.signal import lfilter

from ftrm_ros.model.recurrence import modal_recur, recur


def case(size=6, inputs=3, steps=40, seed=0):
    rng = np.random.default_rng(seed)
    matrix = rng.normal(size=(2 * size, size + inputs)) * 0.3
    work = np.zeros((steps + 1, size + inputs))
    work[:, size:] = rng.normal(size=(steps + 1, inputs))
    work[0, :size] = rng.normal(size=size)
    kick = rng.normal(size=steps) * 1e-2
    return matrix, work, kick


def python_floats(matrix, work, kick):
    """x_{k+1,i} = top_i + κ_k bottom_i, each sum over the columns left to right, in Python floats."""
    m, w, size = matrix.tolist(), [row[:] for row in work.tolist()], matrix.shape[0] // 2
    for k, kappa in enumerate(kick.tolist()):
        for i in range(size):
            top = bottom = 0.0
            for j, x in enumerate(w[k]):
                top += m[i][j] * x
                bottom += m[size + i][j] * x
            w[k + 1][i] = top + bottom * kappa
    return np.array(w)


def test_same_bits_as_the_sums_in_python_floats():
    matrix, work, kick = case()
    expected = python_floats(matrix, work, kick)
    recur(matrix, work, kick)
    assert work.tobytes() == expected.tobytes()


def test_within_rounding_of_numpy_products():
    matrix, work, kick = case(size=10, inputs=7, steps=200, seed=3)
    size = 10
    expected = work.copy()
    for k, kappa in enumerate(kick):
        v = matrix @ expected[k]
        expected[k + 1, :size] = v[:size] + kappa * v[size:]
    recur(matrix, work, kick)
    assert np.abs(work - expected).max() <= 1e-13 * np.abs(expected).max()
    assert not np.array_equal(work[1:, :size], np.zeros_like(work[1:, :size]))


def test_blocks_give_the_bits_of_one_run():
    matrix, whole, kick = case(steps=97, seed=5)
    cut = whole.copy()
    recur(matrix, whole, kick)
    start = 0
    for n in (1, 2, 30, 64):
        recur(matrix, cut[start:start + n + 1], kick[start:start + n])
        start += n
    assert start == kick.size and cut.tobytes() == whole.tobytes()


@pytest.mark.parametrize("change", ["odd rows", "work width", "work too short", "work not contiguous", "work float32"])
def test_bad_shapes_are_refused(change):
    matrix, work, kick = case()
    if change == "odd rows":
        matrix = matrix[:-1]
    elif change == "work width":
        work = work[:, :-1].copy()
    elif change == "work too short":
        work = work[:-2]
    elif change == "work not contiguous":
        work = np.asfortranarray(work)
    else:
        work = work.astype(np.float32)
    with pytest.raises(ValueError, match="recur"):
        recur(matrix, work, kick)


def test_compiled_without_a_cache_where_numba_cannot_keep_one(monkeypatch):
    """With no writable cache directory numba refuses ``cache=True`` ("no locator available"):
    the kernel is then compiled without one, and gives the same bits."""
    import numba

    from ftrm_ros.model import recurrence
    real_njit, asked = numba.njit, []

    def njit(**options):
        asked.append(options["cache"])
        if options["cache"]:
            raise RuntimeError("cannot cache function '_loop': no locator available for file 'recurrence.py'")
        return real_njit(**options)
    monkeypatch.setattr(numba, "njit", njit)
    monkeypatch.setattr(recurrence, "_kernels", {})
    matrix, work, kick = case(seed=9)
    expected = python_floats(matrix, work, kick)
    recur(matrix, work, kick)
    assert asked == [True, False] and work.tobytes() == expected.tobytes()


def modal_case(modes=4, inputs=4, steps=300, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.normal(size=(inputs, steps))
    v[:, :5] = 0.0  # zero inputs: the signs of zeros must come out as lfilter's
    v[-1, 7] = -0.0
    w = rng.normal(size=(modes, inputs)) + 1j * rng.normal(size=(modes, inputs))
    mu = -rng.uniform(0.0, 0.5, modes) + 1j * rng.uniform(5.0, 200.0, modes)
    poles = np.exp(mu * 1e-3)
    state = rng.normal(size=modes) + 1j * rng.normal(size=modes)
    state[0] = 0.0
    return v, w, mu, poles, state


def run_kernel(v, w, mu, poles, state, columns, width):
    steps = v.shape[1]
    eta, eta_dot = np.full((steps, width), np.nan), np.full((steps, width), np.nan)
    s = np.column_stack([state.real, state.imag])
    a1 = -poles
    modal_recur(v, np.ascontiguousarray(w.real), np.ascontiguousarray(w.imag), np.column_stack([a1.real, a1.imag]),
                np.column_stack([mu.real, mu.imag]), s, columns, eta, eta_dot)
    return eta, eta_dot, s[:, 0] + 1j * s[:, 1]


@pytest.mark.parametrize("values", ["normal", "subnormal and overflowing"])
def test_modal_recurrence_has_the_bytes_of_lfilter(values):
    """y_k = d_k + p y_{k−1} by ``lfilter`` (the state handed in and out as its zi/zf), the inputs
    d = Σ w_q v_q summed as numpy does element-wise; η = 2 Re y, η̇ = 2 Re(μ y) into the columns
    asked. Also with subnormal inputs and inputs that overflow to infinities (and the NaNs that
    arithmetic makes of them)."""
    v, w, mu, poles, state = modal_case()
    if values != "normal":
        v[0, 20:40] = 5e-324 * np.arange(20)
        v[2, 60] = 1e308
        v[3, 61] = -1e308
    columns = np.array([4, 0, 2, 5])
    eta, eta_dot, final = run_kernel(v, w, mu, poles, state, columns, 6)
    with np.errstate(over="ignore", invalid="ignore"):  # the overflows asked for
        check_against_lfilter(v, w, mu, poles, state, columns, eta, eta_dot, final)
    assert np.isnan(eta[:, [1, 3]]).all()  # columns not asked for are not written
    if values != "normal":
        assert np.isinf(eta).any() and (eta[:, [0, 2, 4, 5]] != 0).all(axis=1).any()


def check_against_lfilter(v, w, mu, poles, state, columns, eta, eta_dot, final):
    for row, col in enumerate(columns):
        d_real, d_imag = w[row, 0].real * v[0], w[row, 0].imag * v[0]
        for q in range(1, v.shape[0]):
            d_real, d_imag = d_real + w[row, q].real * v[q], d_imag + w[row, q].imag * v[q]
        y, zf = lfilter(np.array([1.0]), np.array([1.0, -poles[row]]), d_real + 1j * d_imag, zi=np.array([state[row]]))
        assert (2.0 * y.real).tobytes() == eta[:, col].tobytes()
        assert (2.0 * (mu[row].real * y.real - mu[row].imag * y.imag)).tobytes() == eta_dot[:, col].tobytes()
        assert np.array([zf[0]]).tobytes() == np.array([final[row]]).tobytes()


def test_modal_recurrence_follows_the_geometric_sum():
    """A constant input d from z = 0: y_k = d (1 − p^{k+1}) / (1 − p), a closed form."""
    v, w, mu, poles, _ = modal_case(modes=2, inputs=1, steps=2000, seed=4)
    v[:] = 1.0
    eta, _, _ = run_kernel(v, w, mu, poles, np.zeros(2, complex), np.array([0, 1]), 2)
    k = np.arange(2000)
    for row in range(2):
        d = w[row, 0]
        exact = 2.0 * (d * (1.0 - poles[row] ** (k + 1)) / (1.0 - poles[row])).real
        assert np.abs(eta[:, row] - exact).max() <= 1e-12 * np.abs(exact).max()


def test_modal_recurrence_cut_into_blocks_gives_the_bits_of_one_run():
    v, w, mu, poles, state = modal_case(steps=257, seed=2)
    columns = np.arange(4)
    whole = run_kernel(v, w, mu, poles, state, columns, 4)
    parts, k, s = [], 0, state
    for n in (1, 100, 3, 153):
        eta, eta_dot, s = run_kernel(np.ascontiguousarray(v[:, k:k + n]), w, mu, poles, s, columns, 4)
        parts.append((eta, eta_dot))
        k += n
    assert np.vstack([p[0] for p in parts]).tobytes() == whole[0].tobytes()
    assert np.vstack([p[1] for p in parts]).tobytes() == whole[1].tobytes()
    assert s.tobytes() == whole[2].tobytes()


@pytest.mark.parametrize("change", ["inputs", "weights", "state", "column", "eta rows", "eta float32"])
def test_modal_recurrence_refuses_what_does_not_fit(change):
    v, w, mu, poles, state = modal_case(modes=2, inputs=3, steps=10)
    args = dict(v=v, w_real=np.ascontiguousarray(w.real), w_imag=np.ascontiguousarray(w.imag),
                a1=np.column_stack([-poles.real, -poles.imag]), mu=np.column_stack([mu.real, mu.imag]),
                state=np.column_stack([state.real, state.imag]), columns=np.array([0, 1]),
                eta=np.zeros((10, 2)), eta_dot=np.zeros((10, 2)))
    if change == "inputs":
        args["v"] = v[:2]
    elif change == "weights":
        args["w_imag"] = args["w_imag"][:, :2]
    elif change == "state":
        args["state"] = args["state"][:1]
    elif change == "column":
        args["columns"] = np.array([0, 2])
    elif change == "eta rows":
        args["eta"] = np.zeros((9, 2))
    else:
        args["eta"] = np.zeros((10, 2), dtype=np.float32)
    with pytest.raises(ValueError, match="modal_recur"):
        modal_recur(**args)
