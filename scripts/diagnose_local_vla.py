"""Where does a local VLA go wrong? The learner drives one episode (no expert help), the
scripted expert labels every step it reaches, and every N-th step prints both actions, the
expert's phase and where the named object is relative to the gripper (SYNTHETIC tabletop).

    .venv/bin/python scripts/diagnose_local_vla.py runs/local_vla2/ckpt_d2 --task 1 --init 0

docs/local_vla.md shows what this found (the learner does not turn the gripper to the grasp).
"""

from __future__ import annotations

import argparse
import os

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("checkpoint")
    p.add_argument("--suite", default="object")
    p.add_argument("--task", type=int, default=0)
    p.add_argument("--init", type=int, default=0, help="init state (eval uses 0..9)")
    p.add_argument("--every", type=int, default=8, help="print every N-th step")
    a = p.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from signvla.policy.local_vla import LocalVLAPolicy, _Watch
    from signvla.policy.registry import make_policy
    from signvla.policy.wrappers import ChunkBroker
    from signvla.sim.collect import record_episode, task_positions
    from signvla.sim.tabletop import SimConfig, make_env

    expert = _Watch(make_policy("scripted"))
    learner = ChunkBroker(LocalVLAPolicy(a.checkpoint))
    env = make_env(a.suite, a.task, SimConfig(image_size=64, render=True))
    log = []

    def drive(label: np.ndarray) -> np.ndarray:
        mine = learner.act(expert.obs, expert.instruction)
        eef = np.asarray(expert.obs["robot0_eef_pos"])
        log.append((expert.policy.debug_state()["phase"], label.copy(), mine.copy(),
                    task_positions(env, expert.obs)[:3] - eef))
        return mine

    learner.reset()
    rec = record_episode(env, expert, a.init, perturb=drive)
    env.close()
    print(f"{a.suite} task {a.task} init {a.init}: success {rec['success']}, {len(log)} steps")
    print("step phase      expert action (xyz, rot xyz, grip)       learner action"
          "                            object - gripper (cm)")
    for t in range(0, len(log), a.every):
        ph, e, m, rel = log[t]
        print(f"{t:4d} {ph:10s} {np.array2string(e, precision=2, suppress_small=True):42s} "
              f"{np.array2string(m, precision=2, suppress_small=True):42s} {np.round(rel * 100, 1)}")


if __name__ == "__main__":
    main()
