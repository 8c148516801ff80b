"""The ``signvla`` command line: one entry point, one subcommand per job.

Subcommands live in the package that owns them and are imported only when used, so
``signvla --help`` is instant and a missing extra only affects the commands that need it.
A subcommand module provides ``add_<name>_args(parser)`` and ``cmd_<name>(args) -> dict | None``
(dashes in the name become underscores). The returned dict is printed as one JSON object on
stdout with ``--json``; human output always goes to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import textwrap
from collections.abc import Sequence

from signvla import __version__
from signvla.argtypes import finite_float
from signvla.console import emit, info, set_quiet
from signvla.errors import InputError, SignVLAError

# name -> (module, one-line help). Order is the order of the pipeline.
COMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("signvla.app.cli", "Main job: a synthetic signer's video commands the robot end to end"),
    "doctor": ("signvla.doctor", "Report what is installed and working, and how to fix what is not"),
    "extract": ("signvla.data.extract", "Extract MediaPipe hand landmarks from videos, image folders or a webcam"),
    "pose": ("signvla.landmarks.cli", "Convert landmark files to and from pose-format .pose files"),
    "dataset": ("signvla.data.cli", "Turn ASL Citizen / WLASL / GISLR / a folder into a SignVLA dataset"),
    "synth": ("signvla.data.synth_cli", "Generate a synthetic-signer dataset (landmarks, optional video) or streams"),
    "train": ("signvla.recognition.cli", "Train a sign recognizer (attn-lstm or lstm) on a dataset"),
    "evaluate": ("signvla.recognition.cli", "Evaluate a recognizer: top-1/top-5, per-class table, confusion matrix"),
    "ablate": ("signvla.recognition.cli", "Train and evaluate LSTM vs Attn-LSTM side by side (paper Table I)"),
    "recipe": ("signvla.recognition.recipes", "Rebuild a shipped recognizer checkpoint (commands, alphabet, signs) from the synthetic signer"),
    "recognize": ("signvla.recognition.cli", "Recognize the sign in one clip (video or landmark file)"),
    "stream": ("signvla.app.stream_cli", "Live/streaming recognition with the stability buffer"),
    "translate": ("signvla.language.cli", "Turn a gloss sequence into a validated robot instruction"),
    "sim": ("signvla.rollout.cli", "LIBERO-style simulation: list suites, evaluate policies, collect demos"),
    "serve-policy": ("signvla.rollout.cli", "Serve a local policy over the GR00T, openpi or OpenVLA protocol"),
    "train-policy": ("signvla.rollout.cli", "Train the small local vision-language-action policy on demos"),
    "run": ("signvla.app.cli", "Live sign-to-robot runtime on a webcam or video"),
    "evaluate-e2e": ("signvla.app.cli", "Sign-conditioned evaluation: signer videos drive the full pipeline"),
    "serve": ("signvla.app.web.cli", "Web app: browser camera -> signs -> robot, with YES/NO/STOP"),
}


def _fn_name(prefix: str, name: str) -> str:
    return prefix + name.replace("-", "_")


def _load(name: str):
    module, _ = COMMANDS[name]
    mod = importlib.import_module(module)
    return getattr(mod, _fn_name("add_", name) + "_args"), getattr(mod, _fn_name("cmd_", name))


class UsageError(InputError):
    """An argparse mistake (unknown flag, bad choice, missing argument), raised instead of
    argparse's exit so :func:`main` reports it like every other user mistake: one line, exit
    2, and with ``--json`` one JSON object."""


class Parser(argparse.ArgumentParser):
    """argparse, but a mistake raises :class:`UsageError` (subparsers inherit the class), and
    every ``type=float`` flag is a :func:`finite_float`."""

    def error(self, message: str):  # type: ignore[override]
        raise UsageError(f"{message} (see '{self.prog} --help')")

    def add_argument(self, *args, **kwargs):
        if kwargs.get("type") is float:
            kwargs["type"] = finite_float
        return super().add_argument(*args, **kwargs)


# Flags that name where a command writes, by argparse dest; "meta" = a file when the flag's
# metavar is FILE or CKPT, else a folder (--out DIR, and the --out of synth, dataset, pose, ...).
_OUTPUT_FLAGS = {"out": "meta", "report": "dir", "record_probs": "file", "video": "dir",
                 "dir": "dir", "port_file": "file", "work": "dir"}


def _chosen_actions(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """The actions of the parser and of the subcommand the user chose (``sim eval``)."""
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            sub = a.choices.get(getattr(args, a.dest, None) or "")
            if sub is not None:
                yield from _chosen_actions(sub, args)
        else:
            yield a


# the outputs a run holds a lock on for its duration (signvla.files.output_lock)
_LOCKED_FLAGS = ("out", "dir", "work")


def _outputs(parser: argparse.ArgumentParser, args: argparse.Namespace):
    """(flag, path, "file" | "dir", dest) for every output flag the command was given."""
    for a in _chosen_actions(parser, args):
        kind = _OUTPUT_FLAGS.get(a.dest)
        value = getattr(args, a.dest, None)
        if kind is None or not a.option_strings or not isinstance(value, (str, os.PathLike)):
            continue
        if kind == "meta":
            kind = "file" if a.metavar in ("FILE", "CKPT") else "dir"
        yield a.option_strings[0], value, kind, a.dest


def check_outputs(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Every output flag of the command is checked before it runs (signvla.files
    .check_writable): a job must not train or roll out for minutes and then fail to save."""
    from signvla.files import check_writable

    for flag, value, kind, _ in _outputs(parser, args):
        check_writable(flag, value, kind)


def lock_outputs(parser: argparse.ArgumentParser, args: argparse.Namespace,
                 stack: contextlib.ExitStack) -> None:
    """Lock the command's main outputs for the run: a second run on them is refused."""
    from signvla.files import output_lock

    for flag, value, _kind, dest in _outputs(parser, args):
        if dest in _LOCKED_FLAGS:
            stack.enter_context(output_lock(value, flag))


_FIELD_FLAGS = {"base_url": "llm"}  # config fields whose flag has another name


def _flag_names(message: str, parser: argparse.ArgumentParser, args: argparse.Namespace) -> str:
    """A config's message names its field (``TrainConfig.epochs must be ...``); where the
    command has a flag for that field, the user reads the flag (``--epochs must be ...``)."""
    import re

    flags = {a.dest: a.option_strings[0] for a in _chosen_actions(parser, args)
             if a.option_strings and a.option_strings[0].startswith("--")}

    def sub(m: re.Match) -> str:
        flag = flags.get(m.group(2)) or flags.get(_FIELD_FLAGS.get(m.group(2), ""))
        return flag if flag is not None else m.group(0)

    return re.sub(r"\b([A-Z][A-Za-z]*(?:Config|Recipe))\.([a-z_]+)\b", sub, message)


def _config_mistake(exc: BaseException) -> str | None:
    """The message of a user mistake that a command found by building its configuration: a
    ``ValueError`` raised in a signvla dataclass's ``__post_init__`` (every config validates
    there, naming the field and the bad value) or a registry's ``KeyError`` that lists the
    choices. Anything else is a bug and keeps its traceback."""
    if isinstance(exc, KeyError) and "choose one of" in str(exc):
        return str(exc.args[0]) if exc.args else str(exc)
    if not isinstance(exc, ValueError):
        return None
    frames = []
    tb = exc.__traceback__
    while tb is not None:
        frames.append(tb.tb_frame)
        tb = tb.tb_next

    def ours(f) -> bool:
        return f.f_globals.get("__name__", "").startswith("signvla.")

    # raised in signvla code, inside a signvla config's __post_init__ (or a check it calls)
    if frames and ours(frames[-1]) and any(
            f.f_code.co_name == "__post_init__" and ours(f) for f in frames):
        return str(exc)
    return None


def _top_parser() -> argparse.ArgumentParser:
    width = max(len(n) for n in COMMANDS)
    listing = "\n".join(f"  {n:<{width}}  {h}" for n, (_, h) in COMMANDS.items())
    p = argparse.ArgumentParser(
        prog="signvla",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="SignVLA: command robot manipulation policies in sign language.",
        epilog=f"commands:\n{listing}\n\nRun 'signvla COMMAND --help' for a command's options.",
        usage="signvla [-h] [--version] COMMAND [options]",
    )
    p.add_argument("--version", action="version", version=f"signvla {__version__}")
    return p


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true",
                   help="print one machine-readable JSON object on stdout (human output goes to stderr)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars or status lines")


def command_parser(name: str) -> argparse.ArgumentParser:
    """The full parser of ``signvla NAME`` (for :func:`main` and :func:`flag_table`)."""
    add_args, _ = _load(name)
    parser = Parser(prog=f"signvla {name}", description=COMMANDS[name][1])
    _add_common(parser)
    add_args(parser)
    return parser


def _fail(name: str, message: str, as_json: bool, code: int) -> int:
    """A user mistake: one line on stderr, and the JSON object when ``--json`` was asked for."""
    print(f"signvla {name}: error: {message}", file=sys.stderr)
    if as_json:
        emit({"ok": False, "error": message})
    return code


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    wants_json = "--json" in argv
    top = _top_parser()
    if not argv or argv[0] in ("-h", "--help"):
        top.print_help()
        return 0
    if argv[0] == "--flag-table":
        sys.stdout.write(flag_table())
        return 0
    if argv[0] == "--version":
        top.parse_args(argv)
        return 0
    name = argv[0]
    if name not in COMMANDS:
        msg = f"unknown command {name!r}; choose one of: {', '.join(COMMANDS)}"
        print(f"signvla: error: {msg}", file=sys.stderr)
        if wants_json:
            emit({"ok": False, "error": msg})
        return 2
    try:
        _, run = _load(name)
        parser = command_parser(name)
    except (ImportError, AttributeError) as exc:
        return _fail(name, f"not available: {exc}", wants_json, 3)
    try:
        args = parser.parse_args(argv[1:])
        check_outputs(parser, args)
    except (UsageError, InputError) as exc:
        return _fail(name, str(exc), wants_json, 2)
    set_quiet(getattr(args, "quiet", False))
    if getattr(args, "json", False):
        os.environ.setdefault("SIGNVLA_NO_PROGRESS", "0")
    try:
        with contextlib.ExitStack() as locks:
            lock_outputs(parser, args, locks)
            result = run(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except UsageError as exc:  # a sub-parser's own check after parsing
        return _fail(name, str(exc), args.json, 2)
    except SignVLAError as exc:
        # one line says what went wrong; what follows it (a policy server's own traceback)
        # is detail, indented below it, and in full in the JSON "error"
        text = _flag_names(str(exc), parser, args)
        first, _, detail = text.partition("\n")
        print(f"signvla {name}: error: {first}", file=sys.stderr)
        if detail.strip():
            info(textwrap.indent(detail.rstrip(), "    "))
        if args.json:
            emit({"ok": False, "error": text})
        return 1
    except (ValueError, KeyError) as exc:
        message = _config_mistake(exc)
        if message is None:
            raise
        return _fail(name, _flag_names(message, parser, args), args.json, 2)
    code = 0
    if isinstance(result, dict):
        code = int(result.pop("_exit_code", 0))
        if args.json:
            # every command's object says whether it succeeded, first (some did not say it)
            emit({"ok": result.pop("ok", code == 0), **result})
    return code


def _flag_rows(prog: str, parser: argparse.ArgumentParser) -> list[tuple[str, str, str, str]]:
    rows: list[tuple[str, str, str, str]] = []
    subs: list[tuple[str, argparse.ArgumentParser]] = []
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            subs.extend(a.choices.items())
            continue
        if isinstance(a, argparse._HelpAction) or a.dest in ("json", "quiet"):
            continue
        if a.option_strings:
            name = ", ".join(f"`{o}`" for o in a.option_strings)
            if a.nargs != 0 and not isinstance(a, argparse.BooleanOptionalAction):
                name += f" {a.metavar or a.dest.upper()}"
        else:
            name = f"`{a.metavar or a.dest}`"
        if not a.option_strings:
            default = "" if a.nargs in ("?", "*") else "required"
        elif a.required:
            default = "required"
        elif a.default is None or a.default is False or a.default is argparse.SUPPRESS:
            default = ""
        else:
            d = a.default
            if isinstance(d, (list, tuple)):  # as it is typed: nargs lists are space-separated
                d = (" " if a.nargs in ("+", "*") else ",").join(map(str, d))
            default = f"`{d}`"
        if isinstance(a.metavar, tuple):
            name = name.replace(str(a.metavar), " ".join(a.metavar))
        text = (a.help or "").replace("%(default)s", str(a.default)).replace("|", "\\|")
        if a.choices and not isinstance(a, argparse._SubParsersAction) and "choose" not in text:
            text += f" (choices: {', '.join(map(str, a.choices))})"
        rows.append((prog, name.replace("|", "\\|"), default, " ".join(text.split())))
    for sub_name, sp in subs:
        rows.extend(_flag_rows(f"{prog} {sub_name}", sp))
    return rows


def flag_table() -> str:
    """docs/cli.md: every command's flags in one table, made from the parsers themselves, so
    the document cannot drift from the code (tests/test_cli_errors.py compares them). Regenerate
    with ``python -m signvla.cli --flag-table > docs/cli.md``."""
    lines = [
        "# Command-line flags",
        "",
        "Generated from the argparse parsers by `signvla.cli.flag_table()` (regenerate with",
        "`python -m signvla.cli --flag-table > docs/cli.md`; a test checks that it is current).",
        "",
        "Every command also takes `--json` (one JSON object on stdout; every failure is",
        '`{"ok": false, "error": ...}` and a non-zero exit; `stream --json` also writes one',
        "JSON line per commit as it happens, before that object) and `-q`/`--quiet`.",
        "",
        "What the flags mean in every command that has them:",
        "",
        "- `--checkpoint`: a recognizer checkpoint file or an embedded name; the default is",
        "  `signs` everywhere (the live model: command signs + A-Z + IDLE).",
        "- `--out`: a **folder** for commands that write several files (demo, extract, sim eval,",
        "  sim collect, evaluate-e2e, dataset, synth, ablate, train-policy) and a **file** for",
        "  commands that write one (train: the .pt checkpoint; stream and run: the MP4; sim",
        "  render: the PNG). A file flag given a folder, or a folder flag given a file, is",
        "  refused with a message that says which one it wants.",
        "- `--tasks`: comma-separated task ids and ranges (`0,2,5-7`); default all tasks.",
        "- `--token`: the shared secret of a server (`serve`, `serve-policy`; `--api-token` is",
        "  kept as an alias).",
        "- `--policy`: a policy name (`signvla sim eval --help` lists them).",
        "",
        "| command | flag | default | meaning |",
        "|---|---|---|---|",
    ]
    for name in COMMANDS:
        try:
            parser = command_parser(name)
        except (ImportError, AttributeError) as exc:  # a missing extra: say so, do not fail
            lines.append(f"| {name} | | | (not available here: {exc}) |")
            continue
        for prog, flag, default, text in _flag_rows(name, parser):
            lines.append(f"| {prog} | {flag} | {default} | {text} |")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    raise SystemExit(main())
