"""The web app (`signvla serve`): rules, protocol and the real page in headless Chromium.

* Pure parts: the token/bind rule, image header checks, the frame-rate adapter.
* The real server on loopback (real runtime: MediaPipe, recognizer, MuJoCo tabletop, scripted
  policy): token enforcement over HTTP and WebSocket, Origin check, bad messages answered with
  errors while the server lives, one controlling page, the dead man's STOP on disconnect.
* Debian's Chromium driven by Playwright: a synthetic signer's rendered video is the fake camera;
  the command is signed end to end through the page (glosses, instruction, screenshot), and the
  STOP button / keyboard map stop the robot on its next control step.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from signvla.app.web import (
    FRAME_HEADER,
    ServeConfig,
    decode_frame,
    image_size,
    is_loopback,
    tokens_equal,
)
from signvla.app.web.protocol import hands_json
from signvla.errors import InputError
from signvla.stream.rate import RateAdapter

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "test-token-0123456789"
COMMAND = "PICK BUTTER PUT IN BASKET YES"
INSTRUCTION = "pick up the butter and place it in the basket"
# The demo's synthetic signer (held out: ids >= 100 are in no training set). This test is about
# the page and its transport; how well the recogniser reads rendered signers in general is
# measured elsewhere (tools/eval_rendered_streams.py: 6 of 11 commands).
SIGNER, SIGNER_SEED = 100, 0
ARTIFACTS = Path(os.environ.get("SIGNVLA_TEST_ARTIFACTS", ROOT / "runs" / "web"))
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync",
                  "--use-fake-device-for-media-stream", "--use-fake-ui-for-media-stream"]


# ------------------------------------------------------------------------ pure rules


def test_bind_rule_needs_a_token_off_loopback():
    assert ServeConfig().host == "127.0.0.1" and ServeConfig().token is None
    for host in ("127.0.0.1", "127.3.2.1", "::1", "localhost", "[::1]"):
        assert is_loopback(host), host
        ServeConfig(host=host)  # fine without a token
    for host in ("0.0.0.0", "192.168.1.5", "::", "example.org"):
        assert not is_loopback(host), host
        with pytest.raises(ValueError, match="requires a token"):
            ServeConfig(host=host)
        assert ServeConfig(host=host, token=TOKEN).token_required
    with pytest.raises(ValueError, match="at least 8"):
        ServeConfig(token="short")
    with pytest.raises(ValueError, match="view_fps"):
        ServeConfig(view_fps=0)
    with pytest.raises(ValueError, match="confirm"):
        ServeConfig(confirm="maybe")
    assert tokens_equal("abc", None) and tokens_equal(TOKEN, TOKEN)
    assert not tokens_equal(None, TOKEN) and not tokens_equal(TOKEN + "x", TOKEN)


def test_cli_refuses_public_bind_without_token(monkeypatch, capsys):
    from signvla.cli import main

    monkeypatch.delenv("SIGNVLA_WEB_TOKEN", raising=False)
    assert main(["serve", "--host", "0.0.0.0", "--port", "0"]) == 1
    err = capsys.readouterr().err
    assert "0.0.0.0" in err and "--token" in err
    assert main(["serve", "--token", "abc"]) == 1
    assert "at least 8" in capsys.readouterr().err


def test_wire_format_and_token_sources():
    """The codec and the token rules without a server: what the page sends parses back, bad
    messages are refused with the reason, and a token counts from query, cookie or bearer."""
    from signvla.app.web.auth import presents_token, same_origin, token_cookie
    from signvla.app.web.protocol import parse_control, parse_frame, view_message

    msg = FRAME_HEADER.pack(0x01, 7, 1234.5) + b"\xff\xd8body"
    assert parse_frame(msg) == (7, 1234.5, b"\xff\xd8body")
    with pytest.raises(InputError, match="13-byte frame header"):
        parse_frame(b"\x02" + msg[1:])
    with pytest.raises(InputError, match="got 3 bytes"):
        parse_frame(b"\x01ab")
    assert view_message(b"JPG") == b"\x02JPG"
    assert parse_control('{"type": "stop"}', 64) == {"type": "stop"}
    with pytest.raises(InputError, match="limit is 64"):
        parse_control('{"type": "gloss", "gloss": "' + "A" * 64 + '"}', 64)
    with pytest.raises(InputError, match="not JSON"):
        parse_control("{type: stop}", 64)
    with pytest.raises(InputError, match='"type"'):
        parse_control('[{"type": "stop"}]', 64)
    assert presents_token(f"/?token={TOKEN}", {}, TOKEN)
    assert presents_token("/", {"Cookie": f"a=b; {token_cookie(TOKEN).split(';')[0]}"}, TOKEN)
    assert presents_token("/ws", {"Authorization": f"Bearer {TOKEN}"}, TOKEN)
    assert not presents_token("/?token=wrong-token", {"Authorization": "Basic x"}, TOKEN)
    assert presents_token("/", {}, None)  # no token configured: nothing to present
    assert same_origin({}) and same_origin({"Origin": "http://h:1", "Host": "H:1"})
    assert not same_origin({"Origin": "http://evil.example", "Host": "h:1"})
    assert not same_origin({"Origin": "file://h:1", "Host": "h:1"})


def _jpeg(w=64, h=48) -> bytes:
    cv2 = pytest.importorskip("cv2")
    img = np.zeros((h, w, 3), np.uint8)
    img[:, : w // 2] = (0, 128, 255)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    return buf.tobytes()


def test_image_header_checks_refuse_bombs_and_junk():

    cv2 = pytest.importorskip("cv2")
    data = _jpeg(64, 48)
    assert image_size(data) == ("jpeg", 64, 48)
    rgb = decode_frame(data, 1920)
    # cv2 wrote BGR (0, 128, 255), i.e. orange; the decoded frame is RGB.
    assert rgb.shape == (48, 64, 3) and rgb[0, 0, 0] > 200 and rgb[0, 0, 2] < 50
    ok, png = cv2.imencode(".png", np.zeros((20, 30, 3), np.uint8))
    assert image_size(png.tobytes()) == ("png", 30, 20)
    # The same small file declaring a 30000x30000 frame: refused from the header, not decoded.
    b = bytearray(data)
    i = 2
    while not (b[i] == 0xFF and 0xC0 <= b[i + 1] <= 0xC3):
        i += 2 + ((b[i + 2] << 8) | b[i + 3])
    b[i + 5:i + 9] = struct.pack(">HH", 30000, 30000)
    with pytest.raises(InputError, match="30000x30000"):
        decode_frame(bytes(b), 1920)
    with pytest.raises(InputError, match="neither JPEG nor PNG"):
        decode_frame(b"GIF89a....", 1920)
    with pytest.raises(InputError, match="corrupt JPEG"):
        decode_frame(b"\xff\xd8\x00\x00\x00\x00", 1920)


def test_robot_view_is_shown_upright():
    """LiveRuntime keeps the policies' view (the render rotated 180 degrees, LIBERO's
    convention); the page shows what the simulator calls upright."""
    from signvla.app.web import upright_view
    from signvla.sim.tabletop import rotate_180, upright_image

    raw = np.random.default_rng(0).integers(0, 255, (6, 8, 3), dtype=np.uint8)
    assert np.array_equal(upright_view(rotate_180(raw)), upright_image(raw))


def _hands(x: float, present=(True, True)):
    from signvla.landmarks.base import FrameLandmarks

    lm = np.full((2, 21, 3), x, np.float32)
    return FrameLandmarks(lm, np.array(present), np.array(present, np.float32),
                          lm.copy(), None)


def test_rate_adapter_interpolates_present_hands_and_keeps_absent_ones():
    a, b = _hands(0.2), _hands(0.6)
    m = RateAdapter.interpolate(a, b, 0.25)
    assert np.allclose(m.landmarks, 0.3) and m.present.all() and np.allclose(m.world, 0.3)
    c = _hands(0.6, present=(False, True))
    m = RateAdapter.interpolate(a, c, 0.25)  # hand 0 only in the earlier frame: the nearer one
    assert m.present.tolist() == [True, True] and np.allclose(m.landmarks[0], 0.2)
    assert np.allclose(m.landmarks[1], 0.3)
    m = RateAdapter.interpolate(a, c, 0.75)
    assert m.present.tolist() == [False, True] and np.allclose(m.landmarks[1], 0.5)


@pytest.fixture(scope="module")
def tiny_pipeline():
    torch = pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    from signvla.language.session import ControlSession
    from signvla.recognition.models import ModelConfig, build_model
    from signvla.recognition.predict import TorchRecognizer
    from signvla.stream.live import SignPipeline
    from signvla.vocab import get_vocabulary

    vocab = get_vocabulary("commands+idle")
    torch.manual_seed(0)
    torch.set_num_threads(1)  # as load_recognizer(threads=1) does for streaming (batch 1)
    model = build_model(ModelConfig(num_classes=len(vocab), hidden=16, attn_dim=8))
    rec = TorchRecognizer(model, vocab, 32)
    return lambda: SignPipeline(None, rec, None, ControlSession("object"))


def test_rate_adapter_puts_any_camera_rate_on_the_30hz_grid(tiny_pipeline):
    # 10 fps camera -> 3 grid frames per camera frame, on exact 1/30 s steps.
    p = tiny_pipeline()
    ad = RateAdapter(p, fps=30.0, max_gap_s=0.5)
    for k in range(10):
        ad.process_landmarks(_hands(0.3 + 0.01 * k), 0.1 * k)
    assert p.frames == 1 + 27  # the first frame starts the grid, then 3 per 0.1 s
    assert np.allclose(np.diff(p.prob_times), 1 / 30)
    assert ad.camera_frames == 10 and ad.frames == p.frames  # delegation
    # 60 fps camera -> every other frame falls between grid points.
    p = tiny_pipeline()
    ad = RateAdapter(p)
    outs = [ad.process_landmarks(_hands(0.4), k / 60) for k in range(61)]
    assert p.frames == 31 and sum(o.probs is None for o in outs) >= 30
    # A 2 s pause (hidden tab) restarts the grid instead of inventing 60 frames of motion.
    before = p.frames
    ad.process_landmarks(_hands(0.5), 1.0 + 2.0)
    assert p.frames == before + 1
    ad.reset()
    assert p.frames == 0 and ad.camera_frames == 0


# ------------------------------------------------------------------ the real server


def _checkpoint(tmp_dir: Path) -> tuple[str, bool]:
    """The embedded recognizer when it is there (True), else an untrained one of the same
    architecture (False: fine for protocol tests, which do not depend on accuracy)."""
    from signvla.recognition.predict import EMBEDDED, embedded_dir

    own = os.environ.get("SIGNVLA_WEB_TEST_CHECKPOINT")  # a trained checkpoint of your own
    if own:
        return own, True
    if (embedded_dir() / EMBEDDED["signs"]).is_file():
        return "signs", True
    torch = pytest.importorskip("torch", reason="the recognizer needs torch (extra 'torch')")
    from signvla.recognition.checkpoint import save_checkpoint
    from signvla.recognition.models import ModelConfig, build_model
    from signvla.vocab import get_vocabulary

    vocab = get_vocabulary("commands+idle")
    torch.manual_seed(0)
    model = build_model(ModelConfig(num_classes=len(vocab), hidden=16, attn_dim=8))
    return str(save_checkpoint(tmp_dir / "untrained.pt", model, vocab, 32)), False


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """One real server (token-protected) for the module: its runtime takes a while to start."""
    pytest.importorskip("websockets", reason="the web app needs websockets (extra 'web')")
    pytest.importorskip("mediapipe", reason="the sign side needs mediapipe (extra 'vision')")
    pytest.importorskip("robosuite", reason="the robot side needs robosuite (extra 'sim')")
    from signvla.app.web import ServerHandle

    ckpt, embedded = _checkpoint(tmp_path_factory.mktemp("web-ckpt"))
    # Lossless camera: the page may keep 600 frames unanswered, so every fake-camera frame is
    # read in order however slow this (shared, 2-core) machine is; the answer comes later, not
    # different. Live use keeps 3 in flight and drops the rest (RateAdapter covers the gaps).
    cfg = ServeConfig(port=0, token=TOKEN, checkpoint=ckpt, view_fps=1.0, view_size=128,
                      max_in_flight=600)
    h = ServerHandle(cfg)
    assert h.app.ready.wait(300), "the runtime did not start in 300 s"
    assert h.app.load_error is None, h.app.load_error
    h.embedded = embedded
    yield h
    h.stop()


def _get(url: str, headers: dict | None = None):
    req = urllib.request.Request(url, headers=headers or {})
    try:
        with urllib.request.urlopen(req, timeout=20) as r:
            return r.status, dict(r.headers), r.read()
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers), e.read()


def _wait_idle(h, timeout=20.0) -> None:
    """Wait until no page is connected (the server notices a close asynchronously)."""
    end = time.monotonic() + timeout
    while h.app.active is not None and time.monotonic() < end:
        time.sleep(0.05)
    assert h.app.active is None, "the previous connection is still active"


def _ws(h, token_in_query=True, headers=None):
    from websockets.sync.client import connect

    q = f"?token={TOKEN}" if token_in_query else ""
    return connect(f"ws://127.0.0.1:{h.port}/ws{q}", additional_headers=headers or {},
                   max_size=1 << 23, open_timeout=20)


def _recv_json(ws, want: str, timeout=30.0) -> dict:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = ws.recv(timeout=max(0.1, end - time.monotonic()))
        if isinstance(m, str):
            d = json.loads(m)
            if d.get("type") == want:
                return d
    raise AssertionError(f"no {want!r} message in {timeout} s")


@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_http_token_enforced_on_every_request(served):
    base = f"http://127.0.0.1:{served.port}"
    for path in ("/", "/app.js", "/style.css", "/health"):
        code, _, body = _get(base + path)
        assert code == 401, path
        assert b"token" in body
    assert _get(base + "/?token=wrong-token-xyz")[0] == 401
    code, headers, body = _get(base + f"/?token={TOKEN}")
    assert code == 200 and b"<title>SignVLA" in body
    cookie = headers["Set-Cookie"]
    assert f"signvla_token={TOKEN}" in cookie and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    assert "default-src 'self'" in headers["Content-Security-Policy"]
    assert headers["X-Content-Type-Options"] == "nosniff"
    # a query value rides along with a valid bearer: the cookie set is the token, never it
    code, headers, _ = _get(base + "/?token=attacker-chosen-value", {"Authorization": f"Bearer {TOKEN}"})
    assert code == 200 and "attacker-chosen-value" not in headers.get("Set-Cookie", "")
    code, headers, body = _get(base + "/app.js", {"Cookie": f"signvla_token={TOKEN}"})
    assert code == 200 and headers["Content-Type"].startswith("text/javascript")
    code, _, body = _get(base + "/health", {"Authorization": f"Bearer {TOKEN}"})
    assert code == 200 and json.loads(body)["ready"] is True
    assert _get(base + f"/nope?token={TOKEN}")[0] == 404


@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_websocket_token_by_query_cookie_or_first_message(served):
    from websockets.exceptions import ConnectionClosed, InvalidStatus

    _wait_idle(served)
    # No token anywhere, and a hello without one: an error, then close 1008.
    with _ws(served, token_in_query=False) as ws:
        ws.send(json.dumps({"type": "hello"}))
        d = _recv_json(ws, "error")
        assert "token" in d["error"] and d["fatal"]
        with pytest.raises(ConnectionClosed) as ei:
            ws.recv(timeout=10)
        assert ei.value.rcvd.code == 1008
    # Wrong token in the first message: refused the same way.
    _wait_idle(served)
    with _ws(served, token_in_query=False) as ws:
        ws.send(json.dumps({"type": "hello", "token": "wrong-token-xyz"}))
        assert "token" in _recv_json(ws, "error")["error"]
    # Right token as the first message, in the query, or as the page's cookie.
    for kw in ({"token_in_query": False}, {"token_in_query": True},
               {"token_in_query": False, "headers": {"Cookie": f"signvla_token={TOKEN}"}}):
        _wait_idle(served)
        with _ws(served, **kw) as ws:
            if not kw.get("headers") and not kw["token_in_query"]:
                ws.send(json.dumps({"type": "hello", "token": TOKEN}))
            w = _recv_json(ws, "welcome")
            assert w["ready"] and w["task"]["instruction"] == INSTRUCTION
            assert "YES" in w["glosses"] and w["keys"]["stop"] == ["Space", "Escape"]
    # Another web site's page may not connect, token or not.
    _wait_idle(served)
    with pytest.raises(InvalidStatus) as ei, _ws(served, headers={"Origin": "http://evil.example"}):
        pass
    assert ei.value.response.status_code == 403


@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_bad_messages_get_errors_and_the_server_lives(served):
    from websockets.exceptions import ConnectionClosed

    _wait_idle(served)
    limit = served.app.config.max_frame_bytes
    with _ws(served) as ws:
        _recv_json(ws, "welcome")
        bad = [
            ("not json", "not JSON"),
            (json.dumps([1, 2]), "JSON object"),
            (json.dumps({"type": "fly"}), "unknown message type 'fly'"),
            (json.dumps({"type": "gloss", "gloss": "BANANA"}), "unknown gloss 'BANANA'"),
            (json.dumps({"type": "gloss", "gloss": 7}), '"gloss" must be'),
            ("x" * 5000, "limit is 4096"),
            (b"\x07junk", "frame header"),
            (FRAME_HEADER.pack(1, 5, 0.0) + b"\x00" * (limit + 1), f"limit is {limit}"),
            (FRAME_HEADER.pack(1, 6, 0.0) + b"GIF89a", "neither JPEG nor PNG"),
            ("[" * 2000 + "]" * 2000, "nested too deeply"),  # closed the connection silently
        ]
        for msg, want in bad:
            ws.send(msg)
            d = _recv_json(ws, "error")
            assert want in d["error"], (want, d)
        ws.send(json.dumps({"type": "ping", "t": 1}))
        assert _recv_json(ws, "pong")["t"] == 1
        # A good frame after all that is processed normally (and acknowledged by seq).
        ws.send(FRAME_HEADER.pack(1, 7, 10.0) + _jpeg(640, 480))
        f = _recv_json(ws, "frame")
        assert f["seq"] == 7 and f["size"] == [640, 480] and f["hands"] == [None, None]
        # Past the hard cap the protocol closes the connection (1009) ...
        ws.send(FRAME_HEADER.pack(1, 8, 0.0) + b"\x00" * (limit + 128 * 1024))
        with pytest.raises(ConnectionClosed) as ei:
            for _ in range(50):
                ws.recv(timeout=10)
        assert ei.value.rcvd is None or ei.value.rcvd.code in (1009, 1011)
    # ... and the server still serves the next connection.
    _wait_idle(served)
    with _ws(served) as ws:
        assert _recv_json(ws, "welcome")["ready"]


@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_one_controlling_page_and_dead_mans_stop(served):
    from websockets.exceptions import ConnectionClosed

    _wait_idle(served)
    with _ws(served) as ws:
        _recv_json(ws, "welcome")
        with _ws(served) as other:  # a second page is refused while the first is connected
            d = _recv_json(other, "error")
            assert "another page" in d["error"]
            with pytest.raises(ConnectionClosed) as ei:
                other.recv(timeout=10)
            assert ei.value.rcvd.code == 1013
        for g in COMMAND.split()[:-1]:
            ws.send(json.dumps({"type": "gloss", "gloss": g}))
        ws.send(json.dumps({"type": "yes"}))
        end = time.monotonic() + 20
        while served.app.runtime.slot.get().instruction != INSTRUCTION:
            assert time.monotonic() < end, "typed command + YES never reached the slot"
            time.sleep(0.05)
        version = served.app.runtime.slot.get().version
    # The page went away: the robot must not go on by itself.
    end = time.monotonic() + 20
    while not served.app.runtime.slot.get().stopped:
        assert time.monotonic() < end, "disconnect did not stop the robot"
        time.sleep(0.05)
    st = served.app.runtime.slot.get()
    assert st.instruction is None and st.version > version


@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_left_hand_switch_changes_the_reading_and_says_so(served):
    """{"type": "hand"} switches the sign side to the left-handed reading of the same model
    (and back); the welcome of the next page says which reading is on; a bad value is refused."""
    from signvla.recognition.handedness import LeftHandedRecognizer

    _wait_idle(served)
    base = served.app.runtime.pipeline.streamer.recognizer
    with _ws(served) as ws:
        assert _recv_json(ws, "welcome")["left_handed"] is False
        ws.send(json.dumps({"type": "hand", "left": True}))
        assert _recv_json(ws, "hand")["left_handed"] is True
        rec = served.app.runtime.pipeline.streamer.recognizer
        assert isinstance(rec, LeftHandedRecognizer) and rec.inner is base
        ws.send(json.dumps({"type": "hand", "left": "yes"}))
        d = _recv_json(ws, "error")
        assert d["about"] == "hand" and "must be true or false" in d["error"]
        ws.send(FRAME_HEADER.pack(1, 3, 10.0) + _jpeg(640, 480))  # frames still flow
        assert _recv_json(ws, "frame")["seq"] == 3
    _wait_idle(served)
    with _ws(served) as ws:
        assert _recv_json(ws, "welcome")["left_handed"] is True
        ws.send(json.dumps({"type": "hand", "left": False}))
        assert _recv_json(ws, "hand")["left_handed"] is False
    assert served.app.runtime.pipeline.streamer.recognizer is base


@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_stop_drops_queued_frames(served):
    """Frames captured before STOP must not confirm anything after it: STOP answers the
    queued ones as dropped (the frame being consumed finishes; with the pipelined server, one
    already past MediaPipe but not yet consumed is dropped too), then the session stops."""
    _wait_idle(served)
    n = 40
    frame = _jpeg(640, 480)
    with _ws(served) as ws:
        _recv_json(ws, "welcome")
        for i in range(n):
            ws.send(FRAME_HEADER.pack(1, 100 + i, 1000.0 + 33.3 * i) + frame)
        ws.send(json.dumps({"type": "stop"}))
        done, dropped, stop_state = [], [], None
        end = time.monotonic() + 120
        while len(done) + len(dropped) < n or stop_state is None:
            assert time.monotonic() < end, (len(done), len(dropped), stop_state)
            m = ws.recv(timeout=60)
            if not isinstance(m, str):
                continue
            d = json.loads(m)
            if d["type"] == "frame":
                done.append(d["seq"])
            elif d["type"] == "error" and d.get("dropped"):
                assert "STOP" in d["error"]
                dropped.append(d["seq"])
            elif d["type"] == "state" and "stop" in d:
                stop_state = d
    assert dropped and (not done or max(done) < min(dropped)), (done, dropped)
    assert sorted(done + dropped) == list(range(100, 100 + n))
    assert any(e["event"] == "Stop" for e in stop_state["events"])
    assert served.app.runtime.slot.get().stopped


@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_pipelined_server_replies_equal_the_sequential_sign_side(served, clip):
    """The server runs frame t+1's decoding and MediaPipe while frame t goes through features,
    model and session; every reply (order, time, hands, top signs, commit) must be what one
    thread reading the same JPEG frames one after another gives."""
    import cv2

    from signvla.app.pipeline import build_pipeline
    from signvla.data.synth.streams import read_y4m
    from signvla.stream.live import event_to_dict

    assert served.app.config.pipelined
    frames, fps = read_y4m(clip)
    jpegs = [cv2.imencode(".jpg", f[:, :, ::-1])[1].tobytes() for f in frames[:90]]
    _wait_idle(served)
    replies = []
    with _ws(served) as ws:
        _recv_json(ws, "welcome")
        for i, jpg in enumerate(jpegs):
            ws.send(FRAME_HEADER.pack(1, i, 5000.0 + 1000.0 * i / fps) + jpg)  # client ms
        end = time.monotonic() + 300
        while len(replies) < len(jpegs):
            assert time.monotonic() < end, len(replies)
            m = ws.recv(timeout=120)
            if isinstance(m, str) and json.loads(m)["type"] in ("frame", "error"):
                replies.append(json.loads(m))
    assert [r.get("type") for r in replies] == ["frame"] * len(jpegs), replies[:3]
    assert [r["seq"] for r in replies] == list(range(len(jpegs)))
    cfg = served.app.config
    # the server's own sign side: build_pipeline on the page's grid (a RateAdapter)
    pipe = ad = build_pipeline(cfg.checkpoint, cfg.suite, cfg.preset, cfg.confirm, aspect=4 / 3,
                               grid_fps=cfg.grid_fps, max_gap_s=cfg.max_gap_s)
    assert isinstance(ad, RateAdapter)
    c0, s0 = served.app._client_origin  # the server's clock: its origin for this connection
    last = s0 - 0.1 if s0 else 0.0  # the clock before this connection (WebApp._clock)
    mine = []
    try:
        for i, (jpg, r) in enumerate(zip(jpegs, replies, strict=True)):
            t = s0 + (5000.0 + 1000.0 * i / fps - c0) / 1000.0  # as exact as the server's
            t = t if t > last else last + 1e-3  # it never goes back
            last = t
            assert abs(t - r["t"]) < 1e-4  # (the reply rounds it)
            rgb = decode_frame(jpg, cfg.max_frame_side)
            ad.pipeline.streamer.set_aspect(rgb.shape[1] / rgb.shape[0])
            out = ad.process(rgb, t)
            mine.append({"hands": json.loads(json.dumps(hands_json(out.hands))),
                         "commit": None if out.commit is None else out.commit.gloss,
                         "events": [event_to_dict(e)["event"] for e in out.events],
                         "top": [[g, round(p, 4)] for g, p in ad.pipeline.top(1)]})
    finally:
        pipe.extractor.close()
    theirs = [{"hands": r["hands"], "commit": (r["commit"] or {}).get("gloss"),
               "events": [e["event"] for e in r["events"]], "top": r["top"][:1]}
              for r in replies]
    # (top-1 only: the near-zero tail ties, and the two sides break ties differently)
    for key in ("hands", "top", "commit", "events"):
        assert [m[key] for m in mine] == [t[key] for t in theirs], key
    assert sum(1 for r in replies if r["hands"] and any(r["hands"])) > 10  # hands were read


# --------------------------------------------------------------------- the browser


def _find_chromium() -> str | None:
    for p in (os.environ.get("SIGNVLA_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium"),
              shutil.which("chromium-browser")):
        if p and os.path.isfile(p) and os.access(p, os.X_OK):
            return p
    return None


@pytest.fixture(scope="module")
def chromium_path():
    path = _find_chromium()
    needs_driver = False
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        needs_driver = True
    if path is None or needs_driver:
        script = ROOT / "scripts" / "install_browser.sh"
        subprocess.run(["bash", str(script), sys.executable], timeout=900, check=False)
        path = _find_chromium()
    if path is None:
        pytest.skip("no Chromium: /usr/bin/chromium is missing and scripts/install_browser.sh "
                    "could not install Debian's chromium")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        pytest.skip("the Python package playwright is missing and could not be installed "
                    "(extra 'web')")
    return path


def _render_clip(path: Path, fps: int = 15) -> Path:
    """The synthetic signer signing COMMAND, rendered at ``fps`` (every other 30 Hz frame for
    15 fps: a 15 fps webcam), as Y4M for Chromium's fake camera. Cached by content key."""
    from signvla.data.synth import generate_stream
    from signvla.data.synth.render import HandRenderer
    from signvla.data.synth.streams import write_y4m

    if path.is_file():
        return path
    stream = generate_stream(COMMAND, signer=SIGNER, seed=SIGNER_SEED, rep=0)
    perf = stream.performance
    step = int(round(perf.fps / fps))
    with HandRenderer(perf.signer) as r:
        frames = np.stack([r.capture(perf.joints[i], perf.elbows[i], perf.shoulders)
                           for i in range(0, len(perf), step)])
    # Two seconds of the last (resting) frame: the fake camera loops, and the loop's restart
    # should not read as a sign.
    frames = np.concatenate([frames, np.repeat(frames[-1:], 2 * fps, axis=0)])
    return write_y4m(frames, path, fps=fps)


@pytest.fixture(scope="module")
def clip():
    pytest.importorskip("mujoco", reason="rendering the synthetic signer needs mujoco")
    from signvla.data.synth.generate import GENERATOR
    from signvla.data.synth.render import RENDER_VERSION
    from signvla.data.synth.streams import Y4M_VERSION

    key = hashlib.sha256(repr((COMMAND, SIGNER, SIGNER_SEED, GENERATOR, RENDER_VERSION, Y4M_VERSION,
                               15)).encode()).hexdigest()
    return _render_clip(ROOT / "runs" / "web" / "cache" / f"signer-{key[:12]}.y4m")


@pytest.fixture(scope="module")
def offline_reading(clip, served):
    """What the same sign side reads from the same clip offline (every frame, in order, at the
    clip's 15 fps through the same RateAdapter): the reference for the page."""
    from signvla.app.pipeline import build_pipeline
    from signvla.data.synth.streams import read_y4m

    cfg = served.app.config
    frames, fps = read_y4m(clip)
    # the server's own sign side: build_pipeline on the page's grid (a RateAdapter)
    pipe = ad = build_pipeline(cfg.checkpoint, cfg.suite, cfg.preset, cfg.confirm, aspect=4 / 3,
                               grid_fps=cfg.grid_fps, max_gap_s=cfg.max_gap_s)
    assert isinstance(ad, RateAdapter)
    try:
        for i, f in enumerate(frames):
            ad.process(f, i / fps)
    finally:
        pipe.extractor.close()
    cur = pipe.session.current
    return {"glosses": [c.gloss for c in pipe.commits], "frames": len(frames),
            "instruction": cur.instruction if cur is not None else None}


def _launch(pw, chromium: str, clip_path: Path | None):
    args = list(CHROMIUM_FLAGS)
    if clip_path is not None:
        args.append(f"--use-file-for-fake-video-capture={clip_path}")
    user_dir = tempfile.mkdtemp(prefix="signvla-chromium-")
    ctx = pw.chromium.launch_persistent_context(
        user_dir, executable_path=chromium, headless=True, args=args,
        viewport={"width": 1400, "height": 1100})
    return ctx, user_dir


def _page_state(page) -> dict:
    return page.evaluate("""() => ({
        instruction: document.getElementById('instruction').textContent,
        instructionState: document.getElementById('instruction').dataset.state,
        glosses: Array.from(document.querySelectorAll('#glosses li')).map(li => li.textContent),
        robot: document.getElementById('robot-mode').textContent,
        announce: document.getElementById('announce').textContent,
        log: document.getElementById('history').textContent,
        sent: window.signvla.sent, acked: window.signvla.acked, dropped: window.signvla.dropped,
        ready: window.signvla.ready,
        hands: window.signvla.lastHands ? window.signvla.lastHands.filter(Boolean).length : 0,
        robotImg: document.getElementById('robot').naturalWidth,
        errors: document.getElementById('errors').textContent,
    })""")


def _wait_steps(rt, n: int, timeout: float = 30.0) -> None:
    end = time.monotonic() + timeout
    while rt.controller.index < n:
        assert time.monotonic() < end, f"the control loop did not reach step {n}"
        time.sleep(0.05)


def _subsequence(want: list[str], got: list[str]) -> bool:
    it = iter(got)
    return all(any(g == w for g in it) for w in want)


@pytest.mark.browser
@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_sign_a_command_through_the_page(served, chromium_path, clip, offline_reading):
    if not served.embedded:
        pytest.skip("the embedded recognizer checkpoint (assets/checkpoints/signs+idle.pt) "
                    "is missing: create it with signvla recipe signs")
    from playwright.sync_api import sync_playwright

    readable = offline_reading["instruction"] == INSTRUCTION
    _wait_idle(served)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    console: list[str] = []
    with sync_playwright() as pw:
        ctx, user_dir = _launch(pw, chromium_path, clip)
        try:
            page = ctx.new_page()
            page.on("console", lambda m: console.append(f"{m.type}: {m.text}"))
            page.on("pageerror", lambda e: console.append(f"pageerror: {e}"))
            page.goto(f"http://127.0.0.1:{served.port}/?token={TOKEN}")
            assert "token=" not in page.url  # the secret leaves the address bar
            seen_hands = 0
            st = _page_state(page)
            end = time.monotonic() + 180
            while time.monotonic() < end:
                st = _page_state(page)
                seen_hands = max(seen_hands, st["hands"])
                if st["instruction"] == INSTRUCTION:
                    break
                if not readable and st["acked"] >= offline_reading["frames"] + 15:
                    break  # one whole loop of the clip has been read: nothing more to wait for
                time.sleep(0.5)
            page.screenshot(path=str(ARTIFACTS / "sign_command.png"), full_page=True)
            (ARTIFACTS / "sign_command.json").write_text(json.dumps(
                {"page": st, "offline": offline_reading}, indent=1, default=str))
            # Transport, whatever the recognizer reads: every frame answered in order, the
            # landmarks came back and were drawn, the page shows exactly the server's commits.
            assert not [c for c in console if c.startswith("pageerror")], console
            assert st["acked"] > 0 and st["dropped"] == 0 and not st["errors"], st
            assert seen_hands >= 1
            server_glosses = [c.gloss for c in served.app.runtime.pipeline.commits]
            assert st["glosses"] == server_glosses[-len(st["glosses"]):] if st["glosses"] else True
            assert not served.app.typed
            if not readable:
                pytest.xfail(
                    f"the recognizer cannot read this synthetic signer's rendered clip even "
                    f"offline (it commits {offline_reading['glosses']}, instruction "
                    f"{offline_reading['instruction']!r}); the page read {st['glosses']}: a "
                    f"recognition-accuracy gap, not the web app's")
            assert st["instruction"] == INSTRUCTION, (st, offline_reading, console[-10:])
            assert st["instructionState"] == "running"
            assert _subsequence(["PICK", "BUTTER", "BASKET", "YES"], st["glosses"]), st["glosses"]
            assert "Robot now: " + INSTRUCTION in st["log"]  # the ARIA log announced it
            # The robot acts on it and its camera is on the page. The camera frame comes as
            # its own binary message and decodes asynchronously, so it may show a moment after
            # the state says "acting": both are waited for, under one deadline.
            end = time.monotonic() + 30
            while ("acting" not in st["robot"] and "task done" not in st["robot"]
                   or st["robotImg"] == 0):
                assert time.monotonic() < end, (st["robot"], st["robotImg"])
                time.sleep(0.5)
                st = _page_state(page)
            page.screenshot(path=str(ARTIFACTS / "sign_command_acting.png"), full_page=True)
        finally:
            ctx.close()
            shutil.rmtree(user_dir, ignore_errors=True)


@pytest.mark.browser
@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_stop_button_and_keyboard_stop_the_robot(served, chromium_path):
    from playwright.sync_api import sync_playwright

    _wait_idle(served)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        ctx, user_dir = _launch(pw, chromium_path, None)
        try:
            page = ctx.new_page()
            page.goto(f"http://127.0.0.1:{served.port}/?token={TOKEN}&camera=off")
            page.wait_for_function("() => window.signvla && window.signvla.ready", timeout=60000)
            # the left-hand switch reaches the sign side, and back (then R, Y, Space as keys)
            for want in (True, False):
                page.click("#lefty")
                end = time.monotonic() + 20
                while served.app.left_handed() is not want:
                    assert time.monotonic() < end, f"the left-hand switch did not reach {want}"
                    time.sleep(0.05)
                assert page.is_checked("#lefty") is want
            page.keyboard.press("r")  # R: robot back to its start state
            end = time.monotonic() + 30
            while not any(e.get("event") == "SceneReset"
                          for e in page.evaluate("() => window.signvla.events")):
                assert time.monotonic() < end, "R did not reset the scene"
                time.sleep(0.2)
            # Type the command (keyboard fallback), then Y confirms it.
            page.click("summary")
            for g in COMMAND.split()[:-1]:
                page.fill("#typed", g)
                page.press("#typed", "Enter")
            page.wait_for_function(
                "() => document.getElementById('pending').dataset.state === 'waiting'",
                timeout=20000)
            page.locator("#yes").focus()
            assert page.evaluate("() => getComputedStyle(document.activeElement).outlineWidth") \
                in ("6px",)  # visible focus
            page.locator("body").click(position={"x": 5, "y": 5})  # focus off the text field
            page.keyboard.press("y")
            page.wait_for_function(
                f"() => document.getElementById('instruction').textContent === '{INSTRUCTION}'",
                timeout=20000)
            rt = served.app.runtime
            end = time.monotonic() + 30
            while not (rt.latest_step and rt.latest_step.mode == "act"
                       and rt.controller.steps_on_instruction >= 10):
                assert time.monotonic() < end, "the robot never acted on the instruction"
                time.sleep(0.05)
            # Space is STOP even with another button focused (never "click the focused button").
            page.locator("#reset").focus()
            page.keyboard.press("Space")
            end = time.monotonic() + 20
            while not rt.result.stops:
                assert time.monotonic() < end, "Space did not reach the server as STOP"
                time.sleep(0.02)
            stop = rt.result.stops[-1]
            _wait_steps(rt, stop["step"] + 6)
            assert not any(e.get("event") == "SceneReset" for e in
                           page.evaluate("() => window.signvla.events")[-5:])
            after = rt.controller.steps[stop["step"]:stop["step"] + 6]
            # The step already running may finish; the next one holds, and so do all after it.
            assert after[1].mode == "stop-hold" and all(s.mode == "stop-hold" for s in after[1:])
            # no rotation; translation is only the runtime's brake back to the stop point
            assert all(np.allclose(s.action[3:6], 0.0) and np.abs(s.action[:3]).max() < 0.5
                       for s in after[1:])
            assert served.app.runtime.slot.get().instruction is None
            page.wait_for_function(
                "() => document.getElementById('instruction').dataset.state === 'stopped'",
                timeout=10000)
            assert "Stopped" in page.evaluate("() => document.getElementById('announce').textContent") \
                or "STOP sent" in page.evaluate("() => document.getElementById('announce').textContent")
            # N discards a pending command (the robot stays stopped), and says so.
            for g in ("PICK", "BUTTER"):
                page.fill("#typed", g)
                page.press("#typed", "Enter")
            page.wait_for_function(
                "() => document.getElementById('pending').dataset.state === 'partial'",
                timeout=20000)
            page.locator("body").click(position={"x": 5, "y": 5})
            page.keyboard.press("n")
            page.wait_for_function(
                "() => document.getElementById('pending').dataset.state === 'none'",
                timeout=20000)
            assert "Discarded PICK BUTTER" in page.evaluate(
                "() => document.getElementById('history').textContent")
            assert rt.slot.get().stopped
            # A false start (PICK abandoned at once for PUT) is dropped and said so; the
            # command before it continues, then N discards it.
            for g in ("PICK", "BUTTER", "PICK", "PUT"):
                page.fill("#typed", g)
                page.press("#typed", "Enter")
            page.wait_for_function(
                "() => document.getElementById('pending').textContent.startsWith('PICK BUTTER PUT')",
                timeout=20000)
            assert ("Dropped PICK (false start: PICK followed at once by PUT; PICK BUTTER "
                    "continues)") in page.evaluate(
                "() => document.getElementById('history').textContent")
            page.locator("body").click(position={"x": 5, "y": 5})
            page.keyboard.press("n")
            page.wait_for_function(
                "() => document.getElementById('pending').dataset.state === 'none'",
                timeout=20000)
            # Escape is STOP even while typing in the text field.
            n_stops = len(rt.result.stops)
            page.locator("#typed").focus()
            page.keyboard.press("Escape")
            end = time.monotonic() + 20
            while len(rt.result.stops) == n_stops:
                assert time.monotonic() < end, "Escape in the text field did not STOP"
                time.sleep(0.02)
            # The big button does the same: confirm again (typed), then click STOP.
            for g in COMMAND.split()[:-1]:
                page.fill("#typed", g)
                page.press("#typed", "Enter")
            page.wait_for_function(
                "() => document.getElementById('pending').dataset.state === 'waiting'",
                timeout=20000)
            page.click("#yes")
            end = time.monotonic() + 20
            while rt.slot.get().instruction != INSTRUCTION:
                assert time.monotonic() < end
                time.sleep(0.05)
            n_stops = len(rt.result.stops)
            page.click("#stop")
            end = time.monotonic() + 20
            while len(rt.result.stops) == n_stops:
                assert time.monotonic() < end, "the STOP button did not reach the server"
                time.sleep(0.02)
            stop = rt.result.stops[-1]
            _wait_steps(rt, stop["step"] + 3)
            assert rt.controller.steps[stop["step"] + 1].mode == "stop-hold"
            page.screenshot(path=str(ARTIFACTS / "stopped.png"), full_page=True)
            holds = [{"stop_step": x["step"],
                      "first_hold_step": next(c.index for c in rt.controller.steps[x["step"]:]
                                              if c.mode == "stop-hold")}
                     for x in rt.result.stops]
            (ARTIFACTS / "stops.json").write_text(json.dumps(holds))
        finally:
            ctx.close()
            shutil.rmtree(user_dir, ignore_errors=True)


def _now_text(page) -> dict:
    """What a person sees: the state the page renders and the visible text of each part."""
    return page.evaluate("""() => ({
        state: document.getElementById('now').dataset.state,
        label: document.getElementById('instruction-label').innerText,
        headline: document.getElementById('instruction').innerText,
        pending: document.getElementById('pending').innerText,
        robot: document.getElementById('robot-mode').innerText,
        typedError: document.getElementById('typed-error').innerText,
        errors: document.getElementById('errors').innerText,
        yes: document.getElementById('yes').disabled,
        no: document.getElementById('no').disabled,
        ends: Array.from(document.querySelectorAll('#glosses li.ends')).map(li => li.innerText),
    })""")


def _until(page, state: str, timeout: float = 30.0, pending: str = "") -> dict:
    """Wait for the page's state (and, with ``pending``, for that text in the pending line:
    typed signs reach the page one at a time, so a state can be shown before the last sign)."""
    end = time.monotonic() + timeout
    now = _now_text(page)
    while now["state"] != state or pending not in now["pending"]:
        assert time.monotonic() < end, f"the page never reached {state!r} ({pending!r}): {now}"
        time.sleep(0.2)
        now = _now_text(page)
    return now


def _type(page, *glosses: str) -> None:
    for g in glosses:
        page.fill("#typed", g)
        page.press("#typed", "Enter")


@pytest.mark.browser
@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_the_page_shows_one_true_state_through_every_transition(served, chromium_path):
    """idle -> (bad sign) -> reading -> pending -> acting -> done -> stopped -> (reset) idle,
    each checked by what the page shows: one state, its headline, the robot note, which of
    YES / NO can be pressed, and errors where they belong and gone when they no longer apply."""
    from playwright.sync_api import sync_playwright

    _wait_idle(served)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as pw:
        ctx, user_dir = _launch(pw, chromium_path, None)
        try:
            page = ctx.new_page()
            page.goto(f"http://127.0.0.1:{served.port}/?token={TOKEN}&camera=off")
            page.wait_for_function("() => window.signvla && window.signvla.ready", timeout=60000)
            page.keyboard.press("r")  # a known start, whatever an earlier test left
            now = _until(page, "idle")
            assert now["headline"] == "waiting for a command" and "STOPPED" not in now["headline"]
            assert now["yes"] and now["no"] and now["pending"] == "\u2014"
            # A bad sign: its error next to the input box, not the page's error line.
            page.click("summary")
            _type(page, "KETCHUPX")
            page.wait_for_function(
                "() => document.getElementById('typed-error').innerText.includes('KETCHUPX')",
                timeout=20000)
            assert not _now_text(page)["errors"]
            # An incomplete command: reading; NO may discard it, YES has nothing to run.
            _type(page, "PICK", "BUTTER")
            now = _until(page, "reading", pending="PICK BUTTER")
            assert "PICK BUTTER" in now["pending"] and "not a whole command" in now["pending"]
            assert now["yes"] and not now["no"]
            assert not now["typedError"]  # an accepted sign clears the old mistake
            # A whole command: pending, YES enabled.
            _type(page, "PUT", "IN", "BASKET")
            now = _until(page, "pending")
            assert INSTRUCTION in now["pending"] and "YES to run" in now["pending"]
            assert not now["yes"] and not now["no"]
            page.screenshot(path=str(ARTIFACTS / "state_pending.png"), full_page=True)
            # Confirm: acting, the instruction in the headline and in the robot note.
            page.click("#yes")
            now = _until(page, "acting")
            assert now["label"].lower() == "robot is doing" and now["headline"] == INSTRUCTION
            assert now["yes"] and now["pending"] == "\u2014"
            assert now["ends"][-1] == "YES"  # the command's last sign ends its group
            # Done: the task's success is shown once, in the headline and the note.
            now = _until(page, "done", timeout=240)
            assert "task done" in now["label"].lower() and now["headline"] == INSTRUCTION
            assert "task done" in now["robot"]
            page.screenshot(path=str(ARTIFACTS / "state_done.png"), full_page=True)
            # STOP: stopped, and "task done" does not stick to it.
            page.click("#stop")
            now = _until(page, "stopped")
            assert now["headline"] == "the robot holds still"
            assert "task done" not in now["robot"] and "task done" not in now["label"].lower()
            end = time.monotonic() + 20
            while "STOP" not in _now_text(page)["robot"]:
                assert time.monotonic() < end, _now_text(page)
                time.sleep(0.2)
            # Another mistake, then reset: idle again, not STOPPED, the mistake gone.
            _type(page, "NOPE")
            page.wait_for_function(
                "() => document.getElementById('typed-error').innerText.includes('NOPE')",
                timeout=20000)
            page.click("#reset")
            now = _until(page, "idle")
            assert now["headline"] == "waiting for a command" and "STOPPED" not in now["robot"]
            assert not now["typedError"] and not now["errors"]
            assert served.app.runtime.slot.get().stopped is False
            page.screenshot(path=str(ARTIFACTS / "state_reset.png"), full_page=True)
        finally:
            ctx.close()
            shutil.rmtree(user_dir, ignore_errors=True)


@pytest.mark.network
def test_cli_serves_the_page_and_reports_a_runtime_that_cannot_start(tmp_path):
    """`signvla serve` as a user runs it: the page is served at once, a runtime that cannot
    start (here: a checkpoint file that is not a checkpoint; a name that does not exist is
    refused before the server starts) is reported on the page and in /health instead of
    killing the server, and Ctrl-C ends it with the summary docs/webapp.md promises (ok false,
    exit 1)."""
    pytest.importorskip("websockets", reason="the web app needs websockets (extra 'web')")
    import re
    import signal

    from websockets.sync.client import connect

    missing = tmp_path / "missing.pt"
    missing.write_bytes(b"not a checkpoint")
    env = {**os.environ, "SIGNVLA_NO_PROGRESS": "1"}
    env.pop("SIGNVLA_WEB_TOKEN", None)
    proc = subprocess.Popen([sys.executable, "-m", "signvla.cli", "serve", "--port", "0",
                             "--checkpoint", str(missing), "--json"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        url = None
        end = time.monotonic() + 60
        while url is None and time.monotonic() < end:
            line = proc.stderr.readline()
            if not line and proc.poll() is not None:
                break
            m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
            url = m.group(1) if m else None
        assert url, "serve never printed its URL"
        code, _, body = _get(url)
        assert code == 200 and b"SignVLA" in body
        end = time.monotonic() + 60
        health = {}
        while time.monotonic() < end:
            health = json.loads(_get(url + "health")[2])
            if health["error"]:
                break
            time.sleep(0.2)
        assert "missing.pt" in health["error"] and health["ready"] is False
        with connect(url.replace("http", "ws") + "ws", open_timeout=20) as ws:
            w = _recv_json(ws, "welcome")
            assert w["ready"] is False and "missing.pt" in w["error"]
            ws.send(FRAME_HEADER.pack(1, 1, 0.0) + _jpeg())
            assert "missing.pt" in _recv_json(ws, "error")["error"]
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 1  # the run failed: ok false, and the exit says so too
    assert "served" in err and "1 connection(s)" in err and "did not start" in err, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert summary["ok"] is False and "missing.pt" in summary["error"]
    assert summary["connections"] == 1


def test_without_a_token_only_requests_to_this_machine_are_answered():
    """DNS rebinding: a page at evil.example whose name now points at 127.0.0.1 is same-origin
    with itself; it must not get the page, /health or the WebSocket of a token-less server."""
    from signvla.app.web.server import host_allowed

    plain = ServeConfig(port=0)
    for host in ("127.0.0.1:8765", "localhost:8765", "[::1]:8765", "LOCALHOST", "127.0.0.1"):
        assert host_allowed({"Host": host}, plain), host
    for host in ("evil.example:8765", "evil.example", "127.0.0.1.evil.example:1", ""):
        assert not host_allowed({"Host": host}, plain), host
    assert host_allowed({"Host": "evil.example:8765"}, ServeConfig(port=0, token=TOKEN))


def test_a_capture_time_from_nowhere_does_not_stop_the_clock():
    """One frame stamped 1e300 froze every later frame's time (1e297 + 1 ms == 1e297): such a
    time is not believed, and the frames after it keep the page's own spacing."""
    from signvla.app.web.state import WebApp

    app = WebApp(ServeConfig(port=0))
    try:
        times = [app._clock(ms) for ms in (1000.0, 1033.0, 1e300, 1066.0, 1099.0, float("nan"))]
    finally:
        app.worker.shutdown()
        app.landmarker.shutdown()
    assert all(b > a for a, b in zip(times, times[1:], strict=False)), times
    assert times[-1] < 1.0 and times[4] - times[3] == pytest.approx(0.033, abs=1e-6)


def test_a_deeply_nested_control_message_is_an_error_not_a_lost_connection():
    from signvla.app.web.protocol import parse_control
    from signvla.errors import InputError

    with pytest.raises(InputError, match="nested too deeply"):
        parse_control("[" * 5000 + "]" * 5000, 1 << 20)


@pytest.fixture()
def loading_server():
    """A real server whose runtime is still loading (it fails when the test lets it): the
    HTTP and WebSocket rules before any robot exists."""
    pytest.importorskip("websockets", reason="the web app needs websockets (extra 'web')")
    import threading

    from signvla.app.web import ServerHandle

    gate = threading.Event()

    def slow_runtime(config):
        gate.wait(60)
        raise RuntimeError("this test's runtime never starts")

    h = ServerHandle(ServeConfig(port=0, token=TOKEN), runtime_factory=slow_runtime)
    yield h
    gate.set()
    h.stop()


@pytest.mark.network
def test_only_get_is_served(loading_server):
    import socket

    for method in ("POST", "PUT", "DELETE", "PATCH", "HEAD"):
        with socket.create_connection(("127.0.0.1", loading_server.port), timeout=10) as s:
            s.sendall(f"{method} /?token={TOKEN} HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                      f"Content-Length: 0\r\n\r\n".encode())
            head = s.recv(4096).decode("latin-1")
        assert head.startswith("HTTP/1.1 405"), (method, head[:80])
        assert "\r\nAllow: GET\r\n" in head, head
    assert _get(f"{loading_server.url}health?token={TOKEN}")[0] == 200


@pytest.mark.network
def test_a_wrong_query_token_on_the_websocket_is_refused_at_once(loading_server):
    from websockets.exceptions import ConnectionClosed
    from websockets.sync.client import connect

    t0 = time.monotonic()
    with connect(f"ws://127.0.0.1:{loading_server.port}/ws?token=wrong-token-000",
                 open_timeout=20) as ws:
        assert "wrong token" in json.loads(ws.recv(timeout=20))["error"]
        with pytest.raises(ConnectionClosed) as ei:
            ws.recv(timeout=20)
    assert ei.value.rcvd.code == 1008
    assert time.monotonic() - t0 < 5  # it waited 10 s for a hello it would never believe


@pytest.mark.network
def test_a_page_that_leaves_while_the_runtime_loads_frees_the_slot(loading_server):
    """The slot was held until the load ended, and the next page was told "busy"."""
    h = loading_server
    with _ws(h) as ws:
        assert _recv_json(ws, "welcome")["ready"] is False
        assert h.app.active is not None
    _wait_idle(h, timeout=5)
    with _ws(h) as ws:  # the next page is the controlling one, not refused as a second page
        assert _recv_json(ws, "welcome")["ready"] is False
        assert h.app.active is not None


def test_the_summary_keeps_every_scene_and_every_page():
    from signvla.app.web.cli import summary_lines

    ins = {"instruction": "pick up the butter and place it in the basket", "step": 12}
    run = {"glosses": ["PICK", "BUTTER", "YES"],
           "scenes": [{"instructions": [ins], "success": True, "success_step": 300,
                       "control_steps": 310},
                      {"instructions": [], "success": False, "control_steps": 40}]}
    lines = summary_lines({"uptime_s": 9, "connections": 2, "frames": 5, "stops": 0,
                           "run": run})
    assert "scene 1 of 2: instruction at step 12: pick up the butter" in "\n".join(lines)
    assert "scene 1 of 2: task done: yes (control step 300); 310 control steps" in lines
    assert "scene 2 of 2: task done: no; 40 control steps" in lines
    one = summary_lines({"uptime_s": 9, "connections": 1, "frames": 5, "stops": 0,
                         "run": {"glosses": [], "scenes": [run["scenes"][0]]}})
    assert "task done: yes (control step 300); 310 control steps" in one


@pytest.mark.network
@pytest.mark.sim
@pytest.mark.mediapipe
@pytest.mark.slow
def test_stop_right_behind_a_reset_is_applied_at_once_and_the_scene_is_remembered(served):
    """Control messages were read one at a time: a STOP sent behind Reset scene waited for the
    whole reset. The reset is held here (a gate around the real one) to make that certain."""
    import threading

    _wait_idle(served)
    app = served.app
    real_reset, gate, started = app.reset_scene, threading.Event(), threading.Event()

    def held_reset():
        started.set()
        gate.wait(30)
        return real_reset()

    app.reset_scene = held_reset
    try:
        with _ws(served) as ws:
            _recv_json(ws, "welcome")
            for g in COMMAND.split():
                ws.send(json.dumps({"type": "gloss", "gloss": g}))
            end = time.monotonic() + 20
            while app.runtime.slot.get().instruction != INSTRUCTION:
                assert time.monotonic() < end, "typed command + YES never reached the slot"
                time.sleep(0.05)
            stops, scenes = app.stats["stops"], len(app.scenes)
            ws.send(json.dumps({"type": "reset"}))
            assert started.wait(20)
            ws.send(json.dumps({"type": "stop"}))
            end = time.monotonic() + 10
            while app.stats["stops"] == stops:
                assert time.monotonic() < end, "STOP waited behind the reset"
                time.sleep(0.02)
            assert app.runtime.slot.get().stopped and not gate.is_set()
            gate.set()
            state = _recv_json(ws, "state")
            while not any(e["event"] == "SceneReset" for e in state["events"]):
                state = _recv_json(ws, "state")
    finally:
        app.reset_scene = real_reset
        gate.set()
    assert len(app.scenes) == scenes + 1
    assert any(i["instruction"] == INSTRUCTION for i in app.scenes[-1]["instructions"])


@pytest.mark.network
def test_a_second_ctrl_c_while_the_runtime_loads_still_prints_the_summary():
    """The first Ctrl-C waits for the runtime to finish loading so that it can be closed; a
    second one used to end the process in that wait with no summary (and exit 130)."""
    pytest.importorskip("websockets", reason="the web app needs websockets (extra 'web')")
    import signal

    env = {**os.environ, "SIGNVLA_NO_PROGRESS": "1"}
    env.pop("SIGNVLA_WEB_TOKEN", None)
    proc = subprocess.Popen([sys.executable, "-m", "signvla.cli", "serve", "--port", "0",
                             "--json"], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        line = ""
        end = time.monotonic() + 60
        while "http://" not in line and time.monotonic() < end and proc.poll() is None:
            line = proc.stderr.readline()
        assert "http://" in line, "serve never printed its URL"
        proc.send_signal(signal.SIGINT)
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert "served" in err and "Traceback" not in err, err
    summary = json.loads(out.strip().splitlines()[-1])
    assert proc.returncode == (0 if summary["ok"] else 1), (proc.returncode, summary)
    if summary["started"] is False:
        assert "still starting" in err
