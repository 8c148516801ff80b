"""``signvla translate GLOSS... [--scene NAME] [--llm URL]``: glosses -> validated instruction."""

from __future__ import annotations

import argparse

from signvla.console import info
from signvla.errors import InputError


def add_translate_args(p: argparse.ArgumentParser) -> None:
    from signvla.language.scenes import SCENES

    p.add_argument("glosses", nargs="*", metavar="GLOSS",
                   help="glosses in signing order, e.g. PICK BUTTER PUT IN BASKET; letters A-Z "
                        "are fingerspelling (commas and one quoted string also work)")
    p.add_argument("--scene", default="object",
                   help=f"scene catalog to validate against (default: object; one of: "
                        f"{', '.join(SCENES)})")
    p.add_argument("--list-scenes", action="store_true",
                   help="print every scene's objects and tasks (with the signs for each) and exit")
    p.add_argument("--partial", action="store_true",
                   help="read the glosses as a live session would (the sequence may still grow)")
    p.add_argument("--llm", metavar="URL", default=None,
                   help="translate with an OpenAI-compatible chat endpoint at URL "
                        "(llama.cpp, Ollama, vLLM), validated like the grammar")
    p.add_argument("--llm-model", default="default", help="model name for --llm (default: default)")
    p.add_argument("--llm-timeout", type=float, default=10.0,
                   help="seconds to wait for --llm before falling back (default: 10)")
    p.add_argument("--no-fallback", action="store_true",
                   help="with --llm: reject instead of using the grammar when the endpoint fails")


def _split(glosses: list[str]) -> list[str]:
    out: list[str] = []
    for g in glosses:
        out.extend(x for x in g.replace(",", " ").split() if x)
    return out


def cmd_translate(args: argparse.Namespace) -> dict:
    from signvla.language.grammar import GrammarTranslator
    from signvla.language.scenes import SCENES, get_scene

    if args.llm is None and (args.no_fallback or args.llm_timeout != 10.0):
        raise InputError(f"{'--no-fallback' if args.no_fallback else '--llm-timeout'} applies "
                         f"with --llm URL (the grammar alone has no endpoint to wait for)")
    if args.list_scenes:
        from signvla.language.grammar import task_glosses

        scenes = []
        for s in SCENES.values():
            info(f"{s.name}: {s.description}")
            d = s.to_dict()
            for t, td in zip(s.tasks, d["tasks"], strict=True):
                signs = None if t.unsignable else " ".join(task_glosses(s.name, t.task_id))
                td["signs"] = signs
                how = f"signs: {signs}" if signs else f"(cannot be signed: {t.unsignable})"
                info(f"  {t.task_id}: {t.instruction}  {how}")
            scenes.append(d)
        return {"ok": True, "scenes": scenes}
    try:
        scene = get_scene(args.scene)
    except KeyError as exc:
        raise InputError(exc.args[0]) from None
    glosses = _split(args.glosses)
    if not glosses:
        raise InputError("give the glosses to translate, e.g. "
                         "'signvla translate PICK BUTTER PUT IN BASKET' (or --list-scenes)")
    if args.llm:
        from signvla.language.llm import LLMConfig, LLMTranslator

        try:
            cfg = LLMConfig(base_url=args.llm, model=args.llm_model, timeout_s=args.llm_timeout,
                            on_error="reject" if args.no_fallback else "grammar")
        except ValueError as exc:
            raise InputError(str(exc)) from None
        translator = LLMTranslator(scene, cfg)
    else:
        translator = GrammarTranslator(scene)
    result = translator.translate(glosses, final=not args.partial)
    d = result.to_dict()
    if d["status"] == "command":
        info(f"{' '.join(glosses)}  ->  {d['instruction']!r}  (scene {scene.name}, task "
             f"{d['task_id']}, via {d['source']})")
        for n in d["notes"]:
            info(f"  note: {n}")
    elif d["status"] == "incomplete":
        info(f"incomplete: after {' '.join(glosses)} expecting {d['expecting']}")
    else:
        info(f"rejected ({d['code']}): {d['reason']}")
    d["_exit_code"] = 0 if d["status"] == "command" else 1
    return d
