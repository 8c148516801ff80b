"""LLM translator: glosses -> command through any OpenAI-compatible chat endpoint.

Works with llama.cpp's ``llama-server``, Ollama, vLLM and anything else that serves
``POST {base}/v1/chat/completions``. The model is shown the scene catalog (objects, tasks as
command JSON) and the glosses and must answer one JSON command object, or ``{"error": ...}``
when the glosses ask for no task. Its answer gets no special trust: it must parse into the same
closed :class:`~signvla.language.command.Command` catalog and pass the same scene validation as
the grammar (:func:`signvla.language.grammar.validate`), else it is rejected (``llm_invalid``).
Network failures (timeout, refused connection, HTTP error, a reply that is not a chat
completion) fall back to the grammar by default. Useful where signers use orders the grammar
does not accept (ASL topicalisation: ``BASKET, BUTTER PUT``); confirm mode (YES) stays the
safeguard against a valid but unintended reading.

Only the standard library is used (``urllib``); nothing from the network is unpickled.
"""

from __future__ import annotations

import json
import os
import socket
import urllib.error
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass
from urllib.parse import urlparse

from signvla.errors import SignVLAError
from signvla.language.command import (
    ACTIONS,
    DIRECTIONS,
    RELATIONS,
    Command,
    Incomplete,
    Rejection,
    Result,
    Translation,
)
from signvla.language.grammar import GrammarTranslator, lex, validate
from signvla.language.scenes import Scene, get_scene

FALLBACKS = ("grammar", "reject")
MAX_REPLY_BYTES = 1 << 20


@dataclass(frozen=True)
class LLMConfig:
    """Where the chat endpoint is and how to use it."""

    base_url: str  # server root, e.g. http://127.0.0.1:8080 (llama.cpp), :11434 (Ollama); "/v1" ok
    model: str = "default"  # model name the server expects (llama.cpp ignores it)
    timeout_s: float = 10.0  # per request; past it the fallback applies
    temperature: float = 0.0  # 0 = deterministic decoding where the server honours it
    max_tokens: int = 200  # an answer is one small JSON object
    api_key: str | None = None  # sent as "Authorization: Bearer"; default $SIGNVLA_LLM_API_KEY
    json_mode: bool = True  # ask for response_format {"type": "json_object"} (all three support it)
    on_error: str = "grammar"  # endpoint failed: "grammar" (translate by rules) or "reject"
    on_invalid: str = "reject"  # answer outside the catalog/scene: "reject" or "grammar"

    def __post_init__(self) -> None:
        u = urlparse(self.base_url)
        if u.scheme not in ("http", "https") or not u.netloc:
            raise ValueError(f"LLMConfig.base_url must be an http(s) URL such as "
                             f"http://127.0.0.1:8080, got {self.base_url!r}")
        if not (float(self.timeout_s) > 0):
            raise ValueError(f"LLMConfig.timeout_s must be > 0, got {self.timeout_s!r}")
        if not (0.0 <= float(self.temperature) <= 2.0):
            raise ValueError(f"LLMConfig.temperature must be in [0, 2], got {self.temperature!r}")
        if not isinstance(self.max_tokens, int) or self.max_tokens < 16:
            raise ValueError(f"LLMConfig.max_tokens must be an integer >= 16, got {self.max_tokens!r}")
        for name in ("on_error", "on_invalid"):
            if getattr(self, name) not in FALLBACKS:
                raise ValueError(f"LLMConfig.{name} {getattr(self, name)!r}; choose one of: "
                                 f"{', '.join(FALLBACKS)}")

    @property
    def endpoint(self) -> str:
        base = self.base_url.rstrip("/")
        if base.endswith("/v1"):
            base = base[:-3]
        return base + "/v1/chat/completions"


class LLMError(SignVLAError):
    """The endpoint failed (not the model's answer: that is judged separately). The translator
    turns it into a grammar fallback or a rejection; a caller of :meth:`LLMTranslator.chat`
    gets it as a :class:`~signvla.errors.SignVLAError`, which the CLI prints without a
    traceback."""


def system_prompt(scene: Scene) -> str:
    """The catalog the model must answer from."""
    tasks = [t for t in scene.signable_tasks]
    lines = [
        "You translate American Sign Language gloss sequences into ONE robot command.",
        "Glosses are sign names in capitals; single letters A-Z are fingerspelling (consecutive "
        "letters spell one word and may contain one recognition error).",
        "Answer with exactly one JSON object and nothing else:",
        '{"action": ..., "object": ..., "target": ..., "relation": ..., "direction": ...}',
        f"action is one of {list(ACTIONS)}; relation one of {list(RELATIONS)} or null; "
        f"direction one of {list(DIRECTIONS)} or null; object and target are object names "
        "from the list below (target null unless the action is pick_place or put).",
        'If the glosses do not clearly ask for one of the tasks, answer {"error": "<why>"}. '
        "Never guess.",
        f"Scene {scene.name!r} objects: " + ", ".join(scene.object_names) + ".",
    ]
    if scene.open_world:
        lines.append("Any command over these objects is allowed.")
    else:
        lines.append("Tasks (the only commands allowed):")
        lines += [f"- {json.dumps(t.command.to_dict())}  # {t.instruction}" for t in tasks]
    return "\n".join(lines)


def extract_json_object(text: str) -> dict:
    """The first JSON object in a model's reply (tolerates ```json fences and prose around)."""
    if not isinstance(text, str):
        raise ValueError(f"reply content is {type(text).__name__}, not text")
    start = text.find("{")
    if start < 0:
        raise ValueError(f"no JSON object in the reply {text[:80]!r}")
    dec = json.JSONDecoder()
    while start >= 0:
        try:
            obj, _ = dec.raw_decode(text[start:])
            if isinstance(obj, dict):
                return obj
        except json.JSONDecodeError:
            pass
        start = text.find("{", start + 1)
    raise ValueError(f"no parseable JSON object in the reply {text[:80]!r}")


class LLMTranslator:
    """Translator over an OpenAI-compatible endpoint, validated like the grammar."""

    name = "llm"

    def __init__(self, scene: Scene | str, config: LLMConfig) -> None:
        self.scene = get_scene(scene) if isinstance(scene, str) else scene
        self.config = config
        self.grammar = GrammarTranslator(self.scene)
        self._cache: dict[tuple[str, ...], Result] = {}
        self.calls = 0  # requests sent (for reports and tests)

    # -- transport
    def chat(self, messages: list[dict]) -> str:
        """One chat completion; the reply's text. Raises :class:`LLMError` on any failure."""
        cfg = self.config
        body = {"model": cfg.model, "messages": messages, "temperature": cfg.temperature,
                "max_tokens": cfg.max_tokens, "stream": False}
        if cfg.json_mode:
            body["response_format"] = {"type": "json_object"}
        headers = {"Content-Type": "application/json", "Accept": "application/json"}
        key = cfg.api_key or os.environ.get("SIGNVLA_LLM_API_KEY")
        if key:
            headers["Authorization"] = f"Bearer {key}"
        req = urllib.request.Request(cfg.endpoint, data=json.dumps(body).encode(),
                                     headers=headers, method="POST")
        self.calls += 1
        try:
            with urllib.request.urlopen(req, timeout=cfg.timeout_s) as resp:
                raw = resp.read(MAX_REPLY_BYTES + 1)
        except urllib.error.HTTPError as exc:
            detail = exc.read(300).decode("utf-8", "replace") if exc.fp else ""
            raise LLMError(f"{cfg.endpoint} answered HTTP {exc.code}: {detail.strip()[:200]}") from None
        except TimeoutError:
            raise LLMError(f"{cfg.endpoint} did not answer within {cfg.timeout_s:g} s") from None
        except (urllib.error.URLError, ConnectionError, OSError) as exc:
            reason = getattr(exc, "reason", exc)
            if isinstance(reason, (socket.timeout, TimeoutError)):
                raise LLMError(f"{cfg.endpoint} did not answer within {cfg.timeout_s:g} s") from None
            raise LLMError(f"cannot reach {cfg.endpoint}: {reason}") from None
        if len(raw) > MAX_REPLY_BYTES:
            raise LLMError(f"{cfg.endpoint} sent more than {MAX_REPLY_BYTES} bytes")
        try:
            env = json.loads(raw.decode("utf-8"))
            content = env["choices"][0]["message"]["content"]
        except Exception:
            raise LLMError(f"{cfg.endpoint} did not send a chat completion: "
                           f"{raw[:120].decode('utf-8', 'replace')!r}") from None
        if not isinstance(content, str):
            raise LLMError(f"{cfg.endpoint} sent non-text message content {content!r:.80}")
        return content

    # -- Translator protocol
    def translate(self, glosses: Sequence[str], final: bool = True) -> Result:
        g = tuple(str(x).strip().upper() for x in glosses)
        tokens, bad = lex(g)
        if bad is not None:  # unknown or control glosses never go to the model
            return Rejection(g, bad.reason, bad.code, self.scene.name)
        if not final:
            r = self.grammar.translate(g, final=False)
            if isinstance(r, Rejection) and r.code not in ("unknown_gloss", "control"):
                return Incomplete(g, "the end of the sequence (the LLM reads it whole)",
                                  self.scene.name)
            return r
        if not tokens:
            return self.grammar.translate(g, final=True)
        if g in self._cache:
            return self._cache[g]
        result = self._ask(g)
        self._cache[g] = result
        return result

    def _fallback(self, g: tuple[str, ...], why: str, code: str) -> Result:
        use_grammar = (self.config.on_error if code == "llm_error"
                       else self.config.on_invalid) == "grammar"
        if not use_grammar:
            return Rejection(g, why, code, self.scene.name)
        r = self.grammar.translate(g, final=True)
        if isinstance(r, Translation):
            return Translation(r.command, r.instruction, r.scene, r.task_id, r.glosses,
                               "grammar", (*r.notes, f"LLM not used: {why}"))
        if isinstance(r, Rejection):
            return Rejection(g, f"{r.reason} (LLM not used: {why})", r.code, r.scene,
                             r.candidates)
        return r

    def _ask(self, g: tuple[str, ...]) -> Result:
        messages = [{"role": "system", "content": system_prompt(self.scene)},
                    {"role": "user", "content": "Glosses: " + " ".join(g)}]
        try:
            content = self.chat(messages)
        except LLMError as exc:
            return self._fallback(g, str(exc), "llm_error")
        try:
            obj = extract_json_object(content)
        except ValueError as exc:
            return self._fallback(g, f"the LLM's answer is not a JSON command: {exc}",
                                  "llm_invalid")
        if "error" in obj and "action" not in obj:
            return self._fallback(g, f"the LLM found no command: {str(obj['error'])[:200]}",
                                  "llm_invalid")
        try:
            cmd = Command.from_dict(obj)
        except (ValueError, TypeError) as exc:
            return self._fallback(g, f"the LLM's answer is outside the command catalog: {exc}",
                                  "llm_invalid")
        res = validate(cmd, self.scene, g, (f"LLM {self.config.model} at "
                                            f"{self.config.base_url}",), source="llm")
        if isinstance(res, Rejection):
            return self._fallback(g, f"the LLM's command fails validation: {res.reason}",
                                  "llm_invalid")
        return res
