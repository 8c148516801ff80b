"""Synthetic-signer throughput: landmark-only vs rendered samples per second, side by side.

    .venv/bin/python benchmarks/bench_synth.py [--quick] [--check]

Landmark-only = ``generate_landmark_sample`` (kinematics + projection + tracking noise).
Rendered = the same sample rendered at 640x480 with MuJoCo offscreen (``MUJOCO_GL=egl``, CPU),
one renderer reused per signer as the data-set writer does, through the camera lens (the
default) and pixel-sharp. ``--check`` also runs the real
MediaPipe render check on the command lexicon and prints its table. SYNTHETIC data.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
os.environ.setdefault("MUJOCO_GL", "egl")

from signvla.vocab import COMMAND_SIGNS  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer samples")
    ap.add_argument("--check", action="store_true", help="also run the MediaPipe render check")
    ap.add_argument("--check-signers", type=int, default=2)
    args = ap.parse_args()

    from signvla.data.synth import generate_landmark_sample, make_signer
    from signvla.data.synth.generate import generate_performance, sample_rng
    from signvla.data.synth.render import HandRenderer

    n_lm = 33 if args.quick else 132
    n_rd = 4 if args.quick else 12
    signers = [make_signer(i) for i in range(4)]
    jobs = [(signers[i % 4], COMMAND_SIGNS[i % 33]) for i in range(max(n_lm, n_rd))]

    t0 = time.perf_counter()
    frames_lm = 0
    for s, g in jobs[:n_lm]:
        frames_lm += len(generate_landmark_sample(g, s))
    t_lm = time.perf_counter() - t0

    def rendered(optics: bool) -> tuple[int, float]:
        t0 = time.perf_counter()
        frames = 0
        renderers: dict[str, HandRenderer] = {}
        for s, g in jobs[:n_rd]:
            r = renderers.get(s.signer_id) or renderers.setdefault(s.signer_id, HandRenderer(s, optics=optics))
            perf = generate_performance(g, s)
            frames += len(r.render(perf, rng=sample_rng(s, g, 0, "render")))
        t = time.perf_counter() - t0
        for r in renderers.values():
            r.close()
        return frames, t

    frames_rd, t_rd = rendered(True)  # the default look: through the camera lens
    frames_sharp, t_sharp = rendered(False)
    rows = [("landmark-only", n_lm, frames_lm, t_lm), ("rendered 640x480", n_rd, frames_rd, t_rd),
            ("  pixel-sharp", n_rd, frames_sharp, t_sharp)]
    print(f"{'mode':<18} {'samples':>7} {'frames':>7} {'seconds':>8} {'samples/s':>10} {'frames/s':>9}")
    for name, n, f, t in rows:
        print(f"{name:<18} {n:>7} {f:>7} {t:>8.2f} {n / t:>10.2f} {f / t:>9.1f}")
    ratio = (n_lm / t_lm) / (n_rd / t_rd)
    print(f"landmark-only is {ratio:.0f}x faster per sample than rendered (same run, same machine); "
          f"the lens costs {t_rd / t_sharp:.2f}x the pixel-sharp render's time")
    result = {"bench": "synth", "synthetic": True, "cpu_count": os.cpu_count(),
              "landmark_samples_per_s": n_lm / t_lm, "rendered_samples_per_s": n_rd / t_rd,
              "rendered_frames_per_s": frames_rd / t_rd, "ratio": ratio,
              "sharp_rendered_samples_per_s": n_rd / t_sharp, "lens_cost_ratio": t_rd / t_sharp,
              "landmark_samples": n_lm, "rendered_samples": n_rd}
    if args.check:
        from signvla.data.synth.check import check_render, format_table

        t0 = time.perf_counter()
        summary = check_render(list(COMMAND_SIGNS), list(range(args.check_signers)))
        print(format_table(summary))
        result["render_check"] = summary["overall"]
        result["render_check_seconds"] = time.perf_counter() - t0
    print(json.dumps(result))


if __name__ == "__main__":
    main()
