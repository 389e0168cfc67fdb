"""Every error body's ``error`` is one of :class:`app.errors.ErrorCode`, and every code is one
the handlers answer with: the enum the OpenAPI document lists is the truth, no more, no less."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from pydantic import BaseModel
from starlette.exceptions import HTTPException

from app.errors import (
    DomainError,
    ErrorBody,
    ErrorCode,
    Invalid,
    example_body,
    install_error_handlers,
    responses,
    status_of,
)
from app.observability import BodyLimitMiddleware


def _domain_errors() -> list[type[DomainError]]:
    found: list[type[DomainError]] = [DomainError]
    for cls in found:
        found += [c for c in cls.__subclasses__() if c not in found]
    return found


class _Body(BaseModel):
    name: str


def _app() -> FastAPI:
    """Every way an error is answered: each domain error, request validation, the framework's
    own (unknown path or method, an undecodable body, one too large), any other status."""
    app = FastAPI()
    install_error_handlers(app)
    for cls in _domain_errors():

        def raise_it(cls: type[DomainError] = cls) -> None:
            raise cls("refused", field="x")

        app.add_api_route(f"/domain/{cls.__name__}", raise_it)

    def teapot() -> None:
        raise HTTPException(status_code=418, detail="I'm a teapot")

    def take(body: _Body) -> dict[str, str]:
        return {"name": body.name}

    app.add_api_route("/teapot", teapot)
    app.add_api_route("/body", take, methods=["POST"])
    app.add_middleware(BodyLimitMiddleware, max_bytes=1024)
    return app


def _requests() -> list[tuple[str, str, dict[str, Any]]]:
    calls: list[tuple[str, str, dict[str, Any]]] = [
        ("GET", f"/domain/{cls.__name__}", {}) for cls in _domain_errors()
    ]
    json = {"content-type": "application/json"}
    return [
        *calls,
        ("GET", "/teapot", {}),
        ("GET", "/nowhere", {}),
        ("DELETE", "/body", {}),
        ("POST", "/body", {"content": b"\xc9\x16", "headers": json}),
        ("POST", "/body", {"content": b'{"name": 1}', "headers": json}),
        ("POST", "/body", {"content": b"x" * 2000, "headers": json}),
    ]


def test_every_code_is_answered_and_every_answer_has_a_code() -> None:
    client = TestClient(_app())
    answered = set()
    for method, path, kwargs in _requests():
        r = client.request(method, path, **kwargs)
        assert r.status_code >= 400, path
        body = ErrorBody.model_validate(r.json())  # its `error` is a member of the enum
        answered.add(body.error)
    assert answered == set(ErrorCode)


@pytest.mark.parametrize("cls", _domain_errors(), ids=lambda c: c.__name__)
def test_a_domain_error_is_answered_with_its_code_and_status(cls: type[DomainError]) -> None:
    r = TestClient(_app()).get(f"/domain/{cls.__name__}")
    assert r.status_code == status_of(cls("x"))
    assert r.json() == {"error": cls.code.value, "message": "refused", "field": "x"}


@pytest.mark.parametrize("cls", _domain_errors(), ids=lambda c: c.__name__)
def test_each_class_documents_an_example_body(cls: type[DomainError]) -> None:
    body = example_body(cls)
    assert ErrorBody.model_validate(body).error == cls.code
    assert body["message"]


def test_responses_document_each_error_with_its_example() -> None:
    listed = responses(Invalid("seq: Input should be greater than or equal to 1", field="seq"))
    assert list(listed) == [422]
    entry = listed[422]
    assert entry["model"] is ErrorBody and entry["description"] == Invalid.description
    assert entry["content"]["application/json"]["example"] == {
        "error": "invalid",
        "message": "seq: Input should be greater than or equal to 1",
        "field": "seq",
    }
    assert responses() == {}  # no 422 unless asked: app.openapi_access adds it where it holds
