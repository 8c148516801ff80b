#!/usr/bin/env bash
# Bring the real public landmark data sets of docs/datasets.md into runs/real/ (git-ignored) at
# their pinned commits and convert them into SignVLA data sets under runs/data/. Never commit
# what this writes: the data belongs to its authors (licences in docs/datasets.md).
#
#   scripts/real_data.sh            # clone from GitHub (needs the network)
#   MIRRORS=DIR scripts/real_data.sh   # or read bare mirrors DIR/OWNER+NAME/repo (no network)
#
# Each step is skipped when its output is there, so the script resumes.
set -euo pipefail
cd "$(dirname "$0")/.."
S=${SIGNVLA:-.venv/bin/signvla}
REAL=${REAL:-runs/real} DATA=${DATA:-runs/data}  # override to write elsewhere
# frame size for the landmark files the corpora store without one (docs/landmarks.md):
# "estimate" (from each data set's hands), "keep" (aspect 1), or WxH
IMAGE_SIZE=${IMAGE_SIZE:-keep}
mkdir -p "$REAL" "$DATA" "$REAL/src"

# name  owner/repo  commit  paths (space-separated)  destination under runs/real
SOURCES=(
  "asl_tester|Adarsha16/ASL_tester|56cc5fbed4d9d1220deaa35799181278453e0818|MP_Data|asl_tester_raw"
  "gislr|jojangandha-saha/asl_signs_isl|4f9782e7dd730752c0721df306f9c1726743e951|asl_dataset_new train_new_csv.csv|gislr"
  "aslai|borisgraudt/asl-ai|fa1dcdb446182c17afd1bd915a70754a99fd02b3|data/raw_gestures|aslai"
  "traduttore|traduttore/traduttore-model|c7c2f3eba11226a32bad547c4f89186afab676da|LETTER_Data MP_Data|traduttore"
  "fowl|FowlDeadPool/sign-sentence-net|9248b79d5c14e45d2119c4e827e1e5e1b0e0dee9|MP_Data|fowl"
  "avanish|avanishgarg/Code|0d6efae321c30afd4c00e7b3dbbf9cc0d1e0b4d2|dataset|avanish"
  "lobo_a|electronicaddict/Jupyter|ea03316191add6327837008dbc47cde55416d852|MP_Data|lobo_a"
  "lobo_b|electronicaddict/Jupyter|58f09894e3d56864725e2e9cea3b412c6e53b36d|MP_Data|lobo_b"
  "detectron|Yashwanth-Karumanchi/Detectron--A-user-friendly-sign-language-translator|e13bdb2f5d7e115fb374a55d818f29c8ab5dc1a2|data|detectron"
  # no licence: held-out evaluation only (docs/datasets.md)
  "claira|Claira27/sign_language_action_recognition|bf955b2c615192f2120902d81c6406c83e75f7c4|data|claira"
  "enami|enamilkovicc/sign-language-detection|08c9d3721d8c6cd69e798a4b0d8ade8c20d0ec92|MP_Data|enami"
  "lim|lim747vincent/Real-Time-Sign-Language-Translation-Using-LSTM-and-MediaPipe|9ba6a49db6e36e6cce36a4defb32ab2a2e06a5c1|Data|lim"
  "arystone|arystone/Sign-Language-Detection|a6b730bd56b13b86f386d49a76674adf8c888c4c|MP_Data|arystone"
  # still photos of letters, GPL-3.0: held-out evaluation only, never trained on
  "grp_stills|grp1605/SignLanguageDetection|85ecc1959db23129c02d61a19e5f0ad735e87b11|Image|grp_stills"
  "aditi_stills|Aditi-T27/ASL_NLP|07c486a1246640238aa89d3e4c389da647958c95|Image|aditi_stills"
  # still photos of letters, MIT (a glob pathspec: the folder's name has a space)
  "vita_stills|princeo741/ViTA|8ed094c6502fb2bb0a2f8ff7e2fb12448bcdb13f|:(glob)Version?1.0/Images/**|vita_stills"
  # webcam videos of command signs by five people, and a sign dictionary's videos; no licence:
  # held-out evaluation only
  "ksukkau|ksukkau/COMP_4989_Project|0f1620a5e4b46c08038f10139ff6c0f4e0f5e194|videos/book videos/milk videos/no videos/yes|ksukkau"
  # jaswanthguptha/signlang-project: its author's webcam letters (no licence: held-out evaluation
  # only) and 80 Kaggle GISLR takes each of BOOK and PHONE ("callonphone"), one hand kept and
  # resampled to 100 frames by its extract_landmarks.py: GISLR's data, CC BY 4.0 (datasets.md)
  "jg_letters|jaswanthguptha/signlang-project|6832f2d676665e213b131bef12ec4e0d67d38e3e|:(glob)data/[A-Z]/*.npy|jg_letters"
  "jg_gislr|jaswanthguptha/signlang-project|6832f2d676665e213b131bef12ec4e0d67d38e3e|data/book data/phone|jg_gislr"
  "signtific|aldairbalanzar/signtific.github.io|6bd57d77c7f730a6ec590ac50f0d95e5adf074dd|assets/videos/apple.mp4 assets/videos/ball.mp4 assets/videos/book.mp4 assets/videos/down.mp4 assets/videos/milk.mp4 assets/videos/phone.mp4 assets/videos/stop.mp4 assets/videos/no.mp4 assets/videos/yes.mp4|signtific"
)

gitdir_of() {  # owner/repo commit -> a git dir holding that commit
  local repo=$1 commit=$2 m="${MIRRORS:-}/${1/\//+}/repo"
  if [[ -n "${MIRRORS:-}" && -d "$m" ]]; then echo "$m"; return; fi
  local d="$REAL/src/${repo/\//+}.git"
  if [[ ! -d "$d" ]]; then
    git clone --bare --filter=blob:none "https://github.com/$repo.git" "$d" >&2
  fi
  echo "$d"
}

for row in "${SOURCES[@]}"; do
  IFS='|' read -r name repo commit paths dest <<<"$row"
  if [[ -e "$REAL/$dest/.done" ]]; then echo "have $name ($REAL/$dest)"; continue; fi
  g=$(gitdir_of "$repo" "$commit")
  mkdir -p "$REAL/$dest"
  # shellcheck disable=SC2086
  git --git-dir "$g" archive "$commit" $paths | tar -x -C "$REAL/$dest"
  echo "$repo $commit" > "$REAL/$dest/.done"
  echo "fetched $name: $repo@$commit -> $REAL/$dest"
done
[[ -d "$REAL/asl_tester" ]] || ln -s asl_tester_raw/MP_Data "$REAL/asl_tester"
echo '{"-": "IDLE"}' > "$REAL/traduttore_map.json"

convert() {  # out, then the dataset arguments
  local out=$1; shift
  if [[ -f "$DATA/$out/splits.csv" ]]; then echo "have $DATA/$out"; return; fi
  "$S" dataset "$@" --image-size "$IMAGE_SIZE" --out "$DATA/$out" -q
  echo "converted $DATA/$out"
}
convert asl_tester npy "$REAL/asl_tester" --vocab all
convert gislr gislr "$REAL/gislr/asl_dataset_new/kaggle/new_asl_signs" \
  --csv "$(cd "$REAL" && pwd)/gislr/train_new_csv.csv" --vocab all
convert aslai npy "$REAL/aslai/data/raw_gestures" --vocab alphabet --mirrored --clip-frames 16
convert trad_letters npy "$REAL/traduttore/LETTER_Data" --vocab alphabet+idle \
  --gloss-map "$REAL/traduttore_map.json"
convert trad_letters_signers npy "$REAL/traduttore/LETTER_Data" --vocab alphabet+idle \
  --gloss-map "$REAL/traduttore_map.json" --signer-ranges alex:0-29,danial:30-59,cam:60-89
convert trad_mpletters npy "$REAL/traduttore/MP_Data" --vocab alphabet
convert trad_words npy "$REAL/traduttore/MP_Data" --vocab commands+idle \
  --gloss-map "$REAL/traduttore_map.json"
convert fowl npy "$REAL/fowl/MP_Data" --vocab commands+idle
# four recording sessions of 30 takes each (body position differs between them): kept apart
convert avanish npy "$REAL/avanish/dataset" --vocab commands+idle \
  --signer-ranges s1:0-29,s2:30-59,s3:60-89,s4:90-119
convert lobo_a npy "$REAL/lobo_a/MP_Data" --vocab commands+idle
convert lobo_b npy "$REAL/lobo_b/MP_Data" --vocab commands+idle
# one signer, half the takes with each hand (126 values: both hands); the letters are held out
# (a second real fingerspelling signer for the alphabet model), the words train
convert detectron_letters npy "$REAL/detectron/data" --vocab alphabet
# the same letters by hand (docs/training.md, "Left-handed signers"; evaluated with --split all):
# takes 15-29 left-handed, 0-14 right-handed, each cut in three groups of the one signer's takes
# (splits need three "signers")
convert detectron_letters_left npy "$REAL/detectron/data" --vocab alphabet \
  --signer-ranges l1:15-19,l2:20-24,l3:25-29
convert detectron_letters_right npy "$REAL/detectron/data" --vocab alphabet \
  --signer-ranges r1:0-4,r2:5-9,r3:10-14
convert detectron_words npy "$REAL/detectron/data" --vocab commands
# held-out evaluation signers of YES / NO / STOP (tutorial recordings, no licence)
convert claira npy "$REAL/claira/data" --vocab commands
convert enami npy "$REAL/enami/MP_Data" --vocab commands
convert lim npy "$REAL/lim/Data" --vocab commands
# a second held-out STOP signer (laptop webcam, hands often at the bottom edge; no licence)
convert arystone npy "$REAL/arystone/MP_Data" --vocab commands

# a sixth fingerspeller: 100 consecutive webcam frames per letter, one file each, of a mirrored
# picture (its collect.py flips the frame) -> clips of 16 frames (held-out evaluation only)
convert jg_letters npy "$REAL/jg_letters/data" --vocab alphabet --mirrored --clip-frames 16
# GISLR signers' BOOK and PHONE: each file a take (100, 63), the signing hand as a right hand
convert gislr_words npy "$REAL/jg_gislr/data" --vocab commands

# Still photos of letters (three more real fingerspellers; grp1605 and Aditi-T27 are GPL-3.0, so
# held-out evaluation only; ViTA is MIT):
# each photo becomes a 16-frame clip of itself read by MediaPipe (tools/stills_to_clips.py,
# about 5 minutes per set), then a folder data set of one signer.
stills() {  # name, the letters to keep[, the image folder under runs/real/NAME_stills]
  local name=$1 keep=$2 images=${3:-Image}
  if [[ -f "$DATA/${name}_letters/splits.csv" ]]; then echo "have $DATA/${name}_letters"; return; fi
  "${PYTHON:-.venv/bin/python}" tools/stills_to_clips.py "$REAL/${name}_stills/$images" \
    "$REAL/${name}_stills_lm" --only "$keep" --prefix "$name" --signvla "$S" >/dev/null
  # one signer: its splits cannot be signer-disjoint (evaluate it with --split all)
  "$S" dataset folder "$REAL/${name}_stills_lm/clips" --vocab alphabet \
    --out "$DATA/${name}_letters" -q
  echo "converted $DATA/${name}_letters"
}
# grp1605's L, N, P and T folders also hold its word signs (Play, Name, Please, Thank you,
# recorded later under the same keys): those four letters are left out
stills grp A,B,C,D,E,F,G,H,I,J,K,M,O,Q,R,S,U,V,W,X,Y,Z
stills aditi A,B,C,D,E,F,G,H,I,J,K,L,M,N,O,P,Q,R,S,T,U,V,W,X,Y,Z
# princeo741/ViTA (MIT): 30 photos per letter of a third photo signer (docs/datasets.md)
stills vita A,B,C,D,E,F,G,H,I,J,K,L,M,N,O,P,Q,R,S,T,U,V,W,X,Y,Z "Version 1.0/Images"
# its 24 static letters (J and Z are photographed as one held pose, not their motion), as a
# training set for experiments (docs/training.md, "A fifth real fingerspeller: ViTA")
if [[ -f "$DATA/vita_static/splits.csv" ]]; then echo "have $DATA/vita_static"; else
  "$S" dataset folder "$REAL/vita_stills_lm/clips" --vocab A,B,C,D,E,F,G,H,I,K,L,M,N,O,P,Q,R,S,T,U,V,W,X,Y \
    --out "$DATA/vita_static" -q
  echo "converted $DATA/vita_static"
fi

# Videos of command signs (held-out evaluation only): laid out as GLOSS/SIGNER_TAKE.mp4 links so
# the folder adapter reads a signer per file, then read by MediaPipe Hands (`signvla extract`,
# under a minute per set). Neither upstream names its signers: the ids below were assigned by
# eye (the same person, clothes and room), docs/datasets.md.
videos() {  # name, upstream folder, then GLOSS/FILE=SIGNER entries (no =SIGNER: no signer id)
  local name=$1 src=$2; shift 2
  if [[ -f "$DATA/$name/.extracted" ]]; then echo "have $DATA/$name"; return; fi
  local clips="$REAL/${name}_clips" e gloss file signer
  rm -rf "$clips"
  for e in "$@"; do
    gloss=${e%%/*} file=${e#*/} signer=
    if [[ $file == *=* ]]; then signer="${file#*=}_" file=${file%=*}; fi
    mkdir -p "$clips/$gloss"
    ln -sf "$(cd "$src" && pwd)/$file" "$clips/$gloss/${signer}${file##*/}"
  done
  "$S" dataset folder "$clips" --vocab commands --out "$DATA/$name" -q
  "$S" extract --dataset "$DATA/$name" -q
  touch "$DATA/$name/.extracted"
  echo "converted $DATA/$name"
}
# ksukkau/COMP_4989_Project: five people at home on webcams (k1: grey hoodie, window blinds; k2:
# headset, ceiling fan; k3: glasses, grey sweater, sofa; k4: dark hoodie, shutters; k5: red sofa)
videos ksukkau "$REAL/ksukkau/videos" \
  book/book/1.mp4=k1 book/book/2.mp4=k2 book/book/3.mp4=k3 book/book/4.mp4=k3 book/book/5.mp4=k4 book/book/6.mp4=k5 \
  milk/milk/1.mp4=k3 milk/milk/2.mp4=k2 milk/milk/3.mp4=k4 milk/milk/4.mp4=k1 milk/milk/5.mp4=k1 milk/milk/6.mp4=k5 \
  no/no/1.mp4=k2 no/no/2.mp4=k3 no/no/3.mp4=k3 no/no/4.mp4=k4 no/no/5.mp4=k1 no/no/6.mp4=k5 \
  yes/yes/1.mp4=k2 yes/yes/2.mp4=k3 yes/yes/3.mp4=k3 yes/yes/4.mp4=k4 yes/yes/5.mp4=k1 yes/yes/6.mp4=k5
# aldairbalanzar/signtific.github.io: one take per sign, APPLE ... STOP by a dictionary's signer
# (whole body, hands at the waist between signs), YES and NO by another (4:3 close-up); two
# signers are too few for signer-disjoint splits, so each clip is its own group (--split all)
videos signtific "$REAL/signtific/assets/videos" \
  apple/apple.mp4 ball/ball.mp4 book/book.mp4 down/down.mp4 milk/milk.mp4 phone/phone.mp4 \
  stop/stop.mp4 no/no.mp4 yes/yes.mp4
