"""Install the joint_faults ament_python package."""

from setuptools import find_packages, setup

package_name = 'joint_faults'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/scenarios', ['scenarios/example.yaml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Joint FDI maintainers',
    maintainer_email='joint-fdi@example.com',
    description='Fault injection for the simulated flexible joint.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={'console_scripts': [
        'fault_manager = joint_faults.nodes.fault_manager:main',
        'faults = joint_faults.client:main',
    ]},
)
