"""Manoeuvre classes, in the order of the model's outputs and of the message constants."""

LANE_CHANGE_LEFT = 0  # LCL
LANE_CHANGE_RIGHT = 1  # LCR
LANE_KEEP = 2  # LK
UNDEFINED = 255  # a window that is neither LCL/LCR within the horizon nor a full horizon of LK

CLASS_NAMES = ('LCL', 'LCR', 'LK')
NUM_CLASSES = 3
