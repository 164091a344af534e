"""
Run ament_flake8 (ROS 2's flake8 configuration) over the package's own sources.

The package root is also the colcon workspace here, so build/, install/, log/ and reports/ are
excluded (ament_flake8 skips folders starting with '.' itself, such as .venv): they hold
generated code that is not ours to lint.
"""

from ament_flake8.main import main_with_errors
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    rc, errors = main_with_errors(argv=['.', '--exclude', 'build', 'install', 'log', 'reports'])
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
