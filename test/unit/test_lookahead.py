"""Frames computed ahead (ftrm_ros/sim/lookahead.py) against the engine run step by step.

The oracle is the plain engine advanced one step at a time with the same boundaries applied at the
same steps (what the real-time node did before blocks were computed ahead): every row served from
a block, and the engine after ``settle``, must equal it to the bit, whatever the block sizes, the
order of the preparation pieces and the step at which a boundary interrupts a block.
"""
import dataclasses

import numpy as np
import pytest

from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.lookahead import Lookahead
from ftrm_ros.sim.reference import make_setpoints

GANTRY = {"stage.joints": ["x", "y", "z"], "beam.axis": "-z", "beam.thickness_axis": "+x", "model.planes": "both",
          "disturbance.axis": "+z", "disturbance.amplitude": 0.002, "disturbance.frequency": 30.0,
          "motion.profile": "setpoint"}
CONFIGS = {"paper": {}, "constant velocity": {"motion.profile": "constant_velocity"}, "gantry": GANTRY}


def rows(frame, j: int) -> dict:
    """Row j of every field of a frame (tuples of arrays: each array's row)."""
    out = {}
    for field in dataclasses.fields(frame):
        value = getattr(frame, field.name)
        if value is None:
            out[field.name] = None
        elif isinstance(value, tuple):
            out[field.name] = tuple(np.array(a[j]) for a in value)
        else:
            out[field.name] = np.array(value[j])
    return out


def assert_same_row(a: dict, b: dict, where: str) -> None:
    """Equal to the byte (the signs of zeros too: they reach the recorded CDR bytes)."""
    assert a.keys() == b.keys()
    for name in a:
        if a[name] is None or b[name] is None:
            assert a[name] is None and b[name] is None, (where, name)
        elif isinstance(a[name], tuple):
            assert all(x.tobytes() == y.tobytes() for x, y in zip(a[name], b[name], strict=True)), (where, name)
        else:
            assert a[name].dtype == b[name].dtype and a[name].tobytes() == b[name].tobytes(), (where, name)


def boundary(engine: Engine, step: int, name: str) -> None:
    """The changes the runs apply at a few steps: a live parameter, a setpoint, a reset."""
    if step == 137:
        engine.apply_boundary({"disturbance.frequency": 21.0})
    elif step == 290:
        joints = engine.geometry.joints
        points = make_setpoints(0.0, list(joints), [0.004] * len(joints))
        engine.apply_boundary(reference={0: points[0]} if len(joints) > 1 else points[0])
    elif step == 401:
        engine.apply_boundary(reset=True)


def reference_run(config: dict, steps: int, name: str) -> list[dict]:
    """The oracle: one step at a time, the boundaries between steps."""
    engine, out = Engine(config), []
    for k in range(steps):
        boundary(engine, k, name)
        out.append(rows(engine.advance(1), 0))
    return out


def lookahead_run(config: dict, steps: int, name: str, block: int, piece_every: int,
                  piece: int | None = None) -> tuple[list[dict], Engine]:
    """Serve the same run from blocks of ``block`` steps computed ahead, doing a preparation piece
    every ``piece_every`` served steps (an advance of at most ``piece`` steps), settling before
    each boundary."""
    engine = Engine(config)
    ahead, out, k = Lookahead(engine), [], 0
    while k < steps:
        if k in (137, 290, 401):
            engine = ahead.settle()
            assert engine.step_index == ahead.served
            boundary(engine, k, name)
            ahead = Lookahead(engine)
        ahead.finish()
        if ahead.current is None:
            if ahead.prepare_advance(block) is None:
                ahead.start(block)
        b, lo, hi = ahead.serve(1)
        assert hi == lo + 1
        out.append(rows(b.frame, lo))
        k += 1
        if k % piece_every == 0:
            ahead.prepare_copy() or ahead.prepare_advance(block, piece)
        assert ahead.engine.step_index <= ahead.served  # the engine never runs past what was served
    return out, ahead.settle()


@pytest.mark.parametrize("name", sorted(CONFIGS))
@pytest.mark.parametrize("block, piece_every, piece", [(40, 1, None), (100, 7, None), (13, 50, None),
                                                       (90, 1, 25), (100, 3, 7), (60, 2, 25)])
def test_rows_served_ahead_are_the_step_by_step_rows(name, block, piece_every, piece):
    """Every served row equals the one-step engine's, through a parameter change, a setpoint and a
    reset that interrupt blocks (and blocks advanced a piece at a time, interrupted part-way),
    and the settled engine ends in the same state."""
    steps = 600
    expected = reference_run(CONFIGS[name], steps, name)
    served, engine = lookahead_run(CONFIGS[name], steps, name, block, piece_every, piece)
    assert len(served) == steps
    for k, (a, b) in enumerate(zip(served, expected, strict=True)):
        assert_same_row(a, b, f"{name}: step {k}")
    oracle = Engine(CONFIGS[name])
    for k in range(steps):
        boundary(oracle, k, name)
        oracle.advance(1)
    assert engine.step_index == oracle.step_index
    assert np.array_equal(engine.state, oracle.state)
    assert engine.peak_tip_deflection == oracle.peak_tip_deflection
    assert engine.config == oracle.config


def test_a_finished_block_hands_over_its_engine_and_the_copy_is_independent():
    """Serving a whole block makes its copy the engine (state after the block); the original is
    untouched until then, and preparing the next block does not move the served engine."""
    engine = Engine()
    ahead = Lookahead(engine)
    ahead.start(50)
    assert engine.step_index == 0 and ahead.ahead_steps() == 50
    assert ahead.prepare_copy() and not ahead.prepare_copy()  # one copy waits
    assert ahead.prepare_advance(50) is not None and ahead.ahead_steps() == 100
    ahead.serve(50)
    finished = ahead.finish()
    assert finished is not None and ahead.engine is finished.engine and ahead.engine.step_index == 50
    assert engine.step_index == 0  # the first engine never advanced
    assert ahead.current is not None and ahead.current.first == 50


def test_a_block_advanced_in_pieces_is_appended_with_its_last_piece():
    """``prepare_advance(steps, piece)`` advances the waiting copy ``piece`` steps a call and
    appends the block with the last call (its frame the pieces' rows, its parts those pieces); a
    call without ``piece`` finishes it; the served engine never moves."""
    engine = Engine()
    ahead = Lookahead(engine)
    ahead.start(10)
    assert ahead.prepare_copy()
    assert ahead.prepare_advance(100, 30) is None and ahead.advancing()
    assert ahead.prepare_advance(5, 30) is None  # the block's length was fixed by its first call
    assert ahead.prepare_advance(100, 30) is None
    assert ahead.ahead_steps() == 10 and engine.step_index == 0
    block = ahead.prepare_advance(100, 30)
    assert block is not None and not ahead.advancing()
    assert [len(part) for part in block.parts] == [30, 30, 30, 10]
    assert block.first == 10 and len(block.frame) == 100 and block.engine.step_index == 110
    assert block.frame.steps.tolist() == list(range(11, 111))
    ahead.serve(10)
    assert ahead.finish() is not None and ahead.current is block
    assert ahead.prepare_copy() and ahead.prepare_advance(50, 20) is None
    finished = ahead.prepare_advance(50)
    assert [len(part) for part in finished.parts] == [20, 30] and finished.first == 110
    assert engine.step_index == 0


def test_serving_with_nothing_ahead_and_starting_with_blocks_ahead_are_refused():
    ahead = Lookahead(Engine())
    with pytest.raises(RuntimeError, match="no block ahead"):
        ahead.serve(1)
    ahead.start(10)
    with pytest.raises(RuntimeError, match="settle"):
        ahead.start(10)


@pytest.mark.parametrize("name", ["paper", "gantry"])
def test_a_copy_shares_the_frozen_models_and_nothing_it_advances(name):
    """``copy_engine`` shares the models (same objects) but advancing the copy leaves the original's
    state, step, peak and reference untouched: the original then produces the same rows itself."""
    from ftrm_ros.sim.lookahead import copy_engine
    engine = Engine(CONFIGS[name])
    engine.advance(17)
    before = (engine.state.copy(), engine.step_index, engine.peak_tip_deflection)
    twin = copy_engine(engine)
    assert twin.modal is engine.modal and twin.geometry is engine.geometry
    assert all(a is b for a, b in zip(twin.planes, engine.planes, strict=True))
    ahead = twin.advance(300)
    assert np.array_equal(engine.state, before[0]) and (engine.step_index, engine.peak_tip_deflection) == before[1:]
    again = engine.advance(300)
    assert all(np.array_equal(rows(ahead, j)["tip"], rows(again, j)["tip"]) for j in (0, 150, 299))
    assert np.array_equal(twin.state, engine.state)
