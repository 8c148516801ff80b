"""A small local vision-language-action policy, trained on CPU from expert demos.

A ~0.5 M-parameter network reading the agent-view (and optionally wrist) camera at 64 px, in the
orientation LIBERO clients send (the simulator array rotated 180 degrees, as the LeRobot demos
store it), the 8-d LIBERO state and the instruction, predicting an (H, 7) action chunk in
LIBERO's convention. Trained by behaviour cloning on the scripted expert's demonstrations (an
L1 loss on the whole chunk). It is not GR00T or pi0: no pretraining, no large corpus, no GPU
(docs/local_vla.md compares them).

Laid out like a LeRobot policy:

* :mod:`.configuration`: :class:`LocalVLAConfig` and the named :data:`PRESETS`;
* :mod:`.processor`: text tokens and camera images as the network reads them;
* :mod:`.modeling`: the network and the checkpoint folder (save, resolve, load);
* :mod:`.data`: LeRobot demo folders -> :class:`DemoSet` (simulator labels come in as hooks);
* :mod:`.train`: seeded, resumable behaviour cloning;
* :mod:`.policy`: :class:`LocalVLAPolicy`, the ``local:PATH`` policy;
* :mod:`.cli`: ``signvla train-policy``'s options and run.

Demo collection (DART noise, DAgger with a learner) is ``signvla sim collect``, in the rollout
layer, since it joins a policy and a simulator.
"""

from signvla.policy.local_vla.configuration import PRESETS, LocalVLAConfig, get_preset
from signvla.policy.local_vla.data import DemoSet, load_demos
from signvla.policy.local_vla.modeling import build_model, load_model, read_meta, resolve_checkpoint
from signvla.policy.local_vla.policy import LocalVLAPolicy
from signvla.policy.local_vla.processor import build_vocab, encode_text, obs_image, tokenize
from signvla.policy.local_vla.train import train

__all__ = ["PRESETS", "DemoSet", "LocalVLAConfig", "LocalVLAPolicy", "build_model", "build_vocab",
           "encode_text", "get_preset", "load_demos", "load_model", "obs_image", "read_meta",
           "resolve_checkpoint", "tokenize", "train"]
