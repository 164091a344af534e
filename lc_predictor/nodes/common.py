"""What the three nodes share: QoS profiles, parameter descriptors, stamp conversion, main()."""

from __future__ import annotations

from collections.abc import Callable
import sys

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Tracker input: the newest frame matters most, so best effort like qos_profile_sensor_data, but
# with a deeper queue so a short CPU stall does not lose frames. Override from YAML.
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.BEST_EFFORT)
# Outputs a planner (or the next node) must not miss: reliable, and transient-local so that a
# subscriber matched a moment after the first message (DDS discovery is not instantaneous, and
# a node may restart) still receives the last 10 frames. Volatile subscribers stay compatible.
RELIABLE_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)


def refuse_runtime_changes(node: Node) -> None:
    """
    Refuse every change of an already declared parameter (the nodes read them at start-up only).

    rclpy checks a declared range before this callback runs, so an out-of-range value is refused
    with the range; an in-range value is refused with the range too, rather than accepted and
    silently ignored. Declarations (start-up values) and ``use_sim_time`` pass. Installed once
    per node by the parameter helpers below.
    """
    if getattr(node, '_lc_refuses_runtime_changes', False):
        return
    node._lc_refuses_runtime_changes = True

    def check(parameters: list[Parameter]) -> SetParametersResult:
        for parameter in parameters:
            if parameter.name == 'use_sim_time' or not node.has_parameter(parameter.name):
                continue
            valid = node.describe_parameter(parameter.name).description
            return SetParametersResult(
                successful=False,
                reason=f'{parameter.name} is read at start-up only ({valid}); restart the node '
                       f'with -p {parameter.name}:=<value>')
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)


def float_param(node: Node, name: str, default: float, low: float, high: float,
                description: str) -> float:
    """Declare a floating-point parameter with a range rclpy enforces, and return its value."""
    refuse_runtime_changes(node)
    descriptor = ParameterDescriptor(
        description=f'{description} [{low}, {high}]',
        floating_point_range=[FloatingPointRange(from_value=low, to_value=high)])
    return float(node.declare_parameter(name, float(default), descriptor).value)


def int_param(node: Node, name: str, default: int, low: int, high: int,
              description: str) -> int:
    """Declare an integer parameter with a range rclpy enforces, and return its value."""
    refuse_runtime_changes(node)
    descriptor = ParameterDescriptor(
        description=f'{description} [{low}, {high}]',
        integer_range=[IntegerRange(from_value=low, to_value=high, step=1)])
    return int(node.declare_parameter(name, int(default), descriptor).value)


def choice_param(node: Node, name: str, default: str, choices: tuple[str, ...],
                 description: str) -> str:
    """Declare a string parameter restricted to choices; raise ValueError for anything else."""
    refuse_runtime_changes(node)
    descriptor = ParameterDescriptor(description=f'{description} (one of {", ".join(choices)})')
    value = str(node.declare_parameter(name, default, descriptor).value)
    if value not in choices:
        raise ValueError(f'parameter {name}={value!r} is not one of {", ".join(choices)}')
    return value


def string_param(node: Node, name: str, default: str, description: str) -> str:
    """Declare a free string parameter and return its value."""
    refuse_runtime_changes(node)
    descriptor = ParameterDescriptor(description=description)
    return str(node.declare_parameter(name, default, descriptor).value)


def stamp_to_ns(stamp: Time) -> int:
    """Return a header stamp in integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Return integer nanoseconds as a header stamp."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def cycle_diagnostics(node: Node, name: str, cycle_ms: list[float], message: str,
                      values: dict[str, object], level: bytes = DiagnosticStatus.OK
                      ) -> DiagnosticArray:
    """Return a diagnostics message with a node's cycle time (median, max) and counters."""
    cycles = np.array(cycle_ms) if cycle_ms else np.zeros(1)
    status = DiagnosticStatus(level=level, name=f'lc_predictor: {name}', message=message,
                              hardware_id='lc_predictor')
    status.values = [KeyValue(key='cycle_ms_median', value=f'{np.median(cycles):.2f}'),
                     KeyValue(key='cycle_ms_max', value=f'{cycles.max():.2f}')]
    status.values += [KeyValue(key=k, value=str(v)) for k, v in values.items()]
    out = DiagnosticArray(status=[status])
    out.header.stamp = node.get_clock().now().to_msg()
    return out


def run_nodes(factories: list[Callable[[], Node]], args: list[str] | None = None,
              threads: int | None = None) -> int:
    """
    Init rclpy, build the nodes, spin until Ctrl-C or shutdown, and clean up (Jazzy pattern).

    One node spins on a single-threaded executor. Several run on a multi-threaded executor: each
    node's callbacks stay mutually exclusive within the node (its default callback group), and
    the nodes run in parallel on the executor's threads, as separate processes would. A
    ValueError from a constructor (a parameter outside its valid range) is reported as one line
    on stderr and exit code 2, without a traceback.
    """
    rclpy.init(args=args)
    nodes: list[Node] = []
    threads = len(factories) if threads is None else threads
    executor = (SingleThreadedExecutor() if threads == 1
                else MultiThreadedExecutor(num_threads=threads))
    try:
        for factory in factories:
            nodes.append(factory())
            executor.add_node(nodes[-1])
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run one node until Ctrl-C (see :func:`run_nodes`)."""
    return run_nodes([factory], args)
