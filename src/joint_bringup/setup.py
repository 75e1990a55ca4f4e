"""Install the joint_bringup ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'joint_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Joint FDI maintainers',
    maintainer_email='joint-fdi@example.com',
    description='Bring-up of the joint graph: plant, sensors, controller, faults, FDI, recorder.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'run_graph = joint_bringup.launcher:main',
            'graph_benchmark = joint_bringup.graph_benchmark:main',
            'fdi_node_benchmark = joint_bringup.node_benchmark:main',
            'joint_container = joint_bringup.container:main',
            'graph_picture = joint_bringup.graph_picture:main',
            'param_probe = joint_bringup.param_probe:main',
        ],
    },
)
