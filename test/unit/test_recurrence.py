"""ftrm_ros.model.recurrence: the compiled step recurrence of the axially loaded arm, against the
same recurrence in plain Python floats (to the bit: the same sums in the same order) and numpy's
matrix products (to rounding); cut into blocks it gives the same bits; bad shapes are refused."""
import numpy as np
import pytest

from ftrm_ros.model.recurrence import recur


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
    monkeypatch.setattr(recurrence, "_kernel", None)
    matrix, work, kick = case(seed=9)
    expected = python_floats(matrix, work, kick)
    recur(matrix, work, kick)
    assert asked == [True, False] and work.tobytes() == expected.tobytes()
