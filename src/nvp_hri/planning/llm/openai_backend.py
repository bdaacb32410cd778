"""The "openai" planner: the official ``openai`` SDK against any OpenAI-compatible server (OpenAI,
vLLM, Ollama, llama.cpp's or llama-cpp-python's server).

The API key is read from the ``OPENAI_API_KEY`` environment variable only, and never logged or put
in an error message. A server on another base URL that needs no key gets a placeholder.

Constrained output: ``response_format`` = ``json_schema`` (strict) with the reply's schema. With
``response_format="auto"`` a server that refuses that (HTTP 400/422) is asked once more with the
llama.cpp form (``json_object`` + ``schema``) and then with plain ``json_object``; the first form
it accepts is kept. Whatever the server promises, the reply is validated independently.
"""

from __future__ import annotations

import os

from ...errors import ConfigError, DependencyMissing, PlanningError, ReplyRejected
from ...safety.crosscheck import CrossCheckConfig
from ..base import PlannerConfig
from .planner import LLMConfig, LLMPlanner

FORMATS = ("auto", "json_schema", "json_object_schema", "json_object", "none")
_NO_KEY = "not-needed"  # sent to keyless local servers; not a credential


class OpenAIPlanner(LLMPlanner):
    name = "openai"

    def __init__(self, config: PlannerConfig | None = None, check: CrossCheckConfig | None = None,
                 base_url: str | None = None, model: str | None = None, response_format: str = "auto",
                 llm: LLMConfig | None = None):
        if response_format not in FORMATS:
            raise ConfigError(f"response_format {response_format!r}; one of {', '.join(FORMATS)}")
        if not model:
            raise ConfigError("the openai planner needs a model name: pass --llm-model (e.g. gpt-4-turbo)")
        try:
            import openai
        except ImportError:
            raise DependencyMissing("the openai planner needs the openai SDK: pip install 'nvp-hri[llm]'") from None
        key = os.environ.get("OPENAI_API_KEY")
        if not key:
            if base_url is None:
                raise ConfigError("the openai planner needs OPENAI_API_KEY in the environment "
                                  "(or --llm-base-url for a server that needs no key)")
            key = _NO_KEY
        super().__init__(config, check, llm)
        self._openai = openai
        self.base_url = base_url
        self.model = model
        self._formats = ["json_schema", "json_object_schema", "json_object", "none"] \
            if response_format == "auto" else [response_format]
        self._client = openai.OpenAI(api_key=key, base_url=base_url, timeout=self.llm.timeout_s, max_retries=0)
        self._secret = key

    def __repr__(self) -> str:
        return f"OpenAIPlanner(base_url={self.base_url!r}, model={self.model!r})"

    @property
    def response_format(self) -> str:
        """The constrained-output form in use (the first one the server accepted)."""
        return self._formats[0]

    def _format(self, kind: str, schema: dict) -> dict | None:
        if kind == "json_schema":
            return {"type": "json_schema", "json_schema": {"name": "robot_plan", "strict": True, "schema": schema}}
        if kind == "json_object_schema":
            return {"type": "json_object", "schema": schema}
        if kind == "json_object":
            return {"type": "json_object"}
        return None

    def scrub(self, text):
        if not isinstance(text, str) or not self._secret or self._secret == _NO_KEY:
            return text
        return text.replace(self._secret, "***")

    _scrub = scrub

    def _complete(self, messages: list[dict], schema: dict) -> str | None:
        oa = self._openai
        while True:
            kind = self._formats[0]
            kwargs = {"model": self.model, "messages": messages, "temperature": self.llm.temperature,
                      "max_tokens": self.llm.max_tokens, "seed": self.llm.seed}
            fmt = self._format(kind, schema)
            if fmt is not None:
                kwargs["response_format"] = fmt
            try:
                response = self._client.chat.completions.create(**kwargs)
                break
            except oa.APITimeoutError:
                raise ReplyRejected(f"no reply within {self.llm.timeout_s:g} s") from None
            except oa.AuthenticationError:
                raise PlanningError("the server refused the API key (check OPENAI_API_KEY)") from None
            except oa.PermissionDeniedError:
                raise PlanningError("the server denied access to this model with this API key") from None
            except oa.NotFoundError:
                raise PlanningError(f"the server has no model {self.model!r} (or no chat endpoint at "
                                    f"{self.base_url or 'the OpenAI API'})") from None
            except oa.APIConnectionError:
                raise PlanningError(f"cannot reach the LLM server at {self.base_url or 'the OpenAI API'}") from None
            except (ValueError, oa.APIResponseValidationError) as exc:  # a 200 whose body is not the API's JSON
                raise ReplyRejected(f"the server's reply is not a chat completion ({type(exc).__name__})") from None
            except oa.APIStatusError as exc:
                text = str(getattr(exc, "message", "") or "").lower()
                about_format = exc.status_code == 422 or any(w in text for w in ("response_format", "json_schema"))
                # llama-cpp-python's server answers a request it cannot validate with HTTP 500.
                if exc.status_code in (400, 422, 500) and about_format and len(self._formats) > 1:
                    self._formats.pop(0)  # the server does not take this response_format: try the next form
                    continue
                if exc.status_code == 429 or exc.status_code >= 500:
                    raise ReplyRejected(f"the server answered HTTP {exc.status_code}: {self._scrub(text)[:200]}") from None
                raise PlanningError(f"the server answered HTTP {exc.status_code}: "
                                    f"{self._scrub(str(exc.message))[:300]}") from None
        choices = getattr(response, "choices", None)
        if not isinstance(choices, list):  # e.g. a 200 with a text/plain body: the SDK hands back a str
            raise ReplyRejected(f"the server's reply is not a chat completion (a {type(response).__name__})")
        if not choices:
            raise ReplyRejected("empty reply: the server returned no choices")
        choice = response.choices[0]
        message = choice.message
        refusal = getattr(message, "refusal", None)
        if refusal:
            raise ReplyRejected(f"the model refused: {self._scrub(str(refusal))[:200]}")
        return message.content  # a reply cut at max_tokens is kept: parsing it says where it was cut
