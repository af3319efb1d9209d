"""ftrm_ros.testing: domain ids reserved across processes, and the line reader."""
import fcntl
import io
import subprocess
import sys

from ftrm_ros import testing

CHILD = """
import sys
from ftrm_ros import testing
ids = [testing.reserve_domain_id() for _ in range(5)]
print(" ".join(map(str, ids)), flush=True)
sys.stdin.read()  # hold them until the parent closes stdin
"""


def locked_by_someone(domain: int) -> bool:
    with open(testing.DOMAIN_LOCK_DIR / f"{domain}.lock", "a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            return True
        fcntl.flock(f, fcntl.LOCK_UN)
        return False


def test_ids_held_by_another_process_are_never_given_out_and_old_ones_are_released():
    child = subprocess.Popen([sys.executable, "-c", CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        theirs = {int(x) for x in testing.LineReader(child.stdout, "child").wait_for(bool, 60).split()}
        assert len(theirs) == 5 and all(1 <= d <= testing.MAX_DOMAIN_ID for d in theirs)
        ours = [testing.reserve_domain_id() for _ in range(testing.MAX_HELD_DOMAINS + 4)]
        assert not theirs & set(ours)
        held_window = testing.MAX_HELD_DOMAINS
        for i, domain in enumerate(ours):  # an id comes back only once 16 newer ones were taken
            assert domain not in ours[max(0, i - held_window + 1):i], (i, ours)
        held = list(testing._held_domains)
        assert held == ours[-testing.MAX_HELD_DOMAINS:]  # the newest 16, oldest first
        assert all(locked_by_someone(d) for d in theirs)  # the child's, still held
        # (Whether the four released ids are free now cannot be checked here: another test run on
        # the machine may have taken them since, which is what releasing them is for.)
    finally:
        child.stdin.close()
        child.wait(timeout=30)


def test_line_reader_finds_a_line_that_is_not_the_first_and_reports_the_end():
    reader = testing.LineReader(io.StringIO("starting\nwarning: x\nready\n"), "fake")
    assert reader.wait_for(lambda line: line == "ready", 5) == "ready"
    assert reader.wait_closed(5) == ["starting", "warning: x", "ready"]
    try:
        reader.wait_for(lambda line: line == "never", 5, "a line that never comes")
    except AssertionError as exc:
        assert "the stream ended" in str(exc) and "a line that never comes" in str(exc)
    else:
        raise AssertionError("wait_for returned for a line that never came")
