"""ament_python package ifir_ros: builds with colcon on a ROS machine and installs with pip elsewhere."""
from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE = 'ifir_ros'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(include=['ifir_ros', 'ifir_ros.*', 'sim_bridge']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml')),
        ('share/' + PACKAGE + '/config/franka', glob('config/franka/*.yaml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.launch.py')),
        ('share/' + PACKAGE + '/config/plant', glob('config/plant/*.yaml')),
    ],
    # The simulator's per-tick arithmetic in C (sim_bridge/_tick.c). Optional: where no compiler or
    # Python headers are found the build goes on and the Python reference runs, at about half the
    # simulator's speed. No fused multiply-add, so that it stays bit-identical to the reference.
    ext_modules=[Extension('sim_bridge._tick', ['sim_bridge/_tick.c'], optional=True,
                           extra_compile_args=['-O2', '-ffp-contract=off', '-std=c11'])],
    python_requires='>=3.10',
    install_requires=[
        'numpy>=1.24',
        'scipy>=1.10',
        'pyyaml>=6',
        'osqp>=1.0',
        'daqp>=0.6',
        'piqp>=0.4',
        'clarabel>=0.9',
        'mujoco>=3.3',
        'matplotlib>=3.7',
        'rosbags>=0.10',
        'threadpoolctl>=3',
    ],
    extras_require={
        'ros': ['ros-jazzy-rclpy', 'ros-jazzy-common-interfaces', 'ros-jazzy-rmw-fastrtps-cpp'],
        # pytest-xdist: make test runs the suite on parallel workers (test/conftest.py says how).
        'test': ['pytest>=7', 'hypothesis>=6', 'pyvrft==1.2', 'pytest-xdist>=3'],
    },
    zip_safe=False,
    maintainer='the ifir_ros project',
    description='Passive data-driven iFIR velocity control for torque-controlled arms, with ROS 2 nodes.',
    license='BSD-3-Clause',
    entry_points={
        'console_scripts': [
            'ifir_train = ifir_ros.train_cli:main',
            'ifir_experiment = ifir_ros.experiment_cli:main',
            'ifir_calibrate = ifir_ros.experiment.calibrate:main',
            'ifir_launch = ifir_ros.launcher:main',
            'ifir_bridge = ifir_ros.nodes.bridge:main',
            'ifir_controller = ifir_ros.nodes.controller:main',
            'ifir_probe = ifir_ros.nodes.probe:main',
            'ifir_trainer = ifir_ros.nodes.trainer:main',
        ],
    },
)
