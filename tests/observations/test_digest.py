"""What makes a retry recognisable: the canonical digest of a batch, old and new."""

from __future__ import annotations

import json
from typing import Any

import pytest

from app.engine import Network
from app.errors import Conflict, Invalid
from app.observability import Metrics
from app.observations.schemas import BatchCreate
from app.observations.service import digest_of, ingest, legacy_digest_of
from app.scenarios import paper_campus_network_data
from app.settings import Settings
from app.store.memory import MemoryStores
from tests.conftest import make_settings


class _Memory:
    def __init__(self, settings: Settings, net: Network) -> None:
        self.settings = settings
        self.metrics = Metrics()
        self.stores = MemoryStores(net)


@pytest.fixture
def ctx() -> _Memory:
    net = Network.from_dict(paper_campus_network_data(0))
    return _Memory(make_settings("sqlite://"), net)


def _body(ctx: _Memory, seq: int, pedestrians: int = 2) -> dict[str, Any]:
    with ctx.stores.read() as store:
        _, net = store.current_network()
    return {
        "seq": seq,
        "event_time": 5.0,
        "link_counts": [
            {"link": net.link_ids[0], "pedestrians": pedestrians, "window_s": 2, "time": 5}
        ],
    }


def test_equal_batches_have_equal_digests_however_spelled() -> None:
    body = {"seq": 3, "event_time": 1, "pickups": [{"node": "a", "time": 1}]}
    respelled = '{"pickups": [{"time": 1.0, "node": "a"}], "event_time": 1.0, "seq": 3}'
    a = BatchCreate.model_validate(body)
    b = BatchCreate.model_validate_json(respelled)
    assert digest_of(a) == digest_of(b)
    assert legacy_digest_of(a) == legacy_digest_of(b)
    other = BatchCreate.model_validate({**body, "event_time": 2})
    assert digest_of(other)[1] != digest_of(a)[1]
    assert legacy_digest_of(other) != legacy_digest_of(a)


def test_the_logged_text_is_the_batch() -> None:
    batch = BatchCreate.model_validate({"seq": 1, "event_time": 2.5, "status": None})
    text, digest = digest_of(batch)
    assert BatchCreate.model_validate_json(text) == batch
    assert json.loads(text)["event_time"] == 2.5
    assert len(digest) == 64 and digest != legacy_digest_of(batch)


@pytest.mark.parametrize("legacy", [False, True])
def test_a_retry_matches_either_digest_and_a_changed_body_conflicts(
    ctx: _Memory, legacy: bool
) -> None:
    batch = BatchCreate.model_validate(_body(ctx, 1))
    with ctx.stores.write() as store:
        if legacy:  # logged by an older version of the service
            network_id, _ = store.current_network()
            assert store.log_batch(
                vehicle_id="v",
                seq=1,
                digest=legacy_digest_of(batch),
                body=json.dumps(batch.model_dump(mode="json"), sort_keys=True),
                network_id=network_id,
                event_time=batch.event_time,
                n_observations=1,
            )
        else:
            assert not ingest(store, ctx, "v", batch).duplicate
    with ctx.stores.write() as store:
        again = ingest(store, ctx, "v", batch)
    assert again.duplicate and again.observations == 1
    changed = BatchCreate.model_validate(_body(ctx, 1, pedestrians=3))
    with pytest.raises(Conflict), ctx.stores.write() as store:
        ingest(store, ctx, "v", changed)


def test_a_rejected_batch_leaves_its_seq_free(ctx: _Memory) -> None:
    bad = _body(ctx, 1)
    bad["link_counts"][0]["time"] = 6.0  # after the batch's event time
    with pytest.raises(Invalid, match=r"link_counts\[0\]\.time"), ctx.stores.write() as store:
        ingest(store, ctx, "v", BatchCreate.model_validate(bad))
    with ctx.stores.read() as store:
        assert store.batch("v", 1) is None
    with ctx.stores.write() as store:
        assert not ingest(store, ctx, "v", BatchCreate.model_validate(_body(ctx, 1))).duplicate
