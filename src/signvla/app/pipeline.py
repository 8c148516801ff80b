"""The standard sign side, assembled: MediaPipe Hands + recognizer + buffer + YES/NO/STOP.

It lives in the app layer because it joins two stages: the sign side (``signvla.stream``) and
the language stage's :class:`signvla.language.session.ControlSession`. ``signvla stream``,
``signvla demo``, ``signvla run`` and ``signvla serve`` all build their pipeline here.
"""

from __future__ import annotations

from signvla.stream.rate import GRID_FPS, MAX_GAP_S


def build_pipeline(checkpoint: str, scene: str, preset: str, confirm: str, stride: int = 1,
                   threshold: float | None = None, mirrored: bool = False, aspect: float = 1.0,
                   pipelined: bool = True, left_handed: bool = False, extractor: bool = True,
                   grid_fps: float | None = GRID_FPS, max_gap_s: float = MAX_GAP_S):
    """The standard sign side: MediaPipe Hands + recognizer + paper buffer + YES/NO/STOP.

    Frames are put on the recognizer's ``grid_fps`` time grid by a
    :class:`~signvla.stream.rate.RateAdapter` (the window and the buffer count frames at the
    rate the models were trained at; a 15 or 60 fps source, or a camera whose frames get
    dropped, would otherwise sign too fast or too slow to the model). A source already at that
    rate goes through unchanged. ``grid_fps=None``: the bare pipeline, frames as they come.

    ``pipelined`` is what :meth:`~signvla.stream.live.SignPipeline.run` does by default: the
    landmarks of frame t+1 on their own thread while frame t goes through features / model /
    buffer (False: every stage on the caller's thread). ``left_handed``: the recognizer reads
    a left-handed signer (:mod:`signvla.recognition.handedness`). ``extractor=False``: no
    MediaPipe (the input is landmarks already, :meth:`SignPipeline.process_landmarks`)."""
    from signvla.landmarks.extractors import ExtractorConfig, make_extractor
    from signvla.language.session import ControlSession, get_control_preset
    from signvla.recognition.predict import load_recognizer
    from signvla.stream.live import SignPipeline
    from signvla.stream.recognizer import StreamConfig
    from signvla.stream.stabilizer import get_preset

    rec = load_recognizer(checkpoint, threads=1, left_handed=left_handed)
    overrides = {} if threshold is None else {"threshold": threshold}
    stab = get_preset(preset, **overrides)
    session = ControlSession(scene, get_control_preset("confirm" if confirm == "yes"
                                                       else "no-confirm"))
    ex = make_extractor(ExtractorConfig(kind="hands", mirrored=mirrored)) if extractor else None
    pipe = SignPipeline(ex, rec, stab, session, StreamConfig(stride=stride), aspect,
                        pipelined=pipelined)
    if grid_fps is None:
        return pipe
    from signvla.stream.rate import RateAdapter

    return RateAdapter(pipe, grid_fps, max_gap_s)


__all__ = ["build_pipeline"]
