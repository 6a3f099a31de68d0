"""omniball benchmarks: how well the suite does its job on this machine (``make bench``).

Every figure comes from the real nodes and the emulated drives (or, for the simulator and
kinematics rows, the real libraries), repeated, and is reported as medians and
percentiles beside its target. Nothing here is asserted: the tests check behaviour, this
package measures speed. See :mod:`benchmarks.__main__` for the command line.
"""
