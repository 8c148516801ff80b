#!/usr/bin/env python
"""Does a local VLA know which way to turn the gripper? Offline, on the frames of demo folders
(SYNTHETIC tabletop, scripted-expert labels): how often the checkpoint's yaw action has the sign
of the expert's where the expert's is saturated, and, for `aux_rotation` models, how well the
auxiliary head tracks the rotation to the expert's grasp. Compare training layouts with
held-out ones (collect expert demos of init states 0..9 for this only; never train on them):

    ./run sim collect --out runs/probe_held --first 0 --last 9 --tasks 1,6 --image-size 64
    .venv/bin/python tools/probe_local_vla_rotation.py runs/probe_held runs/local_vla2/ckpt_d2 ...

docs/local_vla.md (session 5) has what this found: the turn was memorised per training layout.
"""

from __future__ import annotations

import argparse

import numpy as np


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("demos", help="a LeRobot demo folder (collect writes them)")
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--episodes", type=int, default=60, help="first N episodes of the folder")
    a = p.parse_args()
    import torch

    from signvla.policy.local_vla import encode_text, load_demos, load_model
    from signvla.sim.expert_labels import grasp_rotation_targets

    torch.set_num_threads(1)
    data = load_demos([a.demos], 64, True, max_episodes=a.episodes, grasp_rotation=grasp_rotation_targets)
    yaw = data.actions[:, 5]
    sat = np.abs(yaw) > 0.5
    print(f"{a.demos}: {len(data)} frames, {sat.mean():.1%} with a saturated expert yaw (|yaw| > 0.5)")
    for ck in a.checkpoints:
        model, meta = load_model(ck)
        cfg = meta["config"]
        if cfg["image_size"] != 64 or not cfg["use_wrist"]:
            raise SystemExit(f"{ck}: this probe reads 64 px agent + wrist models only")
        toks = np.stack([encode_text(s, meta["vocab"], cfg["max_tokens"]) for s in data.instructions])
        first, auxs = [], []
        with torch.inference_mode():
            for i in range(0, len(data), 256):
                sl = slice(i, i + 256)
                chunk, aux = model(torch.from_numpy(data.agent[sl]), torch.from_numpy(data.states[sl]),
                                   torch.from_numpy(toks[data.text_ids[sl]]),
                                   torch.from_numpy(data.wrist[sl]), return_aux=True)
                first.append(chunk[:, 0].numpy())
                if aux is not None:
                    auxs.append(aux.numpy())
        py = np.concatenate(first)[:, 5]
        line = (f"{ck}: yaw sign right {np.mean(np.sign(py[sat]) == np.sign(yaw[sat])):.1%} where saturated, "
                f"L1 there {np.abs(py[sat] - yaw[sat]).mean():.3f}; |yaw| elsewhere {np.abs(py[~sat]).mean():.3f}")
        if auxs and auxs[0].shape[1] == 9:
            aux = np.concatenate(auxs)
            known = ~np.isnan(data.grasp_rotation[:, 2])
            r = np.corrcoef(aux[known, 8], data.grasp_rotation[known, 2])[0, 1]
            line += f"; aux grasp-yaw correlation {r:.3f}"
        print(line)


if __name__ == "__main__":
    main()
