"""Install the joint_fdi ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'joint_fdi'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # parameter and threshold files as package data (importlib.resources) and under share/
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
    description='Fault detection and isolation for a flexible robotic joint.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={
        'console_scripts': [
            'fdi = joint_fdi.nodes.fdi_node:main',
            'play = joint_fdi.nodes.play_node:main',
            'replay = joint_fdi.replay:main',
            'identify = joint_fdi.identify:main',
            'compare = joint_fdi.compare:main',
            'fdi_calibrate = joint_fdi.calibrate:main',
            'fdi_table = joint_fdi.table:main',
            'fdi_benchmark = joint_fdi.benchmark:main',
            'fdi_node_benchmark = joint_fdi.node_benchmark:main',
            'campaign = joint_fdi.campaign:main',
            'campaign_report = joint_fdi.report:main',
            'supervisor = joint_fdi.nodes.supervisor_node:main',
            'fdi_reaction_benchmark = joint_fdi.closed_loop:main',
        ],
    },
)
