"""The coalescing scheduler of the views' jobs: the newest job per key wins, lanes take turns,
a lane never runs on two threads, failures are logged, closed lanes refuse jobs."""

from __future__ import annotations

import threading

import pytest

from workbench.server.coalesce import CoalescingScheduler


def test_a_pending_job_is_replaced_by_a_newer_one_under_the_same_key() -> None:
    scheduler = CoalescingScheduler()
    lane = scheduler.lane("tab")
    gate, ran = threading.Event(), []
    lane.submit("block", gate.wait)  # holds the lane while the jobs below are submitted
    for x in range(5):
        lane.submit("drag", lambda x=x: ran.append(("drag", x)))
    lane.submit("render", lambda: ran.append("render"))
    gate.set()
    assert lane.wait_idle()
    assert ran == [("drag", 4), "render"]
    assert lane.replaced == 4


def test_lanes_take_turns_one_batch_each() -> None:
    scheduler = CoalescingScheduler()
    gate, order = threading.Event(), []
    blocker = scheduler.lane("blocker")
    blocker.submit("hold", gate.wait)  # the only thread is busy while the lanes fill up
    a, b = scheduler.lane("a"), scheduler.lane("b")

    def job(lane, name: str, resubmit: bool):
        def run() -> None:
            order.append(name)
            if resubmit:  # a job that asks for another turn (a render after a drag)
                lane.submit("again", job(lane, name + "'", False))
        return run

    a.submit("drag", job(a, "a", True))
    b.submit("drag", job(b, "b", True))
    gate.set()
    assert a.wait_idle() and b.wait_idle()
    assert order == ["a", "b", "a'", "b'"]  # b's first batch runs before a's second


def test_a_lane_never_runs_on_two_threads_at_once() -> None:
    scheduler = CoalescingScheduler(threads=3)
    lane = scheduler.lane("tab")
    inside, overlaps = [0], []
    lock = threading.Lock()

    def job() -> None:
        with lock:
            inside[0] += 1
            overlaps.append(inside[0])
        threading.Event().wait(0.001)
        with lock:
            inside[0] -= 1

    for i in range(50):
        lane.submit(i, job)
    assert lane.wait_idle()
    assert len(overlaps) == 50 and max(overlaps) == 1


def test_a_failing_job_is_logged_and_the_lane_goes_on(caplog) -> None:
    lane = CoalescingScheduler().lane("tab")
    ran = []
    lane.submit("bad", lambda: 1 / 0)
    lane.submit("good", lambda: ran.append(True))
    assert lane.wait_idle()
    assert ran == [True]
    assert "tab: workbench job failed" in caplog.text and "ZeroDivisionError" in caplog.text


def test_a_closed_lane_drops_pending_jobs_and_refuses_new_ones() -> None:
    scheduler = CoalescingScheduler()
    lane, other = scheduler.lane("tab"), scheduler.lane("other")
    gate, ran = threading.Event(), []
    other.submit("hold", gate.wait)
    lane.submit("pending", lambda: ran.append("pending"))
    lane.close()
    lane.submit("late", lambda: ran.append("late"))
    gate.set()
    assert other.wait_idle() and lane.wait_idle()
    assert ran == []


def test_wait_idle_from_a_job_of_the_same_lane_is_an_error_not_a_deadlock() -> None:
    lane = CoalescingScheduler().lane("tab")
    errors = []

    def job() -> None:
        try:
            lane.wait_idle(timeout=1.0)
        except RuntimeError as error:
            errors.append(str(error))

    lane.submit("self-wait", job)
    assert lane.wait_idle()
    assert errors and "would never return" in errors[0]


def test_a_scheduler_needs_a_thread() -> None:
    with pytest.raises(ValueError, match="at least one thread"):
        CoalescingScheduler(threads=0)


def test_wait_quiet_waits_for_running_and_ready_lanes_and_no_longer() -> None:
    """Quiet means no lane running and none waiting for its turn; a wait that cannot be quiet
    (a job held on a gate) gives up after its timeout and says so."""
    scheduler = CoalescingScheduler()
    assert scheduler.wait_quiet(10.0)  # nothing submitted yet
    gate, started = threading.Event(), threading.Event()
    busy, waiting = scheduler.lane("busy"), scheduler.lane("waiting")
    busy.submit("hold", lambda: (started.set(), gate.wait()))
    assert started.wait(10.0)
    waiting.submit("next", lambda: None)  # ready, behind the held job
    assert scheduler.wait_quiet(0.05) is False
    gate.set()
    assert scheduler.wait_quiet(10.0)
    assert busy.wait_idle() and waiting.wait_idle()


def test_a_failing_job_still_leaves_the_scheduler_quiet(caplog) -> None:
    scheduler = CoalescingScheduler()
    lane = scheduler.lane("tab")
    lane.submit("boom", lambda: 1 / 0)
    assert lane.wait_idle()
    assert scheduler.wait_quiet(10.0)


def test_a_job_submitted_for_later_runs_once_after_its_delay_and_counts_as_pending() -> None:
    scheduler = CoalescingScheduler()
    lane = scheduler.lane("tab")
    ran = []
    lane.submit_later("plot", 0.05, lambda: ran.append("first"))
    lane.submit_later("plot", 0.0, lambda: ran.append("second"))  # one waits already: dropped
    assert lane.wait_idle()  # waits for the timed job too
    assert ran == ["first"]
    lane.submit_later("plot", 0.0, lambda: ran.append("third"))  # its key is free again
    assert lane.wait_idle()
    assert ran == ["first", "third"]


def test_a_timed_job_replaces_a_pending_one_and_a_closed_lane_drops_it() -> None:
    scheduler = CoalescingScheduler()
    lane = scheduler.lane("tab")
    gate, ran = threading.Event(), []
    lane.submit("block", gate.wait)
    lane.submit("render", lambda: ran.append("now"))
    lane.submit_later("render", 0.0, lambda: ran.append("later"))
    for _ in range(2000):  # until the timed job came due while the lane was held
        if lane.replaced:
            break
        threading.Event().wait(0.005)
    gate.set()
    assert lane.wait_idle()
    assert ran == ["later"]
    closed = scheduler.lane("closed")
    closed.submit_later("render", 0.01, lambda: ran.append("closed"))
    closed.close()
    assert closed.wait_idle() and lane.wait_idle()
    threading.Event().wait(0.05)
    assert ran == ["later"]


def test_a_lane_sees_whether_other_lanes_wait_for_their_turn() -> None:
    scheduler = CoalescingScheduler()
    a, b = scheduler.lane("a"), scheduler.lane("b")
    gate, seen = threading.Event(), []
    a.submit("look", lambda: (gate.wait(), seen.append(a.others_waiting)))
    b.submit("drag", lambda: seen.append(b.others_waiting))  # b waits while a runs
    gate.set()
    assert a.wait_idle() and b.wait_idle()
    assert seen == [True, False]  # a saw b waiting; b, running last, saw nobody
