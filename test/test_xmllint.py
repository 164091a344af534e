"""
Check the package manifests: ament_xmllint, catkin_pkg's format-3 validation, dependencies.

ament_xmllint validates against the schema named in each manifest's ``xml-model`` line, which it
fetches from download.ros.org. These machines have no network, so where that URL cannot be read
the test lints copies without the ``xml-model`` line (well-formedness) and relies on
``catkin_pkg.package.parse_package`` (the parser colcon and rosdep use) for the format-3 rules.
"""

import ast
from pathlib import Path
import re
import shutil
import urllib.request

from ament_index_python import get_packages_with_prefixes
from ament_xmllint.main import main
from catkin_pkg.package import parse_package
import pytest

MANIFESTS = ['package.xml', 'lc_predictor_msgs/package.xml']
SCHEMA_URL = 'http://download.ros.org/schema/package_format3.xsd'
# rosdep keys of the Python libraries in package.xml and the module each provides
PYTHON_KEYS = {'python3-numpy': 'numpy', 'python3-scipy': 'scipy', 'python3-sklearn': 'sklearn',
               'python3-yaml': 'yaml', 'python3-tqdm': 'tqdm',
               'python3-matplotlib': 'matplotlib'}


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


def _imported_modules(*folders: str) -> set[str]:
    """Return the top-level modules imported anywhere in the Python files of the folders."""
    modules = set()
    for folder in folders:
        for path in Path(folder).rglob('*.py'):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    modules.update(alias.name.split('.')[0] for alias in node.names)
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    modules.add(node.module.split('.')[0])
    return modules


def test_manifest_declares_what_the_package_imports():
    package = parse_package('package.xml')
    declared = {d.name for d in package.exec_depends}
    imported = _imported_modules('lc_predictor', 'launch')
    ros_packages = set(get_packages_with_prefixes()) - {'lc_predictor'}
    assert imported & ros_packages <= declared, 'imported but not declared'
    ros_declared = {name for name in declared if not name.startswith('python3-')}
    assert ros_declared <= imported, 'declared but not imported'
    python_declared = {PYTHON_KEYS[name] for name in declared if name.startswith('python3-')}
    assert python_declared == set(PYTHON_KEYS.values()) & imported


def test_license_file_is_the_declared_license():
    licenses = parse_package('package.xml').licenses
    assert licenses == ['Apache-2.0']
    head = Path('LICENSE').read_text()[:400]
    assert 'Apache License' in head and 'Version 2.0, January 2004' in head
    assert 'apache.org/licenses/' in Path('LICENSE').read_text()
