"""Whether a class implements :class:`sim_client.transport.Transport`, member by member."""

from __future__ import annotations

import inspect
import typing
from collections.abc import Callable
from typing import Any

from sim_client.transport import Transport


def protocol_members(protocol: type) -> list[str]:
    """The public methods a protocol declares."""
    return sorted(
        name
        for name, value in vars(protocol).items()
        if not name.startswith("_") and inspect.isfunction(value)
    )


def _resolved(func: Callable[..., Any]) -> inspect.Signature:
    """`func`'s signature with its annotations evaluated (a name's spelling does not count)."""
    hints = typing.get_type_hints(func)
    sig = inspect.signature(func)
    params = [
        p.replace(annotation=hints.get(p.name, inspect.Parameter.empty))
        for p in sig.parameters.values()
    ]
    return sig.replace(
        parameters=params, return_annotation=hints.get("return", inspect.Signature.empty)
    )


def mismatches(cls: type, protocol: type = Transport) -> list[str]:
    """How `cls` fails to implement `protocol` (empty when it conforms).

    Every method of the protocol must be a method of `cls` that takes the same parameters, in
    the same order, of the same kinds and types, and returns the same type; `cls` may add
    parameters only with defaults.
    """
    problems = []
    for name in protocol_members(protocol):
        impl = getattr(cls, name, None)
        if not inspect.isfunction(impl):
            problems.append(f"{name}: missing or not a method")
            continue
        want, got = _resolved(getattr(protocol, name)), _resolved(impl)
        wanted = list(want.parameters.values())
        given = list(got.parameters.values())
        extra = given[len(wanted) :]
        if given[: len(wanted)] != wanted or any(p.default is p.empty for p in extra):
            problems.append(f"{name}: parameters {got} differ from {want}")
        elif (returned := got.return_annotation) != want.return_annotation:
            problems.append(f"{name}: returns {returned}, not {want.return_annotation}")
    return problems
