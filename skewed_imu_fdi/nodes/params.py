"""ROS parameters of the nodes from the package's ParamSpec tables: descriptors (type, range,
choices, read-only), one validation for start-up and run-time changes, and plain values out.

The values are checked by the same `resolve` as the parameter files of `replay` and
`simulate`, so a bad value gives the same one-line message everywhere.
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.config import ConfigError, ParamSpec, resolve

ROS_TYPES: dict[str, Parameter.Type] = {
    "string": Parameter.Type.STRING,
    "string[]": Parameter.Type.STRING_ARRAY,
    "double": Parameter.Type.DOUBLE,
    "double[]": Parameter.Type.DOUBLE_ARRAY,
    "integer": Parameter.Type.INTEGER,
    "bool": Parameter.Type.BOOL,
}

_INT_MAX = 2**63 - 1


def descriptor(spec: ParamSpec, *, managed: bool = False) -> ParameterDescriptor:
    """The ParameterDescriptor of a spec: type, description, range, choices, read-only
    (`managed`: a lifecycle node's, whose read-only parameters may change while it is not
    configured, so rclpy is not told they are read-only: `declare` refuses the change)."""
    d = ParameterDescriptor(
        name=spec.name,
        type=ROS_TYPES[spec.type].value,
        description=spec.description,
        read_only=spec.read_only and not managed,
    )
    constraints = []
    # a required double holds NaN until it is given (`placeholder`): its range is then
    # `declare`'s to check, since rclpy would refuse the NaN
    if spec.type == "double" and (spec.minimum is not None or spec.maximum is not None) \
            and spec.default is not None:
        lo = -sys.float_info.max if spec.minimum is None else float(spec.minimum)
        hi = sys.float_info.max if spec.maximum is None else float(spec.maximum)
        d.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    if spec.type == "integer" and (spec.minimum is not None or spec.maximum is not None):
        lo = -_INT_MAX - 1 if spec.minimum is None else int(spec.minimum)
        hi = _INT_MAX if spec.maximum is None else int(spec.maximum)
        d.integer_range = [IntegerRange(from_value=lo, to_value=hi, step=0)]
    if spec.exclusive_minimum and spec.minimum is not None:
        constraints.append(f"must be > {spec.minimum:g}")
    elif spec.type == "double" and spec.default is None and spec.minimum is not None:
        constraints.append(f"at least {spec.minimum:g}")
    if spec.type == "double" and spec.default is None and spec.maximum is not None:
        constraints.append(f"at most {spec.maximum:g}")
    if spec.choices:
        constraints.append("one of: " + ", ".join(spec.choices))
    if spec.default is None:
        constraints.append("required" + (" (NaN until given)" if spec.type == "double"
                                         else " ([] until given)" if spec.type.endswith("[]")
                                         else ""))
    if spec.why:
        constraints.append(spec.why)
    d.additional_constraints = "; ".join(constraints)
    return d


def placeholder(spec: ParamSpec) -> Any:
    """The value a parameter holds while it is not given: its default, or for a required
    one [] (a list), NaN (a double) or '' (a string). Every parameter then has a typed value,
    so `ros2 param get` and `ros2 param dump` answer (rclpy's get service answers nothing for
    a request that names one parameter without a value)."""
    if spec.default is not None:
        return spec.default
    if spec.type.endswith("[]"):
        return []
    return {"double": math.nan, "string": ""}[spec.type]


def is_placeholder(spec: ParamSpec, value: Any) -> bool:
    """Whether `value` is a required parameter's `placeholder` (not given)."""
    if spec.default is not None:
        return False
    if isinstance(value, float):
        return math.isnan(value)
    return len(value) == 0 if isinstance(value, Sequence) else False


def _plain(value: Any) -> Any:
    """rclpy's array values (array.array, tuples) as lists."""
    if isinstance(value, str | bool | int | float) or value is None:
        return value
    return list(value)


def check(spec: ParamSpec, value: Any) -> Any:
    """A value checked against its spec (ConfigError with a reason otherwise)."""
    values, _ = resolve((spec,), {spec.name: _plain(value)})
    return values[spec.name]


def _coerce_overrides(node: Node, specs: Sequence[ParamSpec]) -> None:
    """Accept integers for double parameters in a parameter file or on the command line.

    rcl types ``rate_hz: 200`` as an integer, and rclpy refuses an integer for a parameter
    declared double. The overrides are rclpy's own ``Node._parameter_overrides`` (filled from
    ``--params-file`` and ``-p`` at construction); a wrong type there is reported here in the
    words of the parameter files' checker. If a future rclpy renames the attribute, declaring
    still fails cleanly below, only without the integer-to-double courtesy.
    """
    overrides = getattr(node, "_parameter_overrides", None)
    if not isinstance(overrides, dict):
        return
    for spec in specs:
        p = overrides.get(spec.name)
        if p is None or p.type_ == Parameter.Type.NOT_SET:
            continue
        if spec.type.endswith("[]") and isinstance(p.value, Sequence) and not p.value:
            del overrides[spec.name]  # [] (typed a byte array by rclpy): the default, empty
            continue
        value = check(spec, p.value)  # raises ConfigError on a wrong type or range
        if spec.type == "string" and p.type_ == Parameter.Type.BOOL:  # on/off, unquoted
            overrides[spec.name] = Parameter(spec.name, Parameter.Type.STRING, value)
        elif spec.type == "double" and p.type_ == Parameter.Type.INTEGER:
            overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE, value)
        elif spec.type == "double[]" and p.type_ == Parameter.Type.INTEGER_ARRAY:
            overrides[spec.name] = Parameter(spec.name, Parameter.Type.DOUBLE_ARRAY, value)


def unknown_overrides(node: Node, known: Sequence[str]) -> list[str]:
    """Overrides that no declared or `known` parameter takes (a typo in a parameter file)."""
    overrides = getattr(node, "_parameter_overrides", None) or {}
    return sorted(
        name for name in overrides
        if not node.has_parameter(name) and name not in known
        and not name.startswith("qos_overrides.")
    )


def _nothing(_value: Any) -> None:
    """No check of its own."""


def declare(
    node: Node,
    specs: Sequence[ParamSpec],
    on_change: Callable[[str, Any], None] | None = None,
    *,
    configured: Callable[[], bool] | None = None,
    fixed: Sequence[str] = (),
    checks: Mapping[str, Callable[[Any], None]] | None = None,
) -> dict[str, Any]:
    """Declare `specs` on `node`; return the values that are set (unset ones are omitted).

    Installs an on-set callback that rejects a bad value with its reason, at declaration and
    at run time (read-only ones rclpy itself refuses to change), and calls ``on_change(name,
    value)`` after a run-time change of a writable parameter. Raises ConfigError with a
    one-line message for a bad value at start-up. With `configured` (a lifecycle node's),
    a read-only parameter may change while `configured()` is false (configure reads it)
    and is refused after, except the `fixed` ones, which never change after start-up.
    `checks`: per name, a test of its own (raising ConfigError), at start-up and every set.
    """
    by_name = {s.name: s for s in specs}
    declaring = True

    def validate(params: list[Parameter]) -> SetParametersResult:
        for p in params:
            spec = by_name.get(p.name)
            if spec is None or p.type_ == Parameter.Type.NOT_SET or \
                    is_placeholder(spec, p.value):
                continue
            if p.name in fixed and configured is not None and not declaring:
                return SetParametersResult(successful=False, reason=(
                    f"{p.name} is chosen at start-up: restart the node to change it"))
            if spec.read_only and configured is not None and not declaring and configured():
                return SetParametersResult(successful=False, reason=(
                    f"{p.name} is read-only once configured: deactivate and clean up, set "
                    "it, then configure again"))
            try:
                (checks or {}).get(p.name, _nothing)(check(spec, p.value))
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def changed(params: list[Parameter]) -> None:
        if declaring or on_change is None:
            return
        for p in params:
            if p.name in by_name:
                on_change(p.name, check(by_name[p.name], p.value))

    node.add_on_set_parameters_callback(validate)
    node.add_post_set_parameters_callback(changed)
    _coerce_overrides(node, specs)
    for spec in specs:
        d = descriptor(spec, managed=configured is not None)
        default = spec.default
        try:
            if default is None or (isinstance(default, list) and not default):
                _declare_typed(node, spec, d)
            else:
                value = [float(v) for v in default] if spec.type == "double[]" else default
                value = float(value) if spec.type == "double" else value
                node.declare_parameter(spec.name, value, d)
        except InvalidParameterTypeException as exc:
            raise ConfigError(
                f"parameter '{spec.name}' must be of type {spec.type}: {exc}".rstrip(".")
            ) from None
        except InvalidParameterValueException as exc:
            raise ConfigError(_reason(exc, spec.name)) from None
        except ParameterException as exc:
            raise ConfigError(f"parameter '{spec.name}': {exc}") from None
    declaring = False
    out: dict[str, Any] = {}
    for spec in specs:
        p = node.get_parameter(spec.name)
        if p.type_ != Parameter.Type.NOT_SET and not is_placeholder(spec, p.value):
            out[spec.name] = _plain(p.value)
    return out


def _declare_typed(node: Node, spec: ParamSpec, d: ParameterDescriptor) -> None:
    """Declare a parameter whose default is empty or absent with a typed value: the given
    one, or its `placeholder`. rclpy types a bare [] as a byte array, so the parameter is
    declared by type, given a typed value, and then told its descriptor (read-only
    afterwards if it is)."""
    ros_type = ROS_TYPES[spec.type]
    open_d = copy.deepcopy(d)
    open_d.read_only = False
    node.declare_parameter(spec.name, ros_type, open_d)
    try:
        node.get_parameter(spec.name)
    except ParameterUninitializedException:
        value = placeholder(spec)
        result = node.set_parameters([Parameter(spec.name, ros_type, value)])[0]
        if not result.successful:
            raise ConfigError(f"parameter '{spec.name}': {result.reason}") from None
    if d.read_only:
        node.set_descriptor(spec.name, d)


def _reason(exc: InvalidParameterValueException, name: str) -> str:
    """The reason out of rclpy's wrapper text ('Invalid parameter value (v) for parameter.
    Reason: ...: name')."""
    text = " ".join(str(exc).split())
    if "Reason: " in text:
        text = text.split("Reason: ", 1)[1]
    text = text.removesuffix(f": {name}")
    return text if name in text else f"parameter '{name}': {text}"
