"""Teach panel: record a demonstration by dragging the tool, keep or discard it, list and remove
the training set's demonstrations, save the set.

Record starts a take: the tool becomes a gizmo (:meth:`Scene.add_take_gizmo`), the frames'
gizmos are put away (a take moves the tool, never a frame), and from the tool's first drag a
sampler thread reads its pose every :data:`~workbench.server.take.SAMPLE_PERIOD` together with
each frame's "observed" tick box. Stop drops the stillness before and after the movement and
shortens pauses longer than the panel's setting (:func:`~workbench.server.take.trim_take`), then
resamples the take onto the task's time grid (:func:`~workbench.server.take.resample_take`) and
previews it over the reproduction; Keep teaches it with the frames' poses as they were at Record
(``Session.add_demonstration`` in the background, as Refit); Discard drops it. A frame unticked
for part of a take is missing for that part of the demonstration only (see
:mod:`workbench.server.take`).
"""

from __future__ import annotations

import os
import threading
import time as _time
from pathlib import Path
from typing import Any

import numpy as np
import viser

from workbench.server import geometry
from workbench.server.panels import Drawn, PanelSpec
from workbench.server.take import MAX_PAUSE, SAMPLE_PERIOD, Take, resample_take, trim_take

LIVE_REDRAW_EVERY = 4  # samples between two redraws of the take's path while recording


class TeachPanel:
    """Record / Stop / Keep / Discard, the demonstrations list with Remove, Save dataset."""

    def __init__(self, view: Any) -> None:
        gui = view.client.gui
        self.view = view
        self._drawn = Drawn()
        self._lock = threading.Lock()
        self._take: Take | None = None
        self._preview: tuple[np.ndarray, dict[str, list[bool]], dict] | None = None
        """The stopped take: samples (T, 1 + D), per-frame availability, the frames' state."""
        self._preview_version = 0  # counts changes of the preview, for the redraw
        self._tool_pose: tuple[tuple[float, float, float], float] | None = None
        self._start_pose: tuple[tuple[float, float, float], float] = ((0.0, 0.0, 0.0), 0.0)
        self._start_heading = 0.0
        self._recording = threading.Event()
        self._moved = threading.Event()
        """Set at the tool's first drag in a take: sampling starts there."""
        self._at_record: dict = {}
        """The frames' poses and windows when Record was pressed (what Keep teaches with)."""
        self._drawn_samples = 0  # samples of the recording take already drawn
        self._sampler: threading.Thread | None = None
        self.saved_path: str | None = None
        with gui.add_folder("Teach", expand_by_default=False):
            self.record_button = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD)
            self.record_button.on_click(view.guarded(self._on_record))
            self.stop_button = gui.add_button("Stop", icon=viser.Icon.PLAYER_STOP, disabled=True)
            self.stop_button.on_click(view.guarded(self._on_stop))
            self.keep_button = gui.add_button("Keep", icon=viser.Icon.CHECK, disabled=True)
            self.keep_button.on_click(view.guarded(self._on_keep))
            self.discard_button = gui.add_button("Discard", icon=viser.Icon.TRASH, disabled=True)
            self.discard_button.on_click(view.guarded(self._on_discard))
            self.max_pause = gui.add_number(
                "longest pause [s]", MAX_PAUSE, min=0.1, max=600.0, step=0.1,
                hint="At Stop, a take's stillness before and after the movement is dropped, and "
                "each pause longer than this is shortened to it (the tick boxes changed during a "
                "pause still apply to that part of the movement).",
            )
            self.take_info = gui.add_markdown(
                "Press Record, drag the tool's gizmo across the workspace, press Stop."
            )
            self.demos_info = gui.add_markdown("")
            self.remove_index = gui.add_number("demonstration", 1, min=1, step=1)
            self.remove_button = gui.add_button("Remove", icon=viser.Icon.X)
            self.remove_button.on_click(view.guarded(self._on_remove))
            self.save_button = gui.add_button("Save dataset", icon=viser.Icon.DEVICE_FLOPPY)
            self.save_button.on_click(view.guarded(self._on_save))
            self.download_button = gui.add_button(
                "Download dataset", icon=viser.Icon.DOWNLOAD,
                hint="The training set (with the taught demonstrations) as a .zip of its .npz and "
                ".json, to this browser's downloads; workbench serve reads the pair unpacked.",
            )
            self.download_button.on_click(view.guarded(self._on_download))
            self.save_info = gui.add_markdown("")
        view.busy_buttons.append(self.remove_button)

    # -- state ----------------------------------------------------------------------------------
    @property
    def recording(self) -> bool:
        """True between Record and Stop (the tool follows its gizmo, not the reproduction)."""
        return self._recording.is_set()

    @property
    def take(self) -> Take | None:
        """The take being recorded or previewed."""
        return self._take

    @property
    def preview(self) -> np.ndarray | None:
        """The stopped take resampled, ``(T, 1 + D)`` rows ``[t, outputs...]``, or None."""
        with self._lock:
            return None if self._preview is None else self._preview[0].copy()

    def close(self) -> None:
        self._recording.clear()

    def _lock_frames(self, locked: bool) -> None:
        """Put the frames' gizmos away during a take (and back after): a drag meant for the
        tool must not move a frame."""
        self.view.frames_locked = locked
        for gizmo in self.view.scene.gizmos.values():
            gizmo.visible = not locked

    # -- drawing --------------------------------------------------------------------------------
    def draw(self, view: Any, force: bool) -> None:
        s = view.session
        if self.recording:
            take = self._take
            if take is not None and len(take) >= self._drawn_samples + 2:
                _, positions, _, _ = take.arrays()
                start = max(self._drawn_samples - 1, 0)  # each piece begins where the last ended
                view.scene.append_take(self._outputs_of(positions[start:]))
                self._drawn_samples = len(positions)
                moved = self._moved_since_record()
                warning = (f" {', '.join(moved)} moved during the take: Keep uses the poses at "
                           "Record." if moved else "")
                self.take_info.content = (
                    f"Recording: {take.duration:.1f} s, {len(take)} samples. Press Stop to end."
                    + warning
                )
        elif self._drawn.changed("preview", self._preview_version, force):
            preview = self.preview
            view.scene.draw_take(None if preview is None else preview[:, 1:])
        if self._drawn.changed("demos", s.versions.dataset, force):
            self.demos_info.content = demonstrations_markdown(s.demonstrations)

    def _outputs_of(self, positions: np.ndarray) -> np.ndarray:
        """Outputs ``(N, D)`` holding the tool positions (other outputs 0: only drawn)."""
        task = self.view.session.task
        outputs = np.zeros((len(positions), len(task.output_names)))
        for k, dim in enumerate(task.position_dims):
            outputs[:, dim] = positions[:, k]
        return outputs

    # -- recording ------------------------------------------------------------------------------
    def _on_record(self, _event: Any) -> None:
        view, s = self.view, self.view.session
        if self.recording:
            return
        view.playback.stop()
        task = s.task
        outputs = s.output_at()
        position = tuple(float(v) for v in task.position(outputs))
        heading = task.heading(outputs)
        heading = 0.0 if heading is None else float(heading)
        if view.scene.take_gizmo is None:
            view.scene.add_take_gizmo().on_update(self._on_gizmo)
        gizmo = view.scene.take_gizmo
        gizmo.position = position
        gizmo.wxyz = geometry.yaw_to_wxyz(heading)
        gizmo.visible = True
        with self._lock:
            self._tool_pose = self._start_pose = (position, heading)
            self._start_heading = heading
            self._take = Take(s.movable_frames)
            self._preview = None
            self._preview_version += 1
            self._at_record = {"poses": s.poses, "windows": s.windows}
            self._drawn_samples = 0
        self._moved.clear()
        self._recording.set()
        self._lock_frames(True)
        self._set_buttons(recording=True, previewing=False)
        self.take_info.content = ("Recording: drag the tool's gizmo (sampling starts with the first "
                                  "drag). Press Stop to end.")
        self._sampler = threading.Thread(target=self._sample_loop, name="workbench-take", daemon=True)
        self._sampler.start()
        view.request_render()

    async def _on_gizmo(self, event: Any) -> None:
        # Only remembers the newest pose (the sampler reads it at a steady rate) and moves the
        # drawn tool with it; never blocks viser's event loop.
        position = tuple(float(v) for v in event.target.position)
        heading = geometry.wxyz_to_yaw(event.target.wxyz)
        with self._lock:
            self._tool_pose = (position, heading)
        self._moved.set()
        tool = self.view.scene.tool
        tool.position = position
        tool.wxyz = geometry.yaw_to_wxyz(heading)

    def _sample_loop(self) -> None:
        view, s = self.view, self.view.session
        next_time = _time.monotonic()
        count = 0
        while self._recording.is_set() and not view.closed:
            with self._lock:
                take, pose = self._take, self._tool_pose
            if take is None or pose is None:
                break
            if not self._moved.is_set():  # not yet dragged: nothing to sample
                _time.sleep(SAMPLE_PERIOD)
                next_time = _time.monotonic()
                continue
            now = _time.monotonic()
            if len(take) == 0:  # the movement starts where the tool stood at Record
                start = self._start_pose
                take.add(now - SAMPLE_PERIOD, start[0], start[1], s.observed)
            take.add(now, pose[0], pose[1], s.observed)
            count += 1
            if count % LIVE_REDRAW_EVERY == 0:
                view.request_render()
            # Steady rate; after a stall (a busy machine) go on from now instead of catching up
            # with a burst of samples of the same pose.
            next_time = max(next_time + SAMPLE_PERIOD, _time.monotonic())
            _time.sleep(max(0.0, next_time - _time.monotonic()))

    def _on_stop(self, _event: Any) -> None:
        view, s = self.view, self.view.session
        if not self.recording:
            return
        self._recording.clear()
        if self._sampler is not None:
            self._sampler.join(timeout=5.0)
        with self._lock:
            take, pose = self._take, self._tool_pose
        self._lock_frames(False)
        view.scene.clear_live_take()
        if take is None or pose is None:
            return
        take.add(_time.monotonic(), pose[0], pose[1], s.observed)  # the pose at Stop closes it
        if view.scene.take_gizmo is not None:
            view.scene.take_gizmo.visible = False
        try:
            samples, available, trimmed = self._resampled(take)
        except ValueError:
            self._discard()
            raise
        frames = self._at_record
        flags = {n: available[:, j].tolist() for j, n in enumerate(take.frame_names)}
        with self._lock:
            self._preview = (samples, flags, frames)
            self._preview_version += 1
        view.scene.draw_take(samples[:, 1:])  # the whole take, in place of the live pieces
        self._set_buttons(recording=False, previewing=True)
        missing = [n for n, f in flags.items() if not all(f)]
        moved = self._moved_since_record()
        notes = [trimmed.describe()] + [
            f"{', '.join(moved)} moved during the take: Keep teaches it with the poses at Record"
        ] * bool(moved)
        self.take_info.content = (
            f"Take: {take.duration:.1f} s, {len(take)} samples, resampled to {len(samples)} steps"
            + (f"; missing {', '.join(missing)} where unticked" if missing else "")
            + "".join(f"; {note}" for note in notes if note)
            + ". Keep it or Discard it."
        )
        view.force_sync()  # the tool goes back to the reproduction

    def _moved_since_record(self) -> list[str]:
        """The frames whose pose changed since Record (by their typed fields: the gizmos are away)."""
        at_record = self._at_record["poses"]
        return sorted(n for n, pose in self.view.session.poses.items() if pose != at_record[n])

    def _resampled(self, take: Take) -> tuple[np.ndarray, np.ndarray, Any]:
        """The take trimmed (:func:`trim_take`) and resampled onto the task's time grid."""
        s = self.view.session
        task = s.task
        times, positions, headings, observed = take.arrays()
        if len(times) < 2:
            raise ValueError("the take is too short: press Record, drag the tool for a moment, "
                             "then press Stop")
        keep, new_times, trimmed = trim_take(times, positions, headings, float(self.max_pause.value))
        rep = s.reproduction
        samples, available = resample_take(
            new_times, positions[keep], headings[keep], observed[keep], task.times(),
            np.array([np.interp(task.times(), rep.t, rep.mean[:, i])
                      for i in range(rep.mean.shape[1])]).T,
            task.position_dims, task.heading_dim, heading_reference=self._start_heading,
        )
        return samples, available, trimmed

    def _on_keep(self, _event: Any) -> None:
        view, s = self.view, self.view.session
        with self._lock:
            preview = self._preview
        if preview is None:
            raise ValueError("no take to keep: press Record, drag the tool, then Stop")
        samples, flags, frames = preview
        self.keep_button.disabled = True  # one Keep per take
        self.discard_button.disabled = True

        def job() -> str:
            with view.model.showing_progress() as progress:
                s.add_demonstration(
                    samples, poses=frames["poses"], windows=frames["windows"], available=flags,
                    progress=progress,
                )
            with self._lock:
                if self._preview is preview:
                    self._preview = None
                    self._preview_version += 1
            self._set_buttons(recording=False, previewing=False)
            n = s.demoset.n_demos
            self.take_info.content = f"Kept as demonstration {n}; the model was refitted."
            return f"Taught demonstration {n} and refitted."

        view.run_background("Teaching the take and refitting...", job)

    def _on_discard(self, _event: Any) -> None:
        self._discard()
        self.take_info.content = "Take discarded."
        self.view.request_render()

    def _discard(self) -> None:
        with self._lock:
            self._preview = None
            self._preview_version += 1
            self._take = None
        self._lock_frames(False)
        self.view.scene.clear_live_take()
        self._set_buttons(recording=False, previewing=False)
        if self.view.scene.take_gizmo is not None:
            self.view.scene.take_gizmo.visible = False
        self.view.force_sync()

    def _set_buttons(self, *, recording: bool, previewing: bool) -> None:
        self.record_button.disabled = recording or previewing
        self.remove_button.disabled = self.save_button.disabled = recording
        robot = getattr(self.view, "robot", None)
        if robot is not None:
            robot.run_button.disabled = recording
        self.stop_button.disabled = not recording
        self.discard_button.disabled = not previewing
        self.keep_button.disabled = not previewing

    # -- the training list ----------------------------------------------------------------------
    def _refuse_during_take(self, what: str) -> None:
        if self.recording:
            raise ValueError(f"{what} waits for the take: press Stop first")

    def _on_remove(self, _event: Any) -> None:
        self._refuse_during_take("Remove")
        index = int(round(float(self.remove_index.value))) - 1
        n = self.view.session.demoset.n_demos
        if not 0 <= index < n:
            raise ValueError(f"no demonstration {index + 1}; the list has 1..{n}")

        def job() -> str:
            with self.view.model.showing_progress() as progress:
                self.view.session.remove_demonstration(index, progress)
            return f"Removed demonstration {index + 1} and refitted."

        self.view.run_background(f"Removing demonstration {index + 1} and refitting...", job)

    def _on_download(self, _event: Any) -> None:
        from workbench.io.exports import dataset_zip

        name = _download_name("dataset", "zip")
        self.view.client.send_file_download(name, dataset_zip(self.view.session.demoset, "dataset"))
        self.view.set_status(f"Sent {name} to the browser's downloads.")

    def _on_save(self, _event: Any) -> None:
        self._refuse_during_take("Save dataset")
        path = self.view.save_path()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ValueError(f"cannot create {str(path.parent)!r} to save the dataset: {error}") from None
        saved = self.view.session.save_dataset(path)
        self.saved_path = saved
        self.save_info.content = f"Saved to `{saved}`"
        self.view.set_status(f"Saved the dataset to {saved}.")


def _download_name(stem: str, extension: str) -> str:
    return f"{stem}-{_time.strftime('%Y%m%dT%H%M%SZ', _time.gmtime())}.{extension}"


def demonstrations_markdown(infos: list[Any]) -> str:
    """The training list as markdown: number, origin, the frames seen throughout, and when each
    other frame was not seen ("missing dust_1 at 3.0-6.0 s")."""
    lines = [f"**{len(infos)} demonstrations**", ""]
    for info in infos:
        throughout = [n for n in info.frames_seen if n not in info.frames_missing]
        missing = "".join(
            f"; missing {name} " + (
                "throughout" if name not in info.frames_seen else
                "at " + ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in info.missing_windows.get(name, ()))
            )
            for name in info.frames_missing
        )
        lines.append(
            f"- {info.index + 1}: {info.origin}, {info.duration:.3g} s, saw "
            f"{', '.join(throughout) or 'no frame throughout'}{missing}"
        )
    return "\n".join(lines)


def default_save_path(folder: str | os.PathLike, client_id: int = 0) -> Path:
    """A new dataset path in ``folder``: ``dataset-<UTC time>-<client>.npz``."""
    stamp = _time.strftime("%Y%m%dT%H%M%SZ", _time.gmtime())
    return Path(folder) / f"dataset-{stamp}-{client_id}.npz"


PANEL = PanelSpec("teach", 70, TeachPanel)
