"""simulator_node and fdi_node in one process: an isolated rclpy context, one executor, real
DDS on loopback in a domain of the test's own."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import SCENARIOS, Observer, isolated_context, overrides, spin_until
from scipy.stats import chi2
from sensor_msgs.msg import JointState

from helpers import geometry_params
from skewed_imu_fdi.core.config import ConfigError
from skewed_imu_fdi.core.geometry import dodecahedron6
from skewed_imu_fdi.nodes.common import make_executor, settle_garbage
from skewed_imu_fdi.nodes.fdi_node import FdiNode, warm_up
from skewed_imu_fdi.nodes.simulator_node import SimulatorNode
from skewed_imu_fdi.nodes.specs import EXECUTORS

OK, WARN, ERROR, STALE = 0, 1, 2, 3
DOUBLE_FAULT = SCENARIOS / "double_fault_dodecahedron6.yaml"
ISOLATION_BOUND = 0.5  # s after the fault starts


@pytest.mark.parametrize("kind", EXECUTORS)
def test_simulator_and_fdi_isolate_the_double_fault(ros_domain_id: int, kind: str) -> None:
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=overrides(DOUBLE_FAULT, "fdi_node",
                                                                 executor=kind,
                                                                 latency_status=True))
        observer = Observer(ctx)
        sim = SimulatorNode(
            context=ctx,
            parameter_overrides=overrides(DOUBLE_FAULT, "simulator_node",
                                          wait_for_subscribers=1),
        )
        executor = make_executor(kind, ctx)
        for node in (fdi, observer, sim):
            executor.add_node(node)
        try:
            n = sim.epochs
            spin_until(
                executor,
                lambda: sim.published == n and fdi.engine.sample + 1 == n
                and len(observer.truth) == n and len(observer.rates) == fdi.sink.rates_published
                and observer.last_array().get("samples") == str(n),
                timeout=30.0, what="the whole run through fdi_node",
            )
            spin_until(executor, lambda: observer.last_snapshot("fdi_node: latency"), 5.0,
                       "fdi_node's latency status")
            latency = observer.last_snapshot("fdi_node: latency")
        finally:
            sim.finish()
            for node in (sim, observer, fdi):
                executor.remove_node(node)
                node.destroy_node()
            executor.shutdown()

    assert sim.start_ns is not None
    scenario = sim.scenario
    fault_start = sim.start_ns + round(scenario.faults[0].start * 1e9)
    period_ns = round(1e9 / scenario.rate_hz)
    # every epoch arrived once, in order, with the exact stamps start + j/rate
    truth_stamps = sorted(observer.truth)
    assert np.all(np.diff(truth_stamps) == period_ns)
    assert fdi.received == n and not fdi.engine.rejected

    # the faulty pair is isolated, within the bound; nothing before the fault
    events = fdi.engine.events
    assert events and events[0].kind == "detected"
    assert events[0].stamp_ns >= fault_start
    isolated = [e for e in events if e.kind == "isolated"]
    assert [e.sensors for e in isolated] == [("gyro_1", "gyro_4")]
    assert isolated[0].stamp_ns - fault_start <= ISOLATION_BOUND * 1e9
    assert fdi.engine.excluded_ids == ["gyro_1", "gyro_4"]
    assert fdi.engine.mode == "detection_only"

    # the published rate matches the truth within its covariance (chi-square, 3 dof); the
    # only epochs excused are those between the fault's start and its detection
    d2 = []
    for s, (w, cov) in observer.rates.items():
        if fault_start <= s < events[0].stamp_ns:
            continue
        e = w - observer.truth[s]
        d2.append(float(e @ np.linalg.solve(cov, e)))
    assert len(d2) > 0.9 * n
    assert max(d2) < chi2.ppf(1 - 1e-6, 3)
    assert 2.5 < np.mean(d2) < 3.5
    # while the fault was detected but not isolated, a rate only from the unsuspected
    # gyros: the d2 bound above holds for those epochs too
    msg = observer.imu_msgs[0]
    assert msg.orientation_covariance[0] == -1.0
    assert msg.linear_acceleration_covariance[0] == -1.0
    assert observer.imu_frames == {"imu_array"}

    # diagnostics: isolated ERROR, the others OK, the array degraded (WARN)
    snap = observer.last_snapshot()
    assert snap is not None
    last = snap.statuses
    for sid in scenario.geometry.sensor_ids:
        level, _, values = last[f"fdi_node: {sid}"]
        assert level == (ERROR if sid in ("gyro_1", "gyro_4") else OK), sid
    level, _, values = last["fdi_node: array"]
    assert level == WARN
    assert values["redundancy mode"] == "detection_only"
    assert values["excluded"] == "gyro_1 gyro_4"
    # published at once on the isolation event, stamped from the node's clock (as
    # diagnostic_updater stamps): just after the epoch's own stamp, from the same clock
    first = next(snap for snap in observer.diagnostics
                 if snap.statuses.get("fdi_node: gyro_1", (OK,))[0] == ERROR)
    assert isolated[0].stamp_ns <= first.stamp_ns < isolated[0].stamp_ns + 0.5e9
    # sim/faults names the injected faults, ERROR once active
    active = observer.faults[-1].statuses
    assert {name: lv for name, (lv, _, _) in active.items()} == {
        "simulator: gyro_1": ERROR, "simulator: gyro_4": ERROR}

    # fdi_node's latency status, once a second: every fdi/imu timed from its stamp and from
    # the node's taking of the input (which comes later than the stamp)
    assert latency is not None
    level, message, values = latency.statuses["fdi_node: latency"]
    assert level == OK and message.startswith("stamp to fdi/imu p99 ")
    total = fdi.summary()["latency"]
    stamp, take = total["stamp_to_publish"], total["take_to_publish"]
    assert stamp["count"] == take["count"] == fdi.sink.rates_published
    assert int(values["since start: fdi/imu published"]) <= fdi.sink.rates_published
    assert 0.0 < take["p50_ms"] <= stamp["p50_ms"] and take["p99_ms"] <= stamp["p99_ms"]
    assert stamp["p50_ms"] < 1000.0 and stamp["ahead"] == 0  # milliseconds, not a clock mixup


# ------------------------------------------------------------------------------------------
# fdi_node against a hand-driven publisher: bad inputs, parameters at run time
# ------------------------------------------------------------------------------------------

SIGMA = 1e-3
T0 = 1_700_000_000_000_000_000
DT = 5_000_000
IDS, H = dodecahedron6()
OMEGA = np.array([0.1, -0.2, 0.05])


def fdi_overrides(**extra: object) -> list[Parameter]:
    values = {**geometry_params("dodecahedron6"), "noise_stddev": SIGMA, "window": 10,
              "diagnostics_rate": 50.0, **extra}
    return [Parameter(k, value=v) for k, v in values.items()]


class Driver:
    """fdi_node, a reliable JointState publisher and an observer on one executor."""

    def __init__(self, ctx: object, **params: object) -> None:
        self.fdi = FdiNode(context=ctx, parameter_overrides=fdi_overrides(**params))
        self.observer = Observer(ctx)
        self.node = self.observer  # publishes from the observer node
        self.pub = self.node.create_publisher(
            JointState, "imu_array/rates", QoSProfile(depth=100,
                                                      reliability=ReliabilityPolicy.RELIABLE))
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.fdi)
        self.executor.add_node(self.observer)
        self.rng = np.random.default_rng(1)
        spin_until(self.executor, lambda: self.pub.get_subscription_count() >= 1, 20.0,
                   "fdi_node to subscribe")

    def close(self) -> None:
        for node in (self.observer, self.fdi):
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()

    def readings(self) -> np.ndarray:
        return H @ OMEGA + SIGMA * self.rng.standard_normal(len(IDS))

    def publish(self, stamp: int, names: list[str], velocity: list[float]) -> None:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
        msg.header.frame_id = "imu_array"
        msg.name = names
        msg.velocity = velocity
        self.pub.publish(msg)

    def good(self, stamp: int) -> None:
        self.publish(stamp, list(IDS), self.readings().tolist())

    def wait_processed(self, count: int) -> None:
        spin_until(self.executor, lambda: self.fdi.engine.sample + 1 >= count, 10.0,
                   f"{count} epochs processed")


def _good_names() -> list[str]:
    return list(IDS)


BAD_INPUTS = {
    # case: (stamp from the last good one, names, velocities from good readings, kind)
    "empty_message": (lambda s: s + DT, lambda: [], lambda v: [], "empty"),
    "wrong_array_length": (lambda s: s + DT, _good_names, lambda v: v[:5], "wrong_length"),
    "duplicated_names": (lambda s: s + DT, lambda: ["gyro_1", *IDS[1:5], "gyro_1"],
                         lambda v: v, "duplicate_names"),
    "unknown_name": (lambda s: s + DT, lambda: [*IDS[:5], "gyro_7"], lambda v: v,
                     "unknown_names"),
    "zero_stamp": (lambda s: 0, _good_names, lambda v: v, "bad_stamp"),
    "duplicated_stamp": (lambda s: s, _good_names, lambda v: v, "duplicate_stamp"),
    "backwards_stamp": (lambda s: s - 3 * DT, _good_names, lambda v: v, "stamp_backwards"),
    # issue 11: one message 10 s ahead was the new time base (10 s without fdi/imu)
    "future_stamp": (lambda s: s + 10 * 10**9, _good_names, lambda v: v, "stamp_jump"),
    # issue 11: a negative stamp crashed fdi_node (its diagnostics were stamped with it)
    "negative_stamp": (lambda s: -10**9, _good_names, lambda v: v, "bad_stamp"),
}


def _three_good_epochs(d: Driver) -> list[int]:
    """Publish three good epochs and wait for fdi_node to take them; their stamps."""
    good = [T0 + k * DT for k in range(3)]
    for s in good:
        d.good(s)
    d.wait_processed(3)
    return good


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_is_counted_and_publishes_no_rate(ros_domain_id: int, case: str) -> None:
    stamp_of, names_of, values_of, kind = BAD_INPUTS[case]
    with isolated_context(ros_domain_id) as ctx:
        d = Driver(ctx)
        try:
            good = _three_good_epochs(d)
            bad_stamp = stamp_of(good[-1])
            d.publish(bad_stamp, names_of(), values_of(d.readings().tolist()))
            d.wait_processed(4)
            after = good[-1] + 2 * DT
            d.good(after)
            label = f"rejected epochs: {kind.replace('_', ' ')}"
            spin_until(
                d.executor,
                lambda: d.fdi.engine.sample + 1 == 5 and len(d.observer.rate_stamps) == 4
                and d.observer.last_array().get(label) == "1",
                10.0, f"diagnostics counting '{label}'",
            )
        finally:
            d.close()
    assert d.fdi.engine.rejected == {kind: 1}
    # a rate for every good epoch, once, and none for the bad one
    assert d.observer.rate_stamps == [*good, after]
    # the node is alive and still right: the epoch after the bad one gave a good rate
    w, cov = d.observer.rates[after]
    e = w - OMEGA
    assert float(e @ np.linalg.solve(cov, e)) < chi2.ppf(1 - 1e-6, 3)
    assert d.fdi.engine.events == []


PARTIAL_INPUTS = {
    "missing_sensor": (lambda: list(IDS[:5]), lambda v: v[:5], IDS[5]),
    "nan_reading": (_good_names, lambda v: [math.nan, *v[1:]], IDS[0]),
    "inf_reading": (_good_names, lambda v: [*v[:3], math.inf, *v[4:]], IDS[3]),
    # issue 11: non-physical readings gave NaN statistics and rates of 4e299 rad/s
    "huge_reading": (_good_names, lambda v: [*v[:2], 1e300, *v[3:]], IDS[2]),
}


@pytest.mark.parametrize("case", sorted(PARTIAL_INPUTS))
def test_a_silent_sensor_is_counted_and_the_others_give_the_rate(ros_domain_id: int,
                                                                 case: str) -> None:
    names_of, values_of, silent = PARTIAL_INPUTS[case]
    with isolated_context(ros_domain_id) as ctx:
        d = Driver(ctx)
        try:
            good = _three_good_epochs(d)
            partial = good[-1] + DT
            d.publish(partial, names_of(), values_of(d.readings().tolist()))
            d.wait_processed(4)
            label = f"epochs without {silent}"
            spin_until(
                d.executor,
                lambda: len(d.observer.rate_stamps) == 4
                and d.observer.last_array().get(label) == "1",
                10.0, f"diagnostics counting '{label}'",
            )
        finally:
            d.close()
    assert d.fdi.engine.rejected == {}
    assert d.fdi.engine.missing == {silent: 1}
    assert d.observer.rate_stamps == [*good, partial]
    w, cov = d.observer.rates[partial]  # from the five that reported: still right
    e = w - OMEGA
    assert float(e @ np.linalg.solve(cov, e)) < chi2.ppf(1 - 1e-6, 3)
    assert d.fdi.engine.events == []


def test_a_negative_stamp_as_the_first_message_is_counted(ros_domain_id: int) -> None:
    """Issue 11: fdi_node crashed ('negative stamp') when the very first message had sec = -1
    (its diagnostics carried that stamp). Now the epoch is rejected, the node goes on."""
    with isolated_context(ros_domain_id) as ctx:
        d = Driver(ctx)
        try:
            d.publish(-10**9, list(IDS), d.readings().tolist())
            d.wait_processed(1)
            good = [T0 + k * DT for k in range(3)]
            for st in good:
                d.good(st)
            spin_until(d.executor, lambda: len(d.observer.rate_stamps) == 3, 10.0,
                       "three rates after the bad first message")
        finally:
            d.close()
    assert d.fdi.engine.rejected == {"bad_stamp": 1}
    assert d.observer.rate_stamps == good


def test_readings_are_matched_by_name_not_order(ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        d = Driver(ctx)
        try:
            m = d.readings()
            d.publish(T0, list(IDS), m.tolist())
            order = [3, 0, 5, 1, 4, 2]
            d.publish(T0 + DT, [IDS[i] for i in order], m[order].tolist())
            spin_until(d.executor, lambda: len(d.observer.rate_stamps) == 2, 10.0,
                       "two rates")
        finally:
            d.close()
    np.testing.assert_array_equal(d.observer.rates[T0][0], d.observer.rates[T0 + DT][0])
    assert not d.fdi.engine.rejected


def _levels(d: Driver) -> dict[str, int]:
    snap = d.observer.last_snapshot()
    return {} if snap is None else {sid: snap.statuses[f"fdi_node: {sid}"][0] for sid in IDS}


def test_silent_input_goes_stale(ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        d = Driver(ctx, stale_timeout=0.2)
        try:
            for k in range(3):
                d.good(T0 + k * DT)
            d.wait_processed(3)
            # (before the first message every sensor is STALE too: no input yet)
            spin_until(d.executor, lambda: set(_levels(d).values()) == {STALE}
                       and "no input for" in d.observer.last_snapshot().statuses[
                           "fdi_node: array"][1], 10.0, "every sensor STALE after the timeout")
        finally:
            d.close()
    snap = d.observer.last_snapshot()
    assert snap is not None
    level, message, _ = snap.statuses["fdi_node: array"]
    assert level == ERROR and "no input for" in message


def _publish_without_gyro_6_until(d: Driver, done: object) -> None:
    stamp = [T0]
    d.good(T0)
    d.wait_processed(1)

    def step() -> bool:
        stamp[0] += DT  # keep publishing without gyro_6, paced by the spinning
        d.publish(stamp[0], list(IDS[:5]), d.readings().tolist()[:5])
        return done()

    spin_until(d.executor, step, 10.0, "the expected gyro_6 status")


def test_a_sensor_that_stops_appearing_goes_stale(ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        # the engine would exclude it after 0.1 s of stamps; here it may not, to see STALE
        d = Driver(ctx, stale_timeout=0.2, missing_timeout=1000.0)
        try:
            _publish_without_gyro_6_until(d, lambda: _levels(d).get("gyro_6") == STALE and all(
                _levels(d)[s] == OK for s in IDS[:5]))
        finally:
            d.close()
    assert d.fdi.engine.rejected == {} and d.fdi.engine.missing["gyro_6"] >= 1
    # the five that report keep the rate coming
    assert len([s for s in d.observer.rate_stamps if s > T0]) >= 10


def test_a_sensor_silent_past_missing_timeout_is_excluded(ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        d = Driver(ctx, missing_timeout=0.05)
        try:
            _publish_without_gyro_6_until(d, lambda: _levels(d).get("gyro_6") == ERROR)
        finally:
            d.close()
    assert [(e.kind, e.sensors) for e in d.fdi.engine.events] == [("isolated", ("gyro_6",))]
    assert d.fdi.engine.mode == "single_isolation"


def test_parameters_have_descriptors_and_reject_bad_values(ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=fdi_overrides())
        try:
            d = fdi.describe_parameter("window")
            assert d.read_only and d.type == ParameterType.PARAMETER_INTEGER
            assert d.integer_range[0].from_value == 1
            d = fdi.describe_parameter("false_alarm_probability")
            assert d.read_only and d.floating_point_range[0].to_value == 0.5
            assert "mvt" in fdi.describe_parameter("detector").additional_constraints

            [res] = fdi.set_parameters([Parameter("window", value=20)])
            assert not res.successful and "read-only" in res.reason
            [res] = fdi.set_parameters([Parameter("diagnostics_rate", value=-1.0)])
            assert not res.successful and "diagnostics_rate" in res.reason
            [res] = fdi.set_parameters([Parameter("stale_timeout", value="soon")])
            assert not res.successful
            [res] = fdi.set_parameters([Parameter("diagnostics_rate", value=2.0)])
            assert res.successful
            assert fdi.outputs.schedule.period_ns == 500_000_000
        finally:
            fdi.destroy_node()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        ({"noise_stddev": "abc"}, "parameter 'noise_stddev' must be a number"),
        ({"window": 0}, "parameter 'window' is 0, must be >= 1"),
        ({"detector": "foo"}, "expected one of: mvt, glt"),
        ({"sensor_axes": [1.0, 0.0, 0.0] * 6}, "bad geometry"),
        ({"parity_dimensions": 5}, "6 sensors have 3 parity directions"),
        ({"design_rate_stddev": [0.1, 0.1]}, "design_rate_stddev is"),
        ({"parity_widening": "per_direction", "detector": "glr"}, "not implemented for detector"),
    ],
)
def test_bad_parameters_raise_one_clear_error(
    ros_domain_id: int, extra: dict[str, object], message: str
) -> None:
    with isolated_context(ros_domain_id) as ctx, pytest.raises(ConfigError, match=message) as info:
        FdiNode(context=ctx, parameter_overrides=fdi_overrides(**extra))
    assert "\n" not in str(info.value)


def test_the_robust_parity_parameters_reach_the_engine(ros_domain_id: int) -> None:
    """parity_dimensions, parity_widening and design_rate_stddev from
    a parameter file, as a user sets them for a ground robot."""
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=fdi_overrides(
            parity_dimensions=2, parity_widening="per_direction",
            design_rate_stddev=[0.05, 0.05, 1.0], misalignment_stddev=3e-4, compensation="off"))
        try:
            cfg = fdi.engine.config
            par = cfg.parity
            assert (par.parity_dimensions, par.parity_widening, par.design_rate_stddev) == \
                (2, "per_direction", (0.05, 0.05, 1.0))
            assert fdi.engine.bank.dof[0] == 2
        finally:
            fdi.destroy_node()


def test_integers_are_accepted_for_double_parameters(ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=fdi_overrides(
            noise_stddev=1, diagnostics_rate=20, stale_timeout=2))
        try:
            assert fdi.config.model.noise_stddev == 1.0
            assert fdi.get_parameter("diagnostics_rate").type_ == Parameter.Type.DOUBLE
            assert fdi.outputs.schedule.period_ns == 50_000_000
        finally:
            fdi.destroy_node()


def test_rates_subscription_qos_is_best_effort_unless_overridden(ros_domain_id: int) -> None:
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=fdi_overrides(qos_depth=321))
        qos = fdi._subscription.qos_profile
        fdi.destroy_node()
        key = "qos_overrides./imu_array/rates.subscription.reliability"
        fdi = FdiNode(context=ctx, parameter_overrides=[*fdi_overrides(),
                                                        Parameter(key, value="reliable")])
        overridden = fdi._subscription.qos_profile
        fdi.destroy_node()
    assert qos.reliability == ReliabilityPolicy.BEST_EFFORT and qos.depth == 321
    assert overridden.reliability == ReliabilityPolicy.RELIABLE


def test_warm_up_runs_a_throwaway_engine_and_leaves_the_node_s_alone(
    ros_domain_id: int,
) -> None:
    with isolated_context(ros_domain_id) as ctx:
        fdi = FdiNode(context=ctx, parameter_overrides=overrides(DOUBLE_FAULT, "fdi_node",
                                                                 compensation="on"))
        try:
            assert fdi.engine.sample == -1 and fdi.engine.events == []
            assert fdi.sink.rates_published == 0 and fdi.sink.diagnostics_published == 0
            spare = warm_up(fdi.config, "fdi_node", "diagnostics")
        finally:
            fdi.destroy_node()
    # exact readings, through the filter's update epochs: every epoch accepted, no alarm
    assert spare is not fdi.engine and spare.filter is not None
    assert spare.sample == 2 * fdi.config.filtering.compensation_period and spare.events == []


def test_settle_garbage_freezes_what_start_up_left() -> None:
    import gc

    try:
        settle_garbage()
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()


def test_one_file_for_scenario_adapter_and_fdi_warns_of_nothing_but_a_typo(
        ros_domain_id: int) -> None:
    """config/scenarios/imus3_left_fails.yaml serves simulator_node, imu_array_adapter and
    fdi_node: none of its parameters is 'unknown' to any of them; a misspelt one is."""
    from skewed_imu_fdi.nodes.imu_array_adapter import ImuArrayAdapter

    path = SCENARIOS / "imus3_left_fails.yaml"
    with isolated_context(ros_domain_id) as ctx:
        nodes = [FdiNode(context=ctx, parameter_overrides=overrides(path, "fdi_node")),
                 SimulatorNode(context=ctx, parameter_overrides=overrides(
                     path, "simulator_node", wait_for_subscribers=1, wait_timeout=30.0)),
                 ImuArrayAdapter(context=ctx, parameter_overrides=overrides(
                     path, "imu_array_adapter"))]
        nodes[1].finish()  # its publishing thread: not needed here
        try:
            assert [n.ignored_parameters for n in nodes] == [[], [], []]
        finally:
            for n in nodes:
                n.destroy_node()
        typo = FdiNode(context=ctx, parameter_overrides=overrides(
            path, "fdi_node", windw=50))
        try:
            assert typo.ignored_parameters == ["windw"]
        finally:
            typo.destroy_node()
