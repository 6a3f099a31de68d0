"""What every omniball package shares, below all of them.

- the CANopen vocabulary: CiA 301 and CiA 402 objects, codes and COB-IDs
  (:mod:`omniball_common.cia402`), so the master and the emulated drive cannot disagree;
- the parameters several nodes declare (:mod:`omniball_common.parameter_spec`) and the
  joint names and message rule every node reads rollers by
  (:mod:`omniball_common.joint_message`);
- thread naming for ``top -H`` and where a package's shipped files are;
- ``ros/``: the ROS plumbing every node uses: executors, intra-process hand-over,
  parameter declaration, process set-up and diagnostics helpers (the only place that
  imports rclpy).
"""

from omniball_common.parameter_spec import ParameterSpec, Refusal

__all__ = ['ParameterSpec', 'Refusal']
