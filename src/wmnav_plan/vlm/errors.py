"""Errors of VLM backends (typed, never strings returned)."""


class VLMError(RuntimeError):
    """No reply could be had from a VLM (after the backend's own retries)."""


class VLMUnreadableRequest(VLMError):
    """The VLM cannot read the request (the offline VLM: an unknown task, no goal line, no
    mosaic layout, no semantic image); the client counts it as that call's fallback."""
