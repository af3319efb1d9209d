"""`report` and `replay` on damaged recordings and on bag folders.

One real recording (the installed sim, 5.5 s at 1000 Hz: three or more zstd chunks, cut at 1 MiB
and at the recorder's wall-clock flushes) is damaged in copies: a bit flipped inside the
compressed data of an inner chunk, the footer cut off, a bit flipped in
the summary section (a channel's topic name), the footer's summary pointer corrupted. The oracle of
what is lost is the original file read with mcap's own reader (chunk by chunk), never
ftrm_ros.bag.reader: a damaged chunk must be left out with exactly its messages, said so (where,
which log times, how many per topic), and everything else reported/replayed unchanged; a damaged
end of file must lose nothing. Never a traceback, never a silently different result.
"""
import csv
import io
import shutil

import pytest
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import CRCValidationError, breakup_chunk
from rclpy.serialization import deserialize_message
from test_tools_cli import RawProbe, file_messages, on_the_wire, record_sim, run

DURATION_S = 5.5
DEFAULT_EXCLUDED = ("/parameter_events",)  # replay's default selection (the sim's inputs are never recorded here)


def read_chunks(path):
    """[(chunk index, [(topic, log_time, data)])] of a complete file, in file order, with mcap."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        out = []
        for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            f.seek(ci.chunk_start_offset + 1 + 8)
            records = breakup_chunk(Chunk.read(ReadDataStream(f)), validate_crc=True)
            out.append((ci, [(summary.channels[r.channel_id].topic, r.log_time, r.data)
                             for r in records if isinstance(r, Message)]))
    return out


def flip(data, position, mask=0x01):
    data = bytearray(data)
    data[position] ^= mask
    return bytes(data)


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp("damaged")
    original = record_sim(folder / "run.mcap", DURATION_S)
    chunks = read_chunks(original)
    assert len(chunks) >= 3, [ci.chunk_start_offset for ci, _ in chunks]
    data = original.read_bytes()
    # The inner chunk holding most /diagnostics messages (1 Hz: the one at t = 3 s is always in an
    # inner chunk, and no chunk spans the 4 s between the first and the last).
    damaged = max(range(1, len(chunks) - 1), key=lambda k: sum(t == "/diagnostics" for t, *_ in chunks[k][1]))
    damaged_index, lost = chunks[damaged]
    assert any(t == "/diagnostics" for t, *_ in lost)
    # Chunk record: opcode, length, start, end, size, crc, "zstd" (4 + 4), records length, data.
    data_start = damaged_index.chunk_start_offset + 1 + 8 + 8 + 8 + 8 + 4 + 4 + len("zstd") + 8
    data_length = damaged_index.chunk_length - (data_start - damaged_index.chunk_start_offset)
    # The worst kind of flip: the chunk still decompresses, to altered bytes that only its CRC
    # reveals (a reader that does not check it returns wrong messages silently). Look for one
    # from the middle of the compressed data on, with mcap's own code.
    flipped = folder / "flipped.mcap"
    for k in range(200):
        candidate = flip(data, data_start + data_length // 2 + 7 * k)
        stream = ReadDataStream(io.BytesIO(candidate[damaged_index.chunk_start_offset + 9:]))
        chunk = Chunk.read(stream)
        try:
            altered = [r.data for r in breakup_chunk(chunk, validate_crc=False) if isinstance(r, Message)]
        except Exception:  # noqa: BLE001 - this flip breaks decompression or the records: try the next
            continue
        if altered != [d for _, _, d in lost] and len(altered) == len(lost):
            break
    else:
        pytest.fail("no silent bit flip found in the middle chunk")
    flipped.write_bytes(candidate)
    with open(flipped, "rb") as f:  # with CRCs checked, mcap's own reader refuses it
        with pytest.raises(CRCValidationError, match="crc validation failed in Chunk"):
            list(make_reader(f, validate_crcs=True).iter_messages())
    kept = [m for k, (_, messages) in enumerate(chunks) if k != damaged for m in messages]
    before = [m for _, messages in chunks[:damaged] for m in messages]
    return {"folder": folder, "original": original, "flipped": flipped, "chunks": chunks, "before": before,
            "damaged_index": damaged_index, "lost": lost, "kept": kept, "data": data}


def tip_values(path_or_messages):
    """{stamp ns: w} of /tip/deflection, decoded with rclpy."""
    from geometry_msgs.msg import Vector3Stamped
    out = {}
    for topic, _log_time, data in path_or_messages:
        if topic == "/tip/deflection":
            msg = deserialize_message(data, Vector3Stamped)
            out[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = msg.vector.y
    return out


def csv_tips(path):
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    out = {}
    for row in rows:
        if row["tip_deflection_m"]:
            sec, nsec = row["t_s"].split(".")
            out[int(sec) * 1_000_000_000 + int(nsec)] = float(row["tip_deflection_m"])
    return out


def per_topic(messages):
    counts = {}
    for topic, *_ in messages:
        counts[topic] = counts.get(topic, 0) + 1
    return counts


# --------------------------------------------------------------------------------------------
# A bit flipped inside a compressed chunk
# --------------------------------------------------------------------------------------------

def test_report_on_a_flipped_chunk_reports_the_rest_and_says_what_was_lost(bag, tmp_path):
    proc = run("report", bag["flipped"], "--out", tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "(complete)" not in proc.stdout
    lost, ci = bag["lost"], bag["damaged_index"]
    lost_counts = per_topic(lost)
    assert f"-- DAMAGED: 1 chunk(s) unreadable and left out, {len(lost)} messages lost; reported the rest" in proc.stdout
    detail = ", ".join(f"{t} {n}" for t, n in sorted(lost_counts.items()))
    assert (f"damaged chunk at byte {ci.chunk_start_offset}, log times {ci.message_start_time * 1e-9:.3f} to "
            f"{ci.message_end_time * 1e-9:.3f} s: {len(lost)} messages lost ({detail}); CRC mismatch") in proc.stdout
    # Every other message is there: the per-topic counts, and the tip series value by value.
    kept = bag["kept"]
    counts = per_topic(kept)
    width = max(map(len, counts))
    for topic, n in counts.items():
        assert f"\n  {topic:<{width}}  {n}\n" in proc.stdout, (topic, n)
    assert "recorder drops (gaps in sequence numbers): none" in proc.stdout  # lost != dropped
    expected = tip_values(kept)
    assert len(expected) == DURATION_S * 1000 - lost_counts.get("/tip/deflection", 0)
    assert csv_tips(tmp_path / "flipped_series.csv") == expected
    assert (tmp_path / "flipped_report.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_report_on_a_flipped_chunk_of_a_file_without_footer(bag, tmp_path):
    """The same damage in a file that is read as a stream (its footer is cut off)."""
    from ftrm_ros.tools.report import analyse, summary_text
    path = tmp_path / "flipped_no_footer.mcap"
    path.write_bytes(bag["flipped"].read_bytes()[:-20])
    report = analyse(path)
    lost = bag["lost"]
    assert not report.truncated and len(report.damaged) == 1
    assert report.damaged[0].offset == bag["damaged_index"].chunk_start_offset
    assert report.lost == len(lost)
    kept = bag["kept"]
    assert report.counts == per_topic(kept)
    stamps = report.stamps_ns[report.columns["tip_deflection_m"] == report.columns["tip_deflection_m"]]
    assert dict(zip(stamps.tolist(), report.w[report.w == report.w].tolist())) == tip_values(kept)
    text = summary_text(report)
    assert "DAMAGED" in text and f"{len(lost)} messages lost" in text and "the end of the file is damaged" in text


def test_replay_on_a_flipped_chunk_skips_it_says_so_and_sends_the_rest(ros, bag):
    lost, ci = bag["lost"], bag["damaged_index"]
    diagnostics = [(lt, d) for t, _, lt, d in file_messages(bag["original"]) if t == "/diagnostics"]
    lost_diag = [(lt, d) for t, lt, d in lost if t == "/diagnostics"]
    assert len(diagnostics) == 5 and 1 <= len(lost_diag) < 5  # at 1 ... 5 s
    probe = RawProbe(ros, {"/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"})
    proc = probe.replay(bag["flipped"], "--fast", "--delay", "0.2")
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    assert f"replay: warning: flipped.mcap: skipped a damaged chunk at byte {ci.chunk_start_offset}" in proc.stderr
    n = len(lost_diag)
    assert f"published {5 - n} messages" in proc.stdout
    assert (f"the file is damaged: skipped 1 unreadable chunk(s), {n} messages of the replayed topics lost: "
            f"chunk at byte {ci.chunk_start_offset}") in proc.stdout and f"(/diagnostics {n})" in proc.stdout
    kept = [on_the_wire(d) for lt, d in diagnostics if (lt, d) not in lost_diag]
    ros.wait_for(lambda: len(probe.got["/diagnostics"]) == len(kept), event=probe.event, what="the diagnostics")
    assert probe.got["/diagnostics"] == kept
    # Every default topic (no subscriber needed to count what is sent): all but the lost ones.
    everything = run("replay", bag["flipped"], "--fast", "--delay", "0")
    assert everything.returncode == 0, everything.stderr
    sent = sum(1 for m in bag["kept"] if m[0] not in DEFAULT_EXCLUDED)
    lost_selected = sum(1 for m in lost if m[0] not in DEFAULT_EXCLUDED)
    assert f"published {sent} messages (0 /clock)" in everything.stdout
    assert f"skipped 1 unreadable chunk(s), {lost_selected} messages of the replayed topics lost" in everything.stdout
    # A window that only the damaged chunk's tip messages fill holds nothing readable: an error
    # that says why.
    lost_tips = [lt for t, lt, _ in lost if t == "/tip/deflection"]
    all_tips = [lt for t, _, lt, _ in file_messages(bag["original"]) if t == "/tip/deflection"]
    a, b = min(lost_tips), max(lost_tips)
    window = run("replay", bag["flipped"], "--topics", "/tip/deflection", "--start", f"{a * 1e-9:.9f}",
                 "--end", f"{b * 1e-9:.9f}")
    assert window.returncode == 2 and window.stdout == ""
    assert window.stderr.strip() == (
        f"replay: error: no messages to replay in the window [{a * 1e-9:.3f} s, {b * 1e-9:.3f} s] of flipped.mcap "
        f"(the selected topics have log times {min(all_tips) * 1e-9:.3f} s to {max(all_tips) * 1e-9:.3f} s; "
        f"{len(lost_tips)} messages in the window are lost in damaged chunks)")


def test_resim_stops_at_a_flipped_chunk_and_says_the_file_is_incomplete(bag):
    """mcap_io's default (skip_damaged=False, used by re-simulation): stop at the damaged chunk,
    as at a truncation, instead of reading altered bytes."""
    from ftrm_ros.bag.reader import McapRecording
    rec = McapRecording(bag["flipped"])
    read = [(c.topic, m.log_time, m.data) for c, m in rec.messages(log_time_order=False)]
    assert read == bag["before"] and rec.truncated
    assert rec.tail_error == f"damaged chunk at byte {bag['damaged_index'].chunk_start_offset} " \
                             "(CRC mismatch (the chunk's data was altered))"


# --------------------------------------------------------------------------------------------
# A damaged end of file: nothing is lost
# --------------------------------------------------------------------------------------------

def damage_end(data, how):
    footer_at = len(data) - 8 - 29  # opcode 1, length 8, summary_start 8, summary_offset_start 8, crc 4
    if how == "footer_cut_off":
        return data[:-20]
    if how == "topic_flipped_in_the_summary":
        summary_start = int.from_bytes(data[footer_at + 9:footer_at + 17], "little")
        at = data.rfind(b"/tip/deflection")
        assert at > summary_start  # the Channel record of the summary section
        return flip(data, at + len("/tip/deflectio"), 0x01)  # "/tip/deflectioo"
    if how == "summary_pointer_corrupted":
        return flip(data, footer_at + 9 + 1, 0x04)
    raise ValueError(how)


@pytest.fixture(scope="module")
def original_report(bag, tmp_path_factory):
    from ftrm_ros.tools.report import analyse, write_csv
    out = tmp_path_factory.mktemp("original") / "series.csv"
    report = analyse(bag["original"])
    assert report.stats["samples"] == DURATION_S * 1000 and not report.truncated
    write_csv(report, out)
    return report, out.read_text()


@pytest.mark.parametrize("how", ["footer_cut_off", "topic_flipped_in_the_summary", "summary_pointer_corrupted"])
def test_report_on_a_damaged_end_of_file_loses_nothing(bag, original_report, tmp_path, how):
    from ftrm_ros.tools.report import analyse, summary_text, write_csv
    path = tmp_path / f"{how}.mcap"
    path.write_bytes(damage_end(bag["data"], how))
    report = analyse(path)
    assert not report.truncated and not report.damaged and report.summary_error, report.summary_error
    reference, reference_csv = original_report
    assert report.counts == reference.counts == per_topic(file_messages(bag["original"]))
    write_csv(report, tmp_path / "series.csv")
    assert (tmp_path / "series.csv").read_text() == reference_csv  # every value, to the bit
    text = summary_text(report)
    assert "(data section complete, nothing lost; the end of the file is damaged or missing" in text
    assert "TRUNCATED" not in text and "DAMAGED" not in text


def test_report_and_replay_executables_on_a_damaged_summary(ros, bag, original_report, tmp_path):
    """Before the summary CRC was checked, the flipped topic name in the summary made every tip
    message arrive on "/tip/deflectioo": report found no tip deflection, replay republished it
    there. Now the file is read as a stream, from the data section's own records."""
    path = tmp_path / "summary.mcap"
    path.write_bytes(damage_end(bag["data"], "topic_flipped_in_the_summary"))
    proc = run("report", path, "--out", tmp_path / "out")
    assert proc.returncode == 0, proc.stderr
    assert "unreadable summary section (ValueError: summary CRC mismatch); read as a stream" in proc.stdout
    assert (tmp_path / "out" / "summary_series.csv").read_text() == original_report[1]
    diagnostics = [on_the_wire(d) for t, _, _, d in file_messages(bag["original"]) if t == "/diagnostics"]
    probe = RawProbe(ros, {"/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"})
    replayed = probe.replay(path, "--fast", "--delay", "0.2")
    assert replayed.returncode == 0, replayed.stderr
    assert "has no usable summary/footer (unreadable summary section" in replayed.stderr
    assert "its data section is complete: replayed it as a stream" in replayed.stdout
    ros.wait_for(lambda: len(probe.got["/diagnostics"]) == len(diagnostics), event=probe.event,
                 what="every /diagnostics message")
    assert probe.got["/diagnostics"] == diagnostics
    # What the replay would publish on every default topic: the original topics, every message.
    from ftrm_ros.bag.reader import McapRecording
    from ftrm_ros.tools.replay import Replayer
    replayer = Replayer(McapRecording(path))
    replayer.plan()
    original = file_messages(bag["original"])
    with open(bag["original"], "rb") as f:
        recorded_topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert set(replayer.topics) == recorded_topics - set(DEFAULT_EXCLUDED) - {"/stage/setpoint", "/stage/trajectory"}
    sent = [(c.topic, m.log_time, m.data) for c, m in replayer.rec.messages(skip_damaged=True)
            if replayer._topic_for(c) is not None]
    assert sent == [(t, lt, d) for t, _, lt, d in original if t not in DEFAULT_EXCLUDED]


# --------------------------------------------------------------------------------------------
# Bag folders (rosbag2 layout; metadata.yaml optional)
# --------------------------------------------------------------------------------------------

def metadata_yaml(*names):
    files = "\n".join(f"    - {n}" for n in names)
    return f"rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  relative_file_paths:\n{files}\n"


def test_a_bag_folder_with_one_recording_is_read(bag, tmp_path, capsys):
    folder = tmp_path / "bag_one"
    folder.mkdir()
    shutil.copy(bag["original"], folder / "bag_one_0.mcap")
    from ftrm_ros.tools.report import main as report_main
    assert report_main([str(folder), "--out", str(tmp_path / "out")]) == 0
    assert capsys.readouterr().out.startswith("ftrm_ros report: bag_one_0.mcap\n")
    assert csv_tips(tmp_path / "out" / "bag_one_0_series.csv") == tip_values(
        [(t, lt, d) for t, _, lt, d in file_messages(bag["original"])])
    replayed = run("replay", folder, "--topics", "/diagnostics", "--fast", "--delay", "0")
    assert replayed.returncode == 0, replayed.stderr
    assert "replaying 1 topics from bag_one_0.mcap" in replayed.stderr and "published 5 messages" in replayed.stdout


def test_bag_folders_with_no_or_several_recordings_are_clear_errors(bag, tmp_path, capsys):
    from ftrm_ros.bag.reader import resolve_recording_path
    from ftrm_ros.tools.replay import main as replay_main
    from ftrm_ros.tools.report import main as report_main
    empty = tmp_path / "empty"
    empty.mkdir()
    sqlite = tmp_path / "sqlite"
    sqlite.mkdir()
    (sqlite / "bag_0.db3").write_bytes(b"SQLite format 3\0")
    (sqlite / "metadata.yaml").write_text(metadata_yaml())  # no files listed: not usable
    split = tmp_path / "split"
    split.mkdir()
    for name in ("split_1.mcap", "split_0.mcap"):
        shutil.copy(bag["original"], split / name)
    cases = {empty: f"{empty}: a folder without a .mcap recording",
             sqlite: f"{sqlite}: a folder without a .mcap recording (only bag_0.db3: only MCAP is supported)",
             split: f"{split}: the folder holds 2 .mcap files (split_0.mcap, split_1.mcap); a recording split "
                    "into several files is not supported: give one file"}
    for folder, message in cases.items():
        assert report_main([str(folder), "--out", str(tmp_path / "out")]) == 2
        assert capsys.readouterr().err == f"report: error: {message}\n"
        assert replay_main([str(folder)]) == 2
        assert capsys.readouterr().err == f"replay: error: {message}\n"
    # metadata.yaml names the recording, as `ros2 bag` reads it: the one listed file is read ...
    (split / "metadata.yaml").write_text(metadata_yaml("split_1.mcap"))
    assert resolve_recording_path(split) == split / "split_1.mcap"
    # ... several listed (a split bag) or a listed file missing: errors naming them, in their order.
    (split / "metadata.yaml").write_text(metadata_yaml("split_1.mcap", "split_0.mcap"))
    assert replay_main([str(split)]) == 2
    assert capsys.readouterr().err == (f"replay: error: {split}: metadata.yaml lists 2 .mcap files (split_1.mcap, "
                                       "split_0.mcap); a recording split into several files is not supported: "
                                       "give one file\n")
    (split / "metadata.yaml").write_text(metadata_yaml("split_2.mcap"))
    assert report_main([str(split)]) == 2
    assert capsys.readouterr().err == (f"report: error: {split}: metadata.yaml lists split_2.mcap, which is not "
                                       "in the folder\n")
    assert not (tmp_path / "out").exists()
