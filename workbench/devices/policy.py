"""A trained diffusion policy as a device: rollouts are the same episode loop as demonstrations.

    obs_t ─► own sample buffers (100 Hz) ─► encoder input exactly as in training
          ─► queue empty? predict a_t..a_{t+15} (8 DDIM steps), queue the first `action_steps`
          ─► JointCommand(queue.pop())

Receding horizon, with the quick and paper presets' action_steps = 8 (of horizon 16):

    step      t    t+1  ...  t+7 | t+8  ...  t+15
    chunk k   run  run  ...  run | dropped: chunk k+1 is predicted at t+8 from a fresh observation

The device sees only what the real robot has: the camera images, q_t and the fingertip samples
of the observation. Camera frames go through the dataset's own image codec (JPEG or PNG) and
resize, so the policy sees the pixels training saw; sensor counts are taken relative to the
episode's zero point (the mean of its first 10 samples, as `samples.zero_point` computes it).
"""

from __future__ import annotations

import time
from collections import deque

import numpy as np
import torch

from ..data.bag import decode_image, encode_image
from ..data.dataset import resize_images
from ..data.state import policy_state
from ..learn.samples import ZERO_POINT_SAMPLES
from ..sim.sensors import SampleBuffer
from ..sim.world import GRIPPER_MAX, JointCommand, Observation
from ..utils.errors import WorkbenchError
from .base import Device


class PolicyDevice(Device):
    name = "policy"

    def __init__(self, policy, seed: int, action_steps: int | None = None, on_chunk=None, limits=None):
        """`policy`: a `learn.train.TrainedPolicy`; `seed` seeds the diffusion noise of this
        episode; `on_chunk(step, chunk)` sees every predicted [horizon, A] chunk (Rerun);
        `limits`: the arm's joint limits (`.lower`, `.upper`) the targets are clipped to, as a
        robot driver clips them (offsets added to measured joints can land just past a limit)."""
        self.policy, self.model = policy, policy.model
        self.limits = limits
        self.cfg = policy.config
        self.action_steps = action_steps or self.cfg.action_steps
        if not 1 <= self.action_steps <= self.cfg.horizon:
            raise ValueError(f"action_steps {self.action_steps} outside 1..{self.cfg.horizon}")
        self.seed, self.on_chunk = seed, on_chunk
        self.image_format = policy.meta["render"]["image_format"]
        sensors = policy.meta.get("sensors") or {}
        self.history, self.relative = sensors.get("history", 0), sensors.get("relative", True)
        self.channels = {m: sc.channels for m, sc in self.model.shapes.sensors.items()}
        self.reset()

    def reset(self) -> None:
        self.generator = torch.Generator().manual_seed(self.seed)
        self.buffers = {m: SampleBuffer(c, max(self.history, ZERO_POINT_SAMPLES)) for m, c in self.channels.items()}
        self.first = {m: [] for m in self.channels}          # the episode's first samples (zero point)
        self.queue: deque = deque()
        self.inference_s: list[float] = []          # seconds per prediction, observation encoding included

    def _remember(self, obs: Observation) -> None:
        """Every step, predicting or not: the buffers must hold every 100 Hz sample."""
        for m in self.channels:
            times, counts = obs.samples[m]
            for t, v in zip(times, counts):
                self.buffers[m].push(t, v)
                if len(self.first[m]) < ZERO_POINT_SAMPLES:
                    self.first[m].append(v.astype(np.float32))

    def _model_input(self, obs: Observation) -> dict:
        """The current observation as the model's [1, ...] input (raw units)."""
        images = {}
        if not obs.images:
            raise WorkbenchError(f"step {obs.step}: the policy predicts, but the observation was not rendered")
        for cam in self.cfg.cameras:
            rgb = decode_image(encode_image(obs.images[cam], self.image_format))
            images[cam] = torch.from_numpy(resize_images(rgb[None], self.cfg.image_size).copy())
        state = policy_state(obs.state, obs.objects, self.cfg.uses_objects, f"step {obs.step}")
        out = {"images": images, "state": torch.from_numpy(state)[None],
               "joints": torch.from_numpy(np.asarray(obs.joints, np.float32))[None]}
        for m in self.channels:
            h = self.buffers[m].history(self.history).astype(np.float32)
            if self.relative:
                h = h - np.mean(self.first[m], axis=0)
            out[m] = torch.from_numpy(h)[None]
        return out

    @property
    def reads_images(self) -> bool:
        return not self.queue                       # the next call predicts a new chunk

    def get_action(self, obs: Observation) -> JointCommand:
        self._remember(obs)
        if not self.queue:
            start = time.perf_counter()
            chunk = self.model.predict_chunk(self._model_input(obs), self.generator)[0].numpy()
            self.inference_s.append(time.perf_counter() - start)
            self.queue.extend(chunk[:self.action_steps])
            if self.on_chunk is not None:
                self.on_chunk(obs.step, chunk)
        a = self.queue.popleft()
        joints = a[:6].astype(np.float64)
        if self.limits is not None:
            joints = np.clip(joints, self.limits.lower, self.limits.upper)
        return JointCommand(joints, min(max(float(a[6]), 0.0), GRIPPER_MAX))
