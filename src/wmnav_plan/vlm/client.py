"""The agents' one door to a VLM: render a prompt template, call the backend, parse the reply,
log the call in the step record and count parse outcomes. A backend failure (VLMError)
becomes the task's counted fallback; the episode goes on."""

from __future__ import annotations

import logging
import time

from wmnav_plan.interfaces import VLM, VLMImage, VLMRequest

from .errors import VLMError
from .parsing import ParseStats, ParseValue, fallback_value, parse_reply
from .prompts import render, reply_schema
from .records import CallLog, VLMCall

log = logging.getLogger(__name__)


class VLMClient:
    def __init__(self, backend: VLM, max_tokens: int = 500, temperature: float = 0.0) -> None:
        self.backend = backend
        self.max_tokens = max_tokens
        self.temperature = temperature
        self.stats = ParseStats()
        """Parse outcomes of every call so far (task -> status -> count)."""
        self.errors = 0
        """Calls that got no reply at all (VLMError)."""

    def ask(self, rec: CallLog, task: str, template: str, images: list[VLMImage],
            n_markers: int | None = None, **fields) -> ParseValue:
        """Render `template` with `fields`, ask `task`, return the parsed (or fallback) value;
        the call is appended to rec.vlm_calls."""
        if n_markers is not None and "n_markers" in _fields_of(template):
            fields["n_markers"] = n_markers
        prompt = render(template, **fields)
        req = VLMRequest(task, prompt, images, reply_schema(task, n_markers=n_markers),
                         self.max_tokens, self.temperature)
        t0 = time.perf_counter()
        try:
            reply = self.backend.complete(req)
        except VLMError as e:
            self.errors += 1
            self.stats.record(task, "fallback")
            log.warning("%s: no reply from %s (%s); using the fallback", task, self.backend.name, e)
            rec.vlm_calls.append(VLMCall(task, prompt, "", "error", latency_s=time.perf_counter() - t0,
                                         error=str(e)))
            return fallback_value(task)
        out = parse_reply(task, reply.text, n_markers=n_markers, stats=self.stats)
        rec.vlm_calls.append(VLMCall(task, prompt, reply.text, out.status, reply.tokens_in, reply.tokens_out,
                                     reply.latency_s, out.error))
        return out.value


def _fields_of(template: str) -> set[str]:
    from .prompts import template_fields

    return template_fields(template)
