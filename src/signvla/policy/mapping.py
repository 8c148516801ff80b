"""LIBERO observations/actions <-> each VLA system's own keys and conventions (PROTOCOLS.md).

Clients map a LIBERO observation *to* a system (images rotated 180 degrees because robosuite
renders upside down, state as eef position + axis-angle + gripper qpos) and its actions *back*
to LIBERO's convention (gripper -1 open / +1 close). Servers do the exact inverse, so a served
local policy sees the LIBERO observation the client had, up to the lossy steps named here
(image resize-with-pad for openpi/OpenVLA, gripper binarisation).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from signvla.errors import InputError
from signvla.policy.orientation import to_policy

AGENT_IMAGE = "agentview_image"
WRIST_IMAGE = "robot0_eye_in_hand_image"
EEF_POS = "robot0_eef_pos"
EEF_QUAT = "robot0_eef_quat"  # (x, y, z, w), robosuite's order
GRIPPER_QPOS = "robot0_gripper_qpos"


# --- geometry -------------------------------------------------------------------------------
def quat2axisangle(quat: np.ndarray) -> np.ndarray:
    """robosuite's quat (x,y,z,w) -> axis-angle, exactly as LIBERO's eval scripts compute it."""
    q = np.array(quat, dtype=np.float64).reshape(4)
    q[3] = min(1.0, max(-1.0, q[3]))
    den = math.sqrt(1.0 - q[3] * q[3])
    if math.isclose(den, 0.0):
        return np.zeros(3)
    return (q[:3] * 2.0 * math.acos(q[3])) / den


def axisangle2quat(vec: np.ndarray) -> np.ndarray:
    """Inverse of :func:`quat2axisangle`: it returns the very quaternion (w >= -1, angle in
    [0, 2pi]) that produced the vector, not just one equal up to sign."""
    v = np.asarray(vec, dtype=np.float64).reshape(3)
    angle = float(np.linalg.norm(v))
    if math.isclose(angle, 0.0):
        return np.array([0.0, 0.0, 0.0, 1.0])
    axis = v / angle
    return np.concatenate([axis * math.sin(angle / 2.0), [math.cos(angle / 2.0)]])


rotate180 = to_policy  # LIBERO's eval scripts rotate every image so before sending


def resize_with_pad(img: np.ndarray, height: int, width: int) -> np.ndarray:
    """openpi's ``image_tools.resize_with_pad`` (PIL bilinear, zero padding, centred); returns
    the image unchanged when it already has the size."""
    a = np.asarray(img)
    if a.shape[-3:-1] == (height, width):
        return a
    from signvla._optional import require

    Image = require("PIL.Image", extra="remote", purpose="resizing images for openpi/OpenVLA")
    lead = a.shape[:-3]
    flat = a.reshape(-1, *a.shape[-3:])
    out = []
    for im in flat:
        pil = Image.fromarray(im)
        cur_w, cur_h = pil.size
        ratio = max(cur_w / width, cur_h / height)
        rh, rw = int(cur_h / ratio), int(cur_w / ratio)
        resized = pil.resize((rw, rh), resample=Image.BILINEAR)
        canvas = Image.new(resized.mode, (width, height), 0)
        canvas.paste(resized, (max(0, int((width - rw) / 2)), max(0, int((height - rh) / 2))))
        out.append(np.asarray(canvas))
    res = np.stack(out)
    return res.reshape(*lead, *res.shape[-3:])


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Float images in [0,1] -> uint8 (openpi's ``convert_to_uint8``); uint8 passes through."""
    a = np.asarray(img)
    if np.issubdtype(a.dtype, np.floating):
        a = (255 * a).astype(np.uint8)
    return a


# --- shared LIBERO pieces -------------------------------------------------------------------
def _get(obs: dict[str, Any], key: str) -> np.ndarray:
    if key not in obs:
        raise InputError(f"observation lacks {key!r} (has: {', '.join(sorted(obs)) or 'nothing'})")
    return np.asarray(obs[key])


def libero_state8(obs: dict[str, Any]) -> np.ndarray:
    """eef_pos (3) + axis-angle(eef_quat) (3) + gripper_qpos (2): the 8-d state openpi,
    OpenVLA-OFT and GR00T's LIBERO configs are trained on."""
    pos = _get(obs, EEF_POS).astype(np.float64).reshape(3)
    aa = quat2axisangle(_get(obs, EEF_QUAT))
    grip = _get(obs, GRIPPER_QPOS).astype(np.float64).reshape(2)
    return np.concatenate([pos, aa, grip])


def state8_to_libero(state: np.ndarray) -> dict[str, np.ndarray]:
    s = np.asarray(state, dtype=np.float64).reshape(-1)
    if s.shape != (8,):
        raise InputError(f"state must have 8 values (pos 3, axis-angle 3, gripper 2), got {s.shape}")
    return {EEF_POS: s[:3].copy(), EEF_QUAT: axisangle2quat(s[3:6]), GRIPPER_QPOS: s[6:8].copy()}


def gripper01_to_libero(x: np.ndarray) -> np.ndarray:
    """A [0,1] gripper (GR00T; OpenVLA after its own 2x-1 and sign flip) -> LIBERO's -1/+1:
    ``sign(1 - 2x)``, so 0 -> +1 (close) and 1 -> -1 (open)."""
    return np.sign(1.0 - 2.0 * np.asarray(x, dtype=np.float64))


def libero_to_gripper01(g: np.ndarray) -> np.ndarray:
    """Inverse for servers: LIBERO gripper g in [-1,1] -> x = (1 - g) / 2 in [0, 1]."""
    return (1.0 - np.asarray(g, dtype=np.float64)) / 2.0


def openvla_gripper_to_libero(x: np.ndarray) -> np.ndarray:
    """OpenVLA's client step: ``2x - 1``, take the sign, multiply by -1."""
    return -np.sign(2.0 * np.asarray(x, dtype=np.float64) - 1.0)


def _image(obs: dict[str, Any], key: str) -> np.ndarray:
    if key in obs and obs[key] is not None:
        return to_uint8(np.asarray(obs[key]))
    raise InputError(f"observation lacks the camera image {key!r}; the policy needs images "
                     "(render them, or serve a policy that declares needs_images=False)")


# --- GR00T ----------------------------------------------------------------------------------
GR00T_ACTION_KEYS = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
GR00T_STATE_KEYS = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")
GR00T_VIDEO_KEYS = ("image", "wrist_image")
GR00T_LANGUAGE_KEY = "annotation.human.action.task_description"
GR00T_HORIZON = 16


def libero_to_gr00t(obs: dict[str, Any], instruction: str, *, batched: bool,
                    video_keys: tuple[str, ...] = GR00T_VIDEO_KEYS,
                    language_key: str = GR00T_LANGUAGE_KEY) -> dict[str, Any]:
    """LIBERO obs -> GR00T's flat LIBERO observation. N1.5 (``batched=False``): time dim only,
    video (1,H,W,3), state (1,1)/(1,2), language [instr]. N1.6 sim wrapper (``batched=True``):
    batch+time dims, video (1,1,H,W,3), state float32 (1,1,D), language [instr] (batch)."""
    out: dict[str, Any] = {}
    cams = {"image": AGENT_IMAGE, "wrist_image": WRIST_IMAGE}
    for vk in video_keys:
        name = vk.split(".", 1)[1] if vk.startswith("video.") else vk
        img = rotate180(_image(obs, cams.get(name, name)))
        img = img[None]
        out[f"video.{name}"] = img[None] if batched else img
    s = libero_state8(obs)
    parts = {"x": s[0:1], "y": s[1:2], "z": s[2:3], "roll": s[3:4], "pitch": s[4:5],
             "yaw": s[5:6], "gripper": s[6:8]}
    for k, v in parts.items():
        if batched:
            out[f"state.{k}"] = v.astype(np.float32).reshape(1, 1, -1)
        else:
            out[f"state.{k}"] = v.reshape(1, -1)  # float64, as LIBERO's N1.5 script sends it
    out[language_key] = [str(instruction)]
    return out


def gr00t_to_libero_obs(g: dict[str, Any]) -> tuple[dict[str, Any], str]:
    """Server side: GR00T flat observation (either shape) -> (LIBERO obs, instruction)."""
    def first(v: Any, ndim: int) -> np.ndarray:
        a = np.asarray(v)
        while a.ndim > ndim:
            a = a[0]
        return a

    obs: dict[str, Any] = {}
    for name, key in (("image", AGENT_IMAGE), ("wrist_image", WRIST_IMAGE)):
        if f"video.{name}" in g:
            obs[key] = rotate180(first(g[f"video.{name}"], 3))
    missing = [k for k in GR00T_STATE_KEYS if f"state.{k}" not in g]
    if missing:
        raise InputError(f"GR00T observation lacks state keys {['state.' + k for k in missing]}")
    vals = [first(g[f"state.{k}"], 1).reshape(-1) for k in GR00T_STATE_KEYS]
    if any(v.shape != (1,) for v in vals[:6]) or vals[6].shape != (2,):
        raise InputError("GR00T state.x..yaw must hold 1 value each and state.gripper 2, got "
                         f"{[tuple(v.shape) for v in vals]}")
    obs.update(state8_to_libero(np.concatenate(vals)))
    lang = g.get(GR00T_LANGUAGE_KEY, g.get("task"))
    while isinstance(lang, (list, tuple)) and lang:
        lang = lang[0]
    if not isinstance(lang, str):
        raise InputError(f"GR00T observation lacks the instruction {GR00T_LANGUAGE_KEY!r}")
    return obs, lang


def gr00t_to_libero_actions(action: dict[str, Any]) -> np.ndarray:
    """GR00T ``action.*`` dict ((H,1) or (1,H,1) each) -> (H,7) LIBERO chunk."""
    cols = []
    for k in GR00T_ACTION_KEYS:
        key = f"action.{k}"
        if key not in action:
            raise InputError(f"GR00T action reply lacks {key!r} (has: {', '.join(sorted(action))})")
        a = np.asarray(action[key], dtype=np.float64)
        if a.ndim == 3:
            a = a[0]
        if a.ndim == 2:
            a = a[:, 0]
        cols.append(a.reshape(-1))
    if len({len(c) for c in cols}) != 1:
        raise InputError(f"GR00T action keys have different horizons: {[len(c) for c in cols]}")
    chunk = np.stack(cols, axis=1)
    chunk[:, 6] = gripper01_to_libero(chunk[:, 6])
    return chunk.astype(np.float32)


def libero_to_gr00t_actions(chunk: np.ndarray, *, batched: bool) -> dict[str, np.ndarray]:
    c = np.asarray(chunk, dtype=np.float32).reshape(-1, 7)
    out = {}
    for i, k in enumerate(GR00T_ACTION_KEYS):
        col = c[:, i].copy()
        if k == "gripper":
            col = libero_to_gripper01(col).astype(np.float32)
        col = col.reshape(-1, 1)
        out[f"action.{k}"] = col[None] if batched else col
    return out


# --- openpi ---------------------------------------------------------------------------------
OPENPI_RESIZE = 224
OPENPI_REPLAN_STEPS = 5


def libero_to_openpi(obs: dict[str, Any], instruction: str, resize: int = OPENPI_RESIZE,
                     *, images: bool = True) -> dict[str, Any]:
    out: dict[str, Any] = {}
    cams = ((AGENT_IMAGE, "observation/image"), (WRIST_IMAGE, "observation/wrist_image"))
    for key, name in cams if images else ():
        img = rotate180(_image(obs, key))
        out[name] = to_uint8(resize_with_pad(img, resize, resize))
    out["observation/state"] = libero_state8(obs)
    out["prompt"] = str(instruction)
    return out


def openpi_to_libero_obs(o: dict[str, Any]) -> tuple[dict[str, Any], str]:
    if "observation/state" not in o:
        raise InputError("openpi observation lacks 'observation/state'")
    obs: dict[str, Any] = state8_to_libero(o["observation/state"])
    for key, name in ((AGENT_IMAGE, "observation/image"), (WRIST_IMAGE, "observation/wrist_image")):
        if name in o:
            obs[key] = rotate180(np.asarray(o[name]))
    prompt = o.get("prompt")
    if not isinstance(prompt, str):
        raise InputError("openpi observation lacks the 'prompt' string")
    return obs, prompt


# --- OpenVLA --------------------------------------------------------------------------------
OPENVLA_RESIZE = 224


def openvla_prompt(instruction: str) -> str:
    """The prompt OpenVLA's server builds from the instruction (for logs and docs)."""
    return f"In: What action should the robot take to {instruction.lower()}?\nOut:"


def libero_to_openvla(obs: dict[str, Any], instruction: str, *, oft: bool,
                      resize: int = OPENVLA_RESIZE, unnorm_key: str | None = None,
                      images: bool = True) -> dict[str, Any]:
    """OpenVLA: ``{"image", "instruction", "unnorm_key"?}``; OFT: ``{"full_image",
    "wrist_image", "state", "instruction"}`` (the keys OFT's LIBERO eval sends)."""
    def cam(key: str) -> np.ndarray:
        return to_uint8(resize_with_pad(rotate180(_image(obs, key)), resize, resize))

    body: dict[str, Any] = {"instruction": str(instruction)}
    if oft:
        if images:
            body.update({"full_image": cam(AGENT_IMAGE), "wrist_image": cam(WRIST_IMAGE)})
        body["state"] = libero_state8(obs)
    elif images:
        body["image"] = cam(AGENT_IMAGE)
    if unnorm_key:
        body["unnorm_key"] = unnorm_key
    return body


def openvla_to_libero_obs(body: dict[str, Any]) -> tuple[dict[str, Any], str]:
    instr = body.get("instruction")
    if not isinstance(instr, str):
        raise InputError("OpenVLA request lacks the 'instruction' string")
    img = body.get("image", body.get("full_image"))
    obs: dict[str, Any] = {}
    if img is not None:
        a = np.asarray(img)
        if a.ndim != 3 or a.shape[-1] != 3 or a.dtype != np.uint8:
            raise InputError(f"OpenVLA 'image' must be uint8 HxWx3, got {a.dtype} {a.shape}")
        obs[AGENT_IMAGE] = rotate180(a)
    if body.get("wrist_image") is not None:
        obs[WRIST_IMAGE] = rotate180(np.asarray(body["wrist_image"]))
    if body.get("state") is not None:
        obs.update(state8_to_libero(body["state"]))
    return obs, instr


def openvla_to_libero_actions(actions: Any) -> np.ndarray:
    """OpenVLA reply (one (7,) array, an (H,7) array, or OFT's list of (7,) arrays) -> (H,7)."""
    if isinstance(actions, (list, tuple)):
        arrs = [np.asarray(a, dtype=np.float64).reshape(-1) for a in actions]
        if not arrs or any(a.shape != (7,) for a in arrs):
            raise InputError(f"OpenVLA reply list must hold (7,) arrays, got {[a.shape for a in arrs]}")
        chunk = np.stack(arrs)
    else:
        chunk = np.asarray(actions, dtype=np.float64)
        if chunk.ndim == 1:
            chunk = chunk[None]
        if chunk.ndim != 2 or chunk.shape[1] != 7:
            raise InputError(f"OpenVLA reply must be a (7,) or (H,7) action, got {chunk.shape}")
        chunk = chunk.copy()
    chunk[:, 6] = openvla_gripper_to_libero(chunk[:, 6])
    return chunk.astype(np.float32)


def libero_to_openvla_actions(chunk: np.ndarray) -> np.ndarray:
    c = np.asarray(chunk, dtype=np.float32).reshape(-1, 7).copy()
    c[:, 6] = libero_to_gripper01(c[:, 6])
    return c


# --- privileged state a served expert asks for ----------------------------------------------
def _pattern(key: str):
    import re

    parts = re.split(r"<[^<>]+>", key)
    return re.compile("^" + "[A-Za-z0-9_.-]+".join(re.escape(p) for p in parts) + "$")


def privileged_values(obs: dict[str, Any], keys: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """The observation entries a policy declared in ``privileged_keys``. A key may be a pattern
    with a ``<placeholder>`` (the scripted expert declares ``<object>_pos``): every observation
    key it matches is sent. A key ending in ``?`` is optional: it is sent where the environment
    has it and missed silently where not (the one expert of every world asks for real
    LIBERO's ``<object>_bbox?``, which the tabletop suites do not have). Lists become arrays;
    image-sized uint8 arrays are never included."""
    out: dict[str, Any] = {}
    for key in keys:
        if key.endswith("?"):
            core = key[:-1]
            rx = _pattern(core) if "<" in core and ">" in core else None
            for k in obs:
                if isinstance(k, str) and (rx.match(k) if rx is not None else k == core):
                    v = np.asarray(obs[k]) if isinstance(obs[k], (list, tuple)) else obs[k]
                    if not (isinstance(v, np.ndarray) and v.dtype == np.uint8 and v.ndim >= 2):
                        out[k] = v
            continue
        if "<" in key and ">" in key:
            rx = _pattern(key)
            hits = [k for k in obs if isinstance(k, str) and rx.match(k)]
            if not hits:
                raise InputError(f"no observation key matches the privileged pattern {key!r} "
                                 "(does the environment expose privileged state?)")
        else:
            if key not in obs:
                raise InputError(f"the policy needs privileged state {key!r}, which the "
                                 "observation lacks (does the environment expose it?)")
            hits = [key]
        for k in hits:
            v = obs[k]
            if isinstance(v, (list, tuple)):
                v = np.asarray(v)
            if isinstance(v, np.ndarray) and v.dtype == np.uint8 and v.ndim >= 2:
                continue
            out[k] = v
    return out
