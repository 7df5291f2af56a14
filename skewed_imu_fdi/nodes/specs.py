"""The nodes' own parameters (besides the engine's and the scenario's tables in core/config.py
and scenario.py), as ParamSpec tables, and the registry of every table of the package: which
executable reads which, so that one parameter file serves them all and each says only the
names that none of them takes (a typo) are unknown. Pure Python.
"""

from __future__ import annotations

from ..core.config import FDI_PARAMETERS, SHARED_PARAMETERS, ParamSpec
from ..outputs.fdi_outputs import STATISTICS_MODES
from ..sim.scenario import SCENARIO_PARAMETERS

EXECUTORS: tuple[str, ...] = ("events", "single_threaded")

FDI_NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("diagnostics_rate", "double", 10.0,
              "/diagnostics publications per second of stamp time (plus one at once on every "
              "event, and from a wall-clock timer while the input is silent)",
              minimum=0.01, maximum=1000.0, read_only=False,
              why=("below 0.01 Hz (one status in 100 s) /diagnostics says nothing a user "
                   "watches; above 1 kHz it outruns any input")),
    ParamSpec("stale_timeout", "double", 0.5,
              "wall-clock seconds without a finite reading after which a sensor is STALE",
              minimum=1e-3, maximum=3600.0, read_only=False,
              why=("wall clock: below 1 ms every sample is late; above an hour a silent "
                   "sensor is never reported")),
    ParamSpec("qos_depth", "integer", 1000,
              "history depth of the imu_array/rates subscription (best effort, keep last)",
              minimum=1, maximum=100000,
              why=("at least one message; above 1e5 the queue holds minutes of input")),
    ParamSpec("statistics", "string", "diagnostics",
              "when fdi/statistics (the test statistics of every hypothesis) is published: "
              "'diagnostics' (with /diagnostics' schedule, as replay writes it by default), "
              "'every_epoch' (for plots; it costs CPU) or 'off'",
              choices=STATISTICS_MODES),
    ParamSpec("executor", "string", "events",
              "the rclpy executor that runs the node: 'events' (rclpy.experimental's "
              "EventsExecutor, in C++: about half the CPU at 1 kHz) or 'single_threaded' "
              "(rclpy's SingleThreadedExecutor)",
              choices=EXECUTORS),
    ParamSpec("latency_status", "bool", False,
              "also publish, once a second, a DiagnosticArray on /diagnostics with one status "
              "'NODE: latency': how late fdi/imu goes out, from the input's stamp and from the "
              "node's taking of it (off: /diagnostics holds only the FDI's arrays)",
              read_only=False),
    ParamSpec("excluded_sensors", "string[]", [],
              "the sensors excluded now: the node keeps it up to date as the FDI excludes; "
              "set it to exclude a sensor by hand (maintenance), or take an id out of it to "
              "readmit that sensor (repaired or replaced: its compensation states restart)",
              read_only=False),
    ParamSpec("events_file", "string", "",
              "write the events JSON (the format of replay --events) here on shutdown "
              "('' = do not)", read_only=False),
)

SIMULATOR_NODE_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("qos_depth", "integer", 1000,
              "history depth of the publishers (reliable, keep last)", minimum=1,
              maximum=100000,
              why=("at least one message; above 1e5 the queue holds minutes of input")),
    ParamSpec("wait_for_subscribers", "integer", 1,
              "before the first sample, wait until imu_array/rates has this many subscriptions "
              "(an FDI node's; 2 with a recorder; 0 = start at once)", minimum=0, maximum=1000,
              why=("0 = start at once; above 1000 no graph has them")),
    ParamSpec("wait_for_sim_topics", "bool", False,
              "with wait_for_subscribers > 0, also wait until sim/truth and sim/faults have a "
              "subscription each (a recorder's)"),
    ParamSpec("wait_timeout", "double", 30.0,
              "longest wait for the subscribers, s; then the run starts anyway, with a warning",
              minimum=0.0, maximum=3600.0,
              why=("wall clock: 0 = do not wait; above an hour a test or a launch has given up")),
    ParamSpec("exit_when_done", "bool", True,
              "exit (status 0) when the duration ends; false: stay up, publishing nothing"),
)

IMU_ARRAY_PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec("imu_topics", "string[]", None, "the k sensor_msgs/Imu topics, one per IMU"),
    ParamSpec("imu_names", "string[]", None,
              "the k IMUs' names: their channels are NAME/x, NAME/y, NAME/z (the FDI's "
              "sensor_ids) and form the fault group NAME"),
    ParamSpec("imu_orientations", "double[]", None,
              "each IMU frame's orientation in the body frame, in orientation_format: "
              "quaternion x, y, z, w (4k values; 0, 0, 0, 1: the IMU's axes are the body's), "
              "w, x, y, z, or URDF's roll, pitch, yaw in radians (3k values)"),
    ParamSpec("orientation_format", "string", "quaternion_xyzw",
              "how imu_orientations is written: quaternion_xyzw (ROS messages' order), "
              "quaternion_wxyz (Eigen's), rpy (URDF's fixed-axis roll, pitch, yaw)",
              choices=("quaternion_xyzw", "quaternion_wxyz", "rpy")),
    ParamSpec("epoch_rate_hz", "double", 200.0,
              "epochs per second on imu_array/rates (t_j = j / rate_hz): at or below the "
              "slowest IMU's rate, so that no IMU is stretched between samples",
              minimum=0.1, maximum=2000.0,
              why="below 0.1 Hz an epoch lasts over 10 s: too slow for a rate to steer by"),
    ParamSpec("max_sample_gap", "double", 0.02,
              "longest time between two samples of one IMU that is interpolated across, s; "
              "an epoch inside a longer gap reads NaN for that IMU (0.02 s: up to three "
              "samples lost in a row at 200 Hz are bridged, four are not)",
              minimum=1e-4, maximum=10.0,
              why="below 0.1 ms no IMU samples that fast; above 10 s the motion is guessed"),
    ParamSpec("max_latency", "double", 0.05,
              "longest wait for a late IMU, s of stamp time: an epoch goes out at the latest "
              "when another IMU's stamps are this far past it, the late IMU reading NaN",
              minimum=1e-4, maximum=10.0,
              why="below 0.1 ms no message arrives in time; above 10 s the rate is history"),
    ParamSpec("start_wait", "double", 1.0,
              "the epochs begin once every IMU has sent a sample, or this long (s of stamp "
              "time) after the first sample, the silent IMUs then reading NaN",
              minimum=0.0, maximum=3600.0,
              why=("stamp time: 0 = start with the first sample; above an hour no IMU is coming")),
    ParamSpec("frame_id", "string", "imu_array",
              "the body frame: header.frame_id of imu_array/rates and of the FDI's axes"),
    ParamSpec("noise_stddev", "double", 0.0,
              "the gyros' white-noise standard deviation of one sample, rad/s, written into "
              "--write-params' file (0 = not known here: the file asks for it)", minimum=0.0,
              why=("a standard deviation: not negative (0 = not known here)")),
    ParamSpec("qos_depth", "integer", 100,
              "history depth of the IMU subscriptions and of the imu_array/rates publisher",
              minimum=1, maximum=100000,
              why=("at least one message; above 1e5 the queue holds minutes of input")),
    ParamSpec("executor", "string", "events",
              "the rclpy executor: 'events' (the EventsExecutor: the IMUs' messages are "
              "taken in the order they arrive) or 'single_threaded' (takes one message of "
              "each topic in turn: a fast IMU's queue then falls behind the slow ones' and "
              "its samples come too late for their epochs under load)",
              choices=EXECUTORS),
)

#: every parameter table of the package, by name
TABLES: dict[str, tuple[ParamSpec, ...]] = {
    "shared": SHARED_PARAMETERS,
    "fdi": FDI_PARAMETERS,
    "scenario": SCENARIO_PARAMETERS,
    "fdi_node": FDI_NODE_PARAMETERS,
    "simulator_node": SIMULATOR_NODE_PARAMETERS,
    "imu_array_adapter": IMU_ARRAY_PARAMETERS,
}
#: the tables each executable reads (and checks) itself
READS: dict[str, tuple[str, ...]] = {
    "fdi_node": ("shared", "fdi", "fdi_node"),
    "simulator_node": ("shared", "scenario", "simulator_node"),
    "imu_array_adapter": ("imu_array_adapter",),
    "replay": ("shared", "fdi"),
    "simulate": ("shared", "scenario"),
}
#: rclpy's own parameters, which every node has
ROS_PARAMETERS: tuple[str, ...] = ("use_sim_time",)


def names(*tables: str) -> tuple[str, ...]:
    """The parameter names of these tables, once each, in table order."""
    return tuple(dict.fromkeys(s.name for t in tables for s in TABLES[t]))


def read_elsewhere(reader: str) -> tuple[str, ...]:
    """The names another executable of the package reads and `reader` does not (and
    rclpy's own): in a parameter file shared with the others these are not unknown."""
    own = set(names(*READS[reader]))
    return tuple(n for n in names(*TABLES) if n not in own) + ROS_PARAMETERS
