"""Run ament_pep257 (pydocstyle with ROS 2's conventions) over the package."""

import pytest
from ament_pep257.main import main


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    rc = main(argv=['--exclude', '.venv', 'build', 'install', 'log', '.cache', 'reports', '--',
                   '.'])
    assert rc == 0, 'Found code style errors / warnings'
