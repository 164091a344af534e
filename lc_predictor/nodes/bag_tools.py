"""Shared pieces of the replay and recorder executables (rclpy side of bag handling)."""

from __future__ import annotations

import importlib


def message_class(msgtype: str) -> type:
    """
    Return the rclpy message class of a type name like 'lc_predictor_msgs/msg/Foo'.

    :raises ValueError: when the type is not built or not installed in this workspace.
    """
    try:
        package, kind, name = msgtype.split('/')
        module = importlib.import_module(f'{package}.{kind}')
        return getattr(module, name)
    except (ValueError, ImportError, AttributeError) as err:
        raise ValueError(f'message type {msgtype!r} is not available in this workspace '
                         f'(is it built and sourced?): {err}') from err
