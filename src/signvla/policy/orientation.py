"""LIBERO's image orientations, decided in one place for every suite, view and client.

* **Observation arrays** (``agentview_image``, ``robot0_eye_in_hand_image`` from every
  Environment: the tabletop suites and real LIBERO alike) are bottom-row-first, robosuite's
  OpenGL convention: ``obs == upright[::-1]``.
* **The policy orientation** is what LIBERO's evaluation clients (GR00T, openpi, OpenVLA) send a
  policy and what LeRobot's LIBERO datasets store: the array rotated 180 degrees,
  ``obs[::-1, ::-1]`` (the upright view mirrored left-right). Every policy, local or remote, is
  given images in this orientation, since that is what LIBERO-trained models saw.
* **The upright view** is what a person sees through the camera: ``obs[::-1]``. Videos, the
  demo's robot panel, ``sim render`` and the web page show this.
"""

from __future__ import annotations

import numpy as np


def to_policy(obs_image: np.ndarray) -> np.ndarray:
    """An observation array in LIBERO's training orientation (rotated 180 degrees)."""
    return np.ascontiguousarray(np.asarray(obs_image)[::-1, ::-1])


def to_upright(obs_image: np.ndarray) -> np.ndarray:
    """An observation array as a person sees the camera (rows top-first, not mirrored)."""
    return np.ascontiguousarray(np.asarray(obs_image)[::-1])


def policy_to_upright(policy_image: np.ndarray) -> np.ndarray:
    """A policy-orientation image (e.g. a LeRobot demo frame) as a person sees it."""
    return np.ascontiguousarray(np.asarray(policy_image)[:, ::-1])


def from_upright(upright: np.ndarray) -> np.ndarray:
    """A top-first render (``mujoco.Renderer``) as an observation array."""
    return np.ascontiguousarray(np.asarray(upright)[::-1])
