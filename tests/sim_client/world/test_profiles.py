"""Rate profiles: validation, pieces, and the named profiles (Melbourne diurnal, step)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_client.world import (
    MELBOURNE_HOURLY_MEANS,
    PROFILES,
    RateProfile,
    constant_profile,
    diurnal_profile,
    melbourne_hourly_means,
    profile,
    step_profile,
)

_ROOT = Path(__file__).resolve().parents[3]
_CSV_NAME = "melbourne_pedestrian_2015-2016.csv"
# shared/ lies beside the work tree (also beside CI's fresh clone).
_CSV = next(
    (
        p
        for p in (
            _ROOT.parent / "shared" / "data" / _CSV_NAME,
            Path("/work/shared/data", _CSV_NAME),
        )
        if p.is_file()
    ),
    None,
)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"name": ""}, "name"),
        ({"name": 3}, "name"),
        ({"description": None}, "description"),
        ({"breaks_s": ()}, "breaks_s"),
        ({"breaks_s": (1.0, 2.0)}, "breaks_s"),
        ({"breaks_s": (0.0, 0.0)}, "breaks_s"),
        ({"breaks_s": (0.0, 5.0, 4.0)}, "breaks_s"),
        ({"breaks_s": (0.0, math.nan)}, r"breaks_s\[1\]"),
        ({"breaks_s": (0.0, "1")}, r"breaks_s\[1\]"),
        ({"breaks_s": 0.0}, "breaks_s"),
        ({"factors": ()}, "factors"),
        ({"factors": ((1.0,),)}, r"factors\[0\]"),
        ({"factors": ((1.0, 1.0), (1.0, -0.5))}, r"factors\[1\]"),
        ({"factors": ((1.0, math.inf),)}, r"factors\[0\]"),
        ({"factors": ((1.0, True),)}, r"factors\[0\]"),
        ({"factors": (1.0, 2.0)}, r"factors\[0\]"),
    ],
)
def test_validation_errors_name_the_field(kwargs: dict[str, object], field: str) -> None:
    fields: dict[str, object] = {
        "name": "p",
        "breaks_s": (0.0, 10.0),
        "factors": ((1.0, 2.0),),
        "description": "d",
    }
    fields.update(kwargs)
    with pytest.raises(ValueError, match=f"RateProfile.{field}"):
        RateProfile(**fields)  # type: ignore[arg-type]


def test_fields_are_normalised_to_float_tuples() -> None:
    p = RateProfile("p", [0, 10], [[1, 2], (0, 3)])  # type: ignore[arg-type]
    assert p.breaks_s == (0.0, 10.0) and p.factors == ((1.0, 2.0), (0.0, 3.0))
    assert all(isinstance(x, float) for row in p.factors for x in row)
    assert not p.is_constant
    assert RateProfile("ones", (0.0, 5.0), ((1.0, 1.0), (1, 1))).is_constant


def test_factor_by_pattern_and_time() -> None:
    p = RateProfile("p", (0.0, 10.0, 20.0), ((1.0, 2.0, 3.0), (4.0, 5.0, 6.0)))
    assert [p.factor(0, t) for t in (-1e9, 0.0, 9.99, 10.0, 19.0, 20.0, 1e9)] == [
        1.0,
        1.0,
        1.0,
        2.0,
        2.0,
        3.0,
        3.0,
    ]
    assert [p.factor(r, 15.0) for r in range(5)] == [2.0, 5.0, 2.0, 5.0, 2.0]
    with pytest.raises(ValueError, match="route"):
        p.factor(-1, 0.0)
    with pytest.raises(ValueError, match="route"):
        p.pieces(True, 0.0, 1.0)
    with pytest.raises(ValueError, match="end"):
        p.pieces(0, 5.0, 4.0)
    with pytest.raises(ValueError, match="start"):
        p.pieces(0, math.nan, 4.0)
    assert p.pieces(0, 3.0, 3.0) == []
    assert p.pieces(1, -5.0, 25.0) == [(-5.0, 10.0, 4.0), (10.0, 20.0, 5.0), (20.0, 25.0, 6.0)]


_PROFILE_PIECES = st.lists(
    st.floats(1.0, 500.0, allow_nan=False), min_size=0, max_size=5, unique=True
).map(lambda xs: (0.0, *sorted(xs)))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    breaks=_PROFILE_PIECES,
    data=st.data(),
    start=st.floats(-100.0, 600.0),
    length=st.floats(0.0, 700.0),
    route=st.integers(0, 5),
)
def test_pieces_cover_the_interval_exactly(
    breaks: tuple[float, ...], data: st.DataObject, start: float, length: float, route: int
) -> None:
    rows = data.draw(
        st.lists(st.tuples(*[st.floats(0.0, 3.0) for _ in breaks]), min_size=1, max_size=3)
    )
    p = RateProfile("p", breaks, tuple(rows))
    end = start + length
    pieces = p.pieces(route, start, end)
    if start == end:
        assert pieces == []
        return
    assert pieces[0][0] == start and pieces[-1][1] == end
    for (_, a1, _), (b0, _, _) in itertools.pairwise(pieces):
        assert a1 == b0
    for t0, t1, f in pieces:
        assert t0 < t1
        assert f == p.factor(route, t0)
        assert not any(t0 < b < t1 for b in breaks[1:])  # no break inside a piece


def test_constant_profile_is_the_papers_world() -> None:
    p = constant_profile()
    assert p.name == "constant" and p.breaks_s == (0.0,) and p.factors == ((1.0,),)
    assert p.is_constant and p.description
    assert p.mean_factor(3, 3600.0) == 1.0
    assert p.pieces(0, -10.0, 50.0) == [(-10.0, 50.0, 1.0)]


@pytest.mark.parametrize("duration", [600.0, 3600.0, 4 * 3600.0, 1234.5])
def test_diurnal_profile_keeps_every_routes_mean_rate(duration: float) -> None:
    p = diurnal_profile(duration)
    assert p.name == "diurnal"
    assert len(p.factors) == 4 and len(p.breaks_s) == 16
    assert p.breaks_s[-1] < duration
    assert p.breaks_s[1] == pytest.approx(duration / 16)
    for r in range(8):
        assert p.mean_factor(r, duration) == pytest.approx(1.0, abs=1e-12)
    assert "City of Melbourne" in p.description and "tsibble" in p.description


def test_diurnal_factors_are_the_normalised_hourly_means() -> None:
    p = diurnal_profile(3600.0, first_hour=8, last_hour=20)
    assert len(p.breaks_s) == 12 and p.breaks_s[1] == 300.0
    for k, sensor in enumerate(sorted(MELBOURNE_HOURLY_MEANS)):
        kept = MELBOURNE_HOURLY_MEANS[sensor][8:20]
        mean = sum(kept) / len(kept)
        assert p.factors[k] == pytest.approx([v / mean for v in kept], rel=1e-12)
    # Southern Cross Station (pattern 3) peaks in the 8-9 am rush, Birrarung Marr (0) does not.
    full = diurnal_profile(16 * 60.0)
    assert max(range(16), key=lambda h: full.factors[3][h]) == 1
    assert full.factor(3, 90.0) > 2.0 > full.factor(0, 90.0)
    for bad in ({"first_hour": 5, "last_hour": 5}, {"last_hour": 25}):
        with pytest.raises(ValueError, match="first_hour and last_hour"):
            diurnal_profile(3600.0, **bad)
    with pytest.raises(ValueError, match="first_hour must be >= 0"):
        diurnal_profile(3600.0, first_hour=-1)
    with pytest.raises(ValueError, match="first_hour"):
        diurnal_profile(3600.0, first_hour=7.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="duration_s"):
        diurnal_profile(0.0)


def test_the_shipped_table_has_four_sensors_of_24_hours() -> None:
    assert list(MELBOURNE_HOURLY_MEANS) == sorted(MELBOURNE_HOURLY_MEANS)
    assert len(MELBOURNE_HOURLY_MEANS) == 4
    for values in MELBOURNE_HOURLY_MEANS.values():
        assert len(values) == 24
        assert all(v > 0 and round(v, 1) == v for v in values)


@pytest.mark.skipif(_CSV is None, reason=f"shared/data/{_CSV_NAME} is not available")
def test_the_shipped_table_is_derived_from_the_csv() -> None:
    assert _CSV is not None
    assert melbourne_hourly_means(_CSV) == MELBOURNE_HOURLY_MEANS


def test_hourly_means_of_a_small_csv(tmp_path: Path) -> None:
    rows = ["sensor,date_time_local,hour,count"]
    for sensor, base in (("B", 10), ("A", 0)):
        for hour in range(24):
            # 2016-02-05 is a Friday, 2016-02-06 a Saturday (ignored), 2016-02-08 a Monday.
            rows.append(f"{sensor},2016-02-05T{hour:02d}:00:00+11:00,{hour},{base + hour}")
            rows.append(f"{sensor},2016-02-06T{hour:02d}:00:00+11:00,{hour},100000")
            rows.append(f"{sensor},2016-02-08T{hour:02d}:00:00+11:00,{hour},{base + hour + 1}")
    path = tmp_path / "counts.csv"
    path.write_text("\n".join(rows) + "\n")
    means = melbourne_hourly_means(path)
    assert list(means) == ["A", "B"]
    assert means["A"] == tuple(h + 0.5 for h in range(24))
    assert means["B"] == tuple(10 + h + 0.5 for h in range(24))
    missing = tmp_path / "missing.csv"
    missing.write_text("\n".join(rows[:-3]) + "\n")  # drops hour 23 of sensor A
    with pytest.raises(ValueError, match="'A' has no weekday counts at 23h"):
        melbourne_hourly_means(missing)


def test_step_profile_moves_the_demand() -> None:
    p = step_profile(3600.0)
    assert p.breaks_s == (0.0, 1800.0) and p.factors == ((1.5, 0.5), (0.5, 1.5))
    assert [p.mean_factor(r, 3600.0) for r in range(4)] == [1.0] * 4
    assert p.factor(0, 1799.0) == p.factor(1, 1800.0) == 1.5
    late = step_profile(3600.0, at_s=2700.0)
    assert late.breaks_s == (0.0, 2700.0)
    assert late.mean_factor(0, 3600.0) == pytest.approx(1.25)
    assert "2700" in late.description
    for at in (0.0, 3600.0, -1.0, math.nan):
        with pytest.raises(ValueError, match="at_s"):
            step_profile(3600.0, at_s=at)


def test_profiles_by_name() -> None:
    assert PROFILES == ("constant", "diurnal", "step")
    assert profile("constant", 60.0) == constant_profile()
    assert profile("diurnal", 7200.0) == diurnal_profile(7200.0)
    assert profile("step", 7200.0) == step_profile(7200.0)
    for name in PROFILES:
        assert profile(name, 900.0).name == name
    with pytest.raises(ValueError, match=r"one of \('constant', 'diurnal', 'step'\)"):
        profile("Diurnal", 3600.0)
    with pytest.raises(ValueError, match="duration_s"):
        profile("constant", -1.0)
