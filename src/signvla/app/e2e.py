"""Sign-conditioned evaluation: for each task, a signer video of its command drives the full
pipeline. Recognition errors, wrong instructions and task failures are counted separately, so
a failure is attributed to the stage that caused it. Each finished episode is stored in its
folder (``episode.json``), so a run that was stopped goes on where it was."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from signvla.console import info
from signvla.files import atomic_write_text

EPISODE_FILE = "episode.json"  # one finished episode's row, written last: a rerun resumes


def _run_key(cfg) -> dict[str, Any]:
    """What an episode's result depends on; a stored row is reused only for the same key."""
    return {"command": cfg.command, "suite": cfg.suite, "task_id": cfg.task_id,
            "policy": cfg.policy, "checkpoint": cfg.checkpoint, "signer": cfg.signer,
            "seed": cfg.seed, "init_state": cfg.init_state}


def _finished(cfg) -> dict[str, Any] | None:
    """The row of an episode a previous run finished with the same settings, else None."""
    path = Path(cfg.out) / EPISODE_FILE
    try:
        row = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return row if isinstance(row, dict) and row.get("run") == _run_key(cfg) else None


def evaluate_e2e(args: argparse.Namespace) -> dict[str, Any]:
    from signvla.app.demo import DemoConfig, run_demo
    from signvla.app.scenario import task_glosses
    from signvla.language.scenes import get_scene

    scene = get_scene(args.suite)
    ids = (list(args.tasks) if args.tasks else [t.task_id for t in scene.signable_tasks])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows, episodes = [], []
    t0 = time.perf_counter()
    # every task's sign sequence first: an unsignable task fails before the first episode runs
    plans = [(task_id, task_glosses(args.suite, task_id)) for task_id in ids]
    for task_id, glosses in plans:
        expected = [*glosses, "YES"]
        n_ok = n_rec = n_instr = 0
        for ep in range(args.episodes):
            cfg = DemoConfig(command=" ".join(glosses), suite=args.suite, task_id=task_id,
                             policy=args.policy, checkpoint=args.checkpoint,
                             signer=args.signer_base + ep, seed=ep, init_state=ep,
                             out=str(out / f"task{task_id}" / f"ep{ep}"), record_video=False,
                             pipelined=False)  # evaluation: the one-thread reference path
            row = _finished(cfg)
            if row is None:
                r = run_demo(cfg)
                rec_ok = r["recognized_glosses"] == expected
                row = {"task_id": task_id, "episode": ep, "signer": cfg.signer,
                       "expected": expected, "recognized": r["recognized_glosses"],
                       "recognition_exact": rec_ok, "instruction": r["instruction"],
                       "instruction_correct": bool(r["instruction_correct"]),
                       "success": r["success"], "run": _run_key(cfg)}
                atomic_write_text(Path(cfg.out) / EPISODE_FILE, json.dumps(row, indent=1))
                how = ""
            else:
                how = " (finished before: kept)"
            n_rec += row["recognition_exact"]
            n_instr += row["instruction_correct"]
            n_ok += bool(row["success"])
            episodes.append({k: v for k, v in row.items() if k != "run"})
            info(f"task {task_id} ep {ep}: recognized {' '.join(row['recognized'])!r} "
                 f"instruction ok={row['instruction_correct']} success={row['success']}{how}")
        rows.append({"task_id": task_id, "instruction": scene.task(task_id).instruction,
                     "signs": " ".join(expected), "episodes": args.episodes,
                     "recognition_exact": n_rec, "instruction_correct": n_instr,
                     "success": n_ok})
    total = len(ids) * args.episodes
    summary = {"ok": True, "suite": args.suite, "policy": args.policy,
               "checkpoint": args.checkpoint, "synthetic_signer": True, "tasks": rows,
               "episodes": episodes,
               "success": sum(r["success"] for r in rows), "total": total,
               "recognition_exact": sum(r["recognition_exact"] for r in rows),
               "instruction_correct": sum(r["instruction_correct"] for r in rows),
               "wall_s": time.perf_counter() - t0}
    atomic_write_text(out / "e2e.json", json.dumps(summary, indent=2, default=str))
    table = table_iii(summary)
    atomic_write_text(out / "e2e.md", table)
    info(table)
    return summary


def table_iii(s: dict[str, Any]) -> str:
    """The paper's Table III layout (success per task and suite), plus where failures came from."""
    lines = [f"Sign-conditioned evaluation, suite {s['suite']!r}, policy {s['policy']!r} "
             f"(SYNTHETIC signers, held out from training)", "",
             "| task | instruction | signs recognised exactly | instruction correct | success |",
             "|---|---|---|---|---|"]
    for r in s["tasks"]:
        n = r["episodes"]
        lines.append(f"| {r['task_id']} | {r['instruction']} | {r['recognition_exact']}/{n} | "
                     f"{r['instruction_correct']}/{n} | {r['success']}/{n} |")
    t = s["total"]
    pct = 100.0 * s["success"] / t if t else 0.0
    lines.append(f"| **suite** | | {s['recognition_exact']}/{t} | {s['instruction_correct']}/{t} | "
                 f"**{s['success']}/{t} ({pct:.1f}%)** |")
    return "\n".join(lines) + "\n"
