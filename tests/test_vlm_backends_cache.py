"""The record/replay cache, usage and cost accounting, the backend factory and its TOML files,
and the run config's VLM fields."""

from __future__ import annotations

import dataclasses
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from fakevlm_server import FakeVLMServer
from wmnav_plan.experiment.config import ConfigError, ExperimentConfig, override
from wmnav_plan.interfaces import VLMImage, VLMReply, VLMRequest
from wmnav_plan.vlm.backends.cache import CachedVLM, request_key
from wmnav_plan.vlm.backends.errors import BackendConfigError, VLMCacheMiss
from wmnav_plan.vlm.backends.factory import build_vlm, load_settings, usage_meter
from wmnav_plan.vlm.backends.openai_compat import OpenAICompatVLM
from wmnav_plan.vlm.backends.usage import CallUsage, Price, UsageMeter, price_of
from wmnav_plan.vlm.offline import OfflineVLM
from wmnav_plan.vlm.prompts import render, reply_schema

KEY = "sk-fake-cache-5d1e0c9b7a"
KEY_ENV = "WMNAV_TEST_CACHE_KEY"


def request(task: str = "stop", shade: int = 90, prompt: str | None = None, **kw) -> VLMRequest:
    rgb = np.full((40, 56, 3), shade, np.uint8)
    rgb[10:20, 5:30] = (200, 10, 10)
    prompt = prompt if prompt is not None else render("stop", goal="sofa", subtask=f"look {shade}")
    return VLMRequest(task, prompt, [VLMImage(rgb)], reply_schema("stop"), **kw)


class Counting:
    """A backend that answers with a counter (to see which calls reached it)."""

    name = "counting"
    model = "count-1"

    def __init__(self) -> None:
        self.calls = 0

    def complete(self, req: VLMRequest) -> VLMReply:
        self.calls += 1
        return VLMReply(f'{{"stop": false, "reason": "call {self.calls}"}}', 100 + self.calls, 7, 0.25, "count-1b")


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


# -- keys ------------------------------------------------------------------------------------
def test_the_key_covers_every_input_that_changes_the_reply():
    base = request()
    k = request_key(base, "openai", "m")
    assert request_key(request(), "openai", "m") == k  # equal content, other objects
    changed = [
        request_key(base, "gemini", "m"), request_key(base, "openai", "m2"),
        request_key(dataclasses.replace(base, task="plan"), "openai", "m"),
        request_key(request(prompt=base.prompt + " "), "openai", "m"),
        request_key(request(shade=91), "openai", "m"),
        request_key(request(temperature=0.2), "openai", "m"),
        request_key(request(max_tokens=501), "openai", "m"),
        request_key(dataclasses.replace(base, schema=None), "openai", "m"),
        request_key(dataclasses.replace(base, images=base.images * 2), "openai", "m"),
    ]
    assert k not in changed and len(set(changed)) == len(changed)
    one = base.images[0].rgb.copy()
    one[0, 0, 0] ^= 1  # one bit of one pixel
    assert request_key(dataclasses.replace(base, images=[VLMImage(one)]), "openai", "m") != k


# -- modes -----------------------------------------------------------------------------------
def test_record_then_replay_gives_identical_replies_without_the_backend(tmp_path):
    inner = Counting()
    rec = CachedVLM(inner, tmp_path / "c.sqlite", "record")
    reqs = [request(shade=s) for s in (10, 20, 30)]
    recorded = [rec.complete(r) for r in reqs]
    again = rec.complete(reqs[0])  # record mode always asks the backend (and replaces the entry)
    assert inner.calls == 4 and again.text != recorded[0].text and rec.entries() == 3
    rec.close()
    inner2 = Counting()
    rep = CachedVLM(inner2, tmp_path / "c.sqlite", "replay")
    replayed = [rep.complete(r) for r in reqs[1:]]
    assert inner2.calls == 0 and replayed == recorded[1:]
    assert rep.complete(reqs[0]) == again
    assert rep.meter.totals().cache_hits == 3 and rep.meter.totals().cost_usd == 0.0


def test_a_replay_miss_is_a_vlm_error_naming_the_key(tmp_path):
    CachedVLM(Counting(), tmp_path / "c.sqlite", "record").complete(request(shade=1))
    rep = CachedVLM(Counting(), tmp_path / "c.sqlite", "replay")
    req = request(shade=2)
    with pytest.raises(VLMCacheMiss, match=rep.key(req)):
        rep.complete(req)
    assert rep.misses == 1 and rep.meter.totals().error_causes == {"cache_miss": 1}
    with pytest.raises(FileNotFoundError):
        CachedVLM(Counting(), tmp_path / "none.sqlite", "replay")


def test_read_through_asks_the_backend_once_per_key_and_off_stores_nothing(tmp_path):
    inner = Counting()
    rt = CachedVLM(inner, tmp_path / "c.sqlite", "read-through")
    a, b = rt.complete(request()), rt.complete(request())
    rt.complete(request(shade=5))
    assert inner.calls == 2 and a == b and (rt.hits, rt.misses, rt.stored) == (1, 2, 2)
    off = CachedVLM(inner, tmp_path / "off.sqlite", "off")
    off.complete(request())
    assert inner.calls == 3 and not (tmp_path / "off.sqlite").exists()
    with pytest.raises(ValueError, match="cache mode"):
        CachedVLM(inner, tmp_path / "x.sqlite", "sometimes")


def test_the_store_holds_no_key_and_the_http_backend_replays_after_the_server_is_gone(tmp_path, monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    toml = write(tmp_path / "vlm.toml", f"""
[openai]
base_url = "{{url}}/v1"
model = "fake-vl"
api_key_env = "{KEY_ENV}"
timeout_s = 2
[cache]
mode = "record"
path = "store/cache.sqlite"
""")
    with FakeVLMServer(key=KEY) as s:
        toml.write_text(toml.read_text().replace("{url}", s.url))
        vlm = build_vlm("openai", toml)
        assert isinstance(vlm, CachedVLM) and isinstance(vlm.inner, OpenAICompatVLM)
        recorded = [vlm.complete(request(shade=k)) for k in (1, 2)]
        vlm.close()
        assert s.count() == 2 and s.problems == []
    db = tmp_path / "store" / "cache.sqlite"  # relative to the config file
    assert KEY.encode() not in db.read_bytes()
    rows = sqlite3.connect(db).execute("SELECT backend, model, task FROM replies").fetchall()
    assert rows == [("openai", "fake-vl", "stop")] * 2
    toml.write_text(toml.read_text().replace('"record"', '"replay"'))
    rep = build_vlm("openai", toml)  # the server is gone: only the store can answer
    assert [rep.complete(request(shade=k)) for k in (1, 2)] == recorded
    assert usage_meter(rep).totals().cache_hits == 2


# -- usage -----------------------------------------------------------------------------------
def test_prices_and_the_meter_totals_per_step_and_task():
    prices = {"gemini-2.0-flash": Price(0.1, 0.4), "gemini-2.0": Price(9.0, 9.0), "qwen": Price(0.0, 0.0)}
    assert price_of(prices, "gemini-2.0-flash-001") is prices["gemini-2.0-flash"]
    assert price_of(prices, "models/gemini-2.0-flash") is prices["gemini-2.0-flash"]
    assert price_of(prices, "", "qwen") is prices["qwen"] and price_of(prices, "llava") is None
    assert Price(0.1, 0.4).cost(1_000_000, 500_000) == pytest.approx(0.3)
    m = UsageMeter()
    m.record(CallUsage("predict", "g", 1000, 100, 0.002, 1.0, attempts=2, retries=("http_429",)))
    m.record(CallUsage("plan", "g", 500, 50, 0.001, 0.5, attempts=1))
    s0 = m.end_step(0)
    m.record(CallUsage("predict", "g", error="timeout", attempts=3, retries=("timeout", "timeout")))
    m.record(CallUsage("predict", "g", 10, 1, cached=True))
    m.record(CallUsage("plan", "x", 5, 5, priced=False, attempts=1))
    s1 = m.end_step(1)
    assert (s0.calls, s0.tokens_in, s0.cost_usd, s0.retries) == (2, 1500, pytest.approx(0.003), 1)
    assert (s1.calls, s1.errors, s1.cache_hits, s1.unpriced_calls, s1.attempts) == (3, 1, 1, 1, 4)
    t = m.totals()
    assert t.retry_causes == {"http_429": 1, "timeout": 2} and t.error_causes == {"timeout": 1}
    assert t.tokens_in == 1515 and t.replies == 4
    assert {k: v.calls for k, v in m.by_task().items()} == {"plan": 2, "predict": 3}
    assert [s["step"] for s in m.summary()["steps"]] == [0, 1]


# -- the factory and its files ---------------------------------------------------------------
def test_offline_is_the_default_and_unchanged():
    assert type(build_vlm("offline", None)) is OfflineVLM and type(build_vlm()) is OfflineVLM
    with pytest.raises(BackendConfigError, match="unknown VLM backend 'claude'"):
        build_vlm("claude", None)


def test_a_config_file_configures_the_backend_retry_prices_and_cache(tmp_path, monkeypatch):
    monkeypatch.setenv(KEY_ENV, KEY)
    toml = write(tmp_path / "g.toml", f"""
[gemini]
model = "gemini-2.0-flash"
api_key_env = "{KEY_ENV}"
timeout_s = 30
schema_field = "responseSchema"
[retry]
max_attempts = 6
budget = 50
[prices."gemini-2.0-flash"]
usd_per_mtok_in = 0.1
usd_per_mtok_out = 0.4
[cache]
mode = "read-through"
path = "{tmp_path / 'abs.sqlite'}"
""")
    vlm = build_vlm("gemini", toml)
    assert isinstance(vlm, CachedVLM) and vlm.mode == "read-through" and vlm.path == tmp_path / "abs.sqlite"
    g = vlm.inner
    assert g.config.timeout_s == 30.0 and g.config.schema_field == "responseSchema"
    assert g.retrier.config.max_attempts == 6 and g.retrier.budget_left == 50
    assert g.prices["gemini-2.0-flash"] == Price(0.1, 0.4) and usage_meter(vlm) is g.meter
    saved = load_settings(toml).to_toml("gemini")
    assert KEY not in saved and KEY_ENV in saved and "[retry]" in saved and "[openai]" not in saved
    assert repr(vlm).count(KEY) == 0


@pytest.mark.parametrize("text,match", [
    ('[openai]\nmodel = "m"\napi_key = "sk-live-123"\n', "not allowed in a config file"),
    ('[gemini]\n[gemini.headers]\nauthorization = "Bearer x"\n', "not allowed in a config file"),
    ('[openai]\nmodel = "m"\napi_key_env = "sk-proj-abcdefghijklmnop"\n', "not the key itself"),
    ('[openai]\nmodel = "m"\nmodle = "typo"\n', "unknown keys modle"),
    ('[openai]\nmodel = "m"\ntimeout_s = "fast"\n', "timeout_s must be a float"),
    ('[openai]\nmodel = "m"\nstructured_output = "xml"\n', "structured_output must be one of"),
    ('[anthropic]\nmodel = "m"\n', "unknown tables"),
    ('[retry]\nmax_attempts = 0\n', "max_attempts must be >= 1"),
    ('[openai]\nmodel = "m"\n[cache]\nmode = "replay"\npath = "missing.sqlite"\n', "does not exist"),
    ("[openai\n", "not valid TOML"),
])
def test_bad_config_files_are_config_errors(tmp_path, text, match):
    toml = write(tmp_path / "bad.toml", text)
    with pytest.raises(BackendConfigError, match=match) as e:
        build_vlm("openai", toml)
    assert "sk-live-123" not in str(e.value) and "sk-proj-abcdefghijklmnop" not in str(e.value)


def test_the_openai_backend_needs_a_model_and_its_key_variable(tmp_path, monkeypatch):
    with pytest.raises(BackendConfigError, match="model is required"):
        build_vlm("openai", None)
    monkeypatch.delenv(KEY_ENV, raising=False)
    toml = write(tmp_path / "k.toml", f'[openai]\nmodel = "m"\napi_key_env = "{KEY_ENV}"\n')
    with pytest.raises(BackendConfigError, match=f"{KEY_ENV} .* is not set"):
        build_vlm("openai", toml)


# -- the run config --------------------------------------------------------------------------
def test_run_config_accepts_the_backends_and_saves_the_config_path(tmp_path):
    cfg = override(ExperimentConfig(), vlm="gemini", vlm_config="/etc/wmnav/gemini.toml")
    cfg.save(tmp_path / "config.toml")
    back = ExperimentConfig.load(tmp_path / "config.toml")
    assert (back.vlm.backend, back.vlm.settings) == ("gemini", "/etc/wmnav/gemini.toml")
    with pytest.raises(ConfigError, match="vlm.backend must be one of offline, openai, gemini"):
        override(ExperimentConfig(), vlm="gpt")
