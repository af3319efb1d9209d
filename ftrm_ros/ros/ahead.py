"""Real-time blocks from frames computed ahead: the half of the node's loop that serves a publish
period's rows from a :class:`ftrm_ros.sim.lookahead.Lookahead` instead of one ``Engine.advance``.

In real time a block is one publish period, and one step of ``Engine.advance`` plus four one-row
encoders cost ~0.5 ms of Python a millisecond on this project's machine, most of it overhead. While
no input publisher is matched, the loop serves the rows of a block of ``AHEAD_S`` computed ahead on
a copy of the engine (its messages built once, by the same numpy encoders as a fast-mode block),
prepares the next block a piece a tick after its sends (copy; advance and encode,
``AHEAD_PIECE_STEPS`` a piece; the markers and margins), records the served rows every
``RECORD_AHEAD_S`` as one batch, and settles the engine at exactly the served step before anything
queued applies (``SimNode._apply_boundary``). Steps, inputs and bits are the same as one
``Engine.advance`` a period (``test/unit/test_lookahead.py``); BENCHMARKS.md has the A/B.

What it changes, measured or by construction: a boundary that applied something starts the next
block inside the tick that follows it (one copy and one advance of a short first block,
``AHEAD_PIECE_STEPS``, ~1 ms here), so that tick's sends are late; recorded ``publish_time`` is
the time a 20 ms batch was handed over (up to 20 ms after the send), and ``recorded_messages`` in
``/diagnostics`` lags by that batch; if the physics thread does not stop within ``close()``'s 5 s
join (a publish stuck in the middleware), the up to 20 ms of rows sent but not yet handed to the
recorder are not recorded.

A mixin of :class:`ftrm_ros.ros.node.SimNode` (it uses the node's engine, queues, publishers and
recorder, and ``FrameSinks``' encoders and rare messages), in its own file as ``emit.py`` is.
"""
from __future__ import annotations

import bisect
import time

import numpy as np

from ftrm_ros.sim.lookahead import Block, Lookahead

#: Simulated time of a block computed ahead in real time (``ftrm_ros.sim.lookahead``) ...
AHEAD_S = 1.0
#: ... and at most this many steps (at dt = 1e-5 s 1 s would be 100 000; a boundary that settles
#: the engine advances it up to a block's steps at once) ...
AHEAD_MAX_STEPS = 1000
#: ... advanced and encoded at most this many steps a piece (``Lookahead.prepare_advance``,
#: ``AheadSinks._payload_piece``): each piece of a block has a fixed cost (~0.2 ms of numpy calls
#: here) and must fit beside a tick's sends; a piece that does not makes the next tick's sends
#: late (BENCHMARKS.md, "Real-time ticks").
AHEAD_PIECE_STEPS = 250
#: ... whose served rows go to the recording at least this often [s of simulated time] (this adds
#: to what a SIGKILL can lose, beside the recorder's ``record.flush_period``).
RECORD_AHEAD_S = 0.02
#: Wall time between two checks for a matched input publisher while blocks are not computed ahead.
INPUT_CHECK_S = 0.1


class AheadSinks:
    """Serving real-time periods from frames computed ahead (mixin of ``SimNode``; see the module docstring)."""

    def _block_payload(self, block: Block, every: int) -> None:
        """Build a block's messages (all of ``_payload_piece`` at once)."""
        while not self._payload_piece(block, every):
            pass

    def _payload_piece(self, block: Block, every: int) -> bool:
        """One piece of a block's messages: the high-rate topics' CDR rows of its next part (the
        frame of one advance piece; the same numpy encoders as a fast-mode block); with the last,
        the payload: its stamps, each topic's rows and the rare messages due at its rows (the
        markers' and margins' rows are a piece of their own, ``_block_rare``; diagnostics are built
        at their turn: they report the loop's state). True once the payload is built. Which stream
        sends at a row is looked up when it is served (no per-row lists: they cost more than the
        encoders for a block of 1000 rows)."""
        encoded, parts = block.encoded, block.parts or [block.frame]
        if len(encoded) < len(parts):
            part, offset = parts[len(encoded)], sum(len(p) for p in parts[:len(encoded)])
            now = self._time_offset_ns + part.steps * self._dt_ns
            encoded.append([(pub, topic, idx + offset, data) for pub, topic, idx, data in self._stream_rows(part, now, every)])
            if len(encoded) < len(parts):
                return False
        topics = {}  # topic -> (publisher, row indices, CDR rows)
        for streams in encoded:
            for pub, topic, idx, data in streams:
                topics.setdefault(topic, (pub, [], []))
                topics[topic][1].append(idx)
                topics[topic][2].append(data)
        # In ``_stream_rows``' order (the streams in table order, then /clock), whichever part a
        # topic first had rows in: at a step the sends go out in ``_emit``'s order.
        rank = {topic: i for i, topic in enumerate((self.topic_deflection, self.topic_position, self.topic_joints,
                                                     self.topic_modes, self.topics["clock"]))}
        streams = []
        for topic, (pub, idx, data) in sorted(topics.items(), key=lambda item: rank.get(item[0], len(rank))):
            idx = idx[0] if len(idx) == 1 else np.concatenate(idx)
            streams.append((pub, topic, idx.tolist(), idx, data[0] if len(data) == 1 else np.concatenate(data)))
        now = self._time_offset_ns + block.frame.steps * self._dt_ns
        rare = {}  # row -> [[kind, prepared CDR row or None], ...], in order
        due = self._rare_steps(now)
        for j, kind in due:
            rare.setdefault(j, []).append([kind, None])
        block.payload = (now, streams, rare, due)  # due: rows still to prepare (``_block_rare``)
        block.encoded, block.parts = [], []  # the parts' frames are no longer needed (``block.frame`` holds their rows)
        return True

    def _block_rare(self, block: Block) -> bool:
        """The second piece of a block's messages: its markers' and margins' CDR rows (a
        diagnostics message stays unprepared). False if there was nothing left to do."""
        now, _, rare, due = block.payload
        if not due:
            return False
        prepared = self._prepared(self._rare_rows(block.frame, due, now))
        for j, kind in due:
            for item in rare[j]:
                if item[0] == kind:
                    item[1] = prepared.get((j, kind))
        due.clear()
        return True

    def _serve_rows(self, block: Block, lo: int, hi: int) -> None:
        """Hand rows ``lo:hi`` of a block to the DDS publishers and a Foxglove client watching a
        topic, in the order of ``_emit`` (at each step the streams in table order, then
        Foxglove's, then the rare messages); the recording takes them with ``_record_block`` (the
        rare messages' records wait in ``block.deferred`` until then)."""
        now, streams, rare, _ = block.payload
        viz = self.viz
        watched = [] if viz is None else [(topic, idx_list, data) for _, topic, idx_list, _, data in streams
                                          if viz.has_subscribers(topic)]
        sends = [(pub, idx_list, data) for pub, _, idx_list, _, data in streams]
        self._deferred = block.deferred
        try:
            for j in range(lo, hi):
                for pub, idx_list, data in sends:
                    i = bisect.bisect_left(idx_list, j)
                    if i < len(idx_list) and idx_list[i] == j:
                        self._send(pub, data[i].tobytes())
                for topic, idx_list, data in watched:
                    i = bisect.bisect_left(idx_list, j)
                    if i < len(idx_list) and idx_list[i] == j:
                        viz.write(topic, data[i].tobytes(), max(int(now[j]), 1))
                for kind, data in rare.get(j, ()):
                    self._hand_out_rare(kind, block.frame, j, int(now[j]), data, record=True)
        finally:
            self._deferred = None

    def _record_block(self, block: Block, hi: int) -> None:
        """Record rows ``block.recorded:hi`` of a served block and the rare messages held for it,
        as one batch (the recorder writes a batch in log-time order)."""
        rec = self.recorder
        lo = block.recorded
        block.recorded = max(lo, hi)
        if rec is None or block.payload is None or (hi <= lo and not block.deferred):
            return
        now, streams = block.payload[:2]
        with rec.batch():
            for _, topic, idx_list, idx, data in streams:
                a, b = bisect.bisect_left(idx_list, lo), bisect.bisect_left(idx_list, hi)
                if b > a:
                    rec.write_rows(topic, data[a:b], np.maximum(now[idx[a:b]], 1))
            for topic, data, log_time in block.deferred:
                rec.write(topic, data, log_time)
        block.deferred.clear()

    def _ahead_wanted(self) -> bool:
        """Real-time blocks from frames computed ahead while no input can arrive: no publisher
        matched on the input topics (looked up at most every ``INPUT_CHECK_S`` of wall time while
        not ahead; once ahead, an input that arrives settles the engine and ends it)."""
        if self._ahead is not None:
            return True
        now = time.monotonic()
        if now - self._inputs_checked_wall < INPUT_CHECK_S:
            return False
        self._inputs_checked_wall = now
        return not self._inputs_matched()

    def _inputs_matched(self) -> bool:
        """Whether a publisher is matched on ``stage/setpoint`` or ``stage/trajectory``."""
        return bool(self.count_publishers(self.topic_setpoint) or self.count_publishers(self.topic_trajectory))

    def _ahead_steps(self, first: int, duration_ns: int) -> int:
        """Steps of a block computed ahead from step ``first``: ``AHEAD_S``, not past sim.duration."""
        steps = max(1, min(int(round(AHEAD_S / self.engine.dt)), AHEAD_MAX_STEPS))
        if duration_ns > 0:
            steps = max(1, min(steps, self._steps_left(first, duration_ns)))
        return steps

    def _serve_ahead(self, steps: int, every: int, duration_ns: int) -> None:
        """Send the next ``steps`` rows (at most to the end of the current block) from frames
        computed ahead, computing a block now if none is ready (at the start, after a boundary
        that applied something, or when the pieces of ``_prepare_ahead`` fell behind)."""
        ahead = self._ahead
        if ahead is None:
            ahead = self._ahead = Lookahead(self.engine)
        self._finish_block()
        block = ahead.current
        if block is None:
            size = self._ahead_steps(ahead.served, duration_ns)
            if ahead.prepare_advance(size) is None:
                ahead.start(min(size, AHEAD_PIECE_STEPS))  # a short first block: this tick waits for it
            block = ahead.current
        if block.payload is None:
            self._block_payload(block, every)
        self._block_rare(block)  # if the pieces of ``_prepare_ahead`` have not done it yet
        block, lo, hi = ahead.serve(steps)
        self._serve_rows(block, lo, hi)
        if (hi - block.recorded) * self.engine.dt >= RECORD_AHEAD_S:
            self._record_block(block, hi)
        self._finish_block()

    def _finish_block(self) -> None:
        """A fully served block: record it and make its engine the node's."""
        ahead = self._ahead
        block = ahead.finish()
        if block is None:
            return
        self._record_block(block, len(block.frame))
        with self._queue_lock:  # callbacks check values against the engine under this lock
            self.engine = ahead.engine

    def _prepare_ahead(self, every: int) -> None:
        """One piece of the next block (copy the engine, advance it a piece at a time, build its
        streams' messages a part at a time, then its markers' and margins'), so that no single tick
        does all of it."""
        ahead = self._ahead
        if not ahead.blocks:
            return
        last = ahead.blocks[-1]
        duration_ns = int(round(self.engine.config["sim.duration"] * 1e9))
        if last.payload is None:
            self._payload_piece(last, every)
        elif self._block_rare(last):
            pass
        elif len(ahead.blocks) == 1 and not (0 < duration_ns <= self._time_offset_ns + last.end * self._dt_ns):
            if not ahead.prepare_copy():
                ahead.prepare_advance(self._ahead_steps(last.end, duration_ns), AHEAD_PIECE_STEPS)

    def _settle(self) -> None:
        """Leave the frames computed ahead: record what was served, bring the engine to exactly
        the served step (``Lookahead.settle``) and drop the rest."""
        ahead = self._ahead
        for block in ahead.blocks:
            if block.first < ahead.served:
                self._record_block(block, min(ahead.served, block.end) - block.first)
        engine = ahead.settle()
        with self._queue_lock:
            self.engine = engine
            self._ahead = None
