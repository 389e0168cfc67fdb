"""Subcommands whose parsers are built only when chosen (so ``--help`` imports nothing heavy)."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    Subcommands = argparse._SubParsersAction[argparse.ArgumentParser]

__all__ = ["LazySubcommands", "add_lazy_subcommand"]


class LazySubcommands(argparse._SubParsersAction):  # type: ignore[type-arg]
    """Subcommands whose parsers are built only when chosen.

    :meth:`add_lazy` registers a name and its help line (all ``--help`` of the parent shows);
    the builder, which may import what it needs, runs when the name is parsed and must add the
    subcommand's parser with ``add_parser(name, ...)``.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._builders: dict[str, Callable[[Subcommands], None]] = {}

    def add_lazy(
        self,
        name: str,
        *,
        help: str,
        build: Callable[[Subcommands], None],
    ) -> None:
        """Register `name` with its `help` line; `build(self)` adds its parser when chosen."""
        self.add_parser(name, help=help)
        self._builders[name] = build

    def __call__(
        self,
        parser: argparse.ArgumentParser,
        namespace: argparse.Namespace,
        values: str | Sequence[Any] | None,
        option_string: str | None = None,
    ) -> None:
        assert isinstance(values, Sequence) and values
        name = values[0]
        build = self._builders.pop(name, None)
        if build is not None:
            del self._name_parser_map[name]
            self._choices_actions = [a for a in self._choices_actions if a.dest != name]
            build(self)
            if name not in self._name_parser_map:  # pragma: no cover - a builder's bug
                raise RuntimeError(f"the builder of subcommand {name!r} did not add it")
        super().__call__(parser, namespace, values, option_string)


def add_lazy_subcommand(
    sub: Subcommands,
    name: str,
    *,
    help: str,
    build: Callable[[Subcommands], None],
) -> None:
    """Add subcommand `name` to `sub`, lazily if `sub` is a :class:`LazySubcommands`.

    Parameters
    ----------
    sub : argparse subparsers
        Where to add it.
    name, help : str
        The subcommand and its help line.
    build : callable
        ``build(sub)`` adds the parser (``sub.add_parser(name, ...)``); called at once unless
        `sub` can wait until `name` is chosen.
    """
    if isinstance(sub, LazySubcommands):
        sub.add_lazy(name, help=help, build=build)
    else:
        build(sub)
