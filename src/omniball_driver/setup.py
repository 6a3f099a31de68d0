from glob import glob

from setuptools import find_packages, setup

package_name = 'omniball_driver'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
        ('share/' + package_name + '/urdf', glob('urdf/*.urdf')),
    ],
    install_requires=['setuptools'],
    # colcon test runs pytest on test/ for a package with pytest among its test extras.
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='omniball developers',
    maintainer_email='omniball@example.com',
    description=(
        'Driver for two CANopen CiA 402 DC motor drives (profile velocity mode) with a '
        'simulator fallback.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'driver_node = omniball_driver.ros.driver_node:main',
            'driver_lifecycle_node = omniball_driver.ros.driver_lifecycle_node:main',
            'bringup = omniball_driver.ros.bringup:main',
            'demo = omniball_driver.ros.demo:main',
            'check_drives = omniball_driver.tools.check_drives:main',
            'robot_description = omniball_driver.tools.robot_description:main',
        ],
        # can.Bus(interface='omniball_local'): a CAN bus between processes, without vcan.
        'can.interface': [
            'omniball_local = omniball_driver.bus.unix_socket_bus:UnixSocketBus',
        ],
    },
)
