"""Frames computed ahead of real time, served a step at a time (the real-time loop's blocks).

In real time the node's block is one publish period, and one step of ``Engine.advance`` with the
messages built from it costs far more in Python overhead than in arithmetic (a 1-row frame, four
1-row encoders). ``Lookahead`` runs the engine's batch path ahead instead: a *copy* of the engine
(``copy_engine``: the whole state, the immutable models shared) advances ``steps`` steps in one
call, and the loop serves that frame's rows as their wall-clock times come. Nothing about when inputs take effect changes:
before anything is applied at a step boundary the loop calls :meth:`Lookahead.settle`, which
advances the node's own engine to exactly the served step and drops what was computed beyond it;
``Engine.advance`` does not depend on how a run is cut into blocks (to the bit), so the rows
served from a block are the rows the settled engine would have produced, and re-simulation stays
bit-exact. A fully served block's copy *becomes* the engine (it holds exactly the state after the
block), so a block costs one copy and one batch advance (or a few, ``prepare_advance``'s pieces).

The work of preparing the next block is split into pieces (copy, then the advance, itself cut into
sub-blocks of ``piece`` steps when asked; the node adds its own, building the messages) so that the
loop can do one a tick after its sends, and no tick takes much longer than the others.

ROS-free; the node (``ftrm_ros.ros.node``) decides when blocks are used (real time, no input
publisher matched) and what a block's payload is.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

from ftrm_ros.sim.engine import Engine
from ftrm_ros.sim.frames import Frame, concat_frames


@dataclass
class Block:
    """Rows ``first + 1 … first + len(frame)`` (engine step indices after each step) computed
    ahead on ``engine``, a copy that ends the block past its last step."""

    first: int
    frame: Frame
    engine: Engine
    payload: Any = None  # built once by the consumer (the node: the block's CDR rows)
    recorded: int = 0    # rows the consumer has recorded (the node records a block once served)
    deferred: list = field(default_factory=list)  # the consumer's records held until then
    parts: list = field(default_factory=list)     # the frames of the pieces it was advanced in, in order
    #                                               (the consumer may drop them once used; empty: ``frame`` alone)
    encoded: list = field(default_factory=list)   # the consumer's work on its parts so far

    @property
    def end(self) -> int:
        return self.first + len(self.frame)


def copy_engine(engine: Engine) -> Engine:
    """``copy.deepcopy`` of ``engine`` that shares its immutable models instead of copying them:
    the modal and axial models, geometry, margins and plane models are frozen dataclasses, the
    steppers hold only what the configuration built (their scan cache is deterministic); advancing
    a copy never writes to them, and a boundary (which replaces them) settles and drops every copy
    first. Measured: 250 µs instead of 520 µs for the paper's engine, 234 µs instead of 790 µs for
    the gantry's (BENCHMARKS.md); ``test_lookahead.py`` holds the copies to the same bits."""
    shared = [engine.modal, engine.geometry, getattr(engine, "stepper", None), engine.margins]
    for plane in engine.planes:
        shared += [plane, plane.modal, plane.axial, plane.stepper, plane.margins]
    return copy.deepcopy(engine, {id(x): x for x in shared if x is not None})


class Lookahead:
    """Blocks of frames ahead of ``engine`` and the step served so far (see the module docstring).

    ``engine`` is the authoritative engine: it never runs past the served step; it lags it by up
    to one block until the block is fully served (then it is replaced by the block's copy) or
    :meth:`settle` is called."""

    def __init__(self, engine: Engine):
        self.engine = engine
        self.served = engine.step_index  # rows up to this step index have been served
        self.blocks: list[Block] = []    # the current block first, then at most one prepared one
        self._copy: Engine | None = None  # the next block's engine, copied but not (fully) advanced yet
        self._parts: list[Frame] = []     # its frames so far, when advanced a piece at a time
        self._target = 0                  # the steps of the block being advanced in pieces

    @property
    def current(self) -> Block | None:
        """The block that holds the next row to serve, if any."""
        return self.blocks[0] if self.blocks and self.blocks[0].end > self.served else None

    def ahead_steps(self) -> int:
        """Steps computed beyond the served one."""
        return (self.blocks[-1].end - self.served) if self.blocks else 0

    def start(self, steps: int) -> Block:
        """Compute a first block of ``steps`` steps from the engine now (the engine is at the
        served step: nothing is ahead)."""
        if self.blocks or self._copy is not None or self.engine.step_index != self.served:
            raise RuntimeError("start() with blocks ahead: settle() first")
        return self._append(copy_engine(self.engine), steps)

    def prepare_copy(self) -> bool:
        """First piece of the next block: copy the last block's engine. False if there is nothing
        to copy or a copy waits already."""
        if not self.blocks or self._copy is not None or len(self.blocks) > 1:
            return False
        self._copy = copy_engine(self.blocks[-1].engine)
        return True

    def prepare_advance(self, steps: int, piece: int | None = None) -> Block | None:
        """Second piece: advance the waiting copy ``steps`` steps into the next block, all at once
        or (``piece``) at most ``piece`` steps a call, the block appended with the last of them
        (its frame the concatenation, the same bits as one advance). ``steps`` is fixed by the
        first call of a block; a call without ``piece`` finishes it. Returns the appended block,
        else None (no copy waits, or pieces remain)."""
        if self._copy is None:
            return None
        if piece is not None and piece < 1:
            raise ValueError(f"piece must be at least 1 step, got {piece}")
        if not self._parts:
            self._target = steps
        left = self._target - sum(len(frame) for frame in self._parts)
        if piece is not None and left > piece:
            self._parts.append(self._copy.advance(piece))
            return None
        engine, self._copy = self._copy, None
        first = engine.step_index - sum(len(frame) for frame in self._parts)
        frames, self._parts = self._parts + [engine.advance(left)], []
        block = Block(first=first, frame=concat_frames(frames), engine=engine, parts=frames)
        self.blocks.append(block)
        return block

    def advancing(self) -> bool:
        """Whether a copy waits to be advanced (or is part-way through its pieces)."""
        return self._copy is not None

    def _append(self, engine: Engine, steps: int) -> Block:
        first = engine.step_index
        frame = engine.advance(steps)
        block = Block(first=first, frame=frame, engine=engine, parts=[frame])
        self.blocks.append(block)
        return block

    def serve(self, steps: int) -> tuple[Block, int, int]:
        """Serve up to ``steps`` rows of the current block: (block, lo, hi), its rows lo:hi. Raises
        when no block holds the next row (the caller prepares one first)."""
        block = self.current
        if block is None:
            raise RuntimeError("no block ahead to serve from")
        lo = self.served - block.first
        hi = min(len(block.frame), lo + steps)
        self.served = block.first + hi
        return block, lo, hi

    def finish(self) -> Block | None:
        """If the first block is fully served, drop it and adopt its engine (the state after its
        last step) as the authoritative one; returns the finished block."""
        if not self.blocks or self.blocks[0].end > self.served:
            return None
        block = self.blocks.pop(0)
        self.engine = block.engine
        return block

    def settle(self) -> Engine:
        """Bring the engine to exactly the served step and drop everything computed beyond it;
        returns the engine (which may be a different object than before: a finished block's copy)."""
        self.finish()
        self.blocks.clear()
        self._copy, self._parts = None, []
        behind = self.served - self.engine.step_index
        if behind > 0:
            self.engine.advance(behind)  # the same rows as served, by block independence
        return self.engine
