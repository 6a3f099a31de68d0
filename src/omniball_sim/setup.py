from glob import glob

from setuptools import find_packages, setup

package_name = 'omniball_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # The emulated drives' EDS is read at run time (omniball_sim.firmware.eds_files.eds_path).
    package_data={package_name: ['data/*.eds']},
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
        'Virtual CAN simulator: two emulated CiA 402 drives, DC motors and platform '
        'physics; validation of the paper.'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = omniball_sim.ros.sim_node:main',
            'validate = omniball_sim.validation.report:main',
        ],
    },
)
