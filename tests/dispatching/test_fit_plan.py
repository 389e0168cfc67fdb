"""fit_plan: a plan cut down to the free fleet gives up open slots, never held ones."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from app.dispatching.service import fit_plan


@st.composite
def _cases(draw: st.DrawFn) -> tuple[list[int], list[int], int, list[float]]:
    n = draw(st.integers(1, 8))
    plan = draw(st.lists(st.integers(0, 3), min_size=n, max_size=n))
    held = draw(st.lists(st.integers(-1, n - 1), max_size=10))
    n_free = draw(st.integers(len(held), len(held) + 6))
    expected = draw(st.lists(st.floats(0, 10), min_size=n, max_size=n))
    return plan, held, n_free, expected


@given(_cases())
def test_open_slots_go_first_and_the_least_expected_of_them(
    case: tuple[list[int], list[int], int, list[float]],
) -> None:
    plan, held, n_free, expected = case
    # Free vehicles beyond those listed hold no slot.
    out = fit_plan(plan, held + [-1] * (n_free - len(held)), expected)
    want = np.array(plan)
    assert out.sum() == min(want.sum(), n_free)
    assert np.all((out >= 0) & (out <= want))
    h = np.array(held, dtype=int)
    taken = np.minimum(np.bincount(h[h >= 0], minlength=len(plan)), want)
    if taken.sum() <= n_free:
        # Every held slot the plan wants survives...
        assert np.all(out >= taken)
        # ...and an open slot is only given up if no open slot with fewer expected customers
        # (or as many, at a higher index) survives.
        cut = np.nonzero(out < want)[0]
        kept_open = np.nonzero(out > taken)[0]
        for c in cut:
            for k in kept_open:
                assert (expected[k], -k) > (expected[c], -c) or k == c
