"""Ship a trained local VLA checkpoint as the package's ``--policy local``.

    .venv/bin/python scripts/ship_local_vla.py CKPT --eval EVAL_DIR \
        --recipe "signvla train-policy ..." --recipe "..." --data "what the demos were"

Copies the weights and config (not the optimiser state) to
``src/signvla/assets/policies/local_vla_object/`` with a ``shipped`` header built from the
evaluation's ``results.json`` (``signvla sim eval --out EVAL_DIR``): success per task over
held-out init states, the command that measured it, the recipe, the data's provenance.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from signvla.errors import InputError
from signvla.policy.local_vla.embedded import ship
from signvla.policy.local_vla.modeling import read_meta

WORLDS = {
    "object": "SignVLA's synthetic LIBERO-style tabletop ('object' suite, robosuite/MuJoCo), not real LIBERO",
    "libero_object": ("real LIBERO-Object (rpent-libero's environments and LIBERO's init states "
                      "and assets on robosuite 1.5 / MuJoCo)"),
}


def header_from_eval(ckpt: str, eval_dir: Path, recipe: list[str], data: str, command: str) -> dict:
    res = json.loads((eval_dir / "results.json").read_text())
    (suite,) = res["suites"]  # one suite per shipped policy
    cfg = read_meta(ckpt)["config"]
    tasks = sorted(suite["tasks"], key=lambda t: t["task_id"])
    if suite["suite"] not in WORLDS:
        raise InputError(f"no world description for suite {suite['suite']!r}; known: {', '.join(WORLDS)}")
    quality = json.loads((eval_dir / "config.json").read_text()).get("render_quality")
    return {
        "name": "local_vla_object",
        "world": WORLDS[suite["suite"]],
        "suite": suite["suite"],
        # the render settings of its demos and of the evaluation (None: the simulator's default)
        "render_quality": quality,
        "image_size": cfg["image_size"],
        "cameras": ["agentview"] + (["robot0_eye_in_hand"] if cfg.get("use_wrist") else []),
        "recipe": recipe,
        "data": data,
        "measured": {
            "successes": suite["successes"], "episodes": suite["episodes"],
            "success_rate": suite["successes"] / suite["episodes"],
            "per_task": [t["successes"] for t in tasks],
            # init states each task succeeded from (the demo starts from one of them)
            "succeeded": {str(t["task_id"]): sorted(e["init_state"] for e in res["episodes"]
                                                   if e["task_id"] == t["task_id"] and e["success"])
                          for t in tasks},
            "init_states": f"0..{res['episodes_per_task'] - 1} of every task (no demo used them)",
            "command": command,
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--eval", required=True, type=Path, help="a 'signvla sim eval --out' folder")
    ap.add_argument("--recipe", action="append", required=True, help="a command of the recipe, in order")
    ap.add_argument("--data", required=True, help="where the demos came from")
    ap.add_argument("--command", required=True, help="the evaluation command, as run")
    ap.add_argument("--dest", default=None, help="default: the package's embedded folder")
    args = ap.parse_args(argv)
    try:
        head = header_from_eval(args.checkpoint, args.eval, args.recipe, args.data, args.command)
        out = ship(args.checkpoint, head, args.dest)
    except (InputError, FileNotFoundError, KeyError, ValueError) as exc:
        print(f"ship_local_vla: {exc}", file=sys.stderr)
        return 2
    print(f"shipped {args.checkpoint} -> {out} ({head['measured']['successes']}/"
          f"{head['measured']['episodes']} on held-out layouts)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
