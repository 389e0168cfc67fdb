"""Reproductions of the paper's experiments (``hailfleet-sim experiment paper``).

The names below are loaded from :mod:`sim_client.experiments.paper` when first used, so that
importing a submodule (the command line's argument parsers, say) does not import the engine.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim_client.experiments.paper import (
        ETAS,
        EXPERIMENTS,
        OUR_PLANNERS,
        EpisodeFn,
        EpisodeSpec,
        PaperConfig,
        episode_specs,
        run_episode,
        run_paper,
        write_outputs,
    )

__all__ = [
    "ETAS",
    "EXPERIMENTS",
    "OUR_PLANNERS",
    "EpisodeFn",
    "EpisodeSpec",
    "PaperConfig",
    "episode_specs",
    "run_episode",
    "run_paper",
    "write_outputs",
]


def __getattr__(name: str) -> Any:
    if name in __all__:
        return getattr(importlib.import_module("sim_client.experiments.paper"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
