"""
The launch file and the params YAML agree with what the nodes declare.

``launch`` has no wheel here, so the launch file cannot run; this checks what can go wrong
without it: every executable it starts is registered in setup.py, every YAML key is a parameter
the node declares, with the same default (the defaults of lc_predictor.stages.defaults), and
the fused node's settings equal the three nodes'.
"""

import ast
from pathlib import Path

from lc_predictor.nodes.estimator import Estimator
from lc_predictor.nodes.pipeline import FusedPipeline
from lc_predictor.nodes.predictor import LaneChangePredictorNode
from lc_predictor.nodes.tracker_adapter import TrackerAdapter
import pytest
import rclpy
from rclpy.context import Context
from ros_helpers import BASE_DOMAIN
import yaml

ROOT = Path(__file__).resolve().parents[1]
PARAMS = yaml.safe_load((ROOT / 'config' / 'lc_predictor.yaml').read_text())
NODES = {'tracker_adapter': TrackerAdapter, 'estimator': Estimator,
         'predictor': LaneChangePredictorNode, 'pipeline': FusedPipeline}
EXECUTABLES = {'tracker_adapter', 'estimator', 'predictor', 'pipeline'}


def _flat(params: dict, prefix: str = '') -> dict:
    """Return nested YAML parameters as ROS's dotted names."""
    out = {}
    for key, value in params.items():
        if isinstance(value, dict):
            out.update(_flat(value, f'{prefix}{key}.'))
        else:
            out[f'{prefix}{key}'] = value
    return out


pytestmark = pytest.mark.ros


def _console_scripts() -> set[str]:
    tree = ast.parse((ROOT / 'setup.py').read_text())
    scripts = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and ' = ' in node.value:
            scripts.add(node.value.split(' = ')[0])
    return scripts


def test_launch_file_starts_registered_executables_with_the_params_file():
    text = (ROOT / 'launch' / 'lc_predictor.launch.py').read_text()
    tree = ast.parse(text)
    executables = {kw.value.value for node in ast.walk(tree) if isinstance(node, ast.Call)
                   for kw in node.keywords if kw.arg == 'executable'}
    assert executables == EXECUTABLES
    assert executables <= _console_scripts()
    assert "'lc_predictor.yaml'" in text and 'params_file' in text
    assert "DeclareLaunchArgument('graph', default_value='fused'" in text


@pytest.fixture
def context():
    ctx = Context()
    rclpy.init(context=ctx, domain_id=BASE_DOMAIN + 21)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize('name', sorted(NODES))
def test_yaml_keys_are_declared_with_the_same_defaults(name, context):
    node = NODES[name](context=context)
    try:
        builtin = ('use_sim_time', 'start_type_description_service')  # declared by rclpy
        declared = {p: node.get_parameter(p).value for p in node._parameters
                    if p not in builtin and not p.startswith('qos_overrides.')}
        yaml_params = _flat(PARAMS[name]['ros__parameters'])
        assert set(yaml_params) == set(declared), name
        for key, value in yaml_params.items():
            assert declared[key] == value, f'{name}.{key}: code {declared[key]!r}, yaml {value!r}'
    finally:
        node.destroy_node()


def test_fused_node_settings_equal_the_three_nodes(context):
    nodes = {name: NODES[name](context=context) for name in NODES}
    try:
        fused = nodes['pipeline'].stage
        assert fused.adapter.settings == nodes['tracker_adapter'].stage.settings
        assert fused.estimator.settings == nodes['estimator'].stage.settings
        assert fused.predictor.settings == nodes['predictor'].stage.settings
    finally:
        for node in nodes.values():
            node.destroy_node()
