"""Install lc_predictor as an ament_python package: library, node executables, launch, config."""

from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'lc_predictor'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'tools', 'tools.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        (os.path.join('share', package_name, 'launch'), glob('launch/*.launch.py')),
        (os.path.join('share', package_name, 'config'),
         glob('config/*.yaml') + glob('config/*.xml')),
        (os.path.join('share', package_name, 'models'), glob('lc_predictor/models/*')),
    ],
    package_data={package_name: ['models/*.pt', 'models/*.npz', 'models/*.json', 'models/*.md']},
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='lc_predictor developers',
    maintainer_email='lc-predictor@example.com',
    description='Lane-change prediction for surrounding vehicles (IDM/MOBIL + LSTM).',
    license='Apache-2.0',
    extras_require={'test': ['pytest', 'hypothesis']},
    entry_points={
        'console_scripts': [
            'tracker_adapter = lc_predictor.nodes.tracker_adapter:main',
            'estimator = lc_predictor.nodes.estimator:main',
            'predictor = lc_predictor.nodes.predictor:main',
            'pipeline = lc_predictor.nodes.pipeline:main',
            'replay = lc_predictor.nodes.replay:main',
            'recorder = lc_predictor.nodes.recorder:main',
            'evaluate = lc_predictor.evaluation_cli:main',
            'cut_in_monitor = examples.cut_in_monitor:main',
        ],
    },
)
