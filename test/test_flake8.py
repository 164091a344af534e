"""
Run ament_flake8 (ROS 2's flake8 configuration) over the package's own sources.

The package root is also the colcon workspace here, so build/, install/, log/ and the venv are
excluded: they hold generated code that is not ours to lint.
"""

import pytest
from ament_flake8.main import main_with_errors


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=[
        '--exclude', '.venv,build,install,log,.cache,reports', '.'])
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
