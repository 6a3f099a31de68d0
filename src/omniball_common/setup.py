from setuptools import find_packages, setup

package_name = 'omniball_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    # colcon test runs pytest on test/ for a package with pytest among its test extras.
    extras_require={'test': ['pytest']},
    zip_safe=True,
    maintainer='omniball developers',
    maintainer_email='omniball@example.com',
    description=(
        'What every omniball package shares: the CiA 301/402 vocabulary, shared parameter '
        'specs, the joint message rule, thread naming and the ROS plumbing.'),
    license='Apache-2.0',
)
