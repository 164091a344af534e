"""
Point the ROS wheels' exported CMake targets at this interpreter's include folders.

The ros-jazzy-* wheels are built in a manylinux container, and their exported CMake files
(``<venv>/share/*/cmake/*.cmake``) name that container's paths, for example
``/opt/python/cp311-cp311/include/python3.11`` and
``/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include``. CMake refuses
imported targets whose include folders do not exist, so a message package that depends on
``std_msgs`` fails to configure. Rewriting those two paths to this interpreter's include folder
and ``numpy.get_include()`` fixes the build. Running it again changes nothing (idempotent).
"""

from pathlib import Path
import re
import sys
import sysconfig

import numpy

BUILDER_PYTHON_INCLUDE = re.compile(r'/opt/python/cp\d+-cp\d+/include/python\d+\.\d+')
BUILDER_NUMPY_INCLUDE = re.compile(
    r'/opt/python/cp\d+-cp\d+/lib/python\d+\.\d+/site-packages/numpy/_core/include')


def main(argv: list[str] | None = None) -> int:
    """Rewrite the CMake files under the given prefix (default: this venv)."""
    args = sys.argv[1:] if argv is None else argv
    prefix = Path(args[0]) if args else Path(sys.prefix)
    python_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    changed = 0
    for path in sorted(prefix.glob('share/*/cmake/*.cmake')):
        text = path.read_text()
        # The numpy path contains the python prefix pattern's start: replace it first.
        new = BUILDER_NUMPY_INCLUDE.sub(numpy_include, text)
        new = BUILDER_PYTHON_INCLUDE.sub(python_include, new)
        if new != text:
            path.write_text(new)
            changed += 1
    print(f'fix_wheel_cmake_paths: {changed} CMake file(s) rewritten under {prefix}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
