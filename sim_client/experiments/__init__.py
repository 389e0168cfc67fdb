"""Reproductions of the paper's experiments (``hailfleet-sim experiment paper``)."""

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
