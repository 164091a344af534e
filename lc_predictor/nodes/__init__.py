"""
rclpy shells: the fused pipeline node, the three stage nodes, replay and recorder.

Imported before any node module imports numpy, so the settings below reach its BLAS: one BLAS
thread per process (the nodes run one LSTM pass per frame; BLAS threads spin-wait for each
other on a busy CPU, and a thread count changed at run time is left alone), and Python
tracebacks of all threads on a fatal signal (a crash says where it happened).
"""

import faulthandler
import os

os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
if not faulthandler.is_enabled():
    faulthandler.enable()
