"""Rendering the synthetic signer with MuJoCo's offscreen renderer (``MUJOCO_GL=egl`` on CPU).

The static scene (backdrop, torso, head, lights) is an MJCF model built per signer; the arms
and hands are added to the scene every frame as capsules and ellipsoids placed exactly on the
kinematic joints, so the ground-truth landmarks are exact projections of what is drawn. The
MuJoCo camera is the signer's :class:`~signvla.data.synth.camera.Camera` (same pose, same
vertical field of view).
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

from signvla._optional import require
from signvla.data.synth.motion import Performance
from signvla.data.synth.variation import Signer
from signvla.errors import SignVLAError

# Bumped whenever the same performance renders to different pixels (caches of rendered clips
# key on it): 2 = brighter frontal light, sleeves over the forearm; 3 = through each signer's
# camera lens (optical blur) by default.
RENDER_VERSION = 3
# Whether renderers record through the signer's camera lens (HandRenderer(optics=None) follows
# this); one switch, so every renderer (clips, streams, the live source, checks) agrees.
# MediaPipe finds 86.5 % of rendered hands through the lens against 76.6 % pixel-sharp.
DEFAULT_OPTICS = True


def optical_blur(frame: np.ndarray, sigma: float) -> np.ndarray:
    """A lens's point-spread function as a separable Gaussian (edge pixels repeated), uint8 in
    and out. numpy only: rendering needs no OpenCV."""
    if sigma <= 0:
        return frame
    radius = max(1, int(np.ceil(3.0 * sigma)))
    x = np.arange(-radius, radius + 1, dtype=np.float32)
    k = np.exp(-0.5 * (x / np.float32(sigma)) ** 2)
    k /= k.sum()
    out = frame.astype(np.float32)
    for axis in (0, 1):
        pad = [(0, 0)] * out.ndim
        pad[axis] = (radius, radius)
        p = np.pad(out, pad, mode="edge")
        n = out.shape[axis]
        acc = np.zeros_like(out)
        for i, w in enumerate(k):
            acc += w * np.take(p, np.arange(i, i + n), axis=axis)
        out = acc
    return np.clip(out + 0.5, 0, 255).astype(np.uint8)


def _rgb(c) -> str:
    return " ".join(f"{float(v):.4f}" for v in c)


def scene_xml(signer: Signer) -> str:
    """The static MJCF scene of one signer: backdrop, body, head and lights."""
    cam, body = signer.camera, signer.body
    tex = {"flat": 'builtin="flat"', "gradient": 'builtin="gradient"',
           "checker": 'builtin="checker" mark="none"'}[signer.background_kind]
    rep = "6 6" if signer.background_kind == "checker" else "1 1"
    ld = np.asarray(signer.light_dir, np.float64)
    ld = ld / np.linalg.norm(ld)
    lp = -ld * 3.0
    hh = body.head_height
    sw = body.shoulder_half_width
    hd = 0.5  # headlight diffuse: frontal light, as a screen or a ring light gives
    return f"""
<mujoco model="synthetic-signer">
  <visual>
    <global offwidth="{cam.width}" offheight="{cam.height}" fovy="{cam.fovy}"/>
    <headlight ambient="{signer.ambient:.3f} {signer.ambient:.3f} {signer.ambient:.3f}"
               diffuse="{hd} {hd} {hd}" specular="0 0 0"/>
    <quality shadowsize="2048"/>
    <map znear="0.02" zfar="20"/>
  </visual>
  <asset>
    <texture name="bg" type="2d" {tex} rgb1="{_rgb(signer.background)}" rgb2="{_rgb(signer.background2)}"
             width="256" height="256"/>
    <material name="bg" texture="bg" texrepeat="{rep}" specular="0.05"/>
  </asset>
  <worldbody>
    <light name="key" directional="true" pos="{_rgb(lp)}" dir="{_rgb(ld)}"
           diffuse="{signer.light_level:.3f} {signer.light_level:.3f} {signer.light_level:.3f}"
           specular="0.2 0.2 0.2" castshadow="false"/>
    <light name="fill" directional="true" pos="0 1 3" dir="0 -0.3 -1" diffuse="0.25 0.25 0.25"
           specular="0 0 0" castshadow="false"/>
    <geom name="backdrop" type="box" pos="0 0 -0.45" size="3 3 0.01" material="bg"/>
    <geom name="torso" type="ellipsoid" pos="0 {-0.12:.3f} -0.07" size="{sw + 0.04:.3f} 0.34 0.12"
          rgba="{_rgb(signer.clothing)} 1"/>
    <geom name="neck" type="capsule" fromto="0 {body.shoulder_height - 0.02:.3f} -0.03 0 {hh - 0.06:.3f} -0.02"
          size="0.05" rgba="{_rgb(signer.skin)} 1"/>
    <geom name="head" type="ellipsoid" pos="0 {hh:.3f} 0" size="0.078 0.105 0.095"
          rgba="{_rgb(signer.skin)} 1"/>
    <geom name="hair" type="ellipsoid" pos="0 {hh + 0.035:.3f} -0.025" size="0.085 0.085 0.09"
          rgba="{_rgb(signer.hair)} 1"/>
    <camera name="cam" pos="{_rgb(cam.pos)}" xyaxes="{_rgb(cam.rot[:, 0])} {_rgb(cam.rot[:, 1])}"
            fovy="{cam.fovy}"/>
  </worldbody>
</mujoco>
"""


class HandRenderer:
    """Renders performances of one signer; reuse it for many clips of the same signer."""

    def __init__(self, signer: Signer, noise: float = 2.0, optics: bool | None = None) -> None:
        """``optics``: record through the camera's lens blur (``signer.camera_blur``), as a real
        webcam does: MediaPipe finds many more hands through it (docs/synthetic.md). None
        follows :data:`DEFAULT_OPTICS` (on); False gives the pixel-sharp render of version 2."""
        os.environ.setdefault("MUJOCO_GL", "egl")
        self.mj = require("mujoco", purpose="rendering synthetic-signer video")
        self.signer = signer
        self.noise = float(noise)  # sensor noise standard deviation, 8-bit levels
        # lens blur sigma in pixels (0: pixel-sharp)
        optics = DEFAULT_OPTICS if optics is None else bool(optics)
        self.blur = float(signer.camera_blur) * signer.camera.width / 640.0 if optics else 0.0
        try:
            self.model = self.mj.MjModel.from_xml_string(scene_xml(signer))
        except ValueError as exc:  # a malformed scene is a bug here, not the user's input
            raise SignVLAError(f"synthetic scene for {signer.signer_id} failed to build: {exc}") from exc
        self.data = self.mj.MjData(self.model)
        self.mj.mj_forward(self.model, self.data)
        cam = signer.camera
        self.renderer = self.mj.Renderer(self.model, cam.height, cam.width)
        self._skin = np.array([*signer.skin, 1.0], np.float32)
        self._sleeve = np.array([*signer.clothing, 1.0], np.float32)
        nail = 0.55 * np.asarray(signer.skin) + 0.45 * np.array([0.95, 0.80, 0.78])
        self._nail_rgba = np.array([*nail, 1.0], np.float32)

    # -- geometry --------------------------------------------------------------------------
    def _add(self, scene, gtype, size, pos, mat, rgba) -> None:
        if scene.ngeom >= scene.maxgeom:
            raise SignVLAError("MuJoCo scene is full (maxgeom); too many synthetic geoms")
        g = scene.geoms[scene.ngeom]
        self.mj.mjv_initGeom(g, gtype, np.asarray(size, np.float64), np.asarray(pos, np.float64),
                             np.asarray(mat, np.float64).ravel(), rgba)
        g.specular = 0.25
        g.shininess = 0.25
        scene.ngeom += 1

    def _capsule(self, scene, a, b, radius, rgba) -> None:
        a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
        if np.linalg.norm(b - a) < 1e-6:
            self._add(scene, self.mj.mjtGeom.mjGEOM_SPHERE, [radius, 0, 0], a, np.eye(3), rgba)
            return
        self._add(scene, self.mj.mjtGeom.mjGEOM_CAPSULE, [radius, radius, radius], a, np.eye(3), rgba)
        self.mj.mjv_connector(scene.geoms[scene.ngeom - 1], self.mj.mjtGeom.mjGEOM_CAPSULE,
                              radius, a, b)

    def _hand(self, scene, j: np.ndarray, elbow: np.ndarray, shoulder: np.ndarray) -> None:
        """One arm and hand from its 21 joints (body frame)."""
        geom = self.signer.hand
        radii = geom.radii
        skin = self._skin
        s = float(np.linalg.norm(j[9] - j[0]) / 0.094)  # this hand's scale
        wrist = j[0]
        # Hand frame from the joints (valid for either hand: normal sign follows chirality).
        y = j[9] - j[0]
        y /= np.linalg.norm(y)
        across = j[5] - j[17]
        z = np.cross(across, y)
        z /= max(np.linalg.norm(z), 1e-9)
        x = np.cross(y, z)
        mat = np.stack([x, y, z], axis=1)
        # Arm: sleeve on the upper arm and part of the forearm, skin reaching into the wrist.
        self._capsule(scene, shoulder, elbow, 0.047, self._sleeve)
        fore_dir = wrist - elbow
        fl = np.linalg.norm(fore_dir)
        if fl > 1e-6:
            self._capsule(scene, elbow, elbow + 0.45 * fore_dir, 0.034 * s, skin)
            self._capsule(scene, elbow + 0.4 * fore_dir, wrist - 0.01 * fore_dir / fl, 0.026 * s, skin)
            if self.signer.sleeve > 0:  # the sleeve over the forearm, a little wider than it
                self._capsule(scene, elbow, elbow + self.signer.sleeve * fore_dir,
                              0.036 * s + 0.004, self._sleeve)
        # Palm: a thick rounded slab (ellipsoid) plus knuckle and heel capsules.
        mcps = j[[5, 9, 13, 17]]
        centre = 0.5 * (wrist + mcps.mean(axis=0))  # the palm ends at the knuckles
        half_w = 0.5 * np.linalg.norm(j[5] - j[17]) + 0.012 * s
        half_l = 0.5 * np.linalg.norm(mcps.mean(axis=0) - wrist) + 0.004 * s
        self._add(scene, self.mj.mjtGeom.mjGEOM_ELLIPSOID, [half_w, half_l, 0.020 * s],
                  centre, mat, skin)
        kr = 0.0115
        for m in (5, 9, 13, 17):
            self._capsule(scene, wrist + 0.25 * (j[m] - wrist), j[m], kr * s, skin)
        for m in (5, 9, 13, 17):  # metacarpal bodies: a squarer palm than the ellipsoid alone
            self._capsule(scene, wrist + 0.12 * (j[m] - wrist) + 0.35 * (j[m] - j[9]),
                          j[m] - 0.1 * (j[m] - wrist), 0.0135 * s, skin)
        self._capsule(scene, j[5], j[17], kr * s, skin)
        self._capsule(scene, wrist + 0.55 * (j[1] - wrist) + 0.012 * s * y,
                      wrist + 0.45 * (j[17] - wrist), 0.016 * s, skin)
        self._capsule(scene, wrist - 0.012 * s * x, wrist + 0.012 * s * x, 0.021 * s, skin)
        # Thumb: a thenar pad from the wrist to the MCP, then the phalanges.
        self._capsule(scene, wrist + 0.35 * (j[1] - wrist), j[2], radii[0, 0], skin)
        self._capsule(scene, j[1], j[2], radii[0, 0] * 0.9, skin)
        self._capsule(scene, j[2], j[3], radii[0, 1], skin)
        tip_dir = j[4] - j[3]
        tl = np.linalg.norm(tip_dir)
        self._capsule(scene, j[3], j[4] - 0.7 * radii[0, 2] * tip_dir / max(tl, 1e-9), radii[0, 2], skin)
        # Fingers.
        for f in range(1, 5):
            b = 1 + 4 * f
            self._capsule(scene, j[b], j[b + 1], radii[f, 0], skin)
            self._capsule(scene, j[b + 1], j[b + 2], radii[f, 1], skin)
            d = j[b + 3] - j[b + 2]
            dl = np.linalg.norm(d)
            self._capsule(scene, j[b + 2], j[b + 3] - 0.7 * radii[f, 2] * d / max(dl, 1e-9),
                          radii[f, 2], skin)
            self._nail(scene, j[b + 2], j[b + 3], j[b + 1], radii[f, 2], mat)
        self._nail(scene, j[3], j[4], j[2], radii[0, 2], mat)

    def _nail(self, scene, dip, tip, pip, radius, hand_mat) -> None:
        """A fingernail: a thin pale ellipsoid on the back (dorsal side) of the distal segment."""
        d = tip - dip
        dl = float(np.linalg.norm(d))
        if dl < 1e-6:
            return
        d = d / dl
        # Dorsal direction: away from the palm (-z of the hand), made perpendicular to the segment;
        # for a curled finger use the bend plane instead (the nail faces away from the curl).
        back = -hand_mat[:, 2]
        bend = np.cross(d, dip - pip)
        if np.linalg.norm(bend) > 1e-6:
            curl_back = np.cross(bend, d)
            if np.dot(curl_back, back) < 0:
                curl_back = -curl_back
            back = curl_back
        back = back - np.dot(back, d) * d
        n = np.linalg.norm(back)
        if n < 1e-6:
            return
        back /= n
        side = np.cross(d, back)
        mat = np.stack([side, d, back], axis=1)
        centre = dip + d * (0.62 * dl) + back * (0.72 * radius)
        self._add(scene, self.mj.mjtGeom.mjGEOM_ELLIPSOID,
                  [0.72 * radius, 0.42 * dl, 0.32 * radius], centre, mat, self._nail_rgba)

    # -- frames ----------------------------------------------------------------------------
    def render_frame(self, joints: np.ndarray, elbows: np.ndarray, shoulders: np.ndarray) -> np.ndarray:
        """One RGB frame (H, W, 3) uint8 for joints (2, 21, 3), elbows (2, 3), shoulders (2, 3)."""
        r = self.renderer
        r.update_scene(self.data, camera="cam")
        scene = r.scene
        for h in range(2):
            self._hand(scene, joints[h], elbows[h], shoulders[h])
        return r.render().copy()

    def capture(self, joints: np.ndarray, elbows: np.ndarray, shoulders: np.ndarray,
                rng: np.random.Generator | None = None) -> np.ndarray:
        """What the camera records of one pose: the rendered scene through the lens (optical
        blur), then the sensor (noise, when ``rng`` is given)."""
        frame = optical_blur(self.render_frame(joints, elbows, shoulders), self.blur)
        if rng is not None and self.noise > 0:
            noisy = frame.astype(np.float32) + rng.normal(0, self.noise, frame.shape).astype(np.float32)
            frame = np.clip(noisy, 0, 255).astype(np.uint8)
        return frame

    def render(self, perf: Performance, rng: np.random.Generator | None = None,
               progress=None) -> np.ndarray:
        """All frames (T, H, W, 3) uint8 of a performance, as the camera records them.
        ``progress(total) -> bar`` (:func:`signvla.console.bar_factory`) shows the slow part:
        about 0.15-0.3 s a frame on a CPU."""
        if perf.signer.signer_id != self.signer.signer_id:
            raise SignVLAError(f"renderer was built for {self.signer.signer_id}, "
                               f"not {perf.signer.signer_id}")
        cam = self.signer.camera
        out = np.empty((len(perf), cam.height, cam.width, 3), np.uint8)
        bar = progress(len(perf)) if progress is not None else None
        try:
            for i in range(len(perf)):
                out[i] = self.capture(perf.joints[i], perf.elbows[i], perf.shoulders, rng)
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
        return out

    def close(self) -> None:
        r, self.renderer = getattr(self, "renderer", None), None
        if r is not None:
            with contextlib.suppress(Exception):  # EGL teardown may fail harmlessly at exit
                r.close()

    def __enter__(self) -> HandRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
