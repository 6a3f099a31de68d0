"""Each package is a pure library plus thin nodes: nothing outside ``<pkg>.ros`` may need
rclpy, so the maths can be used and tested without ROS."""

from __future__ import annotations

import subprocess
import sys

import pytest
from support import REPO

PACKAGES = ('omniball_kinematics', 'omniball_dynamics', 'omniball_sim', 'omniball_driver')


def library_modules(package: str) -> list[str]:
    root = REPO / 'src' / package / package
    modules = []
    for path in sorted(root.rglob('*.py')):
        relative = path.relative_to(root.parent).with_suffix('')
        parts = list(relative.parts)
        if parts[1:2] == ['ros']:
            continue
        if parts[-1] == '__init__':
            parts.pop()
        modules.append('.'.join(parts))
    return modules


@pytest.mark.parametrize('package', PACKAGES)
def test_library_succeeds_importing_without_rclpy(package):
    modules = library_modules(package)
    script = ('import importlib, sys\n'
              f'for name in {modules!r}: importlib.import_module(name)\n'
              'leaked = sorted(m for m in sys.modules if m.split(".")[0] == "rclpy")\n'
              'print(leaked)\n'
              'sys.exit(1 if leaked else 0)')
    result = subprocess.run([sys.executable, '-c', script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, f'{package} library pulls in rclpy: {result.stdout}' \
                                   f'{result.stderr}'
