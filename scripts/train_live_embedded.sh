#!/usr/bin/env bash
# Rebuild the embedded live recognizer, load_recognizer("signs") =
#   src/signvla/assets/checkpoints/signs+idle.pt   33 command signs + A-Z + IDLE
# from SYNTHETIC signing (not real ASL; docs/synthetic.md): windows cut from 300 landmark-only
# streams of signers 0..39 (MediaPipe-like tracking noise), plus, three times over, the windows
# of 78 RENDERED streams of the same signers read by the real MediaPipe Hands (64 of command
# signs, 14 of letters), so the model knows MediaPipe's misses and swaps on rendered hands.
# Signers >= 100 are never used: they are the demo's and evaluate-e2e's.
#
#   scripts/train_live_embedded.sh            (about 25 min of rendering + 10 min of training
#                                              on 2 cores; every step resumes when run again)
#
# The shipped checkpoint's rendered streams came from the renderer before RENDER_VERSION 2
# (no sleeves, dimmer frontal light); run today, this script renders with the current one, so
# it gives a model of the same recipe, not a bit-identical one. Measure a rebuilt model with
# scripts/eval_rendered_streams.py and tests/test_live_model.py before shipping it.
#
# Environment: WORK (default runs/live2), PY (default .venv/bin/python), OUT (default the
# embedded checkpoint).
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
WORK=${WORK:-runs/live2}
OUT=${OUT:-src/signvla/assets/checkpoints/signs+idle.pt}
export MUJOCO_GL=${MUJOCO_GL:-egl}

# Rendered streams read by MediaPipe (two processes at a time: one per core).
"$PY" scripts/render_mp_streams.py --out "$WORK/mpA" --streams 32 --first-signer 0 --signers 20 \
  --vocab commands+idle --seed 11 &
"$PY" scripts/render_mp_streams.py --out "$WORK/mpB" --streams 32 --first-signer 20 --signers 20 \
  --vocab commands+idle --seed 12 &
wait
"$PY" scripts/render_mp_streams.py --out "$WORK/mpL" --streams 14 --first-signer 0 --signers 40 \
  --vocab alphabet+idle --seed 14

"$PY" scripts/train_live_model.py --vocab signs+idle --streams 300 --val-streams 40 --epochs 12 \
  --mp-dir "$WORK/mpA" "$WORK/mpB" "$WORK/mpL" --mp-repeat 3 --out "$OUT"
