"""Start the fused pipeline node (default) or the three-node graph, with one params file."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition, UnlessCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def generate_launch_description():
    """
    Return the graph; ``graph:=three_nodes`` selects three nodes, ``*_topic`` remap the inputs.

    ``lane_map_file:=FILE`` sets the adapter's lane map (it wins over the params file's value).
    Unless ``FASTRTPS_DEFAULT_PROFILES_FILE`` is set, the nodes use the package's Fast DDS
    discovery profile (``config/fastdds_discovery.xml``: a restarted node is found at once).
    """
    config = os.path.join(get_package_share_directory('lc_predictor'), 'config')
    default_params = os.path.join(config, 'lc_predictor.yaml')
    profiles = os.environ.get('FASTRTPS_DEFAULT_PROFILES_FILE',
                              os.path.join(config, 'fastdds_discovery.xml'))
    params_file = LaunchConfiguration('params_file')
    objects_topic = LaunchConfiguration('objects_topic')
    use_sim_time = LaunchConfiguration('use_sim_time')
    fused = PythonExpression(["'", LaunchConfiguration('graph'), "' == 'fused'"])
    common = [params_file, {'use_sim_time': use_sim_time}]
    adapter = [*common, {'lane_map_file': LaunchConfiguration('lane_map_file')}]
    remap = [('tracked_objects', objects_topic),
             ('map_objects', LaunchConfiguration('map_objects_topic'))]
    return LaunchDescription([
        SetEnvironmentVariable('FASTRTPS_DEFAULT_PROFILES_FILE', profiles),
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='YAML with the parameters of the nodes'),
        DeclareLaunchArgument('objects_topic', default_value='tracked_objects',
                              description='TrackedObjectArray topic of the perception stack'),
        DeclareLaunchArgument('lane_map_file', default_value='',
                              description='lane map (CommonRoad .xml or lane map .yaml): '
                                          'also take map-frame objects; empty: road frame only'),
        DeclareLaunchArgument('map_objects_topic', default_value='map_objects',
                              description='MapObjectArray topic (used with lane_map_file)'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='use /clock (bag replay)'),
        DeclareLaunchArgument('graph', default_value='fused', choices=['fused', 'three_nodes'],
                              description='fused: one node, one callback; three_nodes: '
                                          'tracker_adapter, estimator, predictor'),
        Node(package='lc_predictor', executable='pipeline', name='pipeline', output='screen',
             parameters=adapter, remappings=remap, condition=IfCondition(fused)),
        Node(package='lc_predictor', executable='tracker_adapter', name='tracker_adapter',
             output='screen', parameters=adapter, remappings=remap,
             condition=UnlessCondition(fused)),
        Node(package='lc_predictor', executable='estimator', name='estimator',
             output='screen', parameters=common, condition=UnlessCondition(fused)),
        Node(package='lc_predictor', executable='predictor', name='predictor',
             output='screen', parameters=common, condition=UnlessCondition(fused)),
    ])
