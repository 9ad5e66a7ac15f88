"""The HTTP VLM backends against the fake server on loopback (tests/fakevlm_server.py): the
request shapes (OpenAI chat completions, Gemini REST), the structured-output fallback, every
injected fault and what the retry policy does with it, budgets, typed errors, and keys kept
out of messages and logs."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from fakevlm_server import PREDICT_SCORES, PROSE, FakeVLMServer, tokens_in
from wmnav_plan.interfaces import VLMImage, VLMRequest
from wmnav_plan.policy.records import StepRecord
from wmnav_plan.vlm.backends.errors import (
    BackendConfigError, VLMAuthError, VLMBudgetExhausted, VLMConnectionError, VLMHTTPError, VLMRateLimited,
    VLMRefused, VLMServerError,
)
from wmnav_plan.vlm.backends.gemini import GeminiConfig, GeminiVLM, openapi_schema
from wmnav_plan.vlm.backends.http import redact
from wmnav_plan.vlm.backends.openai_compat import OpenAIConfig, OpenAICompatVLM
from wmnav_plan.vlm.backends.retry import Retrier, RetryConfig, parse_retry_after
from wmnav_plan.vlm.backends.usage import Price
from wmnav_plan.vlm.client import VLMClient
from wmnav_plan.vlm.errors import VLMError
from wmnav_plan.vlm.parsing import parse_reply
from wmnav_plan.vlm.prompts import render, reply_schema

KEY = "sk-fake-3f9a1c77e0b24d5e9a61"
TIMEOUT_S = 10.0
"""The client's timeout in every test but the timeout faults': an answered request never
comes near it, however loaded the machine (so attempt counts do not depend on load)."""
FAULT_TIMEOUT_S = 1.0
"""The timeout of the "slow"/"trickle" tests: the fake server's slow reply (1.4 s) exceeds it
on any machine (load only makes that reply later)."""
KEY_ENV = "WMNAV_TEST_VLM_KEY"
COLOURS = ((220, 30, 30), (30, 40, 220))


def image(colour: tuple[int, int, int], h: int = 48, w: int = 64) -> VLMImage:
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:] = colour
    rgb[h // 3: h // 2, w // 4: w // 2] = 255  # some structure for the JPEG
    return VLMImage(rgb)


def stop_request() -> VLMRequest:
    return VLMRequest("stop", render("stop", goal="chair", subtask="go to the chair"), [image(COLOURS[0])],
                      reply_schema("stop"), 120, 0.0)


def predict2_request() -> VLMRequest:
    prompt = render("predict_text_image", goal="bed", history="Step 1: went towards 90.", map_span="12")
    return VLMRequest("predict", prompt, [image(c) for c in COLOURS], reply_schema("predict"), 500, 0.0)


class Sleeps(list):
    """A fake sleep: records the waits instead of waiting."""

    def __call__(self, s: float) -> None:
        self.append(s)


def retry_cfg(**kw) -> RetryConfig:
    return RetryConfig(**{"max_attempts": 3, "base_delay_s": 0.01, "max_delay_s": 0.05, "seed": 7, **kw})


def openai_vlm(server: FakeVLMServer, sleeps: Sleeps | None = None, retry: RetryConfig | None = None,
               **kw) -> OpenAICompatVLM:
    cfg = OpenAIConfig(**{"base_url": server.url + "/v1", "model": server.model, "timeout_s": TIMEOUT_S,
                          "api_key_env": KEY_ENV if server.key else "", **kw})
    return OpenAICompatVLM(cfg, Retrier(retry or retry_cfg(), sleep=sleeps if sleeps is not None else Sleeps()),
                           prices={server.model: Price(2.0, 8.0)})


@pytest.fixture
def keyed(monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeVLMServer(key=KEY, slow_s=1.4) as s:  # slow: past FAULT_TIMEOUT_S
        yield s


# -- request shapes --------------------------------------------------------------------------
def test_openai_request_has_every_image_in_order_the_schema_and_the_key(keyed):
    vlm = openai_vlm(keyed)
    req = predict2_request()
    reply = vlm.complete(req)
    assert keyed.problems == []
    (seen,) = keyed.requests
    assert len(seen.images) == 2
    for got, want in zip(seen.images, COLOURS):  # order kept: the mean colour of each decoded JPEG
        assert np.abs(got[:10].reshape(-1, 3).mean(0) - want).max() < 12
    assert seen.schema == req.schema
    assert seen.body["response_format"]["json_schema"]["strict"] is True
    assert seen.body["max_tokens"] == 500 and seen.body["temperature"] == 0
    out = parse_reply("predict", reply.text)
    assert out.status == "strict" and list(out.value.scores.values()) == list(PREDICT_SCORES)
    assert (reply.tokens_in, reply.tokens_out) == tuple(keyed.served_tokens)
    assert reply.tokens_in == tokens_in(req.prompt, 2)
    t = vlm.meter.totals()
    assert t.cost_usd == pytest.approx((reply.tokens_in * 2.0 + reply.tokens_out * 8.0) / 1e6)
    assert (t.calls, t.attempts, t.retries) == (1, 1, 0)


def test_openai_without_a_key_sends_no_authorization_and_images_may_go_first():
    with FakeVLMServer(key=None) as s:
        vlm = openai_vlm(s, images_first=True, max_tokens_field="max_completion_tokens", image_detail="low")
        vlm.complete(stop_request())
        assert s.problems == []
        content = s.requests[0].body["messages"][0]["content"]
        assert [c["type"] for c in content] == ["image_url", "text"]
        assert content[0]["image_url"]["detail"] == "low"
        assert "max_completion_tokens" in s.requests[0].body and "authorization" not in s.requests[0].headers


def test_schema_rejected_with_400_falls_back_to_the_schema_in_the_prompt_for_the_run(monkeypatch, caplog):
    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeVLMServer(key=KEY, schema_support=False) as s:
        vlm = openai_vlm(s)
        a = vlm.complete(stop_request())
        b = vlm.complete(stop_request())
        assert [r.schema is not None for r in s.requests] == [True, False, False]
        assert s.problems == []  # the fallback requests carry the schema in the prompt
        assert "follows this JSON schema" in s.requests[1].prompt
        assert vlm.structured is False
        assert parse_reply("stop", a.text).status == parse_reply("stop", b.text).status == "strict"
        assert vlm.meter.totals().attempts == 3
        assert any("structured output is off" in r.message for r in caplog.records)


def test_json_object_mode_sends_json_mode_and_the_schema_in_the_prompt(keyed):
    vlm = openai_vlm(keyed, structured_output="json_object")
    vlm.complete(stop_request())
    (seen,) = keyed.requests
    assert seen.body["response_format"] == {"type": "json_object"} and seen.schema is None
    assert keyed.problems == [] and '"required":["stop","reason"]' in seen.prompt


def test_a_400_that_is_not_about_the_schema_is_raised_not_retried(keyed):
    vlm = openai_vlm(keyed, model="no-such-model")
    with pytest.raises(VLMHTTPError) as e:
        vlm.complete(stop_request())
    assert e.value.status == 400 and not e.value.retryable
    assert keyed.count() == 2  # structured, then once with the schema in the prompt; no retries
    assert vlm.structured is True  # the schema was not the problem


# -- faults and the retry policy -------------------------------------------------------------
@pytest.mark.parametrize("fault,cause", [
    ("slow", "timeout"), ("trickle", "timeout"), ("429", "http_429"), ("429_info", "http_429"),
    ("408", "http_408"), ("409", "http_409"), ("500", "http_500"), ("503", "http_503"),
    ("malformed", "bad_response"), ("truncated", "connection"), ("drop", "connection"),
])
def test_each_fault_is_retried_and_the_call_answered(keyed, fault, cause):
    sleeps = Sleeps()
    timeout = {"timeout_s": FAULT_TIMEOUT_S} if cause == "timeout" else {}
    vlm = openai_vlm(keyed, sleeps, **timeout)
    keyed.fail_next(fault)
    reply = vlm.complete(stop_request())
    assert parse_reply("stop", reply.text).status == "strict"  # answered
    assert [r.fault for r in keyed.requests] == [fault, ""]  # retried once, after the fault
    t = vlm.meter.totals()
    assert (t.attempts, t.retries, t.retry_causes, t.errors) == (2, 1, {cause: 1}, 0)
    assert len(sleeps) == 1  # one wait before the retry
    if fault == "429":
        assert sleeps[0] >= 1.0  # at least Retry-After: 1, over the 10 ms backoff
    elif fault == "429_info":
        assert sleeps[0] >= 2.0  # at least Google's RetryInfo.retryDelay in the body
    else:
        assert 0.005 <= sleeps[0] <= 0.01  # the seeded, jittered backoff
    assert keyed.problems == []


def test_retry_after_as_an_http_date_is_honoured(keyed):
    sleeps = Sleeps()
    vlm = openai_vlm(keyed, sleeps)
    keyed.fail_next("429_date")  # Retry-After: an HTTP date 30 s after the server's clock
    vlm.complete(stop_request())
    assert keyed.count() == 2 and len(sleeps) == 1
    assert 20.0 <= sleeps[0] <= 31.0  # (the sleep is faked; the date has a 1 s resolution)


def test_a_retry_after_beyond_the_cap_fails_the_call_at_once(monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeVLMServer(key=KEY, retry_after="3600") as s:
        sleeps = Sleeps()
        vlm = openai_vlm(s, sleeps, retry_cfg(retry_after_max_s=60.0))
        s.fail_next("429")
        with pytest.raises(VLMRateLimited, match="3600 s"):
            vlm.complete(stop_request())
        assert s.count() == 1 and sleeps == []
        assert vlm.meter.totals().error_causes == {"http_429": 1}


def test_retries_run_out_into_a_typed_error_that_the_client_counts_as_a_fallback(keyed):
    vlm = openai_vlm(keyed)
    keyed.fail_next("500", "503", "500")
    with pytest.raises(VLMServerError) as e:
        vlm.complete(stop_request())
    assert e.value.status == 500 and keyed.count() == 3
    keyed.fail_next("500", "500", "500")
    client = VLMClient(vlm, max_tokens=120)
    rec = StepRecord(0)
    value = client.ask(rec, "stop", "stop", [image(COLOURS[0])], goal="chair", subtask="x")
    assert value.stop is False  # the stop task's fallback: go on
    assert client.errors == 1 and client.stats.counts["stop"]["fallback"] == 1
    assert rec.vlm_calls[0].status == "error" and "HTTP 500" in rec.vlm_calls[0].error
    assert vlm.meter.totals().error_causes == {"http_500": 2}


def test_the_run_budget_of_attempts_bounds_every_call(keyed):
    vlm = openai_vlm(keyed, retry=retry_cfg(budget=4))
    keyed.fail_next("500", "500", "500", "500", "500")
    with pytest.raises(VLMServerError):
        vlm.complete(stop_request())  # attempts 1-3
    with pytest.raises(VLMBudgetExhausted):
        vlm.complete(stop_request())  # attempt 4 fails, no attempt 5
    with pytest.raises(VLMBudgetExhausted, match="budget of 4"):
        vlm.complete(stop_request())  # nothing sent
    assert keyed.count() == 4 and vlm.retrier.budget_left == 0
    assert vlm.meter.totals().error_causes == {"budget": 2, "http_500": 1}


def test_a_refused_connection_is_retried_then_a_connection_error():
    with FakeVLMServer() as s:
        url = s.url
    sleeps = Sleeps()
    vlm = OpenAICompatVLM(OpenAIConfig(base_url=url + "/v1", model="m", timeout_s=0.5),
                          Retrier(retry_cfg(), sleep=sleeps))
    with pytest.raises(VLMConnectionError, match="connection failed"):
        vlm.complete(stop_request())
    assert len(sleeps) == 2 and vlm.meter.totals().retry_causes == {"connection": 2}


def test_a_prose_reply_is_a_reply_and_the_parser_counts_the_fallback(keyed):
    vlm = openai_vlm(keyed)
    keyed.fail_next("prose")
    client = VLMClient(vlm, max_tokens=120)
    rec = StepRecord(0)
    assert client.ask(rec, "stop", "stop", [image(COLOURS[0])], goal="chair", subtask="x").stop is False
    assert rec.vlm_calls[0].reply == PROSE and rec.vlm_calls[0].status == "fallback"
    assert client.errors == 0 and client.stats.counts["stop"]["fallback"] == 1
    assert vlm.meter.totals().retries == 0


def test_backoff_is_exponential_capped_jittered_and_seeded():
    cfg = RetryConfig(base_delay_s=1.0, multiplier=2.0, max_delay_s=5.0, jitter=0.5, seed=3)
    a = [Retrier(cfg).backoff(k) for k in range(1, 6)]
    b = [Retrier(cfg).backoff(k) for k in range(1, 6)]
    c = [Retrier(RetryConfig(**{**cfg.__dict__, "seed": 4})).backoff(k) for k in range(1, 6)]
    assert a == b and a != c
    for k, d in enumerate(a, start=1):
        full = min(5.0, 2.0 ** (k - 1))
        assert 0.5 * full <= d <= full
    assert Retrier(RetryConfig(jitter=0.0, base_delay_s=0.5)).backoff(3) == 2.0


def test_parse_retry_after():
    now = 1_700_000_000.0
    assert parse_retry_after("3") == 3.0 and parse_retry_after("0.25") == 0.25
    assert parse_retry_after("Tue, 14 Nov 2023 22:13:30 GMT", now=now) == pytest.approx(10.0)
    assert parse_retry_after("Tue, 14 Nov 2023 22:00:00 GMT", now=now) == 0.0  # in the past
    assert parse_retry_after("soon") is None and parse_retry_after(None) is None and parse_retry_after("-5") == 0.0


# -- keys ------------------------------------------------------------------------------------
def test_a_key_echoed_by_the_server_is_redacted_from_errors_and_logs(keyed, caplog):
    caplog.set_level(logging.DEBUG)
    vlm = openai_vlm(keyed)
    keyed.fail_next("echo_key", "echo_key")
    with pytest.raises(VLMAuthError) as e:
        vlm.complete(stop_request())
    assert e.value.status == 401 and "invalid credentials" in str(e.value)
    client = VLMClient(vlm)
    rec = StepRecord(0)
    client.ask(rec, "stop", "stop", [image(COLOURS[0])], goal="chair", subtask="x")
    texts = [str(e.value), rec.vlm_calls[0].error, caplog.text, repr(vlm), repr(vlm.config)]
    assert all(KEY not in t and KEY[8:] not in t for t in texts), texts
    assert "***" in str(e.value)


def test_redact_removes_credentials_in_any_shape():
    s = ("Authorization: Bearer abc.DEF-123 x-goog-api-key: AIzaXYZ https://h/v1?alt=sse&key=AIzaQQQ "
         '{"api_key": "s3cret"} bearer tok999 and the literal KEY-LITERAL')
    r = redact(s, ["KEY-LITERAL"])
    for secret in ("abc.DEF-123", "AIzaXYZ", "AIzaQQQ", "s3cret", "tok999", "KEY-LITERAL"):
        assert secret not in r
    assert "alt=sse" in r and "https://h/v1" in r


def test_an_unset_key_variable_is_a_config_error_naming_the_variable(monkeypatch):
    monkeypatch.delenv(KEY_ENV, raising=False)
    with pytest.raises(BackendConfigError, match=KEY_ENV):
        OpenAICompatVLM(OpenAIConfig(model="m", api_key_env=KEY_ENV))
    with pytest.raises(BackendConfigError, match="not the key itself") as e:
        GeminiVLM(GeminiConfig(api_key_env="AIzaSyD-not-a-variable-name_0123456789"))
    assert "AIzaSyD" not in str(e.value)


# -- Gemini ----------------------------------------------------------------------------------
def gemini_vlm(server: FakeVLMServer, sleeps: Sleeps | None = None, **kw) -> GeminiVLM:
    cfg = GeminiConfig(**{"base_url": server.url + "/v1beta", "model": "models/" + server.model,
                          "api_key_env": KEY_ENV, "timeout_s": TIMEOUT_S, **kw})
    return GeminiVLM(cfg, Retrier(retry_cfg(), sleep=sleeps if sleeps is not None else Sleeps()),
                     prices={"fake-gem": Price(0.1, 0.4)})


def test_gemini_request_shape_usage_and_price(monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeVLMServer(key=KEY, model="fake-gemini-2.0") as s:
        vlm = gemini_vlm(s)
        req = predict2_request()
        reply = vlm.complete(req)
        assert s.problems == []
        (seen,) = s.requests
        assert seen.protocol == "gemini" and seen.headers["x-goog-api-key"] == KEY and "key=" not in seen.path
        for got, want in zip(seen.images, COLOURS):
            assert np.abs(got[:10].reshape(-1, 3).mean(0) - want).max() < 12
        gen = seen.body["generationConfig"]
        assert gen["responseJsonSchema"] == req.schema and gen["maxOutputTokens"] == 500
        assert parse_reply("predict", reply.text).status == "strict"
        assert (reply.tokens_in, reply.tokens_out) == tuple(s.served_tokens) and reply.model == "fake-gemini-2.0"
        # priced by the longest priced prefix of the model's name
        assert vlm.meter.totals().cost_usd == pytest.approx((reply.tokens_in * 0.1 + reply.tokens_out * 0.4) / 1e6)


def test_gemini_response_schema_dialect_and_retries(monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    with FakeVLMServer(key=KEY, model="fake-gem") as s:
        sleeps = Sleeps()
        vlm = gemini_vlm(s, sleeps, schema_field="responseSchema")
        s.fail_next("429", "drop")
        reply = vlm.complete(predict2_request())
        assert parse_reply("predict", reply.text).status == "strict"
        assert s.problems == [] and s.count() == 3 and len(sleeps) == 2
        assert sleeps[0] >= 1.0  # at least the 429's Retry-After
        sch = s.requests[-1].body["generationConfig"]["responseSchema"]
        assert sch["type"] == "OBJECT" and "additionalProperties" not in sch
        item = sch["properties"]["directions"]["items"]
        assert item["propertyOrdering"] == ["angle", "score", "explanation"]
        assert "enum" not in item["properties"]["angle"] and item["properties"]["score"]["maximum"] == 10
        assert vlm.meter.totals().retry_causes == {"connection": 1, "http_429": 1}


def test_openapi_schema_keeps_string_enums():
    out = openapi_schema({"type": "object", "properties": {"k": {"type": "string", "enum": ["a", "b"]}},
                          "required": ["k"], "additionalProperties": False})
    assert out == {"type": "OBJECT", "required": ["k"], "properties": {"k": {"type": "STRING", "enum": ["a", "b"]}},
                   "propertyOrdering": ["k"]}


def test_gemini_blocked_prompts_and_empty_replies(monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    vlm = GeminiVLM(GeminiConfig(api_key_env=KEY_ENV))
    with pytest.raises(VLMRefused, match="SAFETY"):
        vlm._read_reply({"promptFeedback": {"blockReason": "SAFETY"}})
    with pytest.raises(VLMRefused, match="finishReason"):
        vlm._read_reply({"candidates": [{"content": {"parts": []}, "finishReason": "SAFETY"}]})
    with pytest.raises(VLMError, match="no candidates"):
        vlm._read_reply({"candidates": []})
    text, *_ = vlm._read_reply({"candidates": [{"content": {"parts": [
        {"text": "thinking...", "thought": True}, {"text": '{"stop": true'}, {"text": ', "reason": "r"}'}]}}]})
    assert text == '{"stop": true, "reason": "r"}'
