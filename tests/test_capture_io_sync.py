"""Frame synchronisation: the toolbox's get_synched_frames.m on hand-made timestamp sequences."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from nyud.capture.sync import monotone_nearest, synchronise, toolbox_host_time


def d(t: float, dev: int = 1) -> str:
    return f"d-{t:f}-{dev}.pgm"


def r(t: float, dev: int = 1) -> str:
    return f"r-{t:f}-{dev}.ppm"


def a(t: float, dev: int = 1) -> str:
    return f"a-{t:f}-{dev}.dump"


def test_host_time_is_the_first_field():
    assert toolbox_host_time("d-1316653580.471513-1316138413.pgm") == 1316653580.471513
    assert toolbox_host_time("r-12942.665769-31455701.ppm") == 12942.665769
    assert math.isnan(toolbox_host_time("INDEX.txt"))
    assert math.isnan(toolbox_host_time("d-abc-12.pgm"))


def test_pointer_hand_cases():
    assert monotone_nearest([1.0, 2.0, 3.0], [0.9, 2.1, 2.2]) == [0, 1, 2]
    # tie: |1.0 - 0.5| == |1.0 - 1.5| -> the pointer advances to the later one
    assert monotone_nearest([1.0], [0.5, 1.5]) == [1]
    # reuse: one RGB frame serves three depth frames
    assert monotone_nearest([1.0, 1.1, 1.2], [1.05]) == [0, 0, 0]
    assert monotone_nearest([1.0, 1.05, 1.2], [0.0, 1.1, 5.0]) == [1, 1, 1]
    # never backwards: the second depth frame's exact match (index 0) is behind the pointer
    assert monotone_nearest([1.0, 0.5], [0.5, 1.0]) == [1, 1]
    # a local minimum stops the pointer even if a later candidate is exact
    assert monotone_nearest([2.0], [1.8, 3.0, 2.0]) == [0]
    # a tie chain: every step is a tie, so the pointer walks to the end of it
    assert monotone_nearest([0.0], [-1.0, 1.0, -1.0, 1.0]) == [3]
    assert monotone_nearest([1.0], []) == []


@given(
    st.lists(st.integers(0, 400), min_size=1, max_size=30),
    st.lists(st.integers(0, 400), min_size=1, max_size=30),
)
def test_pointer_on_sorted_streams_is_last_nearest(primary, candidates):
    """On sorted streams the pointer ends at the LAST candidate of minimal |dt| (ties advance)."""
    p = sorted(v / 8 for v in primary)  # multiples of 1/8 are exact: real ties happen
    c = sorted(v / 8 for v in candidates)
    got = monotone_nearest(p, c)
    for t, j in zip(p, got):
        best = min(abs(t - v) for v in c)
        expected = max(k for k, v in enumerate(c) if abs(t - v) == best)
        assert j == expected


def test_synchronise_depth_primary_with_accel_and_index_ignored():
    names = ["INDEX.txt", r(10.00), d(10.015), a(10.01), a(10.03), r(10.04), d(10.06), a(10.07),
             d(10.09)]
    res = synchronise(names)
    assert [f.depth for f in res.frames] == [d(10.015), d(10.06), d(10.09)]
    assert [f.rgb for f in res.frames] == [r(10.00), r(10.04), r(10.04)]  # r(10.04) reused
    assert [f.accel for f in res.frames] == [a(10.01), a(10.07), a(10.07)]
    assert res.frames[1].rgb_gap == pytest.approx(0.02)
    assert res.drops == [] and res.unparsed == []
    assert res.frames[0].stem == "d-10.015000-1"


def test_synchronise_exact_tie_advances():
    names = [r(1.0), r(3.0), d(2.0)]
    res = synchronise(names)
    assert res.frames[0].rgb == r(3.0)


def test_lexicographic_order_as_the_toolbox():
    # '10.5' sorts before '9.5': the toolbox takes depth 10.5 first, then 9.5
    names = [d(9.5), d(10.5), r(9.5), r(10.5)]
    res = synchronise(names)
    assert [f.depth for f in res.frames] == [d(10.5), d(9.5)]
    # lexicographic RGB list is [10.5, 9.5]: for depth 10.5 the pointer stays on r(10.5);
    # for depth 9.5 it advances to r(9.5)
    assert [f.rgb for f in res.frames] == [r(10.5), r(9.5)]
    numeric = synchronise(names, order="numeric")
    assert [f.depth for f in numeric.frames] == [d(9.5), d(10.5)]
    assert [f.rgb for f in numeric.frames] == [r(9.5), r(10.5)]


def test_max_gap_drops_frames_and_detaches_accel():
    names = [r(1.0), d(1.01), a(0.5), d(2.0), r(2.05), d(3.0)]
    res = synchronise(names, max_gap=0.1)
    assert [f.depth for f in res.frames] == [d(1.01), d(2.0)]
    assert all(f.accel is None for f in res.frames)
    drops = {(x.depth, x.stream) for x in res.drops}
    assert drops == {(d(1.01), "accel"), (d(2.0), "accel"), (d(3.0), "rgb")}
    far = [x for x in res.dropped_frames][0]
    assert far.other == r(2.05) and abs(far.gap - 0.95) < 1e-9
    assert res.summary() == {"frames": 2, "dropped_frames": 1, "detached_accel": 2,
                             "unparsed_names": 0}
    # without max_gap it is the toolbox: nothing dropped, the far matches kept
    plain = synchronise(names)
    assert len(plain.frames) == 3 and plain.drops == []


def test_no_rgb_and_unparsed_are_reported():
    res = synchronise([d(1.0), "d-garbage.pgm", a(1.0)])
    assert res.frames == []
    assert res.unparsed == ["d-garbage.pgm"]
    assert res.dropped_frames[0].reason == "the scene has no RGB frame"


def matlab_transcription(t_depth, t_rgb):
    """get_synched_frames.m's RGB loop transcribed literally, 1-based indices and all."""
    num_rgb = len(t_rgb)
    jj = 1
    out = []
    for ii in range(1, len(t_depth) + 1):
        t_diff = abs(t_depth[ii - 1] - t_rgb[jj - 1])
        while jj < num_rgb:
            tmp_diff = abs(t_depth[ii - 1] - t_rgb[jj + 1 - 1])
            if tmp_diff > t_diff:
                break
            t_diff = tmp_diff
            jj = jj + 1
        out.append(jj - 1)
    return out


@given(
    st.lists(st.integers(0, 60), min_size=1, max_size=25),
    st.lists(st.integers(0, 60), min_size=1, max_size=25),
)
def test_pointer_equals_matlab_transcription_on_any_order(primary, candidates):
    p = [v / 4 for v in primary]  # unsorted, with exact ties
    c = [v / 4 for v in candidates]
    assert monotone_nearest(p, c) == matlab_transcription(p, c)


@given(st.lists(st.tuples(st.sampled_from("dra"), st.integers(0, 3000)), min_size=1, max_size=40,
                unique=True))
def test_synchronise_matches_transcription_on_file_names(files):
    """Names with 1-4 digit seconds: the lexicographic sort differs from the numeric one."""
    ext = {"d": "pgm", "r": "ppm", "a": "dump"}
    names = [f"{k}-{v / 10:f}-{i}.{ext[k]}" for i, (k, v) in enumerate(files)]
    res = synchronise(names)
    ordered = sorted(names)
    depth = [n for n in ordered if n[0] == "d"]
    rgb = [n for n in ordered if n[0] == "r"]
    accel = [n for n in ordered if n[0] == "a"]
    if not rgb:
        assert res.frames == [] and len(res.dropped_frames) == len(depth)
        return
    t = toolbox_host_time
    expected_rgb = matlab_transcription([t(n) for n in depth], [t(n) for n in rgb])
    assert [f.depth for f in res.frames] == depth
    assert [f.rgb for f in res.frames] == [rgb[j] for j in expected_rgb]
    if accel:
        expected_accel = matlab_transcription([t(n) for n in depth], [t(n) for n in accel])
        assert [f.accel for f in res.frames] == [accel[j] for j in expected_accel]
    else:
        assert all(f.accel is None for f in res.frames)
