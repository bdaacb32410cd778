"""The LLM planner: prompt → constrained reply → independent validation, and the feedback turn.

A backend only has to answer ``_complete(messages, schema) -> text`` within ``timeout_s``; this
class owns the prompt, the conversation for the request being planned, the parsing and the record
of every call. :func:`nvp_hri.planning.plan_and_check` drives the loop: a reply rejected here
(:class:`ReplyRejected`) or a plan the cross-check refused comes back as ``feedback`` and is sent
to the model with its reasons; the budget of attempts is that loop's.
"""

from __future__ import annotations

import json
import time
from abc import abstractmethod
from dataclasses import dataclass, field

from ...actions import MAX_STEPS, Plan
from ...errors import ConfigError, PlanningError, ReplyRejected
from ...safety.crosscheck import CrossCheckConfig, Verdict
from ..base import Planner, PlannerConfig, PlanRequest
from .prompt import PromptBuilder, feedback_message
from .reply import parse_reply, reply_schema

_ECHO_CHARS = 4000  # how much of a rejected reply goes back into the conversation


@dataclass(frozen=True)
class LLMConfig:
    """Decoding settings shared by the LLM backends.

    timeout_s: wall-clock limit of one model call (s). max_tokens: reply length limit.
    max_steps: most steps a plan may have (≤ the language's MAX_STEPS). examples: worked example
    tasks in the prompt. temperature 0 decodes greedily (repeatable for a local model).
    """

    timeout_s: float = 60.0
    max_tokens: int = 1200
    temperature: float = 0.0
    max_steps: int = 24
    examples: int = 2
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.timeout_s > 0:
            raise ConfigError("LLMConfig.timeout_s must be > 0 s")
        if not 64 <= self.max_tokens <= 32768:
            raise ConfigError("LLMConfig.max_tokens must be within 64..32768")
        if not 1 <= self.max_steps <= MAX_STEPS:
            raise ConfigError(f"LLMConfig.max_steps must be within 1..{MAX_STEPS}")
        if not 0 <= self.examples <= 2:
            raise ConfigError("LLMConfig.examples must be 0, 1 or 2")
        if not 0 <= self.temperature <= 2:
            raise ConfigError("LLMConfig.temperature must be within 0..2")


@dataclass
class Call:
    """One model call: wall time (s), whether its reply parsed into a plan, and why not."""

    seconds: float
    ok: bool
    error: str | None = None
    reply_chars: int = 0


@dataclass
class _Conversation:
    request: PlanRequest
    messages: list[dict]
    last_reply: str | None = None
    calls: int = 0
    history: list = field(default_factory=list)


class LLMPlanner(Planner):
    """Base of the model-backed planners ("openai", "local")."""

    name = "llm"

    def __init__(self, config: PlannerConfig | None = None, check: CrossCheckConfig | None = None,
                 llm: LLMConfig | None = None):
        self.config = config or PlannerConfig()
        self.check = check or CrossCheckConfig()
        self.llm = llm or LLMConfig()
        self.prompt = PromptBuilder(self.config, self.check, self.llm.examples, self.llm.max_steps)
        self.calls: list[Call] = []
        self._conv: _Conversation | None = None

    def messages_for(self, request: PlanRequest, feedback: list[Verdict]) -> list[dict]:
        """The conversation to send: a new one on the first try; after a failure the last reply and
        the reasons it failed (earlier failures are summarised, so the context stays bounded)."""
        conv = self._conv
        if not feedback or conv is None or conv.request is not request:
            self._conv = _Conversation(request, self.prompt.messages(request))
            return list(self._conv.messages)
        reply = conv.last_reply if conv.last_reply else "(no reply)"
        if len(reply) > _ECHO_CHARS:
            reply = reply[:_ECHO_CHARS] + " …(cut)"
        return conv.messages + [{"role": "assistant", "content": reply},
                                {"role": "user", "content": feedback_message(feedback[-1], request, feedback[:-1])}]

    def plan(self, request: PlanRequest, feedback: list[Verdict]) -> Plan:
        if not request.intent.complete:
            raise PlanningError(f"the intent is incomplete: {'; '.join(request.intent.missing) or 'not finished'}")
        messages = self.messages_for(request, feedback)
        schema = reply_schema([o.index for o in request.scene.objects], self.llm.max_steps)
        t0 = time.perf_counter()
        text: str | None = None
        try:
            # The reply is scrubbed before anything reads it: a server that echoes the API key (in a
            # field, an action name, a refusal) cannot put it into a message, a record or a plan.
            text = self.scrub(self._complete(messages, schema))
            plan = parse_reply(text, request, self.name, self.config, self.check, self.llm.max_steps)
        except ReplyRejected as exc:
            self._record(t0, False, self.scrub(str(exc)), text)
            raise ReplyRejected(self.scrub(str(exc))) from None
        except PlanningError as exc:
            self._record(t0, False, self.scrub(str(exc)), text)
            raise type(exc)(self.scrub(str(exc))) from None
        self._record(t0, True, None, text)
        return plan

    def scrub(self, text):
        """``text`` with this backend's secrets masked (the openai backend's API key); None stays None."""
        return text

    def _record(self, t0: float, ok: bool, error: str | None, text: str | None) -> None:
        self.calls.append(Call(time.perf_counter() - t0, ok, error, len(text) if isinstance(text, str) else 0))
        if self._conv is not None:
            self._conv.last_reply = text if isinstance(text, str) else None
            self._conv.calls += 1

    @abstractmethod
    def _complete(self, messages: list[dict], schema: dict) -> str | None:
        """Send ``messages`` and return the reply's text. Raise ReplyRejected when this reply failed
        but another try may not (no reply in time, a refusal); PlanningError when no try can work
        (server unreachable, credentials refused, model missing)."""


def dumps_messages(messages: list[dict]) -> str:
    """The conversation as text, for records and debugging (it carries no credentials)."""
    return json.dumps(messages, indent=1, ensure_ascii=False)
