"""What the nodes share: QoS profiles, read-only parameters, stamps, diagnostics, main()."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable
import signal
import sys
import threading
import time
from typing import Any, TypeVar
import weakref

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from lc_predictor.nodes.conversions import throttle_due
from lc_predictor.stages import Events
from lc_predictor.stages.defaults import FRAME_PERIOD_S
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.node import Node
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile,
                       ReliabilityPolicy)
from rclpy.qos_overriding_options import QoSOverridingOptions
from rclpy.signals import uninstall_signal_handlers

# Tracker input: the newest frame matters most, so best effort like qos_profile_sensor_data, but
# with a deeper queue so a short CPU stall does not lose frames. Matches any publisher.
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
# Outputs, like Autoware's predicted objects: reliable, volatile, the newest frame only. A late
# subscriber gets the next frame, never a stale one; every subscriber matches.
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# Inputs from the other nodes: reliable and volatile (matches a reliable volatile publisher),
# with a queue of a second so that a slow cycle does not drop a frame.
INTERNAL_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
DIAGNOSTICS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
WARN_THROTTLE_S = 5.0
MALFORMED_MESSAGE = 'malformed message'
T = TypeVar('T')


def overridable() -> QoSOverridingOptions:
    """Return the QoS overrides every topic takes: history, depth, reliability, durability."""
    return QoSOverridingOptions(policy_kinds=(
        QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH, QoSPolicyKind.RELIABILITY,
        QoSPolicyKind.DURABILITY))


def _descriptor(description: str, **ranges: object) -> ParameterDescriptor:
    """Return a read-only descriptor: the nodes read their parameters at start-up only."""
    return ParameterDescriptor(description=description, read_only=True, **ranges)


def float_param(node: Node, name: str, default: float, low: float, high: float,
                description: str) -> float:
    """Declare a read-only floating-point parameter with a range rclpy enforces; return it."""
    descriptor = _descriptor(f'{description} [{low}, {high}]', floating_point_range=[
        FloatingPointRange(from_value=low, to_value=high)])
    return float(node.declare_parameter(name, float(default), descriptor).value)


def int_param(node: Node, name: str, default: int, low: int, high: int,
              description: str) -> int:
    """Declare a read-only integer parameter with a range rclpy enforces; return it."""
    descriptor = _descriptor(f'{description} [{low}, {high}]', integer_range=[
        IntegerRange(from_value=low, to_value=high, step=1)])
    return int(node.declare_parameter(name, int(default), descriptor).value)


def bool_param(node: Node, name: str, default: bool, description: str) -> bool:
    """Declare a read-only boolean parameter and return it."""
    return bool(node.declare_parameter(name, bool(default), _descriptor(description)).value)


def choice_param(node: Node, name: str, default: str, choices: tuple[str, ...],
                 description: str) -> str:
    """Declare a read-only string parameter restricted to choices; ValueError for others."""
    descriptor = _descriptor(f'{description} (one of {", ".join(choices)})')
    value = str(node.declare_parameter(name, default, descriptor).value)
    if value not in choices:
        raise ValueError(f'parameter {name}={value!r} is not one of {", ".join(choices)}')
    return value


def string_param(node: Node, name: str, default: str, description: str) -> str:
    """Declare a read-only free string parameter and return it."""
    return str(node.declare_parameter(name, default, _descriptor(description)).value)


def stamp_to_ns(stamp: Time) -> int:
    """Return a header stamp in integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def ns_to_stamp(ns: int) -> Time:
    """Return integer nanoseconds as a header stamp."""
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def from_msg(node: Node, diagnostics: NodeDiagnostics, convert: Callable[[Any], T], msg: Any,
             what: str) -> T | None:
    """
    Return ``convert(msg)``; a malformed message (ValueError) is logged, counted and gives None.

    :param node: the node that logs (throttled).
    :param diagnostics: counts the drop.
    :param convert: a ``conversions`` function.
    :param msg: the received message.
    :param what: the message's name in the log line.
    """
    try:
        return convert(msg)
    except ValueError as err:
        warn_throttled(node, f'malformed {what}', f'{what} message dropped: {err}')
        events = Events()
        events.drop(MALFORMED_MESSAGE)
        diagnostics.count(events)
        return None


# per node (gone with it) and key: when its last throttled warning was logged (monotonic s)
_LAST_WARNING: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def warn_throttled(node: Node, key: str, text: str | Callable[[], str]) -> None:
    """
    Log ``text`` at most once per ``WARN_THROTTLE_S`` for each node and key.

    The nodes' throttle, not rclpy's: that one inspects the caller's stack on every call
    (0.3-0.8 ms, every frame while a warning keeps firing) and is per call site. A callable
    ``text`` is only built when the warning is due.
    """
    if throttle_due(_LAST_WARNING.setdefault(node, {}), key, WARN_THROTTLE_S):
        node.get_logger().warning(text() if callable(text) else text)


def warn_events(node: Node, what: str, events: Events) -> None:
    """Log one throttled warning (per node and stage) when a step dropped or noted anything."""
    if events:
        warn_throttled(node, what, lambda: f'{what}: {events.describe()}')


class NodeDiagnostics:
    """
    One ``/diagnostics`` status per node, once a second: cycle times, counters and a level.

    WARN when a cycle in the last period exceeded the budget (one frame period by default) or
    anything was dropped in the last period (the message names what); OK otherwise. Totals since
    start-up are in the key/values.
    """

    def __init__(self, node: Node, name: str, budget_s: float = FRAME_PERIOD_S,
                 period_s: float = 1.0) -> None:
        """Create the publisher (QoS overridable) and the timer."""
        self._node = node
        self.name = name
        self.budget_ms = budget_s * 1e3
        self._cycle_ms: list[float] = []
        self._period_max_ms = 0.0
        self.cycles = 0
        self.dropped: Counter = Counter()
        self.noted: Counter = Counter()
        self._period = Events()
        self.values: dict[str, object] = {}
        self.publisher = node.create_publisher(DiagnosticArray, '/diagnostics', DIAGNOSTICS_QOS,
                                               qos_overriding_options=overridable())
        node.create_timer(period_s, self.publish)

    def cycle(self, seconds: float, events: Events | None = None) -> None:
        """Record one cycle's duration and what it dropped or noted."""
        ms = seconds * 1e3
        self.cycles += 1
        self._cycle_ms.append(ms)
        del self._cycle_ms[:-200]
        self._period_max_ms = max(self._period_max_ms, ms)
        if events is not None:
            self.count(events)

    def count(self, events: Events) -> None:
        """Add a step's events to the totals and to the current period."""
        self.dropped.update(events.dropped)
        self.noted.update(events.noted)
        self._period.merge(events)

    def status(self) -> DiagnosticStatus:
        """Return the status of the last period (and reset the period)."""
        level, message = DiagnosticStatus.OK, 'running' if self.cycles else 'waiting for input'
        problems = []
        if self._period_max_ms > self.budget_ms:
            problems.append(f'cycle {self._period_max_ms:.1f} ms over the '
                            f'{self.budget_ms:.0f} ms budget')
        if self._period.dropped:
            problems.append('dropped ' + ', '.join(
                f'{k}: {v}' for k, v in sorted(self._period.dropped.items())))
        if problems:
            level, message = DiagnosticStatus.WARN, '; '.join(problems)
        cycles = np.array(self._cycle_ms) if self._cycle_ms else np.zeros(1)
        status = DiagnosticStatus(level=level, name=f'lc_predictor: {self.name}',
                                  message=message, hardware_id='lc_predictor')
        values = {'cycle_ms_median': f'{np.median(cycles):.2f}',
                  'cycle_ms_max': f'{cycles.max():.2f}', 'cycles': self.cycles,
                  **self.values,
                  **{f'dropped: {k}': v for k, v in sorted(self.dropped.items())},
                  **{f'noted: {k}': v for k, v in sorted(self.noted.items())}}
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values.items()]
        self._period = Events()
        self._period_max_ms = 0.0
        return status

    def publish(self) -> None:
        """Publish the status (timer callback)."""
        out = DiagnosticArray(status=[self.status()])
        out.header.stamp = self._node.get_clock().now().to_msg()
        self.publisher.publish(out)


def _stop_signal_handling() -> Any:
    """
    Uninstall rclpy's signal handlers and make a further SIGINT a no-op; return the old handler.

    On SIGINT/SIGTERM rclpy's own signal thread triggers every executor's signal guard condition
    (raw pointers) and shuts the contexts down, while the main thread, woken by the same signal,
    runs the clean-up: destroying the executor frees the guard conditions that thread may still
    be triggering (a node process then dies with SIGSEGV at shutdown). Uninstalling joins that
    thread, so the clean-up starts only once it is done; a repeated SIGINT during the clean-up
    does not raise KeyboardInterrupt in the middle of it.
    """
    uninstall_signal_handlers()
    if threading.current_thread() is not threading.main_thread():
        return None
    previous = signal.getsignal(signal.SIGINT)
    signal.signal(signal.SIGINT, lambda signum, frame: None)
    return previous


def _shutting_down(wait_s: float = 0.5) -> bool:
    """
    Return whether the context is shut down, waiting up to ``wait_s`` for it.

    rclpy's signal thread shuts the context down right after SIGINT or SIGTERM, so an error that
    a callback, a take or the wait set raised because the signal cut it off is followed within
    milliseconds by a shut-down context; a genuine error leaves it running.
    """
    deadline = time.monotonic() + wait_s
    while rclpy.ok():
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.01)
    return True


def run_nodes(factories: list[Callable[[], Node]], args: list[str] | None = None,
              threads: int | None = None) -> int:
    """
    Init rclpy, build the nodes, spin until Ctrl-C or shutdown, and clean up (Jazzy pattern).

    One node spins on a single-threaded executor, several on a multi-threaded one. A ValueError
    or ParameterException from a constructor (a parameter outside its valid range) is reported
    as one line on stderr and exit code 2, without a traceback. SIGINT and SIGTERM exit 0 (no
    traceback) whether they arrive while waiting, in a callback or a take (rclpy's signal thread
    can shut the context down under it: the RuntimeError that follows is part of the shutdown,
    :func:`_shutting_down`) or during start-up; the clean-up waits for rclpy's signal thread
    first (:func:`_stop_signal_handling`).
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
    except RuntimeError:  # RCLError, InvalidHandle, pybind11's conversion errors
        if not _shutting_down():
            raise
    finally:
        previous_sigint = _stop_signal_handling()
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
        if previous_sigint is not None:
            signal.signal(signal.SIGINT, previous_sigint)
    return 0


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Run one node until Ctrl-C (see :func:`run_nodes`)."""
    return run_nodes([factory], args)
