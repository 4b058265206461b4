"""Progress of Session fits: every EM iteration reaches the caller's callback, in the calling
thread, on a thread pool and from a real worker process (``ProgressProcessPool``)."""

from __future__ import annotations

import multiprocessing
import threading
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

from workbench.model import TPGMM
from workbench.session import Session
from workbench.session.progress import FitProgress, ProgressProcessPool, ProgressRelay


def direct_fit(session: Session, k: int) -> TPGMM:
    """The same fit as the session's, made here with the model alone (an independent path)."""
    settings = session.settings
    return TPGMM(
        n_components=k, reg=settings["reg"], e_step=settings["e_step"],
        random_state=settings["random_state"],
    ).fit(session.demoset.demos)


def check_fit_messages(messages: list[FitProgress], model: TPGMM) -> None:
    """One message per EM iteration of ``model``'s fit, in order, with its log-likelihoods."""
    assert [m.iteration for m in messages] == list(range(1, model.n_iter_ + 1))
    assert {m.n_components for m in messages} == {model.n_components}
    lls = np.array([m.log_likelihood for m in messages])
    np.testing.assert_allclose(lls, model.log_likelihood_history_, rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def progress_pool():
    pool = ProgressProcessPool(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    yield pool
    pool.shutdown()


def test_refit_reports_every_iteration_in_the_calling_thread() -> None:
    s = Session(use_cache=False)
    seen: list[FitProgress] = []
    threads: set[int] = set()

    def progress(message: FitProgress) -> None:
        seen.append(message)
        threads.add(threading.get_ident())

    s.refit(n_components=4, progress=progress)
    check_fit_messages(seen, direct_fit(s, 4))
    assert threads == {threading.get_ident()}
    # EM climbs (the M-step's regulariser and the unseen frames of the paper E-step may cost a
    # little at the end, where the fit stops).
    lls = np.array([m.log_likelihood for m in seen])
    assert lls[-1] > lls[0] + 0.5 and np.diff(lls).min() > -1e-3
    assert s.model.converged_ and lls[-1] == pytest.approx(s.model.log_likelihood_, abs=1e-3)
    assert seen[0].describe().startswith("Fitting K = 4: iteration 1, log-likelihood ")
    assert seen[-1].describe().endswith(" per point") and seen[-1].k_range == ()
    # Progress is not an event: the event is the one a refit without a callback records.
    assert s.events[-1].name == "refit" and s.events[-1].args == s.settings


def test_a_cached_model_and_an_unchanged_setting_report_nothing() -> None:
    s = Session(reg=2.5e-4)  # a reg of its own: the models it caches serve no other test
    k = s.settings["n_components"]  # the task's default
    s.refit(n_components=k - 1)
    seen: list[FitProgress] = []
    s.refit(n_components=k, progress=seen.append)  # the model of construction, from the cache
    s.refit(n_components=k, fusion="frames", progress=seen.append)  # nothing to fit
    assert seen == [] and s.model.n_components == k


def test_a_failing_progress_display_does_not_stop_the_fit(caplog) -> None:
    s = Session(use_cache=False)

    def broken(_message: FitProgress) -> None:
        raise RuntimeError("display gone")

    with caplog.at_level("ERROR", logger="workbench.session"):
        s.refit(n_components=3, progress=broken)
    assert s.model.n_components == 3
    assert s.model.n_iter_ == direct_fit(s, 3).n_iter_
    failures = [r.getMessage() for r in caplog.records if "fit progress callback" in r.getMessage()]
    assert failures == [f"fit progress callback {broken!r} failed"] * s.model.n_iter_


def test_model_selection_reports_each_k_and_its_bic() -> None:
    """With the session's own settings (a reg that is not the model's default): the scan's
    iterations are those of fits made here with those settings."""
    s = Session(use_cache=False, reg=2e-3)
    seen: list[FitProgress] = []
    selection = s.select_model_size([3, 2], progress=seen.append)
    assert {m.k_range for m in seen} == {(2, 3)}
    done = [m for m in seen if m.bic is not None]
    assert [(m.n_components, m.bic) for m in done] == list(zip([2, 3], selection.bic, strict=True))
    for k, message in zip((2, 3), done, strict=True):
        model = direct_fit(s, k)
        check_fit_messages([m for m in seen if m.n_components == k and m.bic is None], model)
        assert (message.iteration, message.log_likelihood) == (model.n_iter_, pytest.approx(
            model.log_likelihood_history_[-1], abs=1e-12))  # the last iteration's, with the BIC
    assert seen[0].describe().startswith("Computing BIC: K = 2 of 2..3, iteration 1, log-likelihood")
    assert done[0].describe() == f"Computing BIC: K = 2 of 2..3 done (BIC {selection.bic[0]:,.0f})"


def test_a_thread_pool_fit_reports_to_the_callback() -> None:
    with ThreadPoolExecutor(max_workers=1) as executor:
        s = Session(use_cache=False, fit_executor=executor)
        seen: list[FitProgress] = []
        s.refit(n_components=4, progress=seen.append)
    check_fit_messages(seen, direct_fit(s, 4))


def test_a_worker_process_fit_reports_back_before_the_refit_returns(progress_pool) -> None:
    s = Session(use_cache=False, fit_executor=progress_pool)
    seen: list[FitProgress] = []
    threads: set[str] = set()

    def progress(message: FitProgress) -> None:
        seen.append(message)
        threads.add(threading.current_thread().name)

    s.refit(n_components=4, progress=progress)
    # Every message arrived before refit returned (none is left in flight), on the relay thread.
    check_fit_messages(seen, direct_fit(s, 4))
    assert threads == {"workbench-fit-progress"}
    seen.clear()
    selection = s.select_model_size([2, 3], progress=progress)
    assert [(m.n_components, m.bic) for m in seen if m.bic is not None] == [
        (2, selection.bic[0]), (3, selection.bic[1])
    ]
    check_fit_messages([m for m in seen if m.n_components == 3 and m.bic is None], direct_fit(s, 3))


def test_two_sessions_on_one_worker_get_their_own_progress(progress_pool) -> None:
    a = Session(use_cache=False, fit_executor=progress_pool)
    b = Session(use_cache=False, fit_executor=progress_pool)
    seen_a: list[FitProgress] = []
    seen_b: list[FitProgress] = []
    k = b.settings["n_components"]  # the task's default: refit to two other sizes
    other = threading.Thread(target=lambda: b.refit(n_components=k + 1, progress=seen_b.append))
    other.start()
    a.refit(n_components=k - 2, progress=seen_a.append)
    other.join(120)
    check_fit_messages(seen_a, direct_fit(a, k - 2))
    check_fit_messages(seen_b, direct_fit(b, k + 1))


def test_a_plain_process_pool_fits_without_progress() -> None:
    # A closure cannot cross to another process: the fit runs there and reports nothing.
    with ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn")) as pool:
        s = Session(use_cache=False, fit_executor=pool)
        seen: list[FitProgress] = []
        s.refit(n_components=3, progress=seen.append)
    assert seen == [] and s.model.n_components == 3


def test_a_worker_killed_mid_fit_leaves_the_fit_to_the_calling_thread(caplog) -> None:
    pool = ProgressProcessPool(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    try:
        s = Session(use_cache=False, fit_executor=pool)
        relay = pool.progress_relay
        seen: list[tuple[str, FitProgress]] = []

        def progress(message: FitProgress) -> None:
            if not seen:  # the worker is fitting: stop it before its next message, then kill it
                relay.write_lock.acquire()
                try:
                    for process in list(pool._processes.values()):
                        process.terminate()
                        process.join(30)
                finally:
                    relay.write_lock.release()
            seen.append((threading.current_thread().name, message))

        with caplog.at_level("WARNING", logger="workbench.session"):
            s.refit(n_components=4, progress=progress)
    finally:
        pool.shutdown()
    # The worker's messages up to its death (those written before the kill got through), then
    # the whole fit again in the calling thread.
    relayed = [m for name, m in seen if name == "workbench-fit-progress"]
    here = [m for name, m in seen if name == threading.current_thread().name]
    assert len(relayed) + len(here) == len(seen)
    assert [m.iteration for m in relayed] == list(range(1, len(relayed) + 1))
    check_fit_messages(here, direct_fit(s, 4))
    assert "fit executor broke; fitting in the calling thread" in caplog.text


def test_teaching_and_removing_a_demonstration_report_their_refits() -> None:
    s = Session(use_cache=False)
    take = s.reproduction.mean[::4]  # the model's own path at the default frames, as a take
    samples = np.column_stack([s.t[::4], take])
    seen: list[FitProgress] = []
    s.add_demonstration(samples, progress=seen.append)
    check_fit_messages(seen, direct_fit(s, s.settings["n_components"]))
    seen.clear()
    s.remove_demonstration(0, progress=seen.append)
    check_fit_messages(seen, direct_fit(s, s.settings["n_components"]))
    assert [e.name for e in s.events] == ["add_demonstration", "remove_demonstration"]


def test_loading_demonstrations_reports_the_refit(tmp_path) -> None:
    from workbench import io
    from workbench.tasks import dust

    path = io.save_dataset(tmp_path / "four.npz", dust.generate_dataset(n=4, seed=3))
    s = Session(use_cache=False)
    seen: list[FitProgress] = []
    s.load_demonstrations(path, progress=seen.append)
    check_fit_messages(seen, direct_fit(s, s.settings["n_components"]))


def test_progress_lines_name_the_whole_scan_range():
    """The status lines, by hand (a scan of K = 2..6, not just its first two values)."""
    from workbench.session.progress import FitProgress

    assert FitProgress(6, 12, -3.41249).describe() == (
        "Fitting K = 6: iteration 12, log-likelihood -3.412 per point")
    assert FitProgress(4, 3, 1.5, k_range=(2, 3, 4, 5, 6)).describe() == (
        "Computing BIC: K = 4 of 2..6, iteration 3, log-likelihood 1.500 per point")
    assert FitProgress(4, 9, 1.5, k_range=(2, 3, 4, 5, 6), bic=-12345.6).describe() == (
        "Computing BIC: K = 4 of 2..6 done (BIC -12,346)")


@pytest.fixture
def worker_channel():
    """A worker's side of the progress pipe set up in this process (``_start_worker``), so that
    what a worker process runs is exercised (and measured) here; restored afterwards."""
    from workbench.session import progress

    reader, writer = multiprocessing.Pipe(duplex=False)
    started = []
    progress._start_worker(writer, threading.Lock(), lambda *a: started.append(a), (1, "two"))
    assert started == [(1, "two")]  # the pool's own initializer still runs
    yield progress, reader
    progress._channel = None
    writer.close()


def test_a_worker_sends_each_message_then_the_done_mark_on_its_route(worker_channel) -> None:
    progress, reader = worker_channel
    steps = [FitProgress(3, 1, -2.0), FitProgress(3, 2, -1.5)]

    def fit(a, b, *, progress, c):
        for step in steps:
            progress(step)
        return a + b + c

    assert progress._run_routed(7, fit, (1, 2), {"c": 3}) == 6
    assert [reader.recv() for _ in range(3)] == [(7, steps[0]), (7, steps[1]), (7, None)]

    def broken(*, progress):
        progress(steps[0])
        raise RuntimeError("the fit failed")

    with pytest.raises(RuntimeError, match="the fit failed"):
        progress._run_routed(8, broken, (), {})
    assert [reader.recv() for _ in range(2)] == [(8, steps[0]), (8, None)]  # done mark even so
    assert not reader.poll(0.05)


def test_a_worker_whose_relay_is_gone_fits_on_silently(worker_channel) -> None:
    """The server closed its end (shutting down): the first failed send drops the channel, and
    the fit's result still comes back."""
    progress, reader = worker_channel
    reader.close()
    assert progress._run_routed(9, lambda *, progress: progress(FitProgress(2, 1, 0.0)) or 5, (), {}) == 5
    assert progress._channel is None
    progress._send(9, FitProgress(2, 2, 0.0))  # nothing to send to: no error


def test_closing_the_relay_stops_its_reader_and_closes_both_ends() -> None:
    relay = ProgressRelay(multiprocessing.get_context("spawn"))
    relay.close()
    assert not relay._thread.is_alive()  # joined, not left polling
    assert relay.reader.closed and relay.writer.closed


def _sleep_then(value: float) -> float:
    import time

    time.sleep(value)
    return value


def test_shutting_the_pool_down_waits_for_its_jobs_or_cancels_the_queued_ones() -> None:
    pool = ProgressProcessPool(max_workers=1, mp_context=multiprocessing.get_context("spawn"))
    running = pool.submit(_sleep_then, 0.5)
    queued = [pool.submit(_sleep_then, 0.0) for _ in range(6)]
    pool.shutdown(wait=True, cancel_futures=True)
    assert running.done() and running.result() == 0.5  # waited for
    assert any(f.cancelled() for f in queued)  # beyond the worker's call queue: cancelled
    assert pool.progress_relay.reader.closed


def test_a_relay_left_open_does_not_keep_the_interpreter_from_exiting() -> None:
    """Its reader is a daemon thread: a script that never shuts its pool down still ends."""
    import subprocess
    import sys

    code = ("import multiprocessing; from workbench.session.progress import ProgressRelay; "
            "relay = ProgressRelay(multiprocessing.get_context('spawn')); print('made')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "made"


def test_a_refit_that_changes_only_the_reproduction_fits_nothing() -> None:
    s = Session(use_cache=False)
    fits = s.stats["fits"]
    s.refit(fusion="frames", covariance="moment")  # GMR settings: the model stays
    assert s.stats["fits"] == fits and s.settings["fusion"] == "frames"


class _InProcessPool(ThreadPoolExecutor):
    """A thread pool whose jobs report like a ``ProgressProcessPool``'s workers: through the
    relay's pipe, via the worker side (``_start_worker``) set up in this process."""

    def __init__(self) -> None:
        from workbench.session import progress

        super().__init__(max_workers=1)
        self.progress_relay = ProgressRelay(multiprocessing.get_context("spawn"))
        progress._start_worker(self.progress_relay.writer, threading.Lock(), None, ())

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        from workbench.session import progress

        super().shutdown(wait=wait, cancel_futures=cancel_futures)
        progress._channel = None
        self.progress_relay.close()


def _three_steps(*, progress) -> str:
    for i in range(1, 4):
        progress(FitProgress(2, i, -float(i)))
    return "fitted"


def test_a_routed_job_returns_only_once_its_messages_are_delivered() -> None:
    """The display is slow (its first call takes 0.3 s), so the done mark waits behind it: the
    job's result comes after the last message, never before."""
    import time

    from workbench.session.progress import submit_fit

    pool = _InProcessPool()
    received = []

    def slow_display(message: FitProgress) -> None:
        if not received:
            time.sleep(0.3)
        received.append(message.iteration)

    try:
        job = submit_fit(pool, _three_steps, (), {}, slow_display)
        assert job.result() == "fitted"
        assert received == [1, 2, 3]
        assert pool.progress_relay._routes == {}  # the route is closed
    finally:
        pool.shutdown()


def test_the_relay_drops_an_unreadable_message_and_a_failing_display_and_goes_on(caplog) -> None:
    relay = ProgressRelay(multiprocessing.get_context("spawn"))
    received = []

    def display(message: FitProgress) -> None:
        if message.iteration == 1:
            raise RuntimeError("display gone")
        received.append(message.iteration)

    route = relay.open(display)
    try:
        with caplog.at_level("ERROR", logger="workbench.session.progress"):
            relay.writer.send_bytes(b"not a pickle")
            for i in (1, 2):
                relay.writer.send((route, FitProgress(2, i, 0.0)))
            relay.writer.send((route, None))
            relay.finish(route)
        assert received == [2]
        messages = [r.getMessage() for r in caplog.records]
        assert "fit progress: unreadable message dropped" in messages
        assert f"fit progress callback {display!r} failed" in messages
    finally:
        relay.close()


def test_a_route_whose_done_mark_never_comes_is_dropped_with_a_warning(caplog, monkeypatch) -> None:
    from workbench.session import progress

    monkeypatch.setattr(progress, "DONE_WAIT", 0.3)
    relay = ProgressRelay(multiprocessing.get_context("spawn"))
    route = relay.open(lambda message: None)
    try:
        with caplog.at_level("WARNING", logger="workbench.session.progress"):
            relay.finish(route)
        assert [r.getMessage() for r in caplog.records] == [
            f"fit progress: route {route} never finished; its last messages are dropped"
        ]
        assert relay._routes == {}
        second = relay.open(lambda message: None)
        relay.close()
        relay.finish(second)  # a stopped relay waits for nobody
        assert relay._routes == {}
    finally:
        relay.close()


def test_a_job_refused_by_a_shut_pool_or_lost_with_its_worker_closes_its_route(caplog) -> None:
    from concurrent.futures import BrokenExecutor, Future

    from workbench.session.progress import FitJob, submit_fit

    pool = _InProcessPool()
    relay = pool.progress_relay
    ThreadPoolExecutor.shutdown(pool)  # refuses new jobs; the relay still runs
    with pytest.raises(RuntimeError):
        submit_fit(pool, _three_steps, (), {}, lambda message: None)
    assert relay._routes == {}
    broken: Future = Future()
    broken.set_exception(BrokenExecutor("the worker died"))
    route = relay.open(lambda message: None)
    with caplog.at_level("WARNING", logger="workbench.session.progress"):
        with pytest.raises(BrokenExecutor):
            FitJob(broken, relay, route).result()
    assert relay._routes == {} and not caplog.records  # closed at once: no done mark to wait for
    pool.shutdown()


def test_the_pool_passes_its_size_and_start_method_on() -> None:
    fork = multiprocessing.get_context("fork")
    pool = ProgressProcessPool(max_workers=2, mp_context=fork)
    assert pool._max_workers == 2 and pool._mp_context is fork
    pool.shutdown()
    default = ProgressProcessPool(max_workers=1)
    assert default._mp_context.get_start_method() == "spawn"  # safe beside the server's threads
    default.shutdown()
