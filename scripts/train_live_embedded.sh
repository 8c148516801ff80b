#!/usr/bin/env bash
# Rebuild the embedded live recognizer, load_recognizer("signs") =
#   src/signvla/assets/checkpoints/signs+idle.pt   33 command signs + A-Z + IDLE
# from SYNTHETIC signing (not real ASL; docs/synthetic.md): windows cut from 300 landmark-only
# streams of signers 0..39 (MediaPipe-like tracking noise), plus, twice over, the windows of
# 156 RENDERED streams of the same signers read by the real MediaPipe Hands: 78 through each
# signer's camera lens (the default render since RENDER_VERSION 3) and the same 78 scripts
# pixel-sharp (64 of command signs, 14 of letters each), so the model knows MediaPipe's
# misses and swaps on rendered hands with and without the lens.
# Signers >= 100 are never used: they are the demo's and evaluate-e2e's.
#
#   scripts/train_live_embedded.sh            (about 50 min of rendering + 20 min of training
#                                              on 2 cores; every step resumes when run again)
#
# The shipped checkpoint's pixel-sharp streams came from the renderer before RENDER_VERSION 2
# (no sleeves, dimmer frontal light); run today, this script renders them with the current
# one, so it gives a model of the same recipe, not a bit-identical one. Measure a rebuilt model
# with scripts/eval_rendered_streams.py (with and without --mp4) and tests/test_live_model.py
# before shipping it.
#
# Environment: WORK (default runs/live4), PY (default .venv/bin/python), OUT (default the
# embedded checkpoint).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
WORK=${WORK:-runs/live4}
OUT=${OUT:-src/signvla/assets/checkpoints/signs+idle.pt}
export MUJOCO_GL=${MUJOCO_GL:-egl}

# Rendered streams read by MediaPipe (two processes at a time: one per core), through the lens
# (lens*) and pixel-sharp (sharp*), the same scripts (seeds) both ways.
for look in lens sharp; do
  flag=--camera-blur; [ "$look" = sharp ] && flag=--no-camera-blur
  "$PY" scripts/render_mp_streams.py --out "$WORK/${look}A" --streams 32 --first-signer 0 --signers 20 \
    --vocab commands+idle --seed 11 $flag &
  "$PY" scripts/render_mp_streams.py --out "$WORK/${look}B" --streams 32 --first-signer 20 --signers 20 \
    --vocab commands+idle --seed 12 $flag &
  wait
  "$PY" scripts/render_mp_streams.py --out "$WORK/${look}L" --streams 14 --first-signer 0 --signers 40 \
    --vocab alphabet+idle --seed 14 $flag
done

"$PY" scripts/train_live_model.py --vocab signs+idle --streams 300 --val-streams 40 --epochs 12 \
  --mp-dir "$WORK"/lens{A,B,L} "$WORK"/sharp{A,B,L} --mp-repeat 2 --out "$OUT"
