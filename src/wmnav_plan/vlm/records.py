"""The record of one VLM call (prompt, reply, parse status, tokens, latency), kept as plain
data so that it serialises into the agent's per-step JSON line, and what the client needs of
the step record it appends to."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol


@dataclass
class VLMCall:
    task: str
    """The VLM task asked ("predict", "plan", "explore_action", ...)."""
    prompt: str
    """The rendered prompt text."""
    reply: str
    """The reply text ("" when no reply came)."""
    status: str
    """Parse status: "strict", "tolerant", "fallback", or "error" (no reply at all)."""
    tokens_in: int = 0
    """Prompt tokens the backend reported."""
    tokens_out: int = 0
    """Reply tokens the backend reported."""
    latency_s: float = 0.0
    """Wall time of the call, seconds."""
    error: str = ""
    """Why the parse fell back, or why no reply came ("" when parsed)."""


class CallLog(Protocol):
    """What VLMClient.ask needs of a step record: a list to append its calls to
    (policy.records.StepRecord has it)."""

    vlm_calls: list[VLMCall]
