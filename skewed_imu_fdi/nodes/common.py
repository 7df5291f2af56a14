"""What the nodes share: start-up and shutdown in the demo_nodes_py way (clean exit on Ctrl-C
and SIGTERM, a one-line error and a non-zero status for bad parameters), message classes by
type name, and CDR bytes of the package's `rosbags` messages for raw publishing.

Publishing the bytes that :mod:`..bagio` makes (rather than building rclpy messages) means
fdi_node publishes exactly what replay writes, and simulator_node exactly what simulate
writes.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import re
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from rclpy._rclpy_pybind11 import RCLError
from rclpy.context import Context
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node

from ..core.config import ConfigError, ParamSpec, plain_text
from ..io import bags as bagio
from ..io.threads import one_blas_thread

EXIT_CONFIG = 2  # bad parameters (the status argparse uses for bad arguments)
EXIT_WRITE = 1  # an output the node had to write at exit is lost



def wants_help(args: Sequence[str] | None) -> bool:
    """Whether the command line asks for help (-h or --help before any --ros-args)."""
    argv = list(sys.argv if args is None else args)[1:]
    user = argv[: argv.index("--ros-args")] if "--ros-args" in argv else argv
    return "-h" in user or "--help" in user


def usage(doc: str, tables: Sequence[tuple[str, Sequence[ParamSpec]]]) -> str:
    """A node's --help: its docstring, then each table of parameters (name, type, default
    or 'required', description), whole."""
    lines = [plain_text(doc.strip())]
    for title, specs in tables:
        lines += ["", f"{title}:"]
        for spec in specs:
            default = "required" if spec.default is None else f"default {spec.default!r}"
            extra = f"; one of {', '.join(spec.choices)}" if spec.choices else ""
            lines.append(f"  {spec.name} ({spec.type}, {default}{extra})")
            lines.append(f"      {spec.description}")
    lines += ["", "Parameters come from --ros-args --params-file FILE (or -p NAME:=VALUE)."]
    return "\n".join(lines)


def status_prefix(node: Node) -> str:
    """What a node's diagnostic statuses' names start with: its name, or in a namespace its
    fully qualified name (diagnostic_updater's use_fqn), so that two robots' statuses stay
    two items in diagnostic_aggregator and rqt_robot_monitor."""
    ns = node.get_namespace()
    return node.get_name() if ns in ("", "/") else node.get_fully_qualified_name()


def hardware_prefix(node: Node) -> str:
    """What a node's hardware ids start with: '' in the root namespace (the contract's
    ids), else the namespace and a '/' ('robot1/gyro_1')."""
    ns = node.get_namespace().strip("/")
    return f"{ns}/" if ns else ""


def cdr(msg: Any) -> bytes:
    """CDR bytes of a `rosbags` message (what rmw publishes and bags hold)."""
    return bytes(bagio.TYPESTORE.serialize_cdr(msg, msg.__msgtype__))


def imu_cdr(
    stamp_ns: int, frame_id: str, rate: np.ndarray, covariance: np.ndarray
) -> bytes:
    """CDR bytes of ``bagio.imu(stamp_ns, frame_id, rate, covariance)`` (bagio's fast
    encoder: the bytes rosbags' serializer makes)."""
    return bagio.encode_imu(stamp_ns, frame_id, rate, covariance)


def message_class(type_name: str) -> Any:
    """The rclpy message class of 'pkg/msg/Name'."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def one_line(text: object) -> str:
    """An rcl error as one readable line (without its C source locations)."""
    s = " ".join(str(text).split())
    s = re.sub(r",? at /\S+:\d+", "", s)
    if "Sequence should be of same type" in s:
        s += " (write every number of a list of doubles with a decimal point: 0.0, not 0)"
    return s


def params_file_dir(args: Sequence[str] | None) -> Path | None:
    """Folder of the last ``--params-file`` in the ROS arguments (for relative paths in it)."""
    argv = list(sys.argv if args is None else args)
    found = None
    for i, a in enumerate(argv[:-1]):
        if a == "--params-file":
            found = argv[i + 1]
    return Path(found).resolve().parent if found else None


def _no_keyboard_interrupt(signum: int, frame: object) -> None:
    """Python's half of SIGINT: nothing (rclpy's half shuts the context down)."""


def quiet_sigint() -> None:
    """Make Ctrl-C shut rclpy down without a KeyboardInterrupt.

    rclpy's signal handler (installed by ``rclpy.init``) shuts the context down, so that
    spinning ends with ExternalShutdownException between callbacks, and then chains to the
    handler that was there before, Python's, which would raise KeyboardInterrupt wherever the
    main thread is, possibly in the middle of a callback writing a bag. Installed before
    ``rclpy.init``, this no-op is what rclpy chains to.
    """
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        signal.signal(signal.SIGINT, _no_keyboard_interrupt)


def shut_down_meanwhile(exc: BaseException) -> bool:
    """Whether `exc` only says that the context was shut down (by Ctrl-C or SIGTERM) while
    rclpy was busy, e.g. starting the executor: rclpy then fails on the dead context."""
    return isinstance(exc, KeyboardInterrupt | ExternalShutdownException) or (
        isinstance(exc, RCLError | AttributeError | RuntimeError) and not rclpy.ok()
    )


def settle_garbage() -> None:
    """Collect, then freeze what start-up left (``gc.freeze``): later collections skip those
    objects. Without it a full collection over rclpy's, numpy's and scipy's objects stops
    a node for 40-60 ms, every few seconds at 1 kHz."""
    gc.collect()
    gc.freeze()


def warm_up_serializers(*messages: Any) -> None:
    """Serialize one message of each kind now: `rosbags` generates a type's serializer on
    first use, which takes milliseconds, and that should not happen on a live epoch."""
    for msg in messages:
        cdr(msg)


def make_executor(kind: str, context: Context | None = None) -> Executor:
    """The executor named by a node's ``executor`` parameter: ``events`` is rclpy's
    EventsExecutor (C++, rclpy >= 7.1.4 on Jazzy), ``single_threaded`` rclpy's
    SingleThreadedExecutor; an rclpy without the EventsExecutor gets the latter, with a
    warning."""
    if kind == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            rclpy.logging.get_logger("skewed_imu_fdi").warning(
                "this rclpy has no EventsExecutor: using the SingleThreadedExecutor")
        else:
            return EventsExecutor(context=context)
    return SingleThreadedExecutor(context=context)


def run_node(
    prog: str,
    factory: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    until: Callable[[Node], bool] | None = None,
) -> int:
    """Init rclpy, build the node, spin it until shutdown (or until `until(node)` is true),
    then call its ``finish()`` if it has one. Returns the exit status: 0 also after Ctrl-C
    or SIGTERM, EXIT_CONFIG for bad parameters.

    The executor is the one the node's ``executor_kind`` attribute names (see
    :func:`make_executor`; nodes without one get the SingleThreadedExecutor).
    """
    quiet_sigint()
    one_blas_thread()
    try:
        rclpy.init(args=args)
    except RCLError as exc:
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_CONFIG
    node: Node | None = None
    executor: Executor | None = None
    status = 0
    try:
        node = factory()
        settle_garbage()
        executor = make_executor(getattr(node, "executor_kind", "single_threaded"))
        executor.add_node(node)
        # the EventsExecutor's spin_once(None) may not return on shutdown: poll at 10 Hz
        timeout = 0.1 if until is not None or not isinstance(
            executor, SingleThreadedExecutor) else None
        while rclpy.ok() and not (until is not None and until(node)):
            executor.spin_once(timeout_sec=timeout)
    except ConfigError as exc:
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        status = EXIT_CONFIG
    except BaseException as exc:
        if not shut_down_meanwhile(exc):
            raise
    finally:
        if executor is not None:
            with contextlib.suppress(Exception):
                executor.remove_node(node)
        if node is not None:
            finish = getattr(node, "finish", None)
            if finish is not None:
                status = finish() or status
            node.destroy_node()
        if executor is not None:
            with contextlib.suppress(Exception):
                executor.shutdown()
        rclpy.try_shutdown()
    return status
