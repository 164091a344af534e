"""
run_nodes' shutdown: rclpy's signal thread is done before the clean-up, SIGINT exits 0.

On SIGINT rclpy (Jazzy) wakes the executors and shuts the context down from its own thread,
while the main thread gets KeyboardInterrupt (unless SIGINT was ignored when the process
started, e.g. from a background job) and cleans up. A node process once died with SIGSEGV at
shutdown, and a callback cut off by the context shutdown exited 1 with an RCLError traceback.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

from lc_predictor.nodes import common
from lc_predictor.nodes.launcher import ros_env
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import get_current_signal_handlers_options, SignalHandlerOptions
from ros_helpers import BASE_DOMAIN
from std_msgs.msg import String

pytestmark = pytest.mark.ros
DOMAIN = BASE_DOMAIN + 51


class _Interrupted(Node):
    """A node whose first timer callback raises KeyboardInterrupt, as Ctrl-C does."""

    def __init__(self) -> None:
        super().__init__('interrupted')
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        raise KeyboardInterrupt


class _CutOff(Node):
    """A node whose callback publishes after the context was shut down under it."""

    def __init__(self) -> None:
        super().__init__('cut_off')
        self._publisher = self.create_publisher(String, 'cut_off', 10)
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        # what rclpy's signal thread does: rcl_shutdown, without the Python on_shutdown callbacks
        rclpy.get_default_context().handle.shutdown()
        self._publisher.publish(String(data='late'))


def test_signal_thread_is_joined_before_the_executor_is_destroyed(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN))
    seen = []
    original = SingleThreadedExecutor.shutdown

    def shutdown(self, *args, **kwargs):
        seen.append(get_current_signal_handlers_options())
        return original(self, *args, **kwargs)

    monkeypatch.setattr(SingleThreadedExecutor, 'shutdown', shutdown)
    before = signal.getsignal(signal.SIGINT)
    assert common.run_node(_Interrupted, []) == 0
    # uninstalled (which joins rclpy's signal thread) before the guard conditions are destroyed
    assert seen == [SignalHandlerOptions.NO]
    assert signal.getsignal(signal.SIGINT) is before  # restored for the caller


def test_callback_cut_off_by_the_context_shutdown_exits_cleanly(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN))
    assert common.run_node(_CutOff, []) == 0
    assert not rclpy.ok()


class _Broken(Node):
    """A node whose callback fails while the context is fine."""

    def __init__(self) -> None:
        super().__init__('broken')
        self.create_timer(0.01, self._tick)

    def _tick(self) -> None:
        raise RuntimeError('a genuine error')


def test_a_genuine_runtime_error_still_propagates(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN))
    with pytest.raises(RuntimeError, match='a genuine error'):
        common.run_node(_Broken, [])


_BUSY_NODE = """
import signal, sys, time
from pathlib import Path
# ignored: as when started from a background job; default: from a terminal or ros2 launch
signal.signal(signal.SIGINT, signal.SIG_IGN if sys.argv[1] == 'ignored'
              else signal.default_int_handler)
from lc_predictor.nodes.common import run_node
from rclpy.node import Node
from std_msgs.msg import String


class Busy(Node):
    def __init__(self):
        super().__init__('busy')
        self.pub = self.create_publisher(String, 'busy', 10)
        self.create_subscription(String, 'busy', lambda msg: None, 10)
        self.create_timer(0.005, self.tick)

    def tick(self):
        end = time.perf_counter() + 0.003
        while time.perf_counter() < end:
            self.pub.publish(String(data='x'))
        Path(sys.argv[2]).touch()


sys.exit(run_node(Busy, sys.argv[:1]))
"""


@pytest.mark.parametrize('sigint', ['ignored', 'default'])
def test_busy_node_process_exits_cleanly_on_sigint(tmp_path, sigint):
    script = tmp_path / 'busy_node.py'
    script.write_text(_BUSY_NODE)
    failures = []
    for run in range(4):
        ticked = tmp_path / f'ticked{run}'
        process = subprocess.Popen([sys.executable, str(script), sigint, str(ticked)],
                                   stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   text=True, env=ros_env(DOMAIN))
        deadline = time.monotonic() + 30.0
        while not ticked.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(0.1 + 0.1 * run)  # SIGINT lands in the busy callback most of the time
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=30.0)
        if process.returncode != 0 or 'Traceback' in err or 'Fatal Python' in err:
            failures.append((process.returncode, err[-2000:]))
    assert not failures, failures


def test_stress_tool_parses(tmp_path):
    tool = Path(__file__).resolve().parents[1] / 'tools' / 'stress_shutdown.py'
    result = subprocess.run([sys.executable, str(tool), '--help'], capture_output=True,
                            text=True, env=dict(os.environ), timeout=60)
    assert result.returncode == 0 and '--child-sigint' in result.stdout
