"""Install the joint_fdi ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'joint_fdi'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # parameter and threshold files as package data (importlib.resources) and under share/;
    # the campaign report's curated texts as package data beside their renderer
    package_data={package_name: ['config/*.yaml'],
                  package_name + '.evaluation.report': ['*.yaml']},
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
            'replay = joint_fdi.offline.replay:main',
            'identify = joint_fdi.offline.model_identification:main',
            'fdi_commission = joint_fdi.offline.commission_cli:main',
            'compare = joint_fdi.offline.compare:main',
            'fdi_calibrate = joint_fdi.evaluation.calibration:main',
            'fdi_table = joint_fdi.evaluation.detection_tables:main',
            'fdi_isolability = joint_fdi.evaluation.isolability:main',
            'fdi_benchmark = joint_fdi.bench.replay_throughput:main',
            'campaign = joint_fdi.evaluation.campaign.cli:main',
            'campaign_report = joint_fdi.evaluation.report.document:main',
            'campaign_reisolate = joint_fdi.evaluation.campaign.reisolate:main',
            'campaign_twins = joint_fdi.evaluation.twins:main',
            'supervisor = joint_fdi.nodes.supervisor_node:main',
            'fdi_reaction_benchmark = joint_fdi.evaluation.closed_loop:main',
        ],
    },
)
