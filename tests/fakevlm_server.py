"""A fake VLM server on 127.0.0.1 for the backend tests. It speaks OpenAI chat completions
(POST /v1/chat/completions) and Gemini's REST shape (POST /v1beta/models/<m>:generateContent),
checks every request (key header, JSON body, model, temperature, token limit, every image a
decodable JPEG, the image count the prompt announces, the reply schema), answers each task
with simple valid JSON read from the prompt alone, and injects faults on request.

Faults (FAULTS), applied to requests by arrival index (`schedule`) or to the next requests
(`fail_next`): see `_apply_fault`. Bounded: it answers at most `max_requests` requests (then
503 and a recorded problem) and a slow reply sleeps `slow_s`.
"""

from __future__ import annotations

import base64
import email.utils
import http.server
import json
import math
import re
import socket
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from wmnav_plan.vlm.prompts import REPLY_SCHEMAS

FAULTS = ("slow", "trickle", "429", "429_date", "429_info", "408", "409", "500", "503", "malformed", "truncated",
          "drop", "prose", "echo_key")
PROSE = "I think the robot should head towards the open door on the left, it looks promising."
_ANGLES = (30, 90, 150, 210, 270, 330)
PREDICT_SCORES = (6, 8, 3, 2, 4, 5)
"""The scores the fake world model gives the six directions (90 degrees wins)."""


@dataclass
class Seen:
    """One request as the server received it."""

    index: int
    protocol: str
    """"openai" or "gemini"."""
    path: str
    headers: dict[str, str]
    body: dict[str, Any] | None
    task: str = ""
    prompt: str = ""
    images: list[np.ndarray] = field(default_factory=list)
    """The decoded JPEGs (RGB), in the order sent."""
    schema: dict | None = None
    """The structured-output schema sent with the request (None = none)."""
    fault: str = ""
    problems: list[str] = field(default_factory=list)


def task_of(prompt: str) -> str:
    """The reply task a prompt asks for, from the template's wording."""
    if re.search(r"^Layout: \d+x\d+ mosaic", prompt, re.M):
        return "predict"
    if "goal_flag" in prompt:
        return "plan"
    if 'Action 0 means "turn around"' in prompt:
        return "explore_action"
    if "the goal is not really there" in prompt:
        return "goal_action"
    if "should stop here" in prompt:
        return "stop"
    return ""


def expected_images(prompt: str) -> int:
    return 2 if "You are given two images" in prompt else 1


def answer(task: str, prompt: str) -> str:
    """Simple valid JSON for `task`, from the prompt alone."""
    m = re.search(r"There are (\d+) markers", prompt)
    n = int(m.group(1)) if m else 0
    if task == "predict":
        return json.dumps({"directions": [{"angle": a, "score": s, "explanation": f"A way on at {a} degrees."}
                                          for a, s in zip(_ANGLES, PREDICT_SCORES)]})
    if task == "plan":
        return json.dumps({"subtask": "go through the doorway ahead", "goal_flag": False})
    if task == "explore_action":
        return json.dumps({"action": 1 if n else 0, "reason": "Marker 1 leads on."})
    if task == "goal_action":
        return json.dumps({"action": 1 if n else 0, "reason": "Marker 1 is closest to the goal."})
    if task == "stop":
        return json.dumps({"stop": False, "reason": "The goal is not close enough."})
    return json.dumps({"error": "unknown task"})


def tokens_in(prompt: str, n_images: int) -> int:
    return math.ceil(len(prompt) / 4) + 258 * n_images


class FakeVLMServer:
    """The server; use as a context manager. `url` is http://127.0.0.1:<port>."""

    def __init__(self, *, key: str | None = None, model: str = "fake-vl", schema_support: bool = True,
                 slow_s: float = 0.8, retry_after: str = "1", max_requests: int = 300,
                 reply_delay_s: float = 0.0) -> None:
        self.key = key
        self.model = model
        self.schema_support = schema_support
        """False: a request with structured output gets 400 (like a server without it)."""
        self.slow_s = slow_s
        self.retry_after = retry_after
        self.max_requests = max_requests
        self.reply_delay_s = reply_delay_s
        """Every reply waits this long before it is sent, seconds (a model's latency)."""
        self.schedule: dict[int, str] = {}
        """Request index (0-based, arrival order) -> fault."""
        self.requests: list[Seen] = []
        self.served_tokens = [0, 0]
        """Sum of the usage reported in the successful replies, late (slow) ones not counted (in, out)."""
        self._next: deque[str] = deque()
        self._lock = threading.Lock()
        self._httpd: http.server.ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    # -- life ----------------------------------------------------------------------------------
    def __enter__(self) -> FakeVLMServer:
        self._httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
        self._httpd.daemon_threads = True
        self._httpd.fake = self  # type: ignore[attr-defined]
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05},
                                        daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        assert self._httpd is not None and self._thread is not None
        self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(timeout=5)

    @property
    def url(self) -> str:
        assert self._httpd is not None
        return f"http://127.0.0.1:{self._httpd.server_address[1]}"

    # -- faults and findings -------------------------------------------------------------------
    def fail_next(self, *faults: str) -> None:
        """Apply `faults` to the next requests, one each, in order ("" = a normal reply)."""
        for f in faults:
            assert f in FAULTS or f == "", f
        with self._lock:
            self._next.extend(faults)

    @property
    def problems(self) -> list[str]:
        """Everything wrong with the requests received (should be [])."""
        return [f"request {s.index}: {p}" for s in self.requests for p in s.problems]

    def count(self, fault: str | None = None) -> int:
        return sum(1 for s in self.requests if fault is None or s.fault == fault)

    def _take_fault(self, index: int) -> str:
        with self._lock:
            if self._next:
                return self._next.popleft()
            return self.schedule.get(index, "")


class _Handler(http.server.BaseHTTPRequestHandler):
    server_version = "FakeVLM/1"

    def log_message(self, format: str, *args: Any) -> None:  # quiet
        pass

    def do_POST(self) -> None:
        fake: FakeVLMServer = self.server.fake  # type: ignore[attr-defined]
        with fake._lock:
            index = len(fake.requests)
            seen = Seen(index, "", self.path, {k.lower(): v for k, v in self.headers.items()}, None)
            fake.requests.append(seen)
        if index >= fake.max_requests:
            seen.problems.append(f"more than {fake.max_requests} requests")
            return self._send_json(503, {"error": {"message": "request limit of the fake server"}})
        length = self.headers.get("Content-Length")
        raw = self.rfile.read(int(length)) if length else b""
        try:
            seen.body = json.loads(raw)
        except json.JSONDecodeError:
            seen.problems.append("body is not JSON")
            return self._send_json(400, {"error": {"message": "body is not JSON"}})
        if self.headers.get("Content-Type", "").split(";")[0] != "application/json":
            seen.problems.append(f"Content-Type {self.headers.get('Content-Type')!r}")
        if self.path == "/v1/chat/completions":
            seen.protocol = "openai"
            ok = self._check_openai(fake, seen)
        elif m := re.fullmatch(r"/v1beta/models/([^/:?]+):generateContent", self.path):
            seen.protocol = "gemini"
            if m.group(1) != fake.model:
                seen.problems.append(f"model {m.group(1)!r} in the path")
            ok = self._check_gemini(fake, seen)
        else:
            seen.problems.append(f"unknown path {self.path}")
            return self._send_json(404, {"error": {"message": f"no route {self.path}"}})
        if not ok:
            return self._send_json(400, {"error": {"message": "; ".join(seen.problems) or "rejected"}})
        if seen.schema is not None and not fake.schema_support:
            return self._send_json(400, {"error": {"message": "structured output (a response schema) is not "
                                                              "supported by this server"}})
        seen.fault = fake._take_fault(index)
        text = PROSE if seen.fault == "prose" else answer(seen.task, seen.prompt)
        tin, tout = tokens_in(seen.prompt, len(seen.images)), math.ceil(len(text) / 4)
        if seen.protocol == "openai":
            body = {"id": f"fake-{index}", "object": "chat.completion", "model": fake.model,
                    "choices": [{"index": 0, "message": {"role": "assistant", "content": text},
                                 "finish_reason": "stop"}],
                    "usage": {"prompt_tokens": tin, "completion_tokens": tout, "total_tokens": tin + tout}}
        else:
            body = {"candidates": [{"content": {"role": "model", "parts": [{"text": text}]}, "finishReason": "STOP"}],
                    "usageMetadata": {"promptTokenCount": tin, "candidatesTokenCount": tout,
                                      "totalTokenCount": tin + tout},
                    "modelVersion": fake.model}
        if fake.reply_delay_s > 0:
            time.sleep(fake.reply_delay_s)
        if self._apply_fault(fake, seen.fault, body):
            return
        if seen.fault not in ("slow", "trickle"):  # a late reply reaches nobody
            with fake._lock:
                fake.served_tokens[0] += tin
                fake.served_tokens[1] += tout
        self._send_json(200, body)

    # -- request checks ------------------------------------------------------------------------
    def _check_openai(self, fake: FakeVLMServer, seen: Seen) -> bool:
        b, p = seen.body, seen.problems
        auth = self.headers.get("Authorization")
        if fake.key is not None and auth != f"Bearer {fake.key}":
            p.append("Authorization header missing or wrong")
        if fake.key is None and auth is not None:
            p.append("an Authorization header where no key is configured")
        if b.get("model") != fake.model:
            p.append(f"model {b.get('model')!r}")
        if b.get("temperature") != 0:
            p.append(f"temperature {b.get('temperature')!r}")
        limit = b.get("max_tokens", b.get("max_completion_tokens"))
        if not isinstance(limit, int) or limit <= 0:
            p.append(f"reply token limit {limit!r}")
        msgs = b.get("messages")
        if not (isinstance(msgs, list) and len(msgs) == 1 and msgs[0].get("role") == "user"
                and isinstance(msgs[0].get("content"), list)):
            p.append("messages must be one user message with content parts")
            return False
        texts = [c.get("text", "") for c in msgs[0]["content"] if c.get("type") == "text"]
        urls = [c.get("image_url", {}).get("url", "") for c in msgs[0]["content"] if c.get("type") == "image_url"]
        if len(texts) != 1:
            p.append(f"{len(texts)} text parts")
            return False
        seen.prompt = texts[0]
        for u in urls:
            if not u.startswith("data:image/jpeg;base64,"):
                p.append(f"an image that is not a JPEG data URL: {u[:40]!r}")
            else:
                self._decode(seen, u.split(",", 1)[1])
        rf = b.get("response_format")
        if rf is not None:
            if rf.get("type") == "json_schema":
                js = rf.get("json_schema", {})
                seen.schema = js.get("schema")
                if js.get("name") != task_of(seen.prompt):
                    p.append(f"json_schema name {js.get('name')!r} is not the prompt's task")
            elif rf.get("type") != "json_object":
                p.append(f"response_format {rf!r}")
        return self._check_common(seen, structured=rf is not None and rf.get("type") == "json_schema")

    def _check_gemini(self, fake: FakeVLMServer, seen: Seen) -> bool:
        b, p = seen.body, seen.problems
        if fake.key is not None and self.headers.get("x-goog-api-key") != fake.key:
            p.append("x-goog-api-key header missing or wrong")
        if "key=" in self.path:
            p.append("a key in the URL")
        gen = b.get("generationConfig", {})
        if gen.get("temperature") != 0:
            p.append(f"temperature {gen.get('temperature')!r}")
        if not isinstance(gen.get("maxOutputTokens"), int) or gen["maxOutputTokens"] <= 0:
            p.append(f"maxOutputTokens {gen.get('maxOutputTokens')!r}")
        if gen.get("responseMimeType") != "application/json":
            p.append(f"responseMimeType {gen.get('responseMimeType')!r}")
        contents = b.get("contents")
        if not (isinstance(contents, list) and len(contents) == 1 and contents[0].get("role") == "user"):
            p.append("contents must be one user turn")
            return False
        parts = contents[0].get("parts", [])
        texts = [x["text"] for x in parts if "text" in x]
        if len(texts) != 1:
            p.append(f"{len(texts)} text parts")
            return False
        seen.prompt = texts[0]
        for x in parts:
            if "inline_data" in x:
                if x["inline_data"].get("mime_type") != "image/jpeg":
                    p.append(f"inline_data mime_type {x['inline_data'].get('mime_type')!r}")
                self._decode(seen, x["inline_data"].get("data", ""))
        seen.schema = gen.get("responseJsonSchema", gen.get("responseSchema"))
        return self._check_common(seen, structured=seen.schema is not None)

    def _check_common(self, seen: Seen, structured: bool) -> bool:
        p = seen.problems
        seen.task = task_of(seen.prompt)
        if not seen.task:
            p.append("the prompt asks for no known task")
            return False
        if len(seen.images) != expected_images(seen.prompt):
            p.append(f"{len(seen.images)} images, the prompt announces {expected_images(seen.prompt)}")
        want = set(REPLY_SCHEMAS[seen.task]["required"])
        if structured:
            if not isinstance(seen.schema, dict) or set(seen.schema.get("required", [])) != want:
                p.append(f"the schema is not the {seen.task} schema: {seen.schema!r:.80}")
        elif "JSON schema" not in seen.prompt:
            p.append("neither a response schema nor the schema in the prompt")
        return not p

    def _decode(self, seen: Seen, b64: str) -> None:
        try:
            data = base64.b64decode(b64, validate=True)
        except ValueError:
            seen.problems.append("an image that is not base64")
            return
        img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR) if data[:2] == b"\xff\xd8" else None
        if img is None:
            seen.problems.append("an image that is not a decodable JPEG")
            return
        seen.images.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))

    # -- replies -------------------------------------------------------------------------------
    def _apply_fault(self, fake: FakeVLMServer, fault: str, body: dict) -> bool:
        """Do `fault` instead of (or before) the normal reply; True when the reply is done."""
        if fault == "slow":  # past the client's timeout, then the reply (nobody may be listening)
            time.sleep(fake.slow_s)
            return False
        if fault == "trickle":  # every byte in time for a socket timeout, the whole too late
            raw = json.dumps(body).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(raw)))
            self.end_headers()
            try:
                for i in range(4):
                    self.wfile.write(raw[i * len(raw) // 4:(i + 1) * len(raw) // 4])
                    self.wfile.flush()
                    time.sleep(fake.slow_s / 4)
            except (BrokenPipeError, ConnectionResetError):
                pass
            return True
        if fault == "429_info":  # no Retry-After header; Google's RetryInfo in the body
            self._send_json(429, {"error": {"code": 429, "message": "quota exceeded", "status": "RESOURCE_EXHAUSTED",
                                            "details": [{"@type": "type.googleapis.com/google.rpc.RetryInfo",
                                                         "retryDelay": "2s"}]}})
            return True
        if fault in ("429", "429_date"):
            after = fake.retry_after if fault == "429" else email.utils.formatdate(time.time() + 30, usegmt=True)
            self._send_json(429, {"error": {"message": "rate limit exceeded", "type": "rate_limit"}},
                            {"Retry-After": after})
            return True
        if fault in ("408", "409", "500", "503"):
            self._send_json(int(fault), {"error": {"message": "the model is overloaded"}})
            return True
        if fault == "malformed":
            raw = b'{"choices": [{"message": {"content": "{\\"act'
            self._send_raw(200, raw)
            return True
        if fault == "truncated":
            raw = json.dumps(body).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(raw)))
            self.end_headers()
            self.wfile.write(raw[: len(raw) // 2])
            self.wfile.flush()
            self._hang_up()
            return True
        if fault == "drop":
            self._hang_up()
            return True
        if fault == "echo_key":
            echoed = self.headers.get("Authorization") or self.headers.get("x-goog-api-key") or ""
            self._send_json(401, {"error": {"message": f"invalid credentials {echoed} (key={fake.key})"}})
            return True
        return False

    def _hang_up(self) -> None:
        self.close_connection = True
        try:
            self.connection.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass

    def _send_json(self, status: int, obj: dict, headers: dict[str, str] | None = None) -> None:
        self._send_raw(status, json.dumps(obj).encode(), headers)

    def _send_raw(self, status: int, raw: bytes, headers: dict[str, str] | None = None) -> None:
        try:
            self.send_response(status)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(raw)))
            for k, v in (headers or {}).items():
                self.send_header(k, v)
            self.end_headers()
            self.wfile.write(raw)
        except (BrokenPipeError, ConnectionResetError):  # the client gave up (a slow reply)
            pass
