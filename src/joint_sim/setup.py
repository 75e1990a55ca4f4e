"""Install the joint_sim ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'joint_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # The parameter files twice: as package data, so that
    # importlib.resources.files('joint_sim') / 'config' / 'joint_params.yaml' works in every
    # install mode, and under share/, where ROS tools and `--params-file` users look for them.
    package_data={package_name: ['config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob(package_name + '/config/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Joint FDI maintainers',
    maintainer_email='joint-fdi@example.com',
    description='Simulation of a flexible, torque-controlled robot joint.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'simulate = joint_sim.simulate:main',
            'benchmark = joint_sim.benchmark:main',
            'plant = joint_sim.nodes.plant_node:main',
            'sensors = joint_sim.nodes.sensors_node:main',
            'controller = joint_sim.nodes.controller_node:main',
            'recorder = joint_sim.nodes.recorder_node:main',
        ],
    },
)
