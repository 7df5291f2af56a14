"""core/imu_array: the geometry of an array of 3-axis IMUs, and the common epochs their
unsynchronised, jittered, dropping samples are interpolated to."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.geometry import Geometry
from skewed_imu_fdi.core.imu_array import EpochSynchronizer, ImuArrayGeometry, rotation

S = 1_000_000_000  # ns per s


def omega(t: np.ndarray | float) -> np.ndarray:
    """A smooth body rate (rad/s) with angular accelerations up to about 0.6 rad/s²."""
    t = np.asarray(t, dtype=float)
    return np.stack([0.3 * np.sin(2.0 * t), 0.2 * np.cos(1.3 * t), 0.1 * np.sin(0.7 * t + 1)],
                    axis=-1)


def random_quaternions(k: int, seed: int) -> np.ndarray:
    q = np.random.default_rng(seed).normal(size=(k, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


# ---------------------------------------------------------------------------- geometry

def test_identity_and_quarter_turn_give_the_expected_axes() -> None:
    s = math.sqrt(0.5)
    g = ImuArrayGeometry.from_parameters(["a", "b"], [0, 0, 0, 1, 0, 0, s, s])
    assert g.sensor_ids == ("a/x", "a/y", "a/z", "b/x", "b/y", "b/z")
    assert g.sensor_groups == ("a",) * 3 + ("b",) * 3
    np.testing.assert_allclose(g.H[:3], np.eye(3), atol=1e-15)
    # b is turned 90 degrees about z: its x axis points along the body's y, its y along -x
    np.testing.assert_allclose(g.H[3:], [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-15)


def test_rows_of_H_read_what_each_imu_measures() -> None:
    q = random_quaternions(4, seed=3)
    g = ImuArrayGeometry.from_parameters(list("abcd"), q.ravel())
    w = np.array([0.3, -1.2, 0.7])
    # a gyro in frame i reads the body rate in its own coordinates, R_i^T w
    expected = np.concatenate([rotation(qi).T @ w for qi in q])
    np.testing.assert_allclose(g.H @ w, expected, atol=1e-14)
    for qi in q:
        R = rotation(qi)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0)
    # the FDI's own geometry accepts the parameters as they are written
    p = g.parameters()
    geo = Geometry.from_parameters(p["sensor_ids"], p["sensor_axes"])
    np.testing.assert_allclose(geo.H, g.H, atol=1e-11)


def test_a_rounded_quaternion_is_normalised() -> None:
    g = ImuArrayGeometry.from_parameters(["a", "b"], [0, 0, 0, 1, 0.7071, 0, 0, 0.7071])
    np.testing.assert_allclose(np.linalg.norm(g.H, axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize(("names", "q", "match"), [
    (["a"], [0, 0, 0, 1], "at least 2"),
    (["a", "a"], [0, 0, 0, 1] * 2, "duplicate"),
    (["a", ""], [0, 0, 0, 1] * 2, "not a name"),
    (["a", "b/c"], [0, 0, 0, 1] * 2, "not a name"),
    (["a", "b"], [0, 0, 0, 1] * 2 + [0], "4 per IMU"),
    (["a", "b"], [0, 0, 0, 1, 1, 1, 1, 1], "not a unit quaternion"),
    (["a", "b"], [0, 0, 0, 1, 0, 0, 0, 0], "not a unit quaternion"),
    (["a", "b"], [0, 0, 0, 1, math.nan, 0, 0, 1], "not finite"),
    (["a", "b"], [0, 0, 0, 1, "x", 0, 0, 1], "must be numbers"),
])
def test_bad_parameters_are_refused_with_a_reason(names: list, q: list, match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        ImuArrayGeometry.from_parameters(names, q)


# ---------------------------------------------------------------------------- epochs

def imu_stream(rate_hz: float, duration: float, rng: np.random.Generator, *,
               jitter: float = 0.0, offset: float = 0.0, t0: float = 100.0
               ) -> list[tuple[int, np.ndarray]]:
    """One IMU's (stamp, body-frame rates) at rate_hz with stamp jitter (s, 1-sigma)."""
    t = t0 + offset + np.arange(0.0, duration, 1.0 / rate_hz)
    t = t + rng.normal(scale=jitter, size=t.size) if jitter else t
    t = np.sort(t)
    stamps = np.round(t * S).astype(np.int64)
    return [(int(s), omega(s / S)) for s in stamps]


def merge(streams: list[list[tuple[int, np.ndarray]]], delays: list[float] | None = None
          ) -> list[tuple[int, int, np.ndarray]]:
    """The samples of every IMU in the order they arrive (stamp + transport delay)."""
    delays = delays or [0.0] * len(streams)
    items = [(s + round(d * S), i, s, v)
             for i, (stream, d) in enumerate(zip(streams, delays, strict=True))
             for s, v in stream]
    items.sort(key=lambda x: (x[0], x[1]))
    return [(i, s, v) for _, i, s, v in items]


def run(sync: EpochSynchronizer, arrivals: list[tuple[int, int, np.ndarray]]
        ) -> list[tuple[int, np.ndarray]]:
    out = []
    for i, s, v in arrivals:
        out.extend(sync.add(i, s, v))
    return out


def three_imus(seed: int = 0, duration: float = 2.0, jitter: float = 2e-4):
    rng = np.random.default_rng(seed)
    return [imu_stream(200.0, duration, rng, jitter=jitter, offset=0.0011),
            imu_stream(250.0, duration, rng, jitter=jitter, offset=0.0023),
            imu_stream(400.0, duration, rng, jitter=jitter, offset=0.0007)]


def sync(k: int = 3, **kw: float) -> EpochSynchronizer:
    args = {"max_sample_gap": 0.02, "max_latency": 0.05, **kw}
    rate = args.pop("rate_hz", 200.0)
    return EpochSynchronizer(k, rate, **args)


def test_jittered_imus_at_200_250_400_hz_are_interpolated_to_common_epochs() -> None:
    streams = three_imus()
    out = run(sync(), merge(streams))
    stamps = np.array([s for s, _ in out])
    assert np.all(np.diff(stamps) == 5_000_000)  # every 5 ms epoch, once, in order
    assert len(out) >= 2.0 * 200 - 3
    readings = np.array([r for _, r in out])
    assert not np.isnan(readings).any()
    truth = np.tile(omega(stamps / S), 3)
    # linear interpolation leaves at most |w''| dt^2 / 8: |w''| <= 1.2 rad/s^3, dt <= 6 ms
    assert np.abs(readings - truth).max() < 1.2 * 0.006**2 / 8 + 1e-12
    # nearest-sample pairing would be off by |w'| * dt / 2: the interpolation is far better
    assert np.abs(readings - truth).max() < 0.6 * 0.0025 / 20


def test_an_epoch_on_a_sample_takes_it_exactly() -> None:
    s = sync(k=2)
    assert s.add(0, 1 * S, [1.0, 2.0, 3.0]) == []
    out = s.add(1, 1 * S, [4.0, 5.0, 6.0])
    assert [t for t, _ in out] == [1 * S]
    assert out[0][1].tolist() == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]


def test_one_dropped_sample_is_bridged_and_a_longer_dropout_reads_nan() -> None:
    streams = three_imus(jitter=0.0)
    first = streams[0]
    one = first[:100] + first[101:]  # one 200 Hz sample lost: a 10 ms gap
    out = run(sync(), merge([one, streams[1], streams[2]]))
    assert not np.isnan(np.array([r for _, r in out])).any()
    many = first[:100] + first[110:]  # 10 lost: a 55 ms gap
    out = run(sync(), merge([many, streams[1], streams[2]]))
    gap = (first[99][0], first[110][0])
    for t, r in out:
        inside = gap[0] < t < gap[1]
        assert np.isnan(r[:3]).all() == inside, t  # NaN in the gap only: never extrapolated
        assert not np.isnan(r[3:]).any()


@pytest.mark.parametrize("lost", [1, 2, 3, 4, 5])
def test_a_gap_of_up_to_max_sample_gap_is_bridged(lost: int) -> None:
    """The README's rule: at 200 Hz and max_sample_gap 0.02 s, up to three samples lost in a
    row (a 20 ms gap) are interpolated across; four or more (25 ms) read NaN inside."""
    streams = three_imus(jitter=0.0)
    first = streams[0]
    cut = first[:100] + first[100 + lost:]
    out = run(sync(), merge([cut, streams[1], streams[2]]))
    nan = [t for t, r in out if np.isnan(r[:3]).all()]
    if lost <= 3:
        assert not nan
    else:
        assert nan and all(first[99][0] < t < first[100 + lost][0] for t in nan)


def test_a_dead_imu_reads_nan_and_does_not_delay_the_others() -> None:
    streams = three_imus(jitter=0.0)
    dead_at = streams[1][200][0]
    s = sync()
    out = []
    lag = []
    for i, st, v in merge([streams[0], streams[1][:201], streams[2]]):
        got = s.add(i, st, v)
        out.extend(got)
        lag.extend(st - t for t, _ in got)
    after = [r for t, r in out if t > dead_at + s.max_gap_ns]
    assert after and all(np.isnan(r[3:6]).all() and not np.isnan(r[:3]).any()
                         and not np.isnan(r[6:]).any() for r in after)
    # once the dead IMU can no longer bracket an epoch, epochs go out as the others arrive,
    # not max_latency late
    assert max(lag[-50:]) < 0.006 * S
    assert s.imus[1].epochs_missing == len(after) + sum(
        1 for t, r in out if dead_at < t <= dead_at + s.max_gap_ns and np.isnan(r[3:6]).all())


def test_a_late_imu_is_waited_for_up_to_max_latency() -> None:
    streams = three_imus(jitter=0.0)
    out = run(sync(), merge(streams, delays=[0.0, 0.03, 0.0]))  # 30 ms late: waited for
    assert not np.isnan(np.array([r for _, r in out])).any()
    assert len(out) >= 2.0 * 200 - 3
    out = run(sync(), merge(streams, delays=[0.0, 0.08, 0.0]))  # 80 ms: given up on
    late = np.array([r for _, r in out])
    assert np.isnan(late[:, 3:6]).all(axis=1).mean() > 0.9
    assert not np.isnan(late[:, :3]).any() and not np.isnan(late[:, 6:]).any()
    assert np.all(np.diff([t for t, _ in out]) == 5_000_000)


def test_a_single_message_stamped_far_ahead_changes_nothing() -> None:
    streams = three_imus()
    arrivals = merge(streams)
    clean = run(sync(), arrivals)
    # IMU 2's 300th message arrives in its turn, stamped an hour ahead
    at = [n for n, (i, _, _) in enumerate(arrivals) if i == 2][300]
    hostile = (2, arrivals[at][1] + 3600 * S, np.array([9.0, 9.0, 9.0]))
    s = sync()
    out = run(s, arrivals[:at] + [hostile] + arrivals[at:])
    assert len(out) == len(clean)
    for (t0, r0), (t1, r1) in zip(clean, out, strict=True):
        assert t0 == t1 and np.array_equal(r0, r1)
    assert s.imus[2].dropped_jumps == 1 and s.imus[2].jump is None


def test_stamps_that_do_not_increase_are_dropped() -> None:
    s = sync(k=2)
    s.add(0, 1 * S, [0.0] * 3)
    assert s.add(0, 1 * S, [1.0] * 3) == []
    assert s.add(0, S // 2, [1.0] * 3) == []
    assert s.add(0, 0, [1.0] * 3) == []
    assert s.add(0, S + 5_000_000, [1.0] * 3) == []  # the clock goes on: strays dropped
    assert s.imus[0].dropped_backwards == 3 and s.imus[0].newest == S + 5_000_000


def test_a_jump_that_the_next_sample_confirms_becomes_the_time_base() -> None:
    streams = three_imus(duration=1.0, jitter=0.0)
    later = [[(st + 10 * S, v) for st, v in stream] for stream in three_imus(duration=1.0,
                                                                                jitter=0.0)]
    s = sync()
    out = run(s, merge([a + b for a, b in zip(streams, later, strict=True)]))
    stamps = np.array([t for t, _ in out])
    # both stretches come out; the 10 s in between is skipped, not walked epoch by epoch
    assert (stamps < 102 * S).sum() >= 195 and (stamps > 109 * S).sum() >= 195
    assert s.skipped < 10
    assert not np.isnan(np.array([r for _, r in out])).any()


def test_the_epochs_begin_when_every_imu_has_started() -> None:
    streams = three_imus(jitter=0.0)
    late = [x for x in streams[1] if x[0] >= streams[1][0][0] + 0.3 * S]  # started 0.3 s late
    out = run(sync(), merge([streams[0], late, streams[2]]))
    assert out[0][0] >= late[0][0]
    assert not np.isnan(np.array([r for _, r in out])).any()


def test_an_imu_that_never_starts_is_left_out_after_start_wait() -> None:
    streams = three_imus(jitter=0.0)
    s = sync(start_wait=0.5)
    out = run(s, merge([streams[0], [], streams[2]]))
    readings = np.array([r for _, r in out])
    assert out[0][0] <= streams[0][0][0] + 6_000_000  # from the start, once it has waited
    assert np.isnan(readings[:, 3:6]).all() and not np.isnan(readings[:, [0, 1, 2, 6, 7, 8]]).any()


def test_a_stamp_that_is_not_an_integer_is_refused() -> None:
    s = sync(k=2)
    for bad in (math.nan, 1.5e9, "1"):
        with pytest.raises(TypeError):
            s.add(0, bad, [0.0] * 3)


@pytest.mark.parametrize("ahead", [0.1, 0.5])
def test_one_message_stamped_within_a_second_ahead_changes_nothing(ahead: float) -> None:
    streams = three_imus(jitter=0.0)
    arrivals = merge(streams)
    clean = run(sync(), arrivals)
    at = [n for n, (i, _, _) in enumerate(arrivals) if i == 2][200]
    stray = (2, arrivals[at][1] + round(ahead * S), np.array([9.0, 9.0, 9.0]))
    out = run(sync(), arrivals[:at] + [stray] + arrivals[at:])
    assert [t for t, _ in out] == [t for t, _ in clean]
    assert all(np.array_equal(a, b) for (_, a), (_, b) in zip(out, clean, strict=True))


def test_an_imu_whose_clock_steps_back_is_followed_and_the_others_go_on() -> None:
    # two messages stamped an hour ahead (confirmed: a new time base), then the right time
    # again (confirmed too): the IMU comes back after two samples, nothing piles up
    streams = three_imus(duration=3.0, jitter=0.0)
    arrivals = merge(streams)
    at = [n for n, (i, _, _) in enumerate(arrivals) if i == 2][300]
    far = [(2, arrivals[at][1] + 3600 * S + k * 2_500_000, np.zeros(3)) for k in range(2)]
    s = sync()
    out = run(s, arrivals[:at] + far + arrivals[at:])
    stamps = np.array([t for t, _ in out])
    assert np.all(np.diff(stamps) == 5_000_000) and len(out) >= 3.0 * 200 - 5
    readings = np.array([r for _, r in out])
    missing = np.isnan(readings[:, 6:]).all(axis=1)
    assert missing.sum() <= 3  # a few epochs while its clock is an hour off
    assert not np.isnan(readings[:, :6]).any()
    assert max(len(imu.stamps) for imu in s.imus) < 10


def test_with_three_imus_one_clock_ahead_cannot_make_the_others_late() -> None:
    streams = three_imus(jitter=0.0)
    stepped = [(st + round(0.3 * S) if st >= streams[2][0][0] + S else st, v)
               for st, v in streams[2]]
    # arrival order is true time: the stepped IMU's messages come when they are taken
    items = [(st, i, st, v) for i, stream in enumerate(streams[:2]) for st, v in stream]
    items += [(true, 2, st, v) for (true, _), (st, v) in zip(streams[2], stepped, strict=True)]
    items.sort(key=lambda x: (x[0], x[1]))
    out = run(sync(), [(i, st, v) for _, i, st, v in items])
    readings = np.array([r for _, r in out])
    assert not np.isnan(readings[:, :6]).any()  # the two on time never read NaN


def test_an_imu_that_never_sends_does_not_delay_the_others() -> None:
    streams = three_imus(jitter=0.0)
    s = sync(start_wait=0.5)
    lags = []
    for i, st, v in merge([streams[0], [], streams[2]]):
        lags += [st - t for t, _ in s.add(i, st, v)]
    assert max(lags[-50:]) < 0.006 * S
