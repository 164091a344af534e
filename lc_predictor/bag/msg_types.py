"""
A rosbags typestore that knows lc_predictor_msgs, built from the package's own .msg files.

Registering the types from the same .msg files colcon builds keeps bag and ROS definitions from
ever diverging. The files are found in the source tree, or in the ``share/lc_predictor_msgs/msg``
folder of any prefix on ``AMENT_PREFIX_PATH`` (an installed workspace).
"""

from __future__ import annotations

from functools import lru_cache
import os
from pathlib import Path

from lc_predictor.bag.errors import BagError
from lc_predictor.shared_data import PROJECT_ROOT
from rosbags.typesys import get_types_from_msg, get_typestore, Stores
from rosbags.typesys.store import Typestore

PACKAGE = 'lc_predictor_msgs'


def msg_dir() -> Path:
    """Return the folder holding lc_predictor_msgs' .msg files."""
    candidates = [PROJECT_ROOT / PACKAGE / 'msg']
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'share' / PACKAGE / 'msg')
    for candidate in candidates:
        if any(candidate.glob('*.msg')):
            return candidate
    raise BagError(f'{PACKAGE} .msg files not found in any of: '
                   + ', '.join(str(c) for c in candidates))


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """Return a ROS 2 Jazzy typestore with the lc_predictor_msgs types registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted(msg_dir().glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'{PACKAGE}/msg/{path.stem}'))
    store.register(types)
    return store


def msgtype(name: str) -> type:
    """Return the rosbags class of a message type name such as 'TrackedObjectArray'."""
    full = name if '/' in name else f'{PACKAGE}/msg/{name}'
    return typestore().types[full]
