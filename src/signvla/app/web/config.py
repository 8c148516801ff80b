"""`signvla serve`'s configuration: one frozen dataclass, validated when it is made."""

from __future__ import annotations

from dataclasses import dataclass

from signvla.app.web.auth import MIN_TOKEN_LEN, TOKEN_CHARS, TOKEN_ENV, is_loopback


@dataclass(frozen=True)
class ServeConfig:
    """Everything `signvla serve` needs."""

    host: str = "127.0.0.1"  # bind address; non-loopback needs a token
    port: int = 8765  # TCP port for the page and the WebSocket (0: any free port)
    token: str | None = None  # shared secret every connection must present (None: none)
    suite: str = "object"  # simulation suite (and the scene commands are validated against)
    task: int = 6  # task of the suite whose scene is on the table (6: the butter)
    init_state: int = 0  # fixed init state of the task
    policy: str = "scripted"  # any policy name (signvla.policy.registry)
    checkpoint: str = "signs"  # recognizer checkpoint path or embedded name (signs: the live model)
    left_handed: bool = False  # the signer's dominant hand is the left (mirrored windows,
    #   LEFT/RIGHT swapped back: signvla.recognition.handedness)
    preset: str = "live"  # stability buffer preset (live: the paper's + no double commits)
    confirm: str = "yes"  # "yes": commands wait for YES; "none": execute at once
    view_fps: float = 4.0  # robot camera frames per second sent to the page
    view_size: int = 224  # robot camera render size (pixels, square)
    grid_fps: float = 30.0  # frame rate the recognizer expects (camera frames are resampled)
    max_gap_s: float = 0.5  # a longer pause between frames restarts the grid (no fake motion)
    max_frame_bytes: int = 1 << 20  # largest accepted camera image
    max_frame_side: int = 1920  # largest accepted camera image width or height (pixels)
    max_text_bytes: int = 4096  # largest accepted JSON control message
    max_in_flight: int = 3  # camera frames the page may have unanswered (it drops the rest)
    jpeg_quality: int = 80  # robot view JPEG quality
    pipelined: bool = True  # decode + MediaPipe of the next frame overlap the rest of this one

    def __post_init__(self) -> None:
        if not self.host or any(c.isspace() for c in self.host):
            raise ValueError(f"ServeConfig.host must be an address, got {self.host!r}")
        if not 0 <= int(self.port) <= 65535:
            raise ValueError(f"ServeConfig.port must be in 0..65535, got {self.port!r}")
        if self.token is not None and len(self.token) < MIN_TOKEN_LEN:
            raise ValueError(f"ServeConfig.token must have at least {MIN_TOKEN_LEN} characters "
                             f"(got {len(self.token)})")
        if self.token is not None and not TOKEN_CHARS.fullmatch(self.token):
            raise ValueError("ServeConfig.token may only use letters, digits and . _ ~ + / = - "
                             "(it travels in a URL and a cookie)")
        if not is_loopback(self.host) and not self.token:
            raise ValueError(f"binding to {self.host!r} (not loopback) requires a token: pass "
                             f"--token T (>= {MIN_TOKEN_LEN} characters) or set {TOKEN_ENV}")
        if self.confirm not in ("yes", "none"):
            raise ValueError(f"ServeConfig.confirm {self.confirm!r}; choose one of: yes, none")
        if int(self.task) < 0 or int(self.init_state) < 0:
            raise ValueError(f"ServeConfig.task/init_state must be >= 0, got {self.task!r}/"
                             f"{self.init_state!r}")
        if not 0.2 <= float(self.view_fps) <= 30:
            raise ValueError(f"ServeConfig.view_fps must be in 0.2..30, got {self.view_fps!r}")
        if not 32 <= int(self.view_size) <= 1024:
            raise ValueError(f"ServeConfig.view_size must be in 32..1024, got {self.view_size!r}")
        if not 1 <= float(self.grid_fps) <= 120:
            raise ValueError(f"ServeConfig.grid_fps must be in 1..120, got {self.grid_fps!r}")
        if not float(self.max_gap_s) > 0:
            raise ValueError(f"ServeConfig.max_gap_s must be > 0, got {self.max_gap_s!r}")
        if not 1024 <= int(self.max_frame_bytes) <= (8 << 20):
            raise ValueError(f"ServeConfig.max_frame_bytes must be in 1 KiB..8 MiB, got "
                             f"{self.max_frame_bytes!r}")
        if not 16 <= int(self.max_frame_side) <= 4096:
            raise ValueError(f"ServeConfig.max_frame_side must be in 16..4096, got "
                             f"{self.max_frame_side!r}")
        if not 64 <= int(self.max_text_bytes) <= 65536:
            raise ValueError(f"ServeConfig.max_text_bytes must be in 64..65536, got "
                             f"{self.max_text_bytes!r}")
        if not 1 <= int(self.max_in_flight) <= 1000:
            raise ValueError(f"ServeConfig.max_in_flight must be in 1..1000, got "
                             f"{self.max_in_flight!r}")
        if not 10 <= int(self.jpeg_quality) <= 100:
            raise ValueError(f"ServeConfig.jpeg_quality must be in 10..100, got "
                             f"{self.jpeg_quality!r}")

    @property
    def token_required(self) -> bool:
        return bool(self.token)


__all__ = ["ServeConfig"]
