"""What makes a retry recognisable: the digest of the logged text, else equal canonical texts."""

from __future__ import annotations

import hashlib
import json
from typing import Any

import pytest
from pydantic import ValidationError

from app.engine import Network
from app.errors import Conflict, Invalid
from app.observability import Metrics
from app.observations.schemas import BatchCreate, read_logged
from app.observations.service import canonical_text, ingest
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


def test_equal_batches_have_equal_canonical_texts_however_spelled() -> None:
    body = {"seq": 3, "event_time": 1, "pickups": [{"node": "a", "time": 1}]}
    respelled = '{"pickups": [{"time": 1.0, "node": "a"}], "event_time": 1.0, "seq": 3}'
    a = BatchCreate.model_validate(body)
    b = BatchCreate.model_validate_json(respelled)
    assert canonical_text(a) == canonical_text(b)
    other = BatchCreate.model_validate({**body, "event_time": 2})
    assert canonical_text(other) != canonical_text(a)
    assert read_logged(canonical_text(a)) == a


def test_a_body_only_json_loads_accepts_is_read_back_as_it_was_accepted() -> None:
    # pydantic-core refuses a byte order mark; json.loads of the bytes, and so FastAPI's
    # validation and the service's fallback, take it.
    text = '\ufeff{"seq": 1, "event_time": 1, "pickups": [{"node": "n1", "time": 1}]}'
    with pytest.raises(ValidationError):
        BatchCreate.model_validate_json(text)
    assert read_logged(text).pickups[0].node == "n1"


@pytest.mark.parametrize("logged", ["canonical", "as sent", "legacy"])
def test_a_retry_is_recognised_however_either_was_spelled_and_a_changed_body_conflicts(
    ctx: _Memory, logged: str
) -> None:
    batch = BatchCreate.model_validate(_body(ctx, 1))
    sent = json.dumps(_body(ctx, 1), indent=1)
    with ctx.stores.write() as store:
        if logged == "legacy":  # logged by an older version: sorted keys and their digest
            network_id, _ = store.current_network()
            text = json.dumps(batch.model_dump(mode="json"), sort_keys=True)
            assert store.log_batch(
                vehicle_id="v",
                seq=1,
                digest=hashlib.sha256(text.encode()).hexdigest(),
                body=text,
                network_id=network_id,
                event_time=batch.event_time,
                n_observations=1,
            )
        else:
            body = sent if logged == "as sent" else None
            assert not ingest(store, ctx, "v", batch, text=body).duplicate
    with ctx.stores.read() as store:
        entry = store.batch("v", 1)
    assert entry is not None
    if logged != "legacy":
        assert entry[2] == (sent if logged == "as sent" else canonical_text(batch))
    for again_body in (None, sent, json.dumps(_body(ctx, 1))):
        with ctx.stores.write() as store:
            again = ingest(store, ctx, "v", batch, text=again_body)
        assert again.duplicate and again.observations == 1
    changed = _body(ctx, 1, pedestrians=3)
    with pytest.raises(Conflict), ctx.stores.write() as store:
        ingest(
            store,
            ctx,
            "v",
            BatchCreate.model_validate(changed),
            text=json.dumps(changed, indent=1),
        )


def test_a_rejected_batch_leaves_its_seq_free(ctx: _Memory) -> None:
    bad = _body(ctx, 1)
    bad["link_counts"][0]["time"] = 6.0  # after the batch's event time
    with pytest.raises(Invalid, match=r"link_counts\[0\]\.time"), ctx.stores.write() as store:
        ingest(store, ctx, "v", BatchCreate.model_validate(bad))
    with ctx.stores.read() as store:
        assert store.batch("v", 1) is None
    with ctx.stores.write() as store:
        assert not ingest(store, ctx, "v", BatchCreate.model_validate(_body(ctx, 1))).duplicate
