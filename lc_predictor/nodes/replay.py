"""
replay: play an MCAP rosbag2 bag's topics into the ROS graph, with /clock.

``ros2 bag play`` is not available as a wheel; this plays the same bags. Messages are published
as the serialised bytes stored in the bag (no decode and re-encode). Modes:

- ``--rate R``: real time scaled by R (1.0 = as recorded).
- ``--rate 0``: as fast as possible, no pacing.
- ``--rate 0 --wait-for TOPIC``: as fast as the nodes keep up, for any stamps of the input
  (10 Hz on the grid, 20 Hz jittered, dropped messages, stray stamps): after an input message
  (``--wait-topic-input``) stamped t, the answer on TOPIC stamped with the grid time
  ``floor(t / --grid-period) * --grid-period`` (or later) shows that the nodes have taken it;
  at most ``--window`` input messages are outstanding, and an answer covers every message
  before it, so a message that completes no grid frame costs no time
  (:mod:`lc_predictor.bag.pacing`). An outstanding message unanswered for ``--wait-timeout`` is
  counted as missed; ``--max-missed`` of them in a row stop the replay (exit 1). No input
  message is dropped however slow the nodes are. Stamps are the messages' header stamps (the
  bag's log time for a type without a header). The input topic is the one played topic, else
  ``/tracked_objects`` or ``/map_objects``; one that is not played is an error (exit 1).
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

from lc_predictor.bag.errors import BagError
from lc_predictor.bag.msg_types import typestore
from lc_predictor.bag.pacing import AnswerPacer, header_stamp_ns
from lc_predictor.nodes.bag_tools import message_class
from lc_predictor.nodes.common import ns_to_stamp, stamp_to_ns
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock

REPLAY_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


class ReplayAborted(Exception):
    """Playback stopped because the graph stopped answering."""


def starts_with_header(cls: type) -> bool:
    """Return whether messages of an rclpy message class begin with a std_msgs/Header."""
    types = list(cls.get_fields_and_field_types().values())
    return bool(types) and types[0] == 'std_msgs/Header'


def input_topic(requested: str, played: set[str]) -> str:
    """
    Return the input topic whose messages are paced by their answers.

    :param requested: ``--wait-topic-input`` ('' to choose: the one played topic, else
        /tracked_objects or /map_objects, whichever is played)
    :param played: the topics being played
    :raises ValueError: if that topic is not played (nothing would be paced)
    """
    if not requested:
        candidates = sorted(played) if len(played) == 1 else [
            t for t in ('/tracked_objects', '/map_objects') if t in played]
        requested = candidates[0] if len(candidates) == 1 else ''
    if requested not in played:
        raise ValueError(f'--wait-topic-input {requested or "(not given)"} is not one of the '
                         f'played topics {", ".join(sorted(played))}: nothing would be paced')
    return requested


class BagReplay(Node):
    """Publish a bag's messages; optionally wait for an answer per frame."""

    def __init__(self, args: argparse.Namespace) -> None:
        """Create a publisher per topic of the bag and the /clock publisher."""
        super().__init__('replay')
        self._args = args
        self._clock = self.create_publisher(Clock, '/clock', 10)
        self._topic_publishers = {}
        self._with_header: dict[str, bool] = {}
        self._missed_in_a_row = 0
        self.pacer: AnswerPacer | None = None
        if args.wait_for:
            self.pacer = AnswerPacer(max(1, round(args.grid_period * 1e9)), args.window)
            self._wait_type = message_class(args.wait_for_type)
            self._answer_has_header = starts_with_header(self._wait_type)
            self.create_subscription(self._wait_type, args.wait_for, self._answer_callback,
                                     REPLAY_QOS, raw=True)

    def _answer_callback(self, raw: bytes) -> None:
        stamp = header_stamp_ns(raw) if self._answer_has_header else None
        if stamp is None:
            stamp = stamp_to_ns(deserialize_message(raw, self._wait_type).header.stamp)
        self.pacer.answered(stamp)

    def _wait_for_graph(self, timeout_s: float) -> None:
        """Wait until every played topic and every --require topic has its subscribers."""
        required = dict(self._args.require)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and rclpy.ok():
            played = all(p.get_subscription_count() > 0
                         for p in self._topic_publishers.values())
            ready = all(self.count_subscribers(topic) >= count
                        for topic, count in required.items())
            if played and ready:
                # The graph as seen from here can be complete before every publisher of the
                # nodes has matched every subscriber: give discovery a moment to settle.
                settle_until = time.monotonic() + self._args.settle
                while time.monotonic() < settle_until and rclpy.ok():
                    rclpy.spin_once(self, timeout_sec=0.05)
                return
            rclpy.spin_once(self, timeout_sec=0.05)
        self.get_logger().warning('not every topic has its subscribers; playing anyway')

    def _wait_answers(self, final: bool = False) -> None:
        """
        Wait while the pacer has too many outstanding messages (``final``: any).

        The oldest is given up on after ``--wait-timeout`` without progress, at once if nobody
        publishes the answer topic.
        """
        pacer = self.pacer
        while pacer.must_wait(final) and rclpy.ok():
            outstanding = len(pacer.outstanding)
            deadline = time.monotonic() + self._args.wait_timeout
            while (len(pacer.outstanding) == outstanding and time.monotonic() < deadline
                   and rclpy.ok()):
                if self.count_publishers(self._args.wait_for) == 0:
                    break
                rclpy.spin_once(self, timeout_sec=0.01)
            if len(pacer.outstanding) < outstanding:
                self._missed_in_a_row = 0
                continue
            if not rclpy.ok():
                return
            pacer.give_up()
            self._missed_in_a_row += 1
            if self._missed_in_a_row >= self._args.max_missed:
                raise ReplayAborted(
                    f'{self._missed_in_a_row} frames in a row got no answer on '
                    f'{self._args.wait_for}: is the node that publishes it running?')

    def _stamp_ns(self, topic: str, timestamp: int, raw: bytes) -> int:
        """Return an input message's header stamp (ns); the log time for a type without one."""
        stamp = header_stamp_ns(raw) if self._with_header[topic] else None
        return timestamp if stamp is None else stamp

    def play(self) -> int:
        """Play the bag once; return the number of messages published."""
        args = self._args
        count = 0
        bag = Path(args.bag)  # rosbags wants a Path: a str fails on every bag
        if not bag.exists():
            raise BagError(f'{bag}: no such bag')
        with AnyReader([bag], default_typestore=typestore()) as reader:
            connections = [c for c in reader.connections
                           if not args.topics or c.topic in args.topics]
            for connection in connections:
                if connection.topic not in self._topic_publishers:
                    cls = message_class(connection.msgtype)
                    self._with_header[connection.topic] = starts_with_header(cls)
                    self._topic_publishers[connection.topic] = self.create_publisher(
                        cls, connection.topic, REPLAY_QOS)
            paced = self.pacer if args.rate == 0 else None
            wait_input = (input_topic(args.wait_topic_input, {c.topic for c in connections})
                          if paced is not None else '')
            self._wait_for_graph(args.subscriber_timeout)
            start_wall = time.monotonic()
            start_bag = None
            for connection, timestamp, raw in reader.messages(connections=connections):
                if not rclpy.ok():
                    break
                if start_bag is None:
                    start_bag = timestamp
                is_input = paced is not None and connection.topic == wait_input
                if args.rate > 0:
                    due = start_wall + (timestamp - start_bag) * 1e-9 / args.rate
                    delay = due - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                elif is_input:
                    self._wait_answers()
                self._clock.publish(Clock(clock=ns_to_stamp(timestamp)))
                self._topic_publishers[connection.topic].publish(bytes(raw))
                if is_input:
                    paced.published(self._stamp_ns(connection.topic, timestamp, raw))
                count += 1
            if paced is not None:
                self._wait_answers(final=True)
        if paced is not None and paced.missed:
            self.get_logger().warning(
                f'{paced.missed} input message(s) got no answer on {args.wait_for} within '
                f'{args.wait_timeout} s')
        self.get_logger().info(f'played {count} messages from {args.bag}')
        return count


def _topic_count(item: str) -> tuple[str, int]:
    topic, _, count = item.rpartition(':')
    if not topic.startswith('/') or not count.isdigit():
        raise argparse.ArgumentTypeError(f'{item!r} is not TOPIC:N, e.g. /neighbourhoods:2')
    return topic, int(count)


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Parse the command line (ROS arguments are stripped first)."""
    parser = argparse.ArgumentParser(prog='replay', description=__doc__.split('\n\n')[0])
    parser.add_argument('bag', help='rosbag2 folder (MCAP)')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback speed; 0 = as fast as possible (default 1.0)')
    parser.add_argument('--topics', nargs='*', default=[], help='only these topics')
    parser.add_argument('--wait-for', default='',
                        help='with --rate 0: wait for this topic to answer each frame')
    parser.add_argument('--wait-for-type',
                        default='lc_predictor_msgs/msg/LaneChangePredictionArray',
                        help='message type of --wait-for')
    parser.add_argument('--wait-topic-input', default='',
                        help='the input topic whose frames are answered (default: the one '
                             'played topic, else /tracked_objects or /map_objects)')
    parser.add_argument('--grid-period', type=float, default=0.1,
                        help='with --wait-for: period (s) of the grid the answers are stamped '
                             'on (default 0.1, the model grid; 0: each answer carries its '
                             "input's own stamp)")
    parser.add_argument('--window', type=int, default=2,
                        help='with --wait-for: input messages that may await their answer at '
                             'once (default 2)')
    parser.add_argument('--wait-timeout', type=float, default=2.0,
                        help='seconds to wait for an answer (default 2)')
    parser.add_argument('--require', nargs='*', default=[], type=_topic_count,
                        metavar='TOPIC:N',
                        help='before playing, wait until TOPIC has N subscribers')
    parser.add_argument('--max-missed', type=int, default=10,
                        help='with --wait-for: stop (exit 1) after this many unanswered frames '
                             'in a row (default 10)')
    parser.add_argument('--settle', type=float, default=1.0,
                        help='seconds to let discovery settle once the graph is ready')
    parser.add_argument('--subscriber-timeout', type=float, default=10.0,
                        help='seconds to wait for subscribers before playing (default 10)')
    args = parser.parse_args(argv)
    if args.rate < 0:
        parser.error('--rate must be >= 0')
    if args.grid_period < 0 or args.window < 1:
        parser.error('--grid-period must be >= 0 and --window >= 1')
    return args


def main(argv: list[str] | None = None) -> int:
    """Play a bag; exit 1 with a one-line error for an unreadable bag."""
    argv = sys.argv if argv is None else argv
    args = parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = None
    try:
        node = BagReplay(args)
        node.play()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (BagError, ValueError, ReplayAborted) as err:
        print(f'replay: error: {err}', file=sys.stderr)
        return 1
    except Exception as err:  # noqa: B902 - rosbags/mcap raise many types for a bad file
        detail = ' '.join(str(err).split())
        print(f'replay: error: {args.bag}: cannot read bag: {type(err).__name__}: {detail}',
              file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
