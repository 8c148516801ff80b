"""Where does a local VLA go wrong? The learner drives one episode (no expert help), the
scripted expert labels every step it reaches, and every N-th step prints both actions, the
expert's phase and where the named object is relative to the gripper (SYNTHETIC tabletop).

    .venv/bin/python tools/diagnose_local_vla.py runs/local_vla2/ckpt_d2 --task 1 --init 0

docs/local_vla.md shows what this found (the learner does not turn the gripper to the grasp;
with ``--probe-gripper``: at the object, the learner keeps the fingers open because they are
open, a copycat of the gripper-opening input).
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
    p.add_argument("--replan-steps", type=int, default=None,
                   help="actions executed per chunk (default: the checkpoint's advice)")
    p.add_argument("--probe-gripper", action="store_true",
                   help="on steps where the expert closes and the learner does not, also show the "
                        "learner's gripper chunk with its inputs changed one at a time")
    a = p.parse_args()
    os.environ.setdefault("MUJOCO_GL", "egl")
    from signvla.policy.local_vla import LocalVLAPolicy
    from signvla.policy.wrappers import ChunkBroker
    from signvla.rollout.collect import Watch, record_episode
    from signvla.rollout.policies import make_policy
    from signvla.sim.envs import make_env
    from signvla.sim.tabletop import SimConfig, task_positions

    expert = Watch(make_policy("scripted"))
    learner = ChunkBroker(LocalVLAPolicy(a.checkpoint), a.replan_steps)
    env = make_env(a.suite, a.task, SimConfig(image_size=64, render=True))
    log = []
    stuck = []  # observations where the expert closes the gripper and the learner keeps it open

    def drive(label: np.ndarray) -> np.ndarray:
        mine = learner.act(expert.obs, expert.instruction)
        if label[6] > 0 > mine[6]:
            stuck.append(dict(expert.obs))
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
    if a.probe_gripper:
        probe_gripper(learner.policy, expert.instruction, stuck[::max(1, len(stuck) // 4)][:4])


def probe_gripper(policy, instruction: str, observations: list) -> None:
    """The learner's gripper commands over its chunk (-1 open, +1 close) at a stuck step, as
    is and with one input changed: which input keeps the fingers open?"""
    import torch

    from signvla.policy.lerobot import libero_state
    from signvla.policy.local_vla import obs_image
    from signvla.policy.local_vla.configuration import AGENT_KEY, WRIST_KEY

    size = policy.cfg.image_size
    print(f"\n{len(observations)} stuck steps probed (expert closes, learner keeps the gripper open)")
    for obs in observations:
        state = libero_state(obs).astype(np.float32)
        agent, wrist = obs_image(obs, AGENT_KEY, size), obs_image(obs, WRIST_KEY, size)
        closed, lower = state.copy(), state.copy()
        closed[6:8] = 0.0
        lower[2] -= 0.02
        cases = {"as is": (agent, state, wrist), "opening reads closed": (agent, closed, wrist),
                 "gripper 2 cm lower": (agent, lower, wrist),
                 "agent view black": (np.zeros_like(agent), state, wrist)}
        if policy.cfg.use_wrist:
            cases["wrist view black"] = (agent, state, np.zeros_like(wrist))
        print(f"gripper opening {np.round(state[6:8], 4)}, eef z {state[2]:.3f}")
        for name, (ag, st, wr) in cases.items():
            with torch.inference_mode():
                out = policy.model(torch.from_numpy(ag[None]), torch.from_numpy(st[None]),
                                   policy._text(instruction),
                                   torch.from_numpy(wr[None]) if policy.cfg.use_wrist else None)
            print(f"  {name:22s} {np.array2string(out[0, :, 6].numpy(), precision=2)}")


if __name__ == "__main__":
    main()
