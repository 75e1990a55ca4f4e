"""Install the joint_msgs_py ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'joint_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # the Fast DDS profile is read next to the module (importlib.resources) in every install
    package_data={package_name: ['config/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob(package_name + '/config/*.xml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Joint FDI maintainers',
    maintainer_email='joint-fdi@example.com',
    description='Topic names, QoS, message conversions and bag I/O of the joint workspace.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    entry_points={'console_scripts': [
        'bag_reindex = joint_msgs_py.bag.reindex:main',
    ]},
)
