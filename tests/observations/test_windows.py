"""Node windows against watermarks: each pedestrian counted once, against a brute force.

Windows here have small integer ends so that their union can be measured cell by cell.
"""

from __future__ import annotations

import random
from collections import Counter
from fractions import Fraction

import pytest
from hypothesis import given
from hypothesis import strategies as st

from app.engine import Network
from app.observations.delta import count_node_windows, resolve
from app.observations.schemas import BatchCreate
from app.observations.windows import NodeWindow, clip_window, count_windows
from app.scenarios import paper_campus_network_data
from tests.observations.reference import new_share, replay

NET = Network.from_dict(paper_campus_network_data(), route_links=5)


@st.composite
def _window(draw: st.DrawFn, node: int | None = None) -> NodeWindow:
    start = draw(st.integers(-20, 60))
    end = draw(st.integers(start + 1, start + 40))
    return (
        draw(st.integers(0, 3)) if node is None else node,
        start,
        end,
        draw(st.integers(0, 1000)),
    )


_windows = st.lists(_window(), max_size=12)


def _cells(windows: list[NodeWindow], node: int, after: int = 0) -> set[int]:
    """The unit cells ``(c - 1, c]`` of the node's windows after `after`: their union."""
    return {c for n, s, e, _ in windows if n == node for c in range(max(s, after) + 1, e + 1)}


@given(
    n=st.integers(0, 100_000),
    start=st.integers(-(10**12), 10**12),
    length=st.integers(1, 10**11),
    watermark=st.integers(0, 2 * 10**12),
)
def test_a_window_counts_the_rounded_share_after_the_watermark(
    n: int, start: int, length: int, watermark: int
) -> None:
    end = start + length
    counted, mark = clip_window(n, start, end, watermark)
    assert mark == max(watermark, end)
    assert counted == round(n * new_share(start, end, watermark))  # exact, half to even
    assert 0 <= counted <= n  # never more than was reported
    if start >= watermark:
        assert counted == n  # wholly after the watermark: counted whole
    if end <= watermark:
        assert counted == 0  # counted already


@st.composite
def _in_order(draw: st.DrawFn) -> list[NodeWindow]:
    """Windows whose starts and ends both grow (as shuttles reporting in event-time order)."""
    starts = sorted(draw(st.lists(st.integers(-20, 60), max_size=12)))
    out: list[NodeWindow] = []
    end = -(10**9)
    for s in starts:
        end = max(end, s + draw(st.integers(1, 40)))
        out.append((draw(st.integers(0, 3)), s, end, 0))
    return out


@given(windows=_windows, ordered=_in_order(), per_cell=st.integers(1, 50))
def test_proportional_windows_count_the_length_of_their_union_at_most(
    windows: list[NodeWindow], ordered: list[NodeWindow], per_cell: int
) -> None:
    """Pedestrians spread evenly (`per_cell` per unit of time): a window counts exactly its new
    cells, so all together never count a cell twice, and miss none after time 0 (the first
    watermark) when they come in order."""

    def even(ws: list[NodeWindow]) -> list[NodeWindow]:
        return [(n, s, e, per_cell * (e - s)) for n, s, e, _ in ws]

    counted, marks = count_windows(even(windows), {})
    for node in {w[0] for w in windows}:
        assert counted[node] <= per_cell * len(_cells(windows, node))
        assert marks[node] == max(0, *(e for n, _s, e, _ in windows if n == node))
    counted, _marks = count_windows(even(ordered), {})
    for node in {w[0] for w in ordered}:
        assert counted[node] == per_cell * len(_cells(ordered, node))


@given(windows=_windows, start=st.dictionaries(st.integers(0, 3), st.integers(0, 80)))
def test_counting_is_the_reference_replay(windows: list[NodeWindow], start: dict[int, int]) -> None:
    watched: list[int] = []
    counted, marks = count_windows(windows, start, watched=watched)
    named = [(str(n), s, e, k) for n, s, e, k in windows]
    expected_watched: Counter[str] = Counter()
    expected, expected_marks = replay(
        named, {str(n): m for n, m in start.items()}, expected_watched
    )
    assert {str(n): c for n, c in counted.items() if c} == {n: c for n, c in expected.items() if c}
    by_node: Counter[str] = Counter()
    for w, us in zip(windows, watched, strict=True):
        by_node[str(w[0])] += us
    assert +by_node == +expected_watched
    assert {str(n): m for n, m in marks.items()} == {
        n: m for n, m in expected_marks.items() if n in {str(w[0]) for w in windows}
    }
    for node, total in counted.items():
        assert 0 <= total <= sum(k for n, _s, _e, k in windows if n == node)


@given(windows=_windows)
def test_the_same_windows_again_count_nothing(windows: list[NodeWindow]) -> None:
    """A second shuttle reporting exactly what the first did adds nothing."""
    _counted, marks = count_windows(windows, {})
    again, marks_again = count_windows(windows, marks)
    assert set(again.values()) <= {0}
    assert marks_again == marks


@given(windows=_windows)
def test_nodes_are_independent(windows: list[NodeWindow]) -> None:
    counted, marks = count_windows(windows, {})
    for node in {w[0] for w in windows}:
        alone = count_windows([w for w in windows if w[0] == node], {})
        assert (alone[0][node], alone[1][node]) == (counted[node], marks[node])


@given(windows=st.lists(_window(), max_size=12, unique_by=lambda w: w[2]), seed=st.integers())
def test_a_batch_s_windows_count_in_time_order_however_they_are_listed(
    windows: list[NodeWindow], seed: int
) -> None:
    """Observations of one batch at distinct times: listed in any order, the same counts."""

    def body(ws: list[NodeWindow]) -> BatchCreate:
        items = [
            {
                "node": NET.node_ids[n],
                "non_customers": k,
                "window_s": (e - s) / 10,
                "time": (e + 20) / 10,  # 0.1 s units, all times at or after 0
            }
            for n, s, e, k in ws
        ]
        return BatchCreate(seq=1, event_time=100.0, node_observations=items)

    shuffled = windows[:]
    random.Random(seed).shuffle(shuffled)
    results = []
    for ws in (windows, shuffled):
        d = resolve(body(ws), NET, 300.0)
        count_node_windows(d, {})
        results.append((dict(d.node_non_customers), d.node_observed_until))
    assert results[0] == results[1]
    in_time = sorted(windows, key=lambda w: w[2])
    shifted = [(n, (s + 20) * 100_000, (e + 20) * 100_000, k) for n, s, e, k in in_time]
    assert results[0] == count_windows(shifted, {})


def test_resolve_lists_windows_in_time_then_position_order_and_counts_only_when_asked() -> None:
    node = NET.node_ids[5]
    batch = BatchCreate.model_validate(
        {
            "seq": 1,
            "event_time": 50.0,
            "node_observations": [
                {"node": node, "non_customers": 3, "window_s": 10.0, "time": 50.0},
                {"node": node, "non_customers": 5, "window_s": 20.0, "time": 40.0},
                {"node": node, "non_customers": 7, "window_s": 1e-9, "time": 40.0},
            ],
        }
    )
    d = resolve(batch, NET, 300.0)
    assert d.node_windows == [
        (5, 20_000_000, 40_000_000, 5),
        (5, 39_999_999, 40_000_000, 7),  # at least 1 us, as link windows
        (5, 40_000_000, 50_000_000, 3),
    ]
    assert not d.node_non_customers and not d.node_observed_until
    count_node_windows(d, {5: 30_000_000})
    # Half of (20, 40] is new: 2.5 -> 2; (39.999999, 40] is counted already; (40, 50] whole.
    assert (d.node_non_customers, d.node_observed_until) == ({5: 2 + 0 + 3}, {5: 50_000_000})


def test_a_window_must_end_after_it_starts() -> None:
    with pytest.raises(ValueError, match="ends after it starts"):
        clip_window(1, 5, 5, 0)


def test_rounding_is_half_to_even_and_exact() -> None:
    assert clip_window(3, 0, 6, 1) == (2, 6)  # 3 * 5 / 6 = 2.5 -> 2
    assert clip_window(5, 0, 2, 1) == (2, 2)  # 2.5 -> 2
    assert clip_window(7, 0, 2, 1) == (4, 2)  # 3.5 -> 4
    assert clip_window(7, 0, 3, 1) == (5, 3)  # 4.67 -> 5
    big = 86_400_000_000  # the longest window, at the latest time
    counted, _ = clip_window(99_999, 10**18 - big, 10**18, 10**18 - big // 3)
    assert counted == round(Fraction(99_999 * (big // 3), big)) == 33_333
