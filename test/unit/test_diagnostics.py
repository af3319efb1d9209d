"""The simulator status's hysteresis (``ftrm_ros.ros.diagnostics.Health``): no flapping at rest,
one steady warning for an intermittent fault, and what each counter means."""
from ftrm_ros.ros.diagnostics import BEHIND_S, HOLD_REPORTS, Health, Sample

LATE = "falling behind real time"
SHED = "publishing slower than the loop (middleware stalled): oldest messages dropped"


def sample(**changes) -> Sample:
    values = dict(lag_s=0.001, paused=False, lost_real_time_s=0.0, dropped_publications=0,
                  failed_publications=0, large_deflection=False, last_error="")
    values.update(changes)
    return Sample(**values)


def test_a_healthy_loop_with_late_wake_ups_never_warns():
    health = Health()
    # Wake-ups up to 40 ms late (caught up by the next block) are not "falling behind".
    reports = [health.update(sample(lag_s=lag)) for lag in [0.001, 0.04, 0.0, 0.03, 0.002] * 20]
    assert reports == [[]] * 100


def test_lost_real_time_warns_and_holds_for_the_hold_time_then_clears():
    health = Health()
    assert health.update(sample()) == []
    got = [health.update(sample(lost_real_time_s=0.5))]  # real time was lost since the last report
    got += [health.update(sample(lost_real_time_s=0.5)) for _ in range(HOLD_REPORTS + 2)]
    assert got == [[LATE]] * HOLD_REPORTS + [[]] * 3


def test_an_intermittent_fault_is_one_steady_warning_not_a_flapping_one():
    health = Health()
    health.update(sample())
    lost, levels = 0.0, []
    for k in range(30):
        if k % 2 == 0:  # real time lost in every other report: the old status alternated OK/WARN
            lost += 0.3
        levels.append(bool(health.update(sample(lost_real_time_s=lost))))
    assert all(levels), levels


def test_behind_schedule_warns_only_beyond_the_threshold_and_never_while_paused():
    health = Health()
    health.update(sample())
    assert health.update(sample(lag_s=BEHIND_S * 0.99)) == []
    assert health.update(sample(lag_s=BEHIND_S * 1.01)) == [LATE]
    paused = Health()
    paused.update(sample(paused=True))
    assert [paused.update(sample(paused=True, lag_s=10.0)) for _ in range(3)] == [[]] * 3


def test_shedding_and_failures_are_reported_from_their_counters():
    health = Health()
    assert health.update(sample(dropped_publications=5)) == [SHED]  # counters start at zero
    for _ in range(HOLD_REPORTS - 1):
        assert health.update(sample(dropped_publications=5)) == [SHED]  # held
    assert health.update(sample(dropped_publications=5)) == []
    assert health.update(sample(dropped_publications=9)) == [SHED]
    failing = health.update(sample(dropped_publications=9, failed_publications=1, last_error="boom"))
    assert failing == [SHED, "publishing failed: boom"]


def test_a_pause_ends_a_held_falling_behind_and_is_never_late_itself():
    health = Health()
    assert health.update(sample(lost_real_time_s=0.4)) == [LATE]
    assert health.update(sample(lost_real_time_s=0.4, paused=True, lag_s=3.0)) == []
    assert health.update(sample(lost_real_time_s=0.4)) == []  # resumed, nothing new


def test_large_deflection_is_a_state_shown_exactly_while_it_lasts():
    health = Health()
    flags = [True, False, True, True, False]
    got = [health.update(sample(large_deflection=f)) for f in flags]
    assert [bool(r) for r in got] == flags
    assert got[0] == ["tip deflection above 3 % of L: past linear theory"]


def test_steps_past_buckling_warn_with_the_load_and_the_count_then_clear():
    """The engine's cumulative count of steps at or past the buckling load: a rise is reported
    (with the load and the steps since the last report) and held like the other events."""
    health = Health()
    assert health.update(sample(buckled_steps=0, buckling_load=86.2178)) == []
    got = health.update(sample(buckled_steps=12, buckling_load=86.2178))
    assert got == ["arm compressed at or past its buckling load (86.22 m/s^2 along it) for 12 steps: "
                   "the linear model diverges there"]
    held = [health.update(sample(buckled_steps=12, buckling_load=86.2178)) for _ in range(HOLD_REPORTS)]
    assert held == [got] * (HOLD_REPORTS - 1) + [[]]
