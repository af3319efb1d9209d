"""From frames to sinks: what the `sim` node does with each block the engine advances (issue 10's
"engine → frames → sinks").

``FrameSinks`` is the half of :class:`ftrm_ros.ros.node.SimNode` that consumes a
:class:`ftrm_ros.sim.frames.Frame`: the high-rate topics become CDR rows for the whole block
(``ftrm_ros.bag.cdr``; one-row blocks, the real-time case, packed with ``struct``) handed as one
batch to the recorder and, message by message in step order, to the DDS publishers (directly, or
through the :class:`ftrm_ros.ros.outbox.Outbox` while the middleware stalls) and to a Foxglove
client watching the topic; markers and margins become CDR rows for the block too (one batch per
topic for the recorder), and each diagnostics message is built when it goes out.
It is a mixin of the node (it reads the node's engine, publishers, recorder and counters), kept
in its own file so that the node file holds set-up, callbacks and the loop only.
"""
from __future__ import annotations

import contextlib
import threading
import time

import numpy as np
from rclpy.serialization import serialize_message

from ftrm_ros.bag import cdr
from ftrm_ros.model.stability import is_large_deflection
from ftrm_ros.ros import diagnostics
from ftrm_ros.ros.floquet import statuses as floquet_statuses
from ftrm_ros.sim.frames import Frame

MARKER_RATE_HZ = 30.0
MARGINS_RATE_HZ = 10.0
DIAGNOSTICS_RATE_HZ = 1.0
#: The messages built at their own rate on the simulation clock, in the order they go out at one step.
RARE_RATES_HZ = {"marker": MARKER_RATE_HZ, "margins": MARGINS_RATE_HZ, "diagnostics": DIAGNOSTICS_RATE_HZ}


class FrameSinks:
    """The node's outputs of a block (mixin of ``SimNode``; see the module docstring)."""

    def _emit(self, frame: Frame, every: int) -> None:
        """Hand a block's outputs to the sinks, in step order: the DDS publishers and the recording.

        The high-rate topics (every ``every`` steps; ``/clock`` at ``sim.clock_rate``) become CDR
        rows for the whole block at once (``ftrm_ros.bag.cdr``) and go to the recorder as one batch,
        which writes them in log-time order, and message by message in step order to the DDS
        publishers and to a Foxglove client watching the topic; markers and margins likewise (their
        rows built for the block), diagnostics built one by one at their turn. As fast as
        possible, nothing is published on a topic that no subscriber matches (a latched margins
        message is republished only when it changes).
        """
        now = self._time_offset_ns + frame.steps * self._dt_ns
        rare = self._rare_steps(now)
        rec, viz = self.recorder, self.viz
        streams = self._stream_rows(frame, now, every)
        # Per message, in step order: the DDS publishers, and a Foxglove client watching a topic
        # (so it never sees a stamp older than the last one it got).
        entries = [(pub, None, idx, data) for pub, _, idx, data in streams
                   if self._realtime or pub.get_subscription_count()]
        entries += [(None, topic, idx, data) for _, topic, idx, data in streams
                    if viz is not None and viz.has_subscribers(topic)]
        if rec is not None and not self._realtime:
            self._wait_for_recorder(sum(idx.size for _, _, idx, _ in streams) + len(rare))
        with rec.batch() if rec is not None else contextlib.nullcontext():
            if rec is not None:
                for _, topic, idx, data in streams:
                    rec.write_rows(topic, data, np.maximum(now[idx], 1))
            # Markers and margins are built for the whole block (CDR rows) and recorded as one
            # batch each; diagnostics are built one by one, at their turn (they read the loop's state).
            built = self._rare_rows(frame, rare, now)
            if rec is not None:
                for kind, (steps, data) in built.items():
                    rec.write_rows(self.topics[kind], data, np.maximum(now[steps], 1))
            prepared = self._prepared(built)
            if not entries:
                for j, kind in rare:
                    self._hand_out_rare(kind, frame, j, int(now[j]), prepared.get((j, kind)), record=False)
                return
            # The streams (DDS in table order, then Foxglove) before the rare ones at one step.
            events = [(int(j), k, i) for k, (_, _, idx, _) in enumerate(entries) for i, j in enumerate(idx.tolist())]
            events += [(j, len(entries) + rank, kind) for rank, (j, kind) in enumerate(rare)]
            for j, k, item in sorted(events):
                if k >= len(entries):
                    self._hand_out_rare(item, frame, j, int(now[j]), prepared.get((j, item)), record=False)
                    continue
                pub, topic, _, data = entries[k]
                if pub is not None:
                    self._send(pub, data[item].tobytes())
                else:
                    viz.write(topic, data[item].tobytes(), max(int(now[j]), 1))

    def _rare_rows(self, frame: Frame, rare: list[tuple[int, str]], now: np.ndarray) -> dict:
        """kind -> (rows of ``frame``, CDR rows) of the markers and margins due in a block
        (``rare``, from ``_rare_steps``): built at once, as the streams are."""
        built = {}
        if not rare:  # most real-time periods
            return built
        for kind in ("marker", "margins"):
            steps = np.array([j for j, k in rare if k == kind], dtype=np.int64)
            if not steps.size:
                continue
            if kind == "marker":
                eng = self.engine
                data = self._marker.encode_rows(eng, eng.margins_version, now[steps], frame.carriage[steps],
                                                [eta[steps] for eta in frame.plane_eta])
            else:
                data = self._margins_rows(steps.size)
            built[kind] = (steps, data)
        return built

    @staticmethod
    def _prepared(built: dict) -> dict:
        """(row, kind) -> that message's CDR row, from ``_rare_rows``."""
        return {(j, kind): data[i] for kind, (steps, data) in built.items() for i, j in enumerate(steps.tolist())}

    def _hand_out_rare(self, kind: str, frame: Frame, j: int, now: int, data: np.ndarray | None,
                       record: bool) -> None:
        """Publish the marker or margins message due at row ``j`` from its prepared CDR row
        ``data`` (and record it, if ``record``), or build, publish and record the diagnostics
        due there (``data`` None: never prepared, they report the loop's state when they go
        out, and the engine's counters as of row ``j``)."""
        pub = self._rare_publisher(kind)
        send = self._realtime or pub.get_subscription_count() > 0
        if kind == "diagnostics":
            self._publish_diagnostics(now, float(frame.tip[j]), send, row=(frame, j))
        elif send or self.viz is not None or (record and self.recorder is not None):
            self._publish(pub, self.topics[kind], data.tobytes(), now, send, record=record)

    def _takes(self, pub) -> bool:
        """Whether anyone takes ``pub``'s messages now: the recording, real-time publishing (every
        topic, always), a matched DDS subscriber or a Foxglove client."""
        return (self.recorder is not None or self._realtime or pub.get_subscription_count() > 0
                or (self.viz is not None and self.viz.has_subscribers(pub.topic_name)))

    def _rare_steps(self, now: np.ndarray) -> list[tuple[int, str]]:
        """(step in the frame, kind) of the markers, margins and diagnostics due in a block that
        anyone takes (``_takes``), in step order and, at one step, in that order."""
        due = [(int(j), rank, kind) for rank, (kind, rate) in enumerate(RARE_RATES_HZ.items())
               if self._takes(self._rare_publisher(kind))
               for j in np.flatnonzero(now % int(round(1e9 / rate)) < self._dt_ns)]
        return [(j, kind) for j, _, kind in sorted(due)]

    def _rare_publisher(self, kind: str):
        return {"marker": self.pub_marker, "margins": self.pub_margins, "diagnostics": self.pub_diagnostics}[kind]

    def _wait_for_recorder(self, count: int) -> None:
        """As fast as possible nothing may be lost: wait until the recorder's queue has room for
        ``count`` more messages (it never blocks a caller itself; in real time it drops, counted)."""
        rec = self.recorder
        room = getattr(rec, "max_queue", None)
        if room is None or rec.closed:
            return
        count = min(count, room)  # a block larger than the queue (never planned) must not wait forever
        while rec.messages_queued + count > room and not self._stop.is_set() and rec.error is None \
                and not rec.closed:
            self._stop.wait(0.001)

    # -- publishing -----------------------------------------------------------------------------
    def _publish(self, pub, topic: str, msg, at_ns: int | None = None, send: bool = True,
                 record: bool = True) -> None:
        """Publish ``msg`` (``_send``, unless not ``send``) and, unless not ``record``, record it
        at ``at_ns`` (default: now), serialised once; a Foxglove client gets it too."""
        data = msg if isinstance(msg, bytes) or (self.recorder is None and self.viz is None) else serialize_message(msg)
        if send:
            self._send(pub, data)
        log_time = max(self.now_ns if at_ns is None else at_ns, 1)
        if self.recorder is not None and record:
            if self._deferred is not None:  # served from a block: recorded with the block's rows
                self._deferred.append((topic, data, log_time))
            else:
                self.recorder.write(topic, data, log_time)
        if self.viz is not None:
            self.viz.write(topic, data, log_time)

    def _send(self, pub, data) -> None:
        """Publish a message or its CDR bytes, directly or through the ``Outbox`` while the
        middleware is slow.

        Publishing is done in place while it is healthy (handing every message to another
        thread cost ~5 points of a core at 1 kHz and 15 % of the fast mode, measured). When the
        loop falls behind real time while publishing takes a large share of it (``LATE_S``,
        ``PUBLISH_SHARE``: a stalled middleware, e.g. a SIGKILLed subscriber makes Fast DDS ~6×
        slower until its lease expires), publishing goes to the outbox for ``DIVERT_S``, so the
        loop keeps real time; the outbox drops its oldest messages past its
        capacity (counted) in real time, and makes the loop wait as fast as possible. The order of
        messages is kept: publishing goes direct again only once the outbox is idle.
        """
        if self._publish_direct:  # decided once a tick by the physics thread (``_choose_publishing``)
            start = time.perf_counter()
            try:
                pub.publish(data)
            except Exception:  # noqa: BLE001 - re-raised unless the context is down
                if self.context.ok():
                    raise
                # SIGINT/SIGTERM shut the context down mid-step: nobody can receive this any
                # more, but the step is counted, so it is still recorded and the loop ends at its
                # next check of the context.
            self._tick_publish_s += time.perf_counter() - start
        else:
            if not isinstance(data, bytes):
                data = serialize_message(data)
            on_loop = threading.current_thread() is getattr(self, "_loop", None)
            self.outbox.put(pub, data, droppable=pub in self._stream_publishers, block=not self._realtime,
                            kick=not on_loop or self.paused)

    def _choose_publishing(self) -> None:
        """Direct or through the outbox, for this tick (physics thread; see ``_publish``)."""
        self._realtime = self.engine.config["sim.realtime_factor"] > 0
        self._tick_publish_s = 0.0
        outbox = self.outbox
        if not outbox.alive:  # never expected (its loop catches everything); then publish in place
            self._publish_direct = True
            return
        self._publish_direct = (not self._realtime or time.monotonic() >= self._divert_until) and outbox.idle

    def _stream_rows(self, frame: Frame, now: np.ndarray, every: int) -> list:
        """(publisher, topic, row indices into ``frame``, CDR rows) of the high-rate topics due in
        ``frame`` (stamped ``now`` [ns]) that anyone takes: the recording, real-time publishing,
        or a matched subscriber. Published and recorded as the same bytes."""
        wanted = self._takes
        out = []
        rows = np.flatnonzero(frame.steps % every == 0)
        if rows.size and any(wanted(pub) for pub in (self.pub_deflection, self.pub_position, self.pub_joints,
                                                     self.pub_modes)):
            encode = self._one_row if rows.size == 1 else self._rows
            out += [(pub, topic, rows, data) for (pub, topic), data in zip(
                ((self.pub_deflection, self.topic_deflection), (self.pub_position, self.topic_position),
                 (self.pub_joints, self.topic_joints), (self.pub_modes, self.topic_modes)), encode(frame, rows, now))]
        config = self.engine.config
        if config["sim.publish_clock"] and self.pub_clock is not None:
            # On the continuous simulation clock (as the markers), so its spacing holds across a reset.
            period_ns = max(1, int(round(1.0 / (config["sim.clock_rate"] * self.engine.dt)))) * self._dt_ns
            ticks = np.flatnonzero(now % period_ns < self._dt_ns)
            if ticks.size and wanted(self.pub_clock):
                data = cdr.clock_row(int(now[ticks[0]])) if ticks.size == 1 else cdr.clock(now[ticks])
                out.append((self.pub_clock, self.topics["clock"], ticks, data))
        return out

    def _modes_dims(self) -> tuple | None:
        """The labelled layout of ``modes`` and ``stability/margins`` with two planes (None: one
        plane, the paper's one-dimensional ``mode`` layout)."""
        planes = self.engine.planes
        if len(planes) == 1:
            return None
        n = planes[0].modal.num_modes
        return (("plane", len(planes), len(planes) * n), ("mode", n, n))

    def _rows(self, frame: Frame, rows: np.ndarray, now: np.ndarray) -> tuple:
        """CDR rows of tip/deflection, tip/position, joint_states and modes at ``rows``, vectorised
        (``ftrm_ros.bag.cdr``): what a block of many steps takes."""
        t, d, p = now[rows], frame.deflection[rows], frame.tip_position[rows]
        dims = self._modes_dims()
        eta = frame.eta[rows] if dims is None else np.concatenate([e[rows] for e in frame.plane_eta], axis=1)
        return (cdr.vector3_stamped(t, d[:, 0], d[:, 1], d[:, 2], "stage"),
                cdr.point_stamped(t, p[:, 0], p[:, 1], p[:, 2], "world"),
                cdr.joint_state(t, self.engine.geometry.joints, frame.joint_position[rows], frame.joint_velocity[rows],
                                frame.joint_effort[rows]),
                cdr.float64_multiarray(eta, "mode") if dims is None else cdr.float64_multiarray_dims(eta, dims))

    def _one_row(self, frame: Frame, rows: np.ndarray, now: np.ndarray) -> tuple:
        """The same four messages for a single row (a real-time block of one publish period), packed
        with ``struct`` instead of numpy: the same bytes, ~20× cheaper per message."""
        r = int(rows[0])
        t = int(now[r])
        d, p = frame.deflection[r].tolist(), frame.tip_position[r].tolist()
        dims = self._modes_dims()
        eta = frame.eta[r].tolist() if dims is None else [x for e in frame.plane_eta for x in e[r].tolist()]
        return (cdr.vector3_stamped_row(t, *d, "stage"),
                cdr.point_stamped_row(t, *p, "world"),
                cdr.joint_state_row(t, self.engine.geometry.joints, frame.joint_position[r].tolist(),
                                    frame.joint_velocity[r].tolist(), frame.joint_effort[r].tolist()),
                cdr.float64_multiarray_row(eta, "mode") if dims is None else cdr.float64_multiarray_dims_row(eta, dims))

    def _margins_rows(self, n: int) -> np.ndarray:
        """``stability/margins`` as CDR rows, ``(n, size)`` uint8, all alike: the modes' margins
        now (``engine.margins`` or, with two planes, each plane's in the labelled layout)."""
        dims = self._modes_dims()
        if dims is None:
            values = np.asarray(self.engine.margins.margin, dtype=float)
            return cdr.float64_multiarray(np.broadcast_to(values, (n, values.size)), "mode")
        values = np.concatenate([p.margins.margin for p in self.engine.planes])
        return cdr.float64_multiarray_dims(np.broadcast_to(values, (n, values.size)), dims)

    def _publish_margins(self, at_ns: int | None = None, send: bool = True) -> None:
        self._publish(self.pub_margins, self.topics["margins"], self._margins_rows(1)[0].tobytes(), at_ns, send)

    def _lag_s(self) -> float:
        """How far the loop is behind its schedule now [s] (0 as fast as possible or paused)."""
        rtf = self.engine.config["sim.realtime_factor"]
        if rtf <= 0 or self.paused:
            return 0.0
        due = self._anchor_wall + (self.step_index - self._anchor_step) * self.engine.dt / rtf
        return max(0.0, time.monotonic() - due)

    def _publish_diagnostics(self, now: int, tip: float, send: bool = True, record: bool = True,
                             row: tuple[Frame, int] | None = None) -> None:
        """``/diagnostics`` (``ftrm_ros.ros.diagnostics``): the modes' margins and the loop's health.
        The reports while paused are not recorded (they would repeat one log time). ``row``
        (frame, j): the report of that row, whose buckling counters are the frame's as of row j
        (a block's rows are handed out after the whole block was advanced); else the engine's."""
        eng = self.engine
        buckled, peak = eng.buckled_steps, eng.peak_compression
        if row is not None and row[0].buckled_steps is not None:
            frame, j = row
            buckled, peak = int(frame.buckled_steps[j]), float(frame.peak_compression[j])
        prefix = self.get_fully_qualified_name()
        large = is_large_deflection(tip, eng.modal.beam.length)
        reasons = self.health.update(diagnostics.Sample(
            lag_s=self._lag_s(), paused=self.paused, lost_real_time_s=self.lost_real_time_s,
            dropped_publications=self.outbox.dropped, failed_publications=self.outbox.errors,
            large_deflection=large, last_error=str(self.outbox.last_error), buckled_steps=buckled,
            buckling_load=eng.buckling_load))
        rec = self.recorder
        values = {"achieved_realtime_factor": f"{self.achieved_realtime_factor():.4f}",
                  "step_overruns": str(self.overruns), "lost_real_time [s]": f"{self.lost_real_time_s:.3f}",
                  "simulation_time [s]": f"{now * 1e-9:.3f}", "paused": str(self.paused).lower(),
                  "tip_deflection_over_length": f"{abs(tip) / eng.modal.beam.length:.4f}",
                  "large_deflection": str(large).lower(), "rejected_inputs": str(self.rejected_inputs),
                  "dropped_inputs": str(self.dropped_inputs),
                  "publishing_diverted": str(self.diverted),
                  "dropped_publications": str(self.outbox.dropped),
                  "failed_publications": str(self.outbox.errors),
                  "recording": str(rec.path) if rec else "off"}
        if eng.geometry.axial_loaded:
            values.update({"peak_axial_compression [m/s^2]": f"{peak:.6g}",
                           "buckling_load [m/s^2]": f"{eng.buckling_load:.6g}",
                           "steps_past_buckling": str(buckled)})
        if rec is not None:
            values.update({"recorded_messages": str(rec.messages_written), "dropped_messages": str(rec.messages_dropped),
                           "recording_error": str(rec.error) if rec.error else ""})
        statuses = diagnostics.mode_statuses(prefix, eng.margins, eng.config["stability.tolerance"])
        if self.pub_floquet is not None:
            statuses += floquet_statuses(prefix, self.floquet.result, self.floquet.error)
        statuses.append(diagnostics.simulator_status(prefix, reasons, self.paused, values))
        self._publish(self.pub_diagnostics, self.topics["diagnostics"], diagnostics.array(now, statuses), now, send,
                      record)
