"""Tests of NodeProcess's stop: SIGINT, then wait; a process that ignores it is killed."""

import signal
import sys
import time

from lc_predictor.nodes import launcher
import pytest

_CHILD = """
import signal, sys, time
signal.signal(signal.SIGINT, signal.SIG_IGN if sys.argv[1] == 'deaf'
              else lambda signum, frame: sys.exit(0))
print('ready', flush=True)
while True:
    time.sleep(0.01)
"""


@pytest.fixture
def child(monkeypatch, tmp_path):
    """Return a factory of NodeProcess children that exit 0 on SIGINT or ignore it ('deaf')."""
    script = tmp_path / 'child.py'
    script.write_text(_CHILD)
    monkeypatch.setattr(launcher, 'executable', lambda name: [sys.executable, str(script)])
    started = []

    def start(kind: str) -> launcher.NodeProcess:
        process = launcher.NodeProcess(kind, [kind])
        started.append(process)
        deadline = time.monotonic() + 30.0
        while 'ready' not in process.output()[0] and time.monotonic() < deadline:
            time.sleep(0.01)
        return process
    yield start
    for process in started:
        if process.running():
            process.process.kill()
            process.process.wait()


def test_stop_sends_sigint_and_returns_the_exit_code(child):
    process = child('polite')
    assert process.stop() == 0 and process.returncode == 0
    assert process.stop() == 0  # a second stop of an ended process just reports


def test_processes_interrupted_together_are_reaped_and_a_deaf_one_killed(child):
    polite, deaf = child('polite'), child('deaf')
    for process in (polite, deaf):
        process.interrupt()
    assert polite.reap(timeout_s=10.0) == 0
    assert deaf.reap(timeout_s=0.5) == -signal.SIGKILL and not deaf.running()
