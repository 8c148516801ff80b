"""``local:PATH``: a trained local VLA checkpoint as a :class:`signvla.policy.base.Policy`."""

from __future__ import annotations

import os
from typing import Any

import numpy as np

from signvla._optional import require
from signvla.errors import InputError
from signvla.policy.base import Observation, PolicyError, PolicyMetadata
from signvla.policy.lerobot import libero_state
from signvla.policy.local_vla.configuration import AGENT_KEY, WRIST_KEY, LocalVLAConfig
from signvla.policy.local_vla.embedded import describe, shipped_header
from signvla.policy.local_vla.modeling import load_model
from signvla.policy.local_vla.processor import encode_text, obs_image


class LocalVLAPolicy:
    """``local:PATH``: the trained network as a :class:`signvla.policy.base.Policy`."""

    def __init__(self, path: str | os.PathLike, threads: int | None = None,
                 name: str | None = None) -> None:
        torch = require("torch", purpose="the local VLA policy")
        self.path = str(path)
        self.name = name or f"local:{self.path}"  # "local" for the shipped one
        self.model, self.meta = load_model(path)
        self.cfg = LocalVLAConfig.from_dict(self.meta["config"])
        torch.set_num_threads(int(threads or self.cfg.threads))
        self._torch = torch
        self._vocab = list(self.meta["vocab"])
        self._tokens: dict[str, Any] = {}
        self.cameras = ("agentview",) + (("robot0_eye_in_hand",) if self.cfg.use_wrist else ())

    @property
    def metadata(self) -> PolicyMetadata:
        return PolicyMetadata(
            name=self.name, action_horizon=self.cfg.horizon, needs_images=True,
            extra={"replan_steps": self.cfg.replan_steps, "image_size": self.cfg.image_size,
                   "cameras": list(self.cameras), "instructions": list(self.meta["instructions"]),
                   "trained_steps": self.meta["train"]["step"],
                   "description": describe(self.meta),
                   **({"shipped": head} if (head := shipped_header(self.meta)) else {}),
                   # the camera render settings it was trained on (a shipped header says)
                   **({"render_quality": head["render_quality"]}
                      if head and head.get("render_quality") else {})})

    def reset(self) -> None:
        """Stateless between calls: nothing to clear."""

    def _text(self, instruction: str):
        t = self._tokens.get(instruction)
        if t is None:
            ids = encode_text(instruction, self._vocab, self.cfg.max_tokens)
            if not (ids > 1).any():  # only padding and unknown words
                raise PolicyError(f"instruction {instruction!r} has no word this policy was trained "
                                  f"on (it knows: {', '.join(self.meta['instructions'])})")
            t = self._tokens[instruction] = self._torch.from_numpy(ids[None])
        return t

    def infer(self, obs: Observation, instruction: str) -> np.ndarray:
        torch = self._torch
        try:
            state = libero_state(obs)
        except (KeyError, InputError) as exc:
            raise PolicyError(f"local VLA: {exc}") from None
        agent = obs_image(obs, AGENT_KEY, self.cfg.image_size)
        wrist = obs_image(obs, WRIST_KEY, self.cfg.image_size) if self.cfg.use_wrist else None
        with torch.inference_mode():
            out = self.model(torch.from_numpy(agent[None]), torch.from_numpy(state[None]),
                             self._text(instruction),
                             torch.from_numpy(wrist[None]) if wrist is not None else None)
        chunk = out[0].numpy().astype(np.float32)
        # the expert's gripper is binary (+-1); a regressed 0.7 would close it only partway
        chunk[:, 6] = np.where(chunk[:, 6] >= 0.0, 1.0, -1.0)
        return chunk
