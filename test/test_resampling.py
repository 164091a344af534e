"""Tests of GridResampler: any input rate with jitter and drops onto the 0.1 s grid, causally."""

from __future__ import annotations

import math

from lc_predictor.road.resampling import GridResampler, ResamplerConfig
from lc_predictor.traffic.tracked_objects import ObjectFrame
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M
import numpy as np
import pytest

OMEGA = 2.0 * math.pi / 8.0  # lateral weaving, one period in 8 s
AMPLITUDE = 2.5  # m: d crosses both markings of lane 2
CURVE = 1.5  # m/s^2: |a| bound, so |s''| <= 1.5, |v''| <= 1.5
# bounds of |f''| per column s, d, v, vd, a (the interpolation error bound needs them)
SECOND_DERIVATIVE = np.array([CURVE, AMPLITUDE * OMEGA ** 2, CURVE,
                              AMPLITUDE * OMEGA ** 3, CURVE])
VEHICLES = (3, 7, 11)


def _state(vehicle: int, t: np.ndarray) -> dict[str, np.ndarray]:
    """Return the analytic state of one vehicle at times t (each vehicle has its own phase)."""
    phase = 0.7 * vehicle
    d = 1.5 * LANE_WIDTH_M + AMPLITUDE * np.sin(OMEGA * t + phase)
    return {'s': 10.0 * vehicle + 25.0 * t + CURVE * (1.0 - np.cos(t + phase)),
            'v': 25.0 + CURVE * np.sin(t + phase), 'a': CURVE * np.cos(t + phase), 'd': d,
            'vd': AMPLITUDE * OMEGA * np.cos(OMEGA * t + phase),
            'lane': np.floor(d / LANE_WIDTH_M).astype(np.int64) + 1}


def _message(t: float, vehicles: tuple[int, ...] = VEHICLES) -> ObjectFrame:
    """Return the objects a tracker reports at time t."""
    rows = [_state(v, np.array([t])) for v in vehicles]
    n = len(vehicles)
    return ObjectFrame(ids=list(vehicles), is_host=np.zeros(n, bool),
                       **{k: [r[k][0] for r in rows] for k in ('s', 'd', 'v', 'vd', 'a', 'lane')},
                       has_vd=np.ones(n, bool), has_a=np.ones(n, bool),
                       length=np.full(n, 4.5), width=np.full(n, 1.8))


def _stream(rate_hz: float, seconds: float, seed: int, *, jitter_s: float = 0.02,
            drop: float = 0.02) -> np.ndarray:
    """Return the stamps of a jittered stream with dropped messages (in arrival order)."""
    rng = np.random.default_rng(seed)
    nominal = np.arange(0.0, seconds, 1.0 / rate_hz)
    stamps = nominal + rng.uniform(-jitter_s, jitter_s, nominal.size)
    keep = rng.random(nominal.size) >= drop
    keep[[0, -1]] = True
    return np.sort(stamps[keep] + 1.0)


def _run(stamps: np.ndarray, resampler: GridResampler | None = None,
         vehicles_at=lambda t: VEHICLES) -> tuple[GridResampler, dict[int, ObjectFrame]]:
    """Push every stamp; return the resampler and the grid frames by index."""
    resampler = resampler or GridResampler()
    grid: dict[int, ObjectFrame] = {}
    for t in stamps:
        for k, frame in resampler.push(float(t), _message(float(t), vehicles_at(t))):
            assert k * FRAME_PERIOD_S <= t + 1e-9  # never ahead of the newest message
            assert k not in grid
            grid[k] = frame
    return resampler, grid


@pytest.mark.parametrize('rate_hz', [20.0, 12.5, 10.0])
def test_streams_give_the_10hz_values_within_the_interpolation_bound(rate_hz):
    """Jittered streams with 2 % drops give the analytic grid values within M g^2 / 8."""
    stamps = _stream(rate_hz, 30.0, seed=int(rate_hz * 10))
    resampler, grid = _run(stamps)
    gap = np.diff(stamps).max()
    # linear interpolation over a gap g errs by at most max|f''| g^2 / 8
    tolerance = SECOND_DERIVATIVE * gap ** 2 / 8.0 + 1e-9
    first = math.ceil((stamps[0] - 0.05) / FRAME_PERIOD_S)
    last = math.floor(stamps[-1] / FRAME_PERIOD_S)
    assert sorted(grid) == list(range(first, last + 1))  # every grid frame, none twice
    worst = np.zeros(5)
    for k, frame in grid.items():
        if k == first:
            continue  # the first frame may be moved back from the first sample
        assert frame.ids.tolist() == list(VEHICLES)
        for row, vehicle in enumerate(VEHICLES):
            truth = _state(vehicle, np.array([k * FRAME_PERIOD_S]))
            got = np.array([frame.s[row], frame.d[row], frame.v[row], frame.vd[row],
                            frame.a[row]])
            expected = np.array([truth[c][0] for c in ('s', 'd', 'v', 'vd', 'a')])
            worst = np.maximum(worst, np.abs(got - expected))
            lane = frame.lane[row]
            assert lane == truth['lane'][0] or abs(frame.d[row] - np.round(
                frame.d[row] / LANE_WIDTH_M) * LANE_WIDTH_M) < tolerance[1]
    assert np.all(worst <= tolerance), (worst, tolerance)
    report = resampler.report
    assert report.frames == len(grid)
    assert report.interpolated + report.extrapolated == len(VEHICLES) * len(grid)
    assert report.extrapolated <= len(VEHICLES)  # only the first frame, moved back
    assert report.not_reached == 0 and report.resets == 0 and not report.dropped
    assert report.rate_ok and abs(report.rate_hz - rate_hz) < 0.1 * rate_hz


@pytest.mark.parametrize('has_a', [True, False])
def test_the_speed_follows_the_accelerations_between_samples(has_a):
    """
    With accelerations, v between two samples lies on their cubic Hermite (error ~ g^4).

    v = 25 + 1.5 sin(t + phase) and a = dv/dt: the Hermite errs by at most
    max|d4v/dt4| g^4 / 384 (1.5 m/s^5); without accelerations (has_a false) v is linear,
    within M g^2 / 8 only.
    """
    stamps = _stream(12.5, 20.0, seed=7)
    resampler = GridResampler()
    worst = 0.0
    for t in stamps:
        message = _message(float(t))
        message.has_a[:] = has_a
        for k, frame in resampler.push(float(t), message):
            if k * FRAME_PERIOD_S < stamps[0]:
                continue  # the first frame, moved back from the first sample
            truth = [_state(v, np.array([k * FRAME_PERIOD_S]))['v'][0] for v in frame.ids]
            worst = max(worst, float(np.abs(frame.v - truth).max()))
    gap = np.diff(stamps).max()
    hermite_bound = CURVE * gap ** 4 / 384.0
    assert bool(worst <= hermite_bound + 1e-9) is has_a, (worst, hermite_bound)
    assert worst <= SECOND_DERIVATIVE[2] * gap ** 2 / 8.0 + 1e-9


@pytest.mark.parametrize('has_ad', [True, False])
def test_the_lateral_speed_follows_its_rates_between_samples(has_ad):
    """
    With rates of vd (ad, from a tracker's acceleration vector), vd lies on their Hermite.

    vd = A w cos(w t + phase), ad = -A w^2 sin(w t + phase): the Hermite errs by at most
    A w^5 g^4 / 384; with ad unknown (NaN, as road-frame input) vd stays linear.
    """
    stamps = _stream(12.5, 20.0, seed=5)
    resampler = GridResampler()
    worst = 0.0
    for t in stamps:
        message = _message(float(t))
        if has_ad:
            message.ad = np.array([-AMPLITUDE * OMEGA ** 2 * np.sin(OMEGA * t + 0.7 * v)
                                   for v in VEHICLES])
        for k, frame in resampler.push(float(t), message):
            if k * FRAME_PERIOD_S < stamps[0]:
                continue  # the first frame, moved back from the first sample
            truth = [_state(v, np.array([k * FRAME_PERIOD_S]))['vd'][0] for v in frame.ids]
            worst = max(worst, float(np.abs(frame.vd - truth).max()))
            assert (np.isfinite(frame.ad) if has_ad else np.isnan(frame.ad)).all()
    gap = np.diff(stamps).max()
    hermite_bound = AMPLITUDE * OMEGA ** 5 * gap ** 4 / 384.0
    assert bool(worst <= hermite_bound + 1e-9) is has_ad, (worst, hermite_bound)
    assert worst <= SECOND_DERIVATIVE[3] * gap ** 2 / 8.0 + 1e-9


@pytest.mark.parametrize('phase_s', [0.011, 0.031])
def test_a_track_missing_from_the_newest_message_is_carried_half_way_to_it(phase_s):
    """Vehicle 11 stops being reported: extrapolated from its last two, half-way to the next."""
    stamps = 1.0 + np.arange(0.0, 2.0, 0.05) + phase_s
    end = 2.0
    resampler, grid = _run(stamps, vehicles_at=lambda t: VEHICLES if t < end else (3, 7))
    last_sample = stamps[stamps < end][-1]
    reached = [k for k, f in grid.items() if 11 in f.ids.tolist()]
    # grid time 2.0 lies 0.039 s after its last sample and 0.011 s before the message without
    # it (phase 0.011: not reached), or 0.019 s after and 0.031 s before (phase 0.031: reached)
    assert max(reached) == math.floor((last_sample + 0.025) / FRAME_PERIOD_S)
    assert (max(reached) == 20) is (phase_s > 0.025)
    k = max(reached)
    frame = grid[k]
    row = frame.ids.tolist().index(11)
    tau = k * FRAME_PERIOD_S
    if tau > last_sample:
        previous = last_sample - 0.05
        truth = _state(11, np.array([tau]))
        bound = SECOND_DERIVATIVE[0] * (tau - last_sample) * (tau - previous) / 2.0
        assert abs(frame.s[row] - truth['s'][0]) <= bound + 1e-9
        assert resampler.report.extrapolated >= 1
    assert resampler.report.not_reached >= 1  # the frames after, while it is still remembered


def _tracker_stream(rate_hz: float, spans: dict[int, tuple[int, int]], seed: int,
                    lost: tuple[int, ...] = ()) -> GridResampler:
    """
    Push a jittered stream in which each vehicle is reported as map_stream reports it.

    A vehicle with rows at grid frames first..last is in every message whose nominal stamp lies
    within half an input period of one of its rows; messages at the indices in ``lost`` are
    dropped. Returns the resampler after checking no grid frame comes twice.
    """
    period = 1.0 / rate_hz
    half = 0.5 * period
    nominal = np.arange(math.floor(1.0 / period), math.ceil(7.0 / period)) * period
    stamps = nominal + np.random.default_rng(seed).uniform(-0.02, 0.02, nominal.size)
    resampler = GridResampler()
    resampler.grid = {}
    for i, (n, t) in enumerate(zip(nominal, stamps)):
        if i in lost:
            continue
        seen = tuple(v for v, (first, last) in spans.items()
                     if first * FRAME_PERIOD_S - half - 1e-6 <= n <= last * FRAME_PERIOD_S + half
                     + 1e-6)
        for k, frame in resampler.push(float(t), _message(float(t), seen)):
            assert k not in resampler.grid
            resampler.grid[k] = frame
    return resampler


@pytest.mark.parametrize('rate_hz', [20.0, 12.5, 10.0])
@pytest.mark.parametrize('seed', range(3))
def test_tracks_begin_and_end_on_the_grid_frames_of_their_rows(rate_hz, seed):
    """
    Tracks starting and ending at every phase of the input period have exactly their frames.

    Issue 13: with a fixed reach of 0.05 s, a track's first row could get an extra frame before
    it at 12.5 Hz (a first sample 0.06 s early lies 0.04 s after the grid time before), and
    after a dropped message a first or last row was missing.
    """
    rng = np.random.default_rng(100 + seed)
    spans = {1: (10, 70)}  # always there: the stream has objects
    for v in range(2, 60):
        first = int(rng.integers(14, 40))
        spans[v] = (first, first + int(rng.integers(3, 25)))
    resampler = _tracker_stream(rate_hz, spans, seed)
    for k, frame in resampler.grid.items():
        if k < 12 or k > 68:
            continue
        want = sorted(v for v, (first, last) in spans.items() if first <= k <= last)
        assert sorted(frame.ids.tolist()) == want, k


def test_a_track_next_to_dropped_messages_takes_the_nearer_message():
    """
    Real cases of issue 13 where messages next to a track's first or last sample were lost.

    USA_US101-6 at 12.5 Hz: the message at 0.0 s was lost, the one before (-0.097 s) had no
    objects, every track starts at 0.092 s: grid time 0.0 is nearer to that (tracks present).
    USA_US101-20 at 10 Hz: a track last seen at 1.313 s, the messages at 1.4 and 1.5 s lost, the
    next (1.61 s) without it: present at 1.4 s (0.087 s from its sample), not at 1.5 s.
    """
    resampler = GridResampler()
    grid = {}
    for t, vehicles in ((0.903, ()), (1.092, (3, 7)), (1.163, (3, 7)), (1.24, (3, 7)),
                        (1.313, (3, 7)), (1.61, (3,)), (1.686, (3,))):
        for k, frame in resampler.push(t, _message(t, vehicles)):
            grid[k] = sorted(frame.ids.tolist())
    assert grid[10] == [3, 7]  # first samples 0.092 s after, previous message 0.097 s before
    assert grid[14] == [3, 7] and grid[15] == [3] and grid[16] == [3]


@pytest.mark.parametrize('offset_s', [3.0, -3.0])
def test_one_stray_stamp_costs_only_its_own_message(offset_s):
    """A message stamped 3 s ahead or behind in a 10 Hz stream is dropped; no frame is lost."""
    stamps = 1.0 + np.arange(0.0, 3.0, 0.1)
    clean = _run(stamps)[1]
    resampler = GridResampler()
    grid: dict[int, ObjectFrame] = {}
    for i, t in enumerate(stamps):
        if i == 12:
            assert resampler.push(float(t + offset_s), _message(float(t + offset_s))) == []
        for k, frame in resampler.push(float(t), _message(float(t))):
            grid[k] = frame
    assert sorted(grid) == sorted(clean)
    for k in clean:
        np.testing.assert_allclose(grid[k].s, clean[k].s)
    assert resampler.report.dropped == {'stray stamp': 1}
    assert resampler.report.resets == 0


def test_a_real_jump_restarts_the_grid():
    """Stamps that jump 5 s ahead and stay there restart the grid after one message."""
    stamps = np.concatenate((1.0 + np.arange(0.0, 1.0, 0.1), 7.0 + np.arange(0.0, 1.0, 0.1)))
    resampler, grid = _run(stamps)
    assert resampler.report.resets == 1 and not resampler.report.dropped
    assert sorted(grid) == list(range(10, 20)) + list(range(70, 80))


def test_late_and_repeated_messages_are_counted():
    """A message older than the last emitted grid time is dropped as late, a repeat replaced."""
    resampler = GridResampler()
    for t in (1.0, 1.1, 1.2):
        resampler.push(t, _message(t))
    assert resampler.push(1.05, _message(1.05)) == []
    resampler.push(1.2, _message(1.2))
    assert resampler.report.dropped == {'late': 1, 'repeated stamp (replaced)': 1}
    assert resampler.report.messages == 5 and resampler.report.accepted == 4


def test_out_of_order_message_after_the_last_grid_time_is_used():
    """At 30 Hz with jitter two messages may swap; the older one still serves as a sample."""
    resampler = GridResampler()
    out = []
    for t in (1.0, 1.033, 1.071, 1.061, 1.101):
        out += resampler.push(t, _message(t))
    assert [k for k, _ in out] == [10, 11]
    assert not resampler.report.dropped
    truth = _state(3, np.array([1.1]))['s'][0]
    assert abs(out[1][1].s[0] - truth) < 1e-3


@pytest.mark.parametrize('rate_hz, ok', [(3.0, False), (5.0, True), (30.0, True),
                                         (45.0, False)])
def test_rate_outside_5_to_30_hz_is_flagged(rate_hz, ok):
    """The measured rate is reported and flagged outside 5-30 Hz."""
    stamps = 1.0 + np.arange(0.0, 4.0, 1.0 / rate_hz)
    resampler, grid = _run(stamps)
    assert resampler.report.rate_ok is ok
    assert abs(resampler.report.rate_hz - rate_hz) < 0.05 * rate_hz
    assert len(grid) == math.floor(stamps[-1] / FRAME_PERIOD_S) - math.ceil(
        (stamps[0] - 0.05) / FRAME_PERIOD_S) + 1


def test_non_finite_objects_and_stamps_are_ignored_and_counted():
    """A NaN stamp drops the message; NaN s or a repeated id drops only that object."""
    resampler = GridResampler()
    resampler.push(float('nan'), _message(1.0))
    bad = _message(1.0)
    bad.s[1] = np.nan
    resampler.push(1.0, bad)
    out = resampler.push(1.1, _message(1.1, (3, 3, 7, 11)))
    assert resampler.report.dropped == {'non-finite stamp': 1}
    assert resampler.report.objects_ignored == 2
    assert all(np.isfinite(f.s).all() for _, f in out)


def test_config_is_checked():
    """Limits that contradict each other are refused."""
    with pytest.raises(ValueError, match='max_extrapolation_s'):
        ResamplerConfig(max_extrapolation_s=1.0)
    with pytest.raises(ValueError, match='max_jump_s'):
        ResamplerConfig(max_jump_s=0.2)


def test_plugs_into_the_adapter_stage():
    """As AdapterStage's resampler, a jittered 20 Hz stream gives one frame per 0.1 s."""
    from lc_predictor.stages import AdapterSettings, AdapterStage
    from lc_predictor.traffic.tracked_objects import LaneGeometry
    stage = AdapterStage(AdapterSettings(LaneGeometry(lane_count=3, ramp_lanes=0)),
                         resampler=GridResampler())
    times = []
    for t in _stream(20.0, 3.0, seed=5, drop=0.0):
        for out in stage.step(_message(float(t)), float(t)).outputs:
            times.append(out.time_s)
            assert out.frame == round(out.time_s / FRAME_PERIOD_S)
            assert sorted(out.neighbourhoods.target_id.tolist()) == list(VEHICLES)
    np.testing.assert_allclose(np.diff(times), FRAME_PERIOD_S)
    assert len(times) >= 29


def test_a_stream_on_the_grid_passes_through_bit_for_bit():
    """Samples stamped at grid times are the grid values, their lanes included."""
    resampler = GridResampler()
    for k in range(10, 40):
        t = k * FRAME_PERIOD_S
        message = _message(t)
        # a lane that d / lane width would not give (real lanes are not all 3.66 m wide)
        message.lane[:] = np.where(np.arange(len(VEHICLES)) == 0, 4, message.lane)
        frames = resampler.push(t, message)
        if k == 10:
            continue  # the first grid frame is emitted once the stream has started
        for index, frame in frames:
            want = _message(index * FRAME_PERIOD_S)
            want.lane[0] = 4
            order = np.argsort(frame.ids)
            for name in ('s', 'd', 'v', 'vd', 'a', 'lane'):
                np.testing.assert_array_equal(np.asarray(getattr(frame, name))[order],
                                              np.asarray(getattr(want, name)), err_msg=name)


def test_unsanitised_non_finite_rates_never_reach_the_grid():
    """A NaN lateral speed or acceleration (flagged measured) gives no NaN on the grid."""
    resampler = GridResampler()
    out = []
    for t in (10.06, 10.16, 10.26):
        frame = _message(t)
        frame.vd[0], frame.a[1] = np.nan, np.nan
        out += resampler.push(t, frame)
    assert len(out) == 2
    for _, frame in out:
        assert all(np.isfinite(getattr(frame, name)).all() for name in ('s', 'd', 'v', 'vd', 'a'))
