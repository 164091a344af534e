"""Start tracker adapter, estimator and predictor with one params file and remappable topics."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Return the three-node graph; ``objects_topic`` remaps the tracker input."""
    default_params = os.path.join(get_package_share_directory('lc_predictor'), 'config',
                                  'lc_predictor.yaml')
    params_file = LaunchConfiguration('params_file')
    objects_topic = LaunchConfiguration('objects_topic')
    use_sim_time = LaunchConfiguration('use_sim_time')
    common = [params_file, {'use_sim_time': use_sim_time}]
    return LaunchDescription([
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='YAML with the parameters of the three nodes'),
        DeclareLaunchArgument('objects_topic', default_value='tracked_objects',
                              description='TrackedObjectArray topic of the perception stack'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='use /clock (bag replay)'),
        Node(package='lc_predictor', executable='tracker_adapter', name='tracker_adapter',
             output='screen', parameters=common,
             remappings=[('tracked_objects', objects_topic)]),
        Node(package='lc_predictor', executable='estimator', name='estimator',
             output='screen', parameters=common),
        Node(package='lc_predictor', executable='predictor', name='predictor',
             output='screen', parameters=common),
    ])
