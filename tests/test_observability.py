"""Logs are JSON lines, and bearer tokens in WebSocket URLs never reach them."""

from __future__ import annotations

import json
import logging

from app.observability import JsonFormatter, RedactTokens


def test_tokens_in_query_strings_are_redacted() -> None:
    record = logging.LogRecord(
        "uvicorn.error",
        logging.INFO,
        __file__,
        1,
        '%s - "WebSocket /v1/stream?token=%s&x=1" [accepted]',
        ("127.0.0.1", "s3cr3t"),
        None,
    )
    assert RedactTokens().filter(record)
    line = JsonFormatter().format(record)
    entry = json.loads(line)
    assert "s3cr3t" not in line
    assert entry["message"] == '127.0.0.1 - "WebSocket /v1/stream?token=[redacted]&x=1" [accepted]'
    assert entry["level"] == "INFO" and entry["logger"] == "uvicorn.error"
