"""
Start and stop the node processes many times while traffic flows; count unclean exits.

Each run starts the three stage processes (``--graph three``) or the fused ``pipeline``
(``--graph pipeline``) with :class:`lc_predictor.nodes.launcher.NodeProcess`, plays a bag into
them with the package's ``replay`` (``--rate``, real time scaled), waits for the first
``/lane_change_predictions`` (traffic goes through every node), waits a random delay and stops
the nodes with SIGINT, as the tests and ``ros2 launch`` do: all at once or one after the other
(alternating runs), with SIGINT at its default in the nodes or ignored as in a
background job (``--child-sigint``: Python raises KeyboardInterrupt, or only rclpy's signal
thread acts). A process that exits non-zero (a negative code is a signal: -11 SIGSEGV)
or whose stderr holds a traceback or a faulthandler report is counted, its stderr saved to
``--out`` (faulthandler prints the Python stack of a segfault there). Why: a node process once
died with SIGSEGV at shutdown; this reproduces shutdown under traffic without the test suite.

Example (moderate CPU; the machine is shared)::

    source tools/env.sh
    nice python tools/stress_shutdown.py --runs 40 --graph three --domain 171
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
import random
import signal
import sys
import time

from lc_predictor.nodes.launcher import NodeProcess
from lc_predictor_msgs.msg import LaneChangePredictionArray
import rclpy
from rclpy.node import Node

ROOT = Path(__file__).resolve().parents[1]
GRAPHS = {'three': ('tracker_adapter', 'estimator', 'predictor'), 'pipeline': ('pipeline',)}
MARKS = ('Traceback', 'Fatal Python error')


def wait_for_predictions(node: Node, timeout_s: float) -> bool:
    """Spin the watcher node until one predictions message arrived; False on timeout."""
    got: list[bytes] = []
    subscription = node.create_subscription(LaneChangePredictionArray,
                                            '/lane_change_predictions', got.append, 10,
                                            raw=True)
    deadline = time.monotonic() + timeout_s
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_subscription(subscription)
    return bool(got)


def stop_together(nodes: list[NodeProcess], timeout_s: float = 20.0) -> dict[str, int]:
    """Send SIGINT to every process at once (as ``ros2 launch`` does), wait; return codes."""
    for process in nodes:
        process.interrupt()
    return {process.name: process.reap(timeout_s) for process in nodes}


def one_run(args: argparse.Namespace, watcher: Node, rng: random.Random,
            index: int) -> dict[str, int]:
    """Start the nodes and the replay, stop the nodes under traffic; return exit codes."""
    nodes = [NodeProcess(name, domain_id=args.domain) for name in GRAPHS[args.graph]]
    replay = NodeProcess('replay', [str(args.bag), '--rate', str(args.rate), '--topics',
                                    '/tracked_objects', '--subscriber-timeout', '60'],
                         domain_id=args.domain)
    flowing = wait_for_predictions(watcher, args.start_timeout)
    delay_s = rng.uniform(0.0, args.max_delay)
    time.sleep(delay_s)
    together = index % 2 == 0
    if together:
        codes = stop_together(nodes)
    else:
        codes = {process.name: process.stop(timeout_s=20.0) for process in nodes}
    replay.stop()
    bad = {}
    for process in nodes:
        err = process.output()[1]
        if codes[process.name] != 0 or any(mark in err for mark in MARKS):
            bad[process.name] = codes[process.name]
            path = args.out / f'run{index:03d}_{process.name}.txt'
            path.write_text(f'exit {codes[process.name]}, delay {delay_s:.2f} s, '
                            f'together {together}, flowing {flowing}\n{err}')
    print(f'run {index}: flowing={flowing} delay={delay_s:.2f}s together={together} '
          f'codes={codes}' + (f' BAD {bad}' if bad else ''), flush=True)
    return codes


def main(argv: list[str] | None = None) -> int:
    """Run the stress loop; exit 1 when any node process ended uncleanly."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=20)
    parser.add_argument('--graph', choices=sorted(GRAPHS), default='three')
    parser.add_argument('--domain', type=int, default=171)
    parser.add_argument('--bag', type=Path, default=ROOT / 'bags' / 'sumo_i80_demo')
    parser.add_argument('--rate', type=float, default=2.0, help='replay rate (1 = real time)')
    parser.add_argument('--max-delay', type=float, default=3.0,
                        help='stop at a random time up to this long after traffic flows (s)')
    parser.add_argument('--start-timeout', type=float, default=60.0)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--out', type=Path, default=ROOT / 'log' / 'stress_shutdown')
    parser.add_argument('--child-sigint', choices=('default', 'ignored'), default='default',
                        help='SIGINT disposition the nodes start with: default (a terminal, '
                        'ros2 launch: Python raises KeyboardInterrupt) or ignored (started from '
                        'a background job: only rclpy handles it)')
    args = parser.parse_args(argv)
    # a handled signal is reset to the default in a child, an ignored one stays ignored
    signal.signal(signal.SIGINT, signal.default_int_handler if args.child_sigint == 'default'
                  else signal.SIG_IGN)
    args.out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(args.seed)
    rclpy.init(args=['--ros-args'], domain_id=args.domain)
    watcher = rclpy.create_node('stress_watcher')
    tally: Counter = Counter()
    try:
        for index in range(args.runs):
            for name, code in one_run(args, watcher, rng, index).items():
                tally[(name, code)] += 1
    finally:
        watcher.destroy_node()
        rclpy.try_shutdown()
    unclean = sum(n for (_, code), n in tally.items() if code != 0)
    print(f'{args.runs} runs ({args.graph}, child SIGINT {args.child_sigint}): exit codes '
          + ', '.join(f'{name} {code}: {n}' for (name, code), n in sorted(tally.items()))
          + f'; non-zero exits {unclean}')
    return 1 if unclean else 0


if __name__ == '__main__':
    sys.exit(main())
