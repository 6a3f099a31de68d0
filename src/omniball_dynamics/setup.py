from glob import glob

from setuptools import find_packages, setup

package_name = 'omniball_dynamics'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    # colcon test runs pytest on test/ for a package with pytest among its test extras.
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='omniball developers',
    maintainer_email='omniball@example.com',
    description=(
        'Lagrange model of the spherical-wheel platform: feedforward torque, traction '
        'margin and odometry.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'dynamics_node = omniball_dynamics.ros.dynamics_node:main',
            'identify = omniball_dynamics.ros.identify:main',
        ],
    },
)
