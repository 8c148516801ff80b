"""Is a change of training data better for signers the model never saw, judged over seeds?

Retrains of one recipe differ by several points on real signers from seed to seed (the
alphabet recipe reads asl-ai's letters at 71-80 % over three seeds; docs/training.md), so one
checkpoint against another says little about a recipe. This trains every *arm* (the real data
sets a recipe adds to its synthetic signing) at every seed with ``signvla recipe``, reads each
checkpoint on held-out sets with ``signvla evaluate --split all``, and prints one table: per
arm and set, the top-1 of each seed and their mean, and each seed's validation top-1 (what the
recipe would choose by; "kept": the seed it would keep, ties to the earlier). A set an arm
trained on is not read for that arm ("trained on").

    .venv/bin/python tools/seed_sweep.py --recipe alphabet --seeds 5,6,7 \\
        --arm A0=default \\
        --arm A5=default,runs/data/detectron_letters,runs/data/vita_static \\
        --read runs/data/aslai --read runs/data/grp_letters --read runs/data/aditi_letters \\
        --out runs/sweep --jobs 2

``default`` stands for the recipe's own real data sets (``REAL_DATA``), ``none`` for synthetic
signing only. Each run takes its own work folder ``OUT/work-ARM-sSEED`` (about 4 minutes per
alphabet run on 2 cores) and writes ``OUT/ARM-sSEED.pt``; run the same command again and
finished checkpoints are not retrained, finished reads not repeated (``OUT/reads.json``), so a
killed sweep resumes. Write the rule you will judge by before the first run: the table is the
evidence, not the decision. Only the folder name tells a held-out set from a training set: a
read set converted from the same people as a training set under another name is not caught.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from signvla.files import atomic_write_text
from signvla.recognition.checkpoint import read_header
from signvla.recognition.recipes import REAL_DATA

RECIPES = ("commands", "alphabet")  # the isolated-sign recipes (`--seeds` is theirs alone)


def parse_arm(text: str, recipe: str) -> tuple[str, tuple[str, ...]]:
    """``NAME=DIR,DIR,...`` -> (NAME, dirs); ``default`` expands to the recipe's real sets."""
    name, sep, rest = text.partition("=")
    if not sep or not name or not rest:
        raise ValueError(f"--arm {text!r}: write NAME=DIR[,DIR...], NAME=default or NAME=none")
    if not name.replace("-", "").replace("_", "").isalnum():
        raise ValueError(f"--arm {text!r}: the name {name!r} must be letters, digits, - or _")
    dirs: list[str] = []
    for part in rest.split(","):
        if part == "default":
            dirs += REAL_DATA[recipe]
        elif part != "none" and part:
            dirs.append(part)
    return name, tuple(dict.fromkeys(dirs))


def parse_seeds(text: str) -> tuple[int, ...]:
    try:
        seeds = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--seeds {text!r}: write integers separated by commas, e.g. 0,1,2") from None
    if any(s < 0 for s in seeds) or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r}: seeds must be distinct integers >= 0")
    return seeds


def trained_on(data: str, dirs: tuple[str, ...]) -> bool:
    """Whether an arm trained on this set (same folder, however the path is written)."""
    return any(Path(data).resolve() == Path(d).resolve() for d in dirs)


def read_key(arm: str, seed: int, data: str) -> str:
    return f"{arm}|{seed}|{Path(data).resolve()}"


def train(recipe: str, arm: str, dirs: tuple[str, ...], seed: int, out: Path, smoke: bool) -> Path:
    """One recipe run (``signvla recipe``), unless its checkpoint is already there."""
    ckpt = out / f"{arm}-s{seed}.pt"
    if ckpt.is_file():
        return ckpt
    cmd = [sys.executable, "-m", "signvla.cli", "recipe", recipe, "--check-signers", "0",
           "--seeds", str(seed), "--out", str(ckpt), "--work", str(out / f"work-{arm}-s{seed}"),
           "-q"]
    cmd += [a for d in dirs for a in ("--real", d)] if dirs else ["--no-real"]
    if smoke:
        cmd.append("--smoke")
    print(f"[sweep] train {arm} seed {seed}: {' '.join(cmd[3:])}", flush=True)
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0 or not ckpt.is_file():
        last = (r.stderr or r.stdout).strip().splitlines() or ["no output"]
        raise RuntimeError(f"{arm} seed {seed}: signvla recipe failed (exit {r.returncode}): "
                           f"{last[-1]}; its work folder stays for the rerun")
    return ckpt


def read(ckpt: Path, data: str) -> dict:
    """Top-1 of one checkpoint on every clip of one set (``signvla evaluate --split all``)."""
    r = subprocess.run([sys.executable, "-m", "signvla.cli", "evaluate", "--data", data,
                        "--checkpoint", str(ckpt), "--split", "all", "--json", "-q"],
                       capture_output=True, text=True)
    if r.returncode != 0:
        try:
            why = json.loads(r.stdout)["error"]
        except (ValueError, KeyError):
            why = (r.stderr or r.stdout).strip()
        raise RuntimeError(f"signvla evaluate of {ckpt} failed: {why}")
    res = json.loads(r.stdout)
    return {"top1": res["top1"], "samples": res["samples"]}


def sweep(recipe: str, arms: dict[str, tuple[str, ...]], seeds: tuple[int, ...],
          sets: list[str], out: Path, jobs: int = 1, smoke: bool = False) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    cache_path = out / "reads.json"
    cache: dict = json.loads(cache_path.read_text()) if cache_path.is_file() else {}
    lock = threading.Lock()

    def one(arm: str, seed: int) -> None:
        ckpt = train(recipe, arm, arms[arm], seed, out, smoke)
        stamp = f"{ckpt.stat().st_size}-{ckpt.stat().st_mtime_ns}"  # a retrain reads again
        for d in sets:
            if trained_on(d, arms[arm]):
                continue
            key = read_key(arm, seed, d)
            with lock:
                hit = cache.get(key)
            if hit and hit.get("stamp") == stamp:
                continue
            got = {**read(ckpt, d), "stamp": stamp}
            print(f"[sweep] {arm} seed {seed} on {d}: top-1 {got['top1']:.2f} %", flush=True)
            with lock:
                cache[key] = got
                atomic_write_text(cache_path, json.dumps(cache, indent=1, sort_keys=True))

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        for f in [pool.submit(one, a, s) for a in arms for s in seeds]:
            f.result()
    rows = {}
    for arm, dirs in arms.items():
        val = {s: round(float(read_header(out / f"{arm}-s{s}.pt")["metrics"]["val_top1"]), 4)
               for s in seeds}
        per = {}
        for d in sets:
            if trained_on(d, dirs):
                per[d] = None
                continue
            tops = [cache[read_key(arm, s, d)]["top1"] for s in seeds]
            per[d] = {"seeds": dict(zip(seeds, tops, strict=True)),
                      "mean": round(statistics.mean(tops), 2)}
        kept = max(seeds, key=lambda sd: (val[sd], -sd))  # what the recipe would keep
        rows[arm] = {"real": list(dirs), "validation": val, "kept": kept, "sets": per}
    return {"recipe": recipe, "seeds": list(seeds), "sets": sets, "arms": rows}


def table(res: dict) -> str:
    seeds = res["seeds"]
    head = ["arm", "validation " + " / ".join(map(str, seeds)), "kept"]
    for d in res["sets"]:
        head += [Path(d).name, "mean"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for arm, row in res["arms"].items():
        cells = [arm, " / ".join(f"{row['validation'][s]:.4f}" for s in seeds), str(row["kept"])]
        for d in res["sets"]:
            cell = row["sets"][d]
            if cell is None:
                cells += ["(trained on)", ""]
            else:
                cells += [" / ".join(f"{cell['seeds'][s]:.2f}" for s in seeds),
                          f"{cell['mean']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--recipe", required=True, help=f"one of: {', '.join(RECIPES)}")
    ap.add_argument("--arm", action="append", required=True, metavar="NAME=DIR,...",
                    help="the real data sets this arm trains on (default: the recipe's own, "
                         "none: synthetic only); repeat for each arm")
    ap.add_argument("--seeds", required=True, help="training seeds, e.g. 5,6,7")
    ap.add_argument("--read", action="append", required=True, metavar="DIR",
                    help="a held-out data set to read every checkpoint on; repeat for several")
    ap.add_argument("--out", required=True, help="checkpoints, work folders and reads.json")
    ap.add_argument("--jobs", type=int, default=1, help="runs at a time (default 1)")
    ap.add_argument("--smoke", action="store_true",
                    help="each run at the recipe's smoke sizes (seconds; for testing the sweep)")
    ap.add_argument("--json", metavar="FILE", help="also write the numbers here")
    args = ap.parse_args()
    if args.recipe not in RECIPES:
        ap.error(f"--recipe {args.recipe!r}: choose one of {', '.join(RECIPES)}")
    if args.jobs < 1:
        ap.error(f"--jobs must be >= 1, got {args.jobs}")
    try:
        seeds = parse_seeds(args.seeds)
        arms: dict[str, tuple[str, ...]] = {}
        for text in args.arm:
            name, dirs = parse_arm(text, args.recipe)
            if name in arms:
                raise ValueError(f"--arm {text!r}: the name {name!r} is given twice")
            arms[name] = dirs
    except ValueError as exc:
        ap.error(str(exc))
    for d in [d for dirs in arms.values() for d in dirs] + args.read:
        if not (Path(d) / "splits.csv").is_file():
            ap.error(f"{d}: no splits.csv there (convert it with signvla dataset, or bring the "
                     f"real sets in with scripts/real_data.sh)")
    try:
        res = sweep(args.recipe, arms, seeds, args.read, Path(args.out), args.jobs, args.smoke)
    except RuntimeError as exc:  # a run or a read failed: what finished stays for the rerun
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(table(res), flush=True)
    if args.json:
        atomic_write_text(args.json, json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
