"""`info`: what ``ros2 bag info`` prints, checked against the file read by ``mcap`` directly.

The numbers (counts, start, end, types, encodings, QoS offers, size) come from ``mcap``'s own
reader and ``os.stat`` in the test, never from ftrm_ros.bag.reader; a truncated copy is compared
with what ``mcap``'s streaming reader gets before the cut.
"""
import json
import re
import subprocess
import time

import pytest
import yaml
from conftest import next_domain_id, record_short_run
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from ftrm_ros.testing import child_env as env_for
from ftrm_ros.testing import executable


def info(*args):
    return subprocess.run([str(executable("info")), *map(str, args)], env=env_for(next_domain_id()),
                          capture_output=True, text=True, timeout=60)


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    """A real recording of the default scenario (``conftest.record_short_run``)."""
    return record_short_run(tmp_path_factory.mktemp("info") / "run.mcap")


def independent(path):
    """Per topic (type, encoding, count, QoS offers) and the log-time span, read with mcap."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: {"type": summary.schemas[c.schema_id].name, "format": c.message_encoding, "count": 0,
                            "qos": yaml.safe_load(c.metadata["offered_qos_profiles"])}
                  for c in summary.channels.values()}
        times = []
        for _s, channel, message in reader.iter_messages(log_time_order=False):
            topics[channel.topic]["count"] += 1
            times.append(message.log_time)
    return topics, min(times), max(times)


def test_text_is_rosbag2s_layout_with_the_files_numbers(sim_run):
    topics, first, last = independent(sim_run)
    proc = info(sim_run)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    lines = proc.stdout.split("\n")
    assert lines[0] == "" and lines[1] == f"Files:             {sim_run.name}"
    size = sim_run.stat().st_size
    assert lines[2] == f"Bag size:          {size / 1024:.1f} KiB" and 1024 <= size < 1024 ** 2
    assert lines[3:5] == ["Storage id:        mcap", "ROS Distro:        jazzy"]
    assert lines[5] == f"Duration:          {(last - first) // 10**9}.{(last - first) % 10**9:09d}s"
    for line, ns in ((lines[6], first), (lines[7], last)):
        local = time.localtime(ns // 10**9)
        stamp = f"{ns // 10**9}.{ns % 10**9:09d}"
        assert line == (f"{line[:19]}{time.strftime('%b %e %Y %H:%M:%S', local)}.{ns % 10**9:09d} ({stamp})")
    assert lines[6].startswith("Start:  ") and lines[7].startswith("End:    ")
    assert lines[8] == f"Messages:          {sum(t['count'] for t in topics.values())}"
    expected = []
    for name in sorted(topics):
        t = topics[name]
        qos = "; ".join(f"{q['reliability']}, {q['durability']}, {q['history']}"
                        + (f" {q['depth']}" if q["history"] == "keep_last" else "") for q in t["qos"])
        expected.append(f"Topic: {name} | Type: {t['type']} | Count: {t['count']} | "
                        f"Serialization Format: {t['format']} | QoS: {qos}")
    table = lines[9:9 + len(expected)]
    assert [table[0][:19]] + [x[:19] for x in table[1:]] == ["Topic information: "] + [" " * 19] * (len(table) - 1)
    assert [x[19:] for x in table] == expected
    assert "Topic: /stability/margins | Type: std_msgs/msg/Float64MultiArray" in proc.stdout
    assert "reliable, transient_local, keep_last 1" in proc.stdout  # the latched margins
    assert lines[9 + len(expected):] == ["Service:           0", "Service information: ", ""]


def test_json_and_topic_names_agree_with_mcap(sim_run):
    topics, first, last = independent(sim_run)
    proc = info(sim_run, "--json")
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert (data["start_ns"], data["end_ns"], data["duration_ns"]) == (first, last, last - first)
    assert data["bag_size"] == sim_run.stat().st_size and data["counts_from"] == "summary"
    assert data["message_count"] == sum(t["count"] for t in topics.values())
    assert {t["name"]: (t["type"], t["count"], t["serialization_format"], t["offered_qos_profiles"])
            for t in data["topics"]} == {n: (t["type"], t["count"], t["format"], t["qos"]) for n, t in topics.items()}
    assert data["damaged"] == [] and data["truncated"] is False
    names = info(sim_run, "-t")
    assert names.stdout.split() == sorted(topics)


def test_truncated_file_counts_the_readable_part_and_says_so(sim_run, tmp_path):
    with open(sim_run, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(sim_run.read_bytes()[: chunks[-1].chunk_start_offset + chunks[-1].chunk_length // 2])
    counts, times = {}, []
    with open(cut, "rb") as f:
        channels = {}
        try:
            for record in StreamReader(f).records:
                if type(record).__name__ == "Channel":
                    channels[record.id] = record.topic
                elif type(record).__name__ == "Message":
                    counts[channels[record.channel_id]] = counts.get(channels[record.channel_id], 0) + 1
                    times.append(record.log_time)
        except Exception:  # noqa: BLE001 - the tail is cut
            pass
    assert 0 < counts["/tip/deflection"] < 100
    data = json.loads(info(cut, "--json").stdout)
    assert data["counts_from"] == "read" and data["truncated"] is True
    assert {t["name"]: t["count"] for t in data["topics"] if t["count"]} == counts
    assert (data["start_ns"], data["end_ns"], data["message_count"]) == (min(times), max(times), sum(counts.values()))
    text = info(cut)
    assert text.returncode == 0
    assert f"Messages:          {sum(counts.values())}\n" in text.stdout
    assert "ROS Distro:        unknown" in text.stdout  # its rosbag2 record is written at the end
    assert re.search(r"^Warning: +no summary section .*truncated", text.stdout, flags=re.M), text.stdout


def test_damaged_chunk_is_named_with_what_it_lost(sim_run, tmp_path):
    with open(sim_run, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        chunk = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
        lost = {}  # topic -> messages in the log-time span of that chunk (the chunks do not overlap)
        for _s, channel, message in reader.iter_messages(log_time_order=False):
            if chunk.message_start_time <= message.log_time <= chunk.message_end_time:
                lost[channel.topic] = lost.get(channel.topic, 0) + 1
    data = bytearray(sim_run.read_bytes())
    data[chunk.chunk_start_offset + chunk.chunk_length - 10] ^= 0xFF  # inside the compressed records
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    out = info(bad, "--json")
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert [d["offset"] for d in got["damaged"]] == [chunk.chunk_start_offset]
    assert got["damaged"][0]["lost"] == lost
    total = sum(summary.statistics.channel_message_counts.values())
    assert got["message_count"] == total and sum(t["readable"] for t in got["topics"]) == total - sum(lost.values())
    text = info(bad).stdout
    assert f"Damaged:           chunk at byte {chunk.chunk_start_offset}" in text
    assert f"{total - sum(lost.values())} of the {total} recorded messages are readable" in text


def test_errors_exit_2_with_one_line(tmp_path):
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file at all")
    for args, text in (([tmp_path / "missing.mcap"], "no such file"), ([tmp_path / "junk.mcap"], "not an MCAP file"),
                       ([tmp_path / "junk.mcap", "--bogus"], "unrecognized arguments")):
        proc = info(*args)
        assert proc.returncode == 2 and proc.stdout == "", proc
        assert proc.stderr.startswith("info: error:") and text in proc.stderr and len(proc.stderr.splitlines()) == 1
