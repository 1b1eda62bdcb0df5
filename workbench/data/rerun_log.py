"""Rerun logging shared by collect, replay and evaluation.

Layout (like LeRobot's): one 2-D view per camera, time series for the fingertip sensors (with
the 150 AD contact threshold above each tactile channel's rest), robot state and action.
Timelines: `frame_index` (control step within the episode), `episode_index`, `timestamp` (s).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..sim.phases import CONTACT_THRESHOLD_AD, PHASE_NAMES

STATE_NAMES = ["x", "y", "z", "rx", "ry", "rz", "finger_left", "finger_right"]


def episode_views(policy: bool = False, prefix: str = "", name: str | None = None) -> rrb.Horizontal:
    """Cameras beside the sensor, state, action and phase series of the episodes logged under
    `prefix` (`RerunLogger(prefix=...)`); `policy` adds the predicted chunk views of a rollout."""
    at = (lambda path: f"{prefix}/{path}") if prefix else (lambda path: path)   # noqa: E731
    left = [rrb.Spatial2DView(origin=at("camera/hand"), name="hand camera"),
            rrb.Spatial2DView(origin=at("camera/front"), name="front camera")]
    if policy:
        left.append(rrb.Spatial3DView(origin=at("policy"), name="predicted TCP path (each chunk)"))
    return rrb.Horizontal(
        rrb.Vertical(*left),
        rrb.Vertical(rrb.TimeSeriesView(origin=at("sensors/tactile"), name="tactile [AD]"),
                     rrb.TimeSeriesView(origin=at("sensors/proximity"), name="proximity [AD]"),
                     rrb.TimeSeriesView(origin=at("state"), name="q_t"),
                     rrb.TimeSeriesView(origin=at("action"), name="a_t"),
                     rrb.TimeSeriesView(origin=at("phase"), name="phase (0 pre, 1 approach, 2 contact)")),
        column_shares=[1, 2], name=name)


def blueprint(policy: bool = False) -> rrb.Blueprint:
    """The default layout; `policy` adds the predicted chunk views of a rollout."""
    return rrb.Blueprint(episode_views(policy))


def spawn_viewer(rec: rr.RecordingStream, **kwargs) -> None:
    """Stream `rec` to a viewer: connect to a running one, or spawn the viewer of this
    interpreter's environment; a WorkbenchError where none can start."""
    from ..utils.display import require_viewer
    exe = require_viewer()
    rr.spawn(executable_path=str(exe) if exe else None, recording=rec, **kwargs)


def training_recording(spawn: bool, save: Path | None, app_id: str) -> rr.RecordingStream | None:
    """A plain recording stream for a training loop's curves (None when neither flag is set)."""
    if not spawn and save is None:
        return None
    rec = rr.RecordingStream(app_id)
    if save is not None:
        rec.save(str(save))
    if spawn:
        spawn_viewer(rec)
    return rec


class Prefixed:
    """A recording stream whose entity paths all start with `prefix`: the stages of `workbench run`
    log into one recording, each under its own path."""

    def __init__(self, rec: rr.RecordingStream, prefix: str):
        self._rec, self._prefix = rec, prefix.strip("/")

    def log(self, path: str, *args, **kwargs) -> None:
        self._rec.log(f"{self._prefix}/{path}", *args, **kwargs)

    def __getattr__(self, name):             # set_time, flush, ... as the stream's own
        return getattr(self._rec, name)


class RerunLogger:
    """One recording stream; `spawn` opens/connects a viewer, `save` writes an .rrd file headless.
    With `rec`, it logs into that existing stream instead (under `prefix`), which it leaves open.
    `jpeg_quality` logs camera images JPEG-compressed (a fraction of the raw size)."""

    def __init__(self, spawn: bool = False, save: Path | None = None, app_id: str = "workbench",
                 policy_views: bool = False, rec: rr.RecordingStream | None = None, prefix: str = "",
                 jpeg_quality: int | None = None):
        self.shared = rec is not None
        self.rec = rec if rec is not None else rr.RecordingStream(app_id)
        self.jpeg_quality = jpeg_quality
        if not self.shared:
            layout = blueprint(policy_views)
            if save is not None:
                Path(save).parent.mkdir(parents=True, exist_ok=True)
                self.rec.save(str(save), default_blueprint=layout)
            if spawn:
                spawn_viewer(self.rec, default_blueprint=layout)
        if prefix:
            self.rec = Prefixed(self.rec, prefix)
        self.last_phase = None

    def set_time(self, episode: int, step: int, seconds: float) -> None:
        self.rec.set_time("episode_index", sequence=episode)
        self.rec.set_time("frame_index", sequence=step)
        self.rec.set_time("timestamp", duration=seconds)

    def log_sensor_samples(self, episode: int, step: int, modality: str, times_s: np.ndarray, counts: np.ndarray,
                           resting: np.ndarray | None = None) -> None:
        """100 Hz samples, each at its own time; tactile also draws rest + 150 AD per channel."""
        for t, v in zip(times_s, counts):
            self.set_time(episode, step, float(t))
            self.rec.log(f"sensors/{modality}", rr.Scalars(np.asarray(v, dtype=float)))
            if modality == "tactile" and resting is not None:
                self.rec.log("sensors/tactile/contact_threshold", rr.Scalars(np.asarray(resting) + CONTACT_THRESHOLD_AD))

    def log_step(self, episode: int, step: int, seconds: float, images: dict[str, np.ndarray], state: np.ndarray,
                 action: np.ndarray, phase: int | None = None) -> None:
        self.set_time(episode, step, seconds)
        for cam, rgb in images.items():
            image = rr.Image(rgb)
            self.rec.log(f"camera/{cam}", image.compress(self.jpeg_quality) if self.jpeg_quality else image)
        self.rec.log("state", rr.Scalars(np.asarray(state, dtype=float)))
        self.rec.log("action", rr.Scalars(np.asarray(action, dtype=float)))
        if phase is not None:
            self.rec.log("phase", rr.Scalars(float(phase)))
            if phase != self.last_phase:
                self.rec.log("events", rr.TextLog(f"step {step}: {PHASE_NAMES[phase]}"))
                self.last_phase = phase

    def log_text(self, text: str) -> None:
        self.rec.log("events", rr.TextLog(text))

    def close(self) -> None:
        self.rec.flush()
        if not self.shared:
            self.rec.disconnect()


def log_live_step(logger: RerunLogger, episode: int, obs, action, resting: dict) -> None:
    """Log one control step as it happens (collect --rerun, eval)."""
    for modality, (times, counts) in obs.samples.items():
        logger.log_sensor_samples(episode, obs.step, modality, times, counts, resting.get(modality))
    logger.log_step(episode, obs.step, obs.time, obs.images, obs.state, action)


def log_recorded_episode(logger: RerunLogger, episode_index: int, ep) -> None:
    """Log a recorded episode (workbench replay), phase labels included."""
    phases = ep.phases
    for m, (times, counts) in ep.sensors.items():
        step_of = np.searchsorted(ep.step_ns, times, side="left")
        for k in range(len(times)):
            logger.log_sensor_samples(episode_index, int(step_of[k]), m, times[k:k + 1] / 1e9, counts[k:k + 1],
                                      ep.resting(m) if m == "tactile" else None)
    for t in range(ep.length):
        images = {cam: frames[t] for cam, frames in ep.images.items()}
        logger.log_step(episode_index, t, ep.step_ns[t] / 1e9, images, ep.state[t], ep.action[t], int(phases[t]))
