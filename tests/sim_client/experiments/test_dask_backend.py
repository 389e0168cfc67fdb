"""The dask backend: episodes sent to a scheduler on 127.0.0.1 give the local results."""

from __future__ import annotations

import pytest

from sim_client.experiments import PaperConfig, run_paper
from tests.sim_client.experiments.fakes import fake_episode

distributed = pytest.importorskip("distributed")


def test_dask_cluster_gives_the_same_results() -> None:
    config = PaperConfig(runs=3, experiments=("ride_hailing",))
    with distributed.LocalCluster(
        n_workers=1,
        threads_per_worker=2,
        processes=False,
        protocol="tcp://",
        host="127.0.0.1",
        scheduler_port=0,
        dashboard_address=None,
    ) as cluster:
        remote = run_paper(
            config,
            episode_fn=fake_episode,
            backend="dask",
            scheduler=cluster.scheduler_address,
            n_jobs=2,
        )
    assert remote == run_paper(config, episode_fn=fake_episode)
