"""The sweep API and CLI: grid shape, columns, names and defaults (the node's), backends, and values
against direct runs and theory."""
import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.integrate import quad
from scipy.optimize import brentq

from ftrm_ros.model.motion import ConstantAcceleration, HarmonicDisturbance, StageMotion
from ftrm_ros.model.params import BeamParams, Damping, ModelParams
from ftrm_ros.model.simulate import InitialConditions, simulate
from ftrm_ros.tools.sweep import (
    ALIASES,
    DEFAULT_ALLOWABLE_AMPLITUDE,
    METRIC_COLUMNS,
    SETTING_COLUMNS,
    SWEEP_PARAMETERS,
    expand_grid,
    main,
    sweep,
)

LENGTH = 0.575
SMALL_GRID = {"epsilon": [5.0, 15.0], "gamma": [0.001, 0.003], "forcing": ["corrected", "paper"],
              "tip_mass": [0.0, 0.02]}


def same(a, b) -> bool:
    """Row values equal, NaN equal to NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def assert_same_rows(left, right):
    assert len(left) == len(right)
    for x, y in zip(left, right):
        assert x.keys() == y.keys()
        for key in x:
            assert same(x[key], y[key]), (key, x[key], y[key])


@pytest.fixture(scope="module")
def serial_table():
    return sweep(SMALL_GRID, duration=2.0, dt=1e-3, backend="serial")


def test_rows_columns_and_grid_order(serial_table):
    table = serial_table
    assert len(table) == 16
    assert table.columns == ["run", *SWEEP_PARAMETERS, *SETTING_COLUMNS, *METRIC_COLUMNS]
    assert [r["run"] for r in table.rows] == list(range(16))
    # itertools.product order, the last grid name fastest
    assert [r["beam.tip_mass"] for r in table.rows[:4]] == [0.0, 0.02, 0.0, 0.02]
    assert [r["model.forcing"] for r in table.rows[:4]] == ["corrected", "corrected", "paper", "paper"]
    assert all(r["disturbance.frequency"] == 5.0 for r in table.rows[:8])
    # parameters not swept carry the node's defaults
    assert all(r["motion.acceleration"] == 0.1 and r["model.num_modes"] == 5 for r in table.rows)
    # the paper's model has no tip mass: those rows carry an error and NaN metrics
    bad = [r for r in table.rows if r["model.forcing"] == "paper" and r["beam.tip_mass"] > 0]
    assert len(bad) == 4
    assert all("tip_mass" in r["error"] and math.isnan(r["peak"]) for r in bad)
    assert all(r["error"] == "" and r["peak"] > 0 for r in table.rows if r not in bad)


def test_serial_and_processes_give_identical_tables(serial_table):
    parallel = sweep(SMALL_GRID, duration=2.0, dt=1e-3, backend="processes", chunk_size=3, max_workers=2)
    assert parallel.meta["chunks"] == 6
    assert_same_rows(serial_table.rows, parallel.rows)


def test_row_equals_a_direct_simulate_call():
    table = sweep({"epsilon": [15.0], "damping_ratio": [0.01], "tip_mass": [0.02]}, duration=6.0, dt=1e-3,
                  settle_time=4.0, backend="serial")
    row = table.rows[0]
    beam = BeamParams(tip_mass=0.02)
    motion = StageMotion(ConstantAcceleration(0.1), HarmonicDisturbance(0.001, 15.0))
    tr = simulate(motion, 6.0, 1e-3, beam=beam, model=ModelParams(damping=Damping(0.01)),
                  initial=InitialConditions(-0.001, 0.001))
    w = tr.tip_deflection
    late = w[tr.t >= 4.0]
    assert row["peak"] == np.max(np.abs(w))
    assert row["rms"] == pytest.approx(np.sqrt(np.mean(w**2)), rel=1e-14)
    assert row["settled_peak"] == np.max(np.abs(late))
    assert row["settled_amplitude"] == pytest.approx(0.5 * (late.max() - late.min()), rel=1e-14)
    assert row["peak_fraction_of_length"] == pytest.approx(row["peak"] / LENGTH, rel=1e-15)


def first_mode():
    """ω_1 and p_1 = φ_1(L)∫φ_1/∫φ_1² of the bare clamped-free beam, from scratch."""
    u = brentq(lambda x: np.cos(x) + 1 / np.cosh(x), 1.5, 2.2, xtol=1e-15)
    k = u / LENGTH
    r = (np.sinh(u) - np.sin(u)) / (np.cosh(u) + np.cos(u))
    phi = lambda x: np.cosh(k * x) - np.cos(k * x) - r * (np.sinh(k * x) - np.sin(k * x))  # noqa: E731
    p = phi(LENGTH) * quad(phi, 0, LENGTH, epsrel=1e-13)[0] / quad(lambda x: phi(x) ** 2, 0, LENGTH, epsrel=1e-13)[0]
    omega = k**2 * np.sqrt(197e9 * 0.028 * 0.001**3 / 12 / (7850 * 0.028 * 0.001))
    return omega, p


def test_margins_and_settled_amplitude_against_theory():
    """Damped, from rest, no drive: after the transient (e^{−ζω_1 t} < 1e-9 by 15 s) the tip moves at
    ε with the stationary amplitude, dominated by mode 1 at ε = 14 (modes ≥ 2 add < 0.3 %)."""
    omega, p = first_mode()
    zeta, eps, gamma, allowable = 0.1, 14.0, 0.001, 0.01
    table = sweep({"epsilon": [eps]}, duration=20.0, dt=1e-3, settle_time=15.0, allowable_amplitude=allowable,
                  fixed={"damping_ratio": zeta, "acceleration": 0.0, "tip_deflection0": 0.0,
                         "tip_velocity0": 0.0}, backend="serial")
    row = table.rows[0]
    stationary_1 = p * gamma * eps**2 / np.hypot(omega**2 - eps**2, 2 * zeta * omega * eps)
    assert row["omega_1"] == pytest.approx(omega, rel=1e-12)
    assert row["stationary_amplitude_1"] == pytest.approx(stationary_1, rel=1e-10)
    assert row["settled_amplitude"] == pytest.approx(stationary_1, rel=5e-3)
    half_width = np.sqrt(max((p * omega * gamma / (2 * allowable)) ** 2 - (zeta * omega) ** 2, 0.0))
    assert row["band_half_width_1"] == pytest.approx(half_width, rel=1e-10)
    assert row["margin_1"] == pytest.approx(abs(eps - omega) - half_width, rel=1e-10)
    # the paper's Eq. 30 as printed: ¼ (2/β_1) ω_1 γ
    beta = np.sqrt(omega / np.sqrt(197e9 * 0.028 * 0.001**3 / 12 / (7850 * 0.028 * 0.001)))
    assert row["margin_paper_eq30_1"] == pytest.approx(abs(eps - omega) - 0.25 * (2 / beta) * omega * gamma, rel=1e-10)
    assert row["static_deflection"] == 0.0


def test_velocity_never_changes_the_deflection():
    table = sweep({"velocity": [0.0, 0.01, 0.5]}, duration=2.0, backend="serial")
    for key in ("peak", "rms", "settled_peak", "settled_amplitude"):
        assert len({r[key] for r in table.rows}) == 1


def test_csv_round_trip_and_cli(tmp_path, serial_table):
    text = serial_table.to_csv()
    parsed = list(csv.DictReader(io.StringIO(text)))
    assert [c for c in parsed[0]] == serial_table.columns
    for row, original in zip(parsed, serial_table.rows):
        assert float(row["peak"]) == original["peak"] or math.isnan(original["peak"])  # repr round-trips
    out = tmp_path / "sweep.csv"
    assert main(["--grid", "epsilon=5,15", "--grid", "gamma=0.001:0.003:3", "--set", "acceleration=0.5",
                 "--duration", "1", "--backend", "serial", "--out", str(out), "--quiet"]) == 0
    rows = list(csv.DictReader(open(out, encoding="utf-8")))
    assert len(rows) == 6
    assert {float(r["disturbance.amplitude"]) for r in rows} == {0.001, 0.002, 0.003}
    assert all(float(r["motion.acceleration"]) == 0.5 and float(r["duration"]) == 1.0 for r in rows)
    assert main(["--grid", "no_such_parameter=1", "--quiet"]) == 2


def node_defaults() -> dict:
    """The `sim` node's defaults from its params file config/ftrm.yaml, as dotted names."""
    text = (Path(__file__).resolve().parents[2] / "config" / "ftrm.yaml").read_text()
    (node,) = yaml.safe_load(text).values()  # one entry: "/**" (any node name) or the node name
    tree = node["ros__parameters"]
    return {f"{group}.{name}": value for group, values in tree.items() for name, value in values.items()}


#: The names the sweep has and the node has not (docs/sweep.md).
SWEEP_ONLY = {"motion.start_velocity": 0.0, "beam.rayleigh_mass": 0.0, "beam.rayleigh_stiffness": 0.0,
              "beam.tip_rotary_inertia": 0.0, "initial.shape": "first_mode"}


def test_parameter_names_and_defaults_are_the_nodes():
    node = node_defaults()
    assert node["disturbance.frequency"] == 15.0 and node["stability.tolerance"] == 0.005  # read right
    shared = {name: default for name, default in SWEEP_PARAMETERS.items() if name not in SWEEP_ONLY}
    assert len(shared) == 15
    for name, default in shared.items():
        assert name in node, name
        assert default == node[name] and type(default) is type(node[name]), (name, default, node[name])
    assert {n: SWEEP_PARAMETERS[n] for n in SWEEP_ONLY} == SWEEP_ONLY
    assert not set(SWEEP_ONLY) & set(node)
    # W* of the margin columns: the node's stability.tolerance (5 mm; it was 10 mm before)
    assert DEFAULT_ALLOWABLE_AMPLITUDE == node["stability.tolerance"]
    row = sweep({"gamma": [0.001]}, duration=0.1, backend="serial").rows[0]
    assert row["allowable_amplitude"] == 0.005
    assert {k: v for k, v in row.items() if k in SWEEP_PARAMETERS} == SWEEP_PARAMETERS | {"disturbance.amplitude": 0.001}


def test_old_names_are_aliases_of_the_node_names():
    assert ALIASES["epsilon"] == "disturbance.frequency" and ALIASES["gamma"] == "disturbance.amplitude"
    assert ALIASES["tip_deflection0"] == "initial.tip_deflection" and ALIASES["length"] == "beam.length"
    assert set(ALIASES.values()) == set(SWEEP_PARAMETERS)  # every parameter keeps its old name
    old = expand_grid({"epsilon": [5.0, 15.0], "length": [0.5]}, fixed={"tip_deflection0": 0.0, "forcing": "paper"})
    new = expand_grid({"disturbance.frequency": [5.0, 15.0], "beam.length": [0.5]},
                      fixed={"initial.tip_deflection": 0.0, "model.forcing": "paper"})
    assert old == new and [r["disturbance.frequency"] for r in new] == [5.0, 15.0]
    assert all(r["beam.length"] == 0.5 and r["model.forcing"] == "paper" and r["initial.tip_deflection"] == 0.0
               for r in new)
    with pytest.raises(ValueError, match="disturbance.frequency is given twice"):
        expand_grid({"epsilon": [5.0], "disturbance.frequency": [6.0]})
    with pytest.raises(ValueError, match=r"both swept and fixed: \['disturbance.amplitude'\]"):
        expand_grid({"gamma": [1e-3]}, fixed={"disturbance.amplitude": 2e-3})
    with pytest.raises(ValueError, match="'sim.dt' is a setting of the whole sweep: use --dt"):
        expand_grid({"sim.dt": [1e-3]})


def test_table_where_and_column_take_both_spellings(serial_table):
    by_alias = serial_table.where(forcing="paper", epsilon=15.0)
    by_name = serial_table.where({"model.forcing": "paper", "disturbance.frequency": 15.0})
    assert [r["run"] for r in by_alias] == [r["run"] for r in by_name] == [10, 11, 14, 15]
    np.testing.assert_array_equal(by_alias.column("gamma"), [0.001, 0.001, 0.003, 0.003])
    np.testing.assert_array_equal(by_alias.column("gamma"), by_name.column("disturbance.amplitude"))


def test_bad_grids_are_refused():
    with pytest.raises(ValueError, match="unknown sweep parameter"):
        expand_grid({"epsilonn": [1.0]})
    with pytest.raises(ValueError, match="both swept and fixed"):
        expand_grid({"gamma": [1e-3]}, fixed={"gamma": 2e-3})
    with pytest.raises(ValueError, match="no values"):
        expand_grid({"gamma": []})
    with pytest.raises(ValueError, match="backend"):
        sweep({"gamma": [1e-3]}, backend="threads")


def test_to_pandas(serial_table):
    pytest.importorskip("pandas", reason="pandas is an optional extra (to_pandas)")
    frame = serial_table.to_pandas()
    assert list(frame.columns) == serial_table.columns and len(frame) == 16


def test_dask_backend_on_a_local_cluster(serial_table):
    distributed = pytest.importorskip(
        "dask.distributed", reason="dask.distributed is an optional extra (backend='dask'); not installed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        table = sweep(SMALL_GRID, duration=2.0, dt=1e-3, backend="dask", client=client, chunk_size=4)
    assert table.meta["backend"] == "dask"
    assert_same_rows(serial_table.rows, table.rows)
