"""
Check the package manifests: ament_xmllint plus catkin_pkg's format-3 validation.

ament_xmllint validates against the schema named in each manifest's ``xml-model`` line, which it
fetches from download.ros.org. These machines have no network, so where that URL cannot be read
the test lints copies without the ``xml-model`` line (well-formedness) and relies on
``catkin_pkg.package.parse_package`` (the parser colcon and rosdep use) for the format-3 rules.
"""

from pathlib import Path
import re
import shutil
import urllib.request

from ament_xmllint.main import main
from catkin_pkg.package import parse_package
import pytest

MANIFESTS = ['package.xml', 'lc_predictor_msgs/package.xml']
SCHEMA_URL = 'http://download.ros.org/schema/package_format3.xsd'


def _schema_reachable() -> bool:
    try:
        with urllib.request.urlopen(SCHEMA_URL, timeout=2):
            return True
    except OSError:
        return False


@pytest.mark.linter
@pytest.mark.xmllint
def test_xmllint(tmp_path):
    assert shutil.which('xmllint'), 'xmllint not found: install libxml2-utils (make setup does)'
    files = MANIFESTS
    if not _schema_reachable():
        files = []
        for i, manifest in enumerate(MANIFESTS):
            text = re.sub(r'<\?xml-model[^>]*\?>\n', '', Path(manifest).read_text())
            copy = tmp_path / f'{i}_package.xml'
            copy.write_text(text)
            files.append(str(copy))
    assert main(argv=files) == 0, 'Found errors'


@pytest.mark.linter
@pytest.mark.parametrize('manifest', MANIFESTS)
def test_manifest_is_valid_format3(manifest):
    package = parse_package(manifest)
    package.validate()
    assert package.package_format == 3
    assert package.licenses == ['Apache-2.0']
