"""
Start the installed node executables as separate processes, as ``ros2 run`` would.

Used by the demo, the regression tests and the benchmarks, where ``ros2 launch`` is not
available. Each process gets the caller's ROS_DOMAIN_ID,
ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and, unless set, the package's Fast DDS discovery
profile;
``stop()`` sends SIGINT (what Ctrl-C and ``ros2 launch`` send) and returns the exit code and the
stderr text, so callers can check that the shutdown was clean.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile

from ament_index_python.packages import get_package_share_directory
from lc_predictor.shared_data import PROJECT_ROOT

# The workspace's executables: beside the source checkout, or relative to this installed module
# (install/lc_predictor/lib/pythonX.Y/site-packages/lc_predictor/nodes/launcher.py).
INSTALL_LIBS = (PROJECT_ROOT / 'install' / 'lc_predictor' / 'lib' / 'lc_predictor',
                Path(__file__).resolve().parents[4] / 'lc_predictor')


def executable(name: str) -> list[str]:
    """Return the command line that runs a named node executable, installed or from source."""
    for folder in INSTALL_LIBS:
        if (folder / name).exists():
            return [str(folder / name)]
    modules = {'tracker_adapter', 'estimator', 'predictor', 'pipeline', 'replay', 'recorder'}
    if name not in modules:
        raise ValueError(f'unknown executable {name!r}')
    return [sys.executable, '-m', f'lc_predictor.nodes.{name}']


def discovery_profile() -> str | None:
    """Return the package's Fast DDS discovery profile (a restarted node is found at once)."""
    name = 'fastdds_discovery.xml'
    try:
        path = Path(get_package_share_directory('lc_predictor')) / 'config' / name
    except LookupError:  # the package is not installed: run from source
        path = PROJECT_ROOT / 'config' / name
    return str(path) if path.exists() else None


def ros_env(domain_id: int | None = None) -> dict[str, str]:
    """Return the environment for node processes, confined to this machine."""
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    profile = discovery_profile()
    if profile is not None:
        env.setdefault('FASTRTPS_DEFAULT_PROFILES_FILE', profile)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('PYTHONUNBUFFERED', '1')
    return env


class NodeProcess:
    """One executable running in its own process."""

    def __init__(self, name: str, args: list[str] | None = None, *,
                 domain_id: int | None = None, ros_args: list[str] | None = None) -> None:
        """Start the process (stdout and stderr go to temporary files)."""
        self.name = name
        command = executable(name) + list(args or [])
        if ros_args:
            command += ['--ros-args'] + list(ros_args)
        self._out = tempfile.TemporaryFile(mode='w+')
        self._err = tempfile.TemporaryFile(mode='w+')
        self.process = subprocess.Popen(command, stdout=self._out, stderr=self._err,
                                        env=ros_env(domain_id))
        self.returncode: int | None = None

    def running(self) -> bool:
        """Return whether the process is still alive."""
        return self.process.poll() is None

    def wait(self, timeout_s: float) -> int:
        """Wait for the process to end by itself; return its exit code."""
        self.returncode = self.process.wait(timeout=timeout_s)
        return self.returncode

    def interrupt(self) -> None:
        """Send SIGINT if the process is still alive (several stopped at once: then reap)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGINT)

    def reap(self, timeout_s: float = 10.0) -> int:
        """Wait for the process to end, kill it if it hangs; return the exit code."""
        try:
            self.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        self.returncode = self.process.returncode
        return self.returncode

    def stop(self, timeout_s: float = 10.0) -> int:
        """Send SIGINT, wait, kill if it hangs; return the exit code."""
        self.interrupt()
        return self.reap(timeout_s)

    def output(self) -> tuple[str, str]:
        """Return (stdout, stderr) so far."""
        texts = []
        for handle in (self._out, self._err):
            handle.flush()
            handle.seek(0)
            texts.append(handle.read())
        return texts[0], texts[1]

    def __enter__(self) -> NodeProcess:
        """Use as a context manager that stops the process on exit."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Stop the process."""
        self.stop()


PREDICTIONS = ('/lane_change_predictions', 'lc_predictor_msgs/msg/LaneChangePredictionArray')
CHARACTERISTICS = ('/driving_characteristics',
                   'lc_predictor_msgs/msg/DrivingCharacteristicsArray')
MARKERS = ('/lane_change_markers', 'visualization_msgs/msg/MarkerArray')


def _params(assignments: list[str]) -> list[str]:
    """Return ``name:=value`` assignments as ROS arguments."""
    return [arg for assignment in assignments for arg in ('-p', assignment)]


def _deeper(*topics: str) -> list[str]:
    """
    Return QoS overrides that give output topics a history of 100 messages.

    The outputs keep one message by default (a planner wants the newest frame); a recorder that
    must get every frame of a replay played as fast as the nodes answer can be a frame behind
    on a busy machine, so the harness deepens the writers' history (reliable delivery then
    waits for it instead of overwriting).
    """
    return [f'qos_overrides.{topic}.publisher.depth:=100' for topic in topics]


def replay_through_nodes(bag: Path, record_to: Path, *, domain_id: int,
                         single_process: bool = False, model_path: Path | None = None,
                         lane_count: int | None = None, with_predictor: bool = True,
                         wait_timeout_s: float = 5.0) -> dict[str, tuple[int, str]]:
    """
    Replay a bag through the nodes as fast as they keep up and record what they publish.

    Starts tracker_adapter, estimator and predictor (or the fused ``pipeline`` node; or only
    adapter and estimator when ``with_predictor`` is false) and a recorder, plays the bag's
    ``/tracked_objects`` waiting for each frame's answer on the last stage's topic, then stops
    everything with SIGINT.

    :return: exit code and stderr of every process, by executable name.
    """
    bag, record_to = Path(bag).resolve(), Path(record_to).resolve()
    lanes = [] if lane_count is None else [f'lane_count:={lane_count}']
    model = [f'model_path:={Path(model_path).resolve()}'] if model_path else []
    recorded = [PREDICTIONS, CHARACTERISTICS, MARKERS] if with_predictor else [CHARACTERISTICS]
    answer = recorded[0]
    if single_process:
        # the fused node: its parameters are the three nodes' under a prefix
        params = [f'adapter.{p}' for p in lanes] + [f'predictor.{p}' for p in model]
        nodes = [NodeProcess('pipeline', domain_id=domain_id, ros_args=_params(
            params + _deeper('/lane_change_predictions', '/driving_characteristics',
                             '/lane_change_markers')))]
        # subscribers before playing: the recorder and the replay itself
        require = ['/lane_change_predictions:2', '/driving_characteristics:1']
        # the graph shows a subscriber before the node's writer has matched it: seen once, the
        # recorder missed the first 28 frames of a fast replay after a 1 s settle
        settle_s = 3.0
    else:
        nodes = [NodeProcess('tracker_adapter', domain_id=domain_id,
                             ros_args=_params(lanes + _deeper('/neighbourhoods'))),
                 NodeProcess('estimator', domain_id=domain_id,
                             ros_args=_params(_deeper('/driving_characteristics')))]
        if with_predictor:
            nodes.append(NodeProcess('predictor', domain_id=domain_id,
                                     ros_args=_params(model + _deeper(
                                         '/lane_change_predictions', '/lane_change_markers'))))
        # subscribers before playing: the next stage(s), the recorder and the replay itself
        require = (['/neighbourhoods:2', '/driving_characteristics:2',
                    '/lane_change_predictions:2']
                   if with_predictor else ['/neighbourhoods:1', '/driving_characteristics:2'])
        # outputs are volatile: the graph seen from the replay can be complete a moment before
        # each node's writer has matched the next node's reader (busy machine), so wait longer
        settle_s = 3.0
    recorder = NodeProcess('recorder', [str(record_to), '--topics']
                           + [f'{topic}:{kind}' for topic, kind in recorded],
                           domain_id=domain_id)
    results = {}
    try:
        # a long subscriber timeout: node start-up (torch, the model) on a busy machine
        replay = NodeProcess('replay', [
            str(bag), '--rate', '0', '--topics', '/tracked_objects', '--wait-for', answer[0],
            '--wait-for-type', answer[1], '--wait-timeout', str(wait_timeout_s), '--settle',
            str(settle_s), '--subscriber-timeout', '60', '--require'] + require,
            domain_id=domain_id)
        replay.wait(timeout_s=3600.0)
        results['replay'] = (replay.returncode, replay.output()[1])
    finally:
        for process in [recorder] + nodes:
            process.stop()
            results[process.name] = (process.returncode, process.output()[1])
    return results
