"""Throughput of ftrm_ros.ros.foxglove_live.FoxgloveLive.write_rows, with and without a watcher.

The mix, per simulated millisecond, as CDR rows of :mod:`ftrm_ros.bag.cdr` (encoded beforehand,
not timed): Vector3Stamped (/tip/deflection), PointStamped (/tip/position), JointState
(/joint_states, 1 joint) and Float64MultiArray (/modes, 8 values), handed over in blocks of 100
ms (one ``write_rows`` per topic per block, as the node's publisher thread does). Cases:

- ``no client``: the server runs, nobody is connected;
- ``connected``: a client is connected but subscribed to nothing (the topics are advertised);
- ``subscribed``: a client in another process (this script with ``--client``, a ``websockets``
  client speaking the Foxglove protocol) is subscribed to all four topics and drains its socket;
  it reports how many data frames it received (fewer than sent = dropped by the server's
  per-client backlog of ``--backlog`` messages: the oldest go first when the client lags).

- ``paced``: subscribed, one block per 100 ms of wall time for ``--paced-seconds`` (the node at
  real time): the share of wall time spent in ``write_rows`` and whether the client got every
  message.

Reported: messages/s through ``write_rows`` (wall time of the hand-over calls only), x real time
(simulated seconds / wall seconds of those calls), the worst single ``write_rows`` call, median of
``--reps``. The ``--check`` target: with a subscriber, at least ``TARGET_REALTIME_FACTOR`` x real
time (the node's 1 kHz mix must not be slowed by a watcher), and no message lost in the paced case.

Run: ``AMENT_PREFIX_PATH=.venv .venv/bin/python bench/bench_foxglove.py [--seconds 20] [--check]``.
"""
from __future__ import annotations

import argparse
import asyncio
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PointStamped, Vector3Stamped
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ftrm_ros.bag import cdr
from ftrm_ros.ros.foxglove_live import SUBPROTOCOL, FoxgloveLive

TICK_NS = 1_000_000
BLOCK_TICKS = 100
TARGET_REALTIME_FACTOR = 20.0
TOPICS = {"/tip/deflection": Vector3Stamped, "/tip/position": PointStamped,
          "/joint_states": JointState, "/modes": Float64MultiArray}


def build_blocks(seconds: float) -> list[list[tuple[str, np.ndarray, np.ndarray]]]:
    """Per 100 ms block, (topic, rows, log times) for each of the four topics."""
    blocks = []
    for first in range(0, int(seconds * 1000), BLOCK_TICKS):
        stamps = (np.arange(first, first + BLOCK_TICKS, dtype=np.int64) + 1) * TICK_NS
        t = stamps * 1e-9
        y = 1e-3 * np.sin(15.0 * t)
        blocks.append([
            ("/tip/deflection", cdr.vector3_stamped(stamps, 0.0, y, 0.0, "tip"), stamps),
            ("/tip/position", cdr.point_stamped(stamps, 0.05 * t * t, y, 0.575, "base"), stamps),
            ("/joint_states", cdr.joint_state(stamps, ["stage"], position=(0.05 * t * t)[:, None],
                                              velocity=(0.1 * t)[:, None]), stamps),
            ("/modes", cdr.float64_multiarray(np.outer(y, np.arange(1, 9)), "modes"), stamps),
        ])
    return blocks


def run_case(live: FoxgloveLive, blocks, paced: bool = False) -> dict:
    """Hand every block over (``paced``: one block per 100 ms of wall time, as the node in real
    time); time the calls alone."""
    total, worst, handed = 0.0, 0.0, 0
    start = time.perf_counter()
    for k, block in enumerate(blocks):
        if paced:
            time.sleep(max(0.0, start + k * BLOCK_TICKS * 1e-3 - time.perf_counter()))
        for topic, rows, stamps in block:
            t0 = time.perf_counter()
            handed += live.write_rows(topic, rows, stamps)
            dt = time.perf_counter() - t0
            total += dt
            worst = max(worst, dt)
    messages = sum(rows.shape[0] for block in blocks for _, rows, _ in block)
    return {"messages": messages, "handed": handed, "wall_s": total, "worst_ms": worst * 1e3}


async def client_main(port: int, subscribe: bool, idle_s: float) -> None:
    """Connect, (subscribe to every advertised channel), print 'ready', count data frames until
    ``idle_s`` passes without one after the first or the server closes, print the count."""
    import websockets
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None) as ws:
        seen: dict[str, int] = {}
        while len(seen) < len(TOPICS):
            msg = json.loads(await ws.recv())
            if msg["op"] == "advertise":
                seen.update({c["topic"]: c["id"] for c in msg["channels"]})
        if subscribe:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": cid} for i, cid in enumerate(seen.values())]}))
        print("ready", flush=True)
        frames = 0
        while True:
            try:
                frame = await asyncio.wait_for(ws.recv(), idle_s if frames else 600.0)
            except (TimeoutError, websockets.ConnectionClosed):  # idle, or the server closed
                break
            if isinstance(frame, bytes) and frame[0] == 0x01:
                frames += 1
        print(f"received {frames}", flush=True)


def start_client(port: int, subscribe: bool, live: FoxgloveLive) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--client", str(port)]
                            + ([] if subscribe else ["--no-subscribe"]),
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    if subscribe:
        for topic in TOPICS:
            assert live.wait_for_subscriber(topic, 30.0), topic
    return proc


def measure(case: str, blocks, backlog: int | None, paced: bool = False) -> dict:
    with FoxgloveLive(0, message_backlog_size=backlog) as live:
        for topic, cls in TOPICS.items():
            live.add_topic(topic, cls)
        proc = start_client(live.port, case == "subscribed", live) if case != "no client" else None
        result = run_case(live, blocks, paced)
        if case == "connected":
            live.close()  # nothing will arrive: end the client
        if proc is not None:
            out, _ = proc.communicate(timeout=120)
            result["received"] = int(out.split()[-1])
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per repetition")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--paced-seconds", type=float, default=5.0, help="wall seconds of the paced 1 kHz case")
    ap.add_argument("--backlog", type=int, default=None, help="message_backlog_size (SDK default 1024)")
    ap.add_argument("--check", action="store_true", help=f"exit 1 below {TARGET_REALTIME_FACTOR}x real time")
    ap.add_argument("--client", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--no-subscribe", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.client is not None:
        asyncio.run(client_main(args.client, not args.no_subscribe, idle_s=2.0))
        return 0
    blocks = build_blocks(args.seconds)
    ok = True
    print(f"{args.seconds:g} s simulated, 4 topics at 1 kHz, blocks of {BLOCK_TICKS} ms, median of {args.reps}")
    for case in ("no client", "connected", "subscribed"):
        runs = [measure(case, blocks, args.backlog) for _ in range(args.reps)]
        wall = statistics.median(r["wall_s"] for r in runs)
        messages = runs[0]["messages"]
        factor = args.seconds / wall
        line = (f"{case:>10}: {messages / wall:12,.0f} msg/s  {factor:9,.0f}x real time  "
                f"worst call {max(r['worst_ms'] for r in runs):7.2f} ms  handed {runs[0]['handed']}/{messages}")
        if "received" in runs[0]:
            line += f"  client received {statistics.median(r['received'] for r in runs):,.0f}"
        print(line, flush=True)
        if case == "subscribed" and factor < TARGET_REALTIME_FACTOR:
            ok = False
    paced = build_blocks(args.paced_seconds)
    result = measure("subscribed", paced, args.backlog, paced=True)
    print(f"paced 1 kHz, subscribed, {args.paced_seconds:g} s: write_rows took "
          f"{100 * result['wall_s'] / args.paced_seconds:.2f} % of wall time, worst call {result['worst_ms']:.2f} ms, "
          f"client received {result['received']:,}/{result['messages']:,}", flush=True)
    if result["received"] != result["messages"]:
        ok = False
    if args.check and not ok:
        print(f"FAIL: below {TARGET_REALTIME_FACTOR}x real time with a subscriber, or the paced client "
              "missed messages", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
