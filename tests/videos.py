"""Test helper: video files OpenCV cannot write (a variable frame rate)."""

from __future__ import annotations

import numpy as np


def write_vfr_mp4(path, frames, times):
    """An H.264 MP4 whose frames carry the given presentation times (s): a variable frame
    rate, as phones record. PyAV (the 'sim' extra) writes it; OpenCV cannot."""
    from fractions import Fraction

    import av

    tb = Fraction(1, 90000)
    with av.open(str(path), "w") as c:
        st = c.add_stream("libx264", rate=30)
        st.width, st.height, st.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
        st.codec_context.time_base = st.time_base = tb
        for img, t in zip(frames, times, strict=True):
            f = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            f.pts, f.time_base = int(round(t / tb)), tb
            for pkt in st.encode(f):
                c.mux(pkt)
        for pkt in st.encode():
            c.mux(pkt)
    return path
