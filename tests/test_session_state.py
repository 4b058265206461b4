"""The Session's explicit state: the store's revisions and groups, outputs cached on what they read,
the operation registry, and a new part with its event that records, replays and undoes with no
word anywhere else (the point of declaring the state)."""

from __future__ import annotations

import pytest

from workbench import recording
from workbench.recording.event_text import describe
from workbench.session import OPERATIONS, Part, Session, Store
from workbench.session.derived import Derived
from workbench.session.journal import UNDOABLE, operation


def store() -> Store:
    parts = {
        "a": Part("a", group="frames"), "b": Part("b", group="frames"), "c": Part("c", group="time"),
        "big": Part("compared by identity", identity=True, default=None),
    }
    return Store(parts, {"a": 1, "b": {"x": 1}, "c": 0.0})


def test_a_change_gives_each_changed_part_a_new_revision_and_moves_its_group_once():
    s = store()
    assert s.versions == (0, 0, 0, 0, 0) and s.big is None  # the declared default
    assert s.set(a=2, b={"x": 2}) == {"a", "b"}
    assert s.versions.frames == 1 and s.versions.time == 0  # two parts, one group: one move
    ra, rb, rc = s.revisions("abc")
    assert ra == rb > rc == 0
    assert s.set(a=2, b={"x": 2}, c=0.0) == set()  # equal values are no change
    assert s.versions.frames == 1 and s.revisions("abc") == (ra, rb, rc)
    s.set(c=1.0)
    assert s.versions == (0, 0, 1, 1, 0) and s.revisions("c")[0] > ra


def test_identity_parts_compare_by_identity_and_values_are_never_set_in_place():
    s = store()
    value = [1, 2]
    s.set(big=value)
    assert s.set(big=value) == set() and s.set(big=[1, 2]) == {"big"}
    with pytest.raises(AttributeError, match="store.set"):
        s.a = 3
    with pytest.raises(ValueError, match="no part 'nope'"):
        s.set(nope=1)
    with pytest.raises(ValueError, match=r"missing for \['c'\]"):
        Store({"c": Part("c")}, {})
    with pytest.raises(ValueError, match="hide the store's own"):
        Store({"set": Part("a part named like a method")}, {"set": 1})
    with pytest.raises(ValueError, match="hide the store's own"):
        Store({"parts": Part("a part named like the store's declarations")}, {"parts": 1})


def test_an_output_is_recomputed_only_when_a_part_it_read_changed_also_through_another_output():
    import threading

    s = store()
    cache = Derived(s, threading.RLock())
    runs = {"inner": 0, "outer": 0}

    def inner():
        runs["inner"] += 1
        return s.a * 10

    def outer():
        runs["outer"] += 1
        return cache.get("inner", inner) + s.c

    assert cache.get("outer", outer) == 10.0
    assert cache.reads("outer") == ("a", "c") and cache.reads("inner") == ("a",)
    s.set(b={"x": 5})  # read by neither
    assert cache.get("outer", outer) == 10.0 and runs == {"inner": 1, "outer": 1}
    s.set(c=1.0)  # read by outer only
    assert cache.get("outer", outer) == 11.0 and runs == {"inner": 1, "outer": 2}
    s.set(a=3)  # read by inner, so by outer through it (also from inner's cache hit above)
    assert cache.get("outer", outer) == 31.0 and runs == {"inner": 2, "outer": 3}
    assert cache.get("outer", outer, key="other") == 31.0 and runs["outer"] == 4  # another key


def test_a_drag_recomputes_what_reads_the_poses_and_nothing_that_reads_only_the_data():
    s = Session()
    s.novelty, s.reproduction, s.memory_noise  # noqa: B018 - computing them is the point
    assert "poses" in s.outputs.reads("reproduction") and "poses" in s.outputs.reads("novelty")
    assert s.outputs.reads("demonstrated_ranges") == ("demoset",)
    ranges = s.outputs.get("demonstrated_ranges", lambda: pytest.fail("recomputed"))
    reproductions = s.stats["reproductions"]
    s.move_frame("dust_1", x=0.3)
    s.reproduction  # noqa: B018
    assert s.stats["reproductions"] == reproductions + 1
    assert s.outputs.get("demonstrated_ranges", lambda: pytest.fail("recomputed")) is ranges


def test_every_operation_is_a_registered_session_method_and_undo_reads_the_marks():
    assert all(callable(getattr(Session, name)) for name in OPERATIONS)
    assert "move_frame" in UNDOABLE and "set_time" not in UNDOABLE and "undo" not in UNDOABLE
    assert set(UNDOABLE) == {n for n, op in OPERATIONS.items() if op.undoes}
    s = Session()
    with pytest.raises(ValueError, match="not a registered operation"):
        s.emit("teleport", {})


def test_the_recorded_state_is_every_recorded_part_and_the_robot_reads_the_live_ones():
    s = Session()
    parts = s.state.parts
    assert set(s.recorded_state()) == {p.recorded for p in parts.values() if p.recorded}
    assert set(s.robot_state()) == {n for n, p in parts.items() if p.live}
    # the keys a recording's header and a robot run's schedule have always used
    assert {"poses", "observed", "windows", "time", "confidence_threshold", "demonstrations",
            "remember", "fill_gaps", "novelty_gate"} <= set(s.recorded_state())
    assert set(s.robot_state()) == {"poses", "observed", "windows", "threshold", "remember"}


def test_restore_state_leaves_what_refits_to_its_own_operation_and_changes_nothing_then():
    s = Session()
    before = s.recorded_state()
    for state in ({"fill_gaps": True}, {"demonstrations": [{"dataset": 0}], "time": 1.0}):
        with pytest.raises(ValueError, match="does not put back"):
            s.restore_state(state)
    assert s.recorded_state() == before and not s.events


def test_the_novelty_gate_set_before_a_recording_starts_replays(tmp_path):
    live = Session()
    live.set_novelty_gate(True)
    live.move_frame("dust_1", x=0.35)
    folder = recording.record(live, tmp_path, rrd=False)
    live.set_time(2.0)
    recording.stop_recording(live)
    replayed = recording.replay(folder)
    assert replayed.novelty_gate and replayed.poses == live.poses and replayed.time == 2.0
    assert replayed.confidence_gate.tolist() == live.confidence_gate.tolist()


def test_a_new_part_and_its_event_record_replay_and_undo_with_nothing_else_written(tmp_path):
    """The change experiment of a new recorded event: one class (here a subclass) declares a note
    and the operation that sets it; recording, replay, undo and the log line follow."""

    try:
        class NotedSession(Session):
            STATE = {"note": Part("the user's note", recorded="note", default="")}

            @operation(undoes="the note", text=lambda a: f"note: {a['text']}")
            def set_note(self, text: str) -> None:
                with self.lock:
                    self.state.set(note=str(text))
                    self.emit("set_note", {"text": str(text)})

        live = NotedSession()
        live.set_note("sweep gently")  # before the recording starts: its header must carry it
        folder = recording.record(live, tmp_path, rrd=False)
        live.move_frame("dust_2", y=0.1)
        live.set_note("then the pan")
        live.undo()
        recording.stop_recording(live)

        replayed = NotedSession()
        recording.continue_session(replayed, folder)
        assert replayed.state.note == live.state.note == "sweep gently"
        assert replayed.poses == live.poses
        assert describe(3, "set_note", {"text": "x"}) == "#3 set_note: note: x"
        replayed.undo()  # the move: the note before the recording stays
        assert replayed.state.note == "sweep gently" and replayed.poses == Session().poses
    finally:
        OPERATIONS.pop("set_note", None)
