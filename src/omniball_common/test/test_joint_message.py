"""The joint message rule and the bounded quote, without ROS."""

from __future__ import annotations

import math
from array import array

import pytest

from omniball_common.joint_message import QUOTE_LIMIT, JointMessageFault, joint_values, quote

JOINTS = ('roller_1_joint', 'roller_2_joint')
Fault = JointMessageFault


def test_joint_values_succeed_in_joint_order_whatever_the_message_order():
    assert joint_values(['roller_1_joint', 'roller_2_joint'], [1.0, 2.0], JOINTS) == (1.0, 2.0)
    assert joint_values(['roller_2_joint', 'roller_1_joint'], [2.0, 1.0], JOINTS) == (1.0, 2.0)
    # rclpy hands float64[] fields over as array('d').
    assert joint_values(['roller_1_joint', 'roller_2_joint'], array('d', [3.0, 4.0]),
                        JOINTS) == (3.0, 4.0)


@pytest.mark.parametrize('names, values, fault', [
    # The driver used to take the last of two roller_1 values.
    (['roller_1_joint', 'roller_2_joint', 'roller_1_joint'], [0.0, 0.0, 100.0],
     Fault.DUPLICATE_NAME),
    (['roller_1_joint'], [1.0], Fault.MISSING_JOINT),
    # roller_2 with a zero-width space is not roller_2.
    (['roller_1_joint', 'roller_2_joint\u200b'], [1.0, 2.0], Fault.UNKNOWN_NAME),
    (['roller_1_joint', 'roller_2_joint', 'yaw_joint'], [1.0, 2.0, 3.0], Fault.UNKNOWN_NAME),
    (['roller_1_joint', 'roller_2_joint'], [1.0], Fault.LENGTH_MISMATCH),
    (['roller_1_joint', 'roller_2_joint'], [1.0, 2.0, 3.0], Fault.LENGTH_MISMATCH),
    ([], [], Fault.MISSING_JOINT),
    (['roller_1_joint', 'roller_2_joint'], [math.nan, 2.0], Fault.NON_FINITE),
    (['roller_1_joint', 'roller_2_joint'], [1.0, -math.inf], Fault.NON_FINITE),
])
def test_joint_values_fail_on_an_ambiguous_or_broken_message(names, values, fault):
    assert joint_values(names, values, JOINTS) is fault


def test_joint_values_fail_with_the_first_fault_of_the_contract():
    # Wrong length and a duplicate: the length is checked first.
    assert joint_values(['roller_1_joint', 'roller_1_joint'], [1.0], JOINTS) is \
        Fault.LENGTH_MISMATCH
    # A duplicate and a NaN: the duplicate (the shape) comes first.
    assert joint_values(['roller_1_joint', 'roller_1_joint', 'roller_2_joint'],
                        [math.nan, 1.0, 2.0], JOINTS) is Fault.DUPLICATE_NAME
    # Unknown before missing: 'roller_2_joint ' (trailing space) is an unknown name.
    assert joint_values(['roller_1_joint', 'roller_2_joint '], [1.0, 2.0], JOINTS) is \
        Fault.UNKNOWN_NAME


def test_joint_values_with_other_joints_succeed_ignoring_them_but_not_duplicates():
    names = ['roller_2_joint', 'pan_joint', 'roller_1_joint']
    # pan_joint's NaN is not looked at: it is not a joint this reader takes.
    assert joint_values(names, [2.0, math.nan, 1.0], JOINTS, other_joints=True) == (1.0, 2.0)
    assert joint_values(names, [2.0, 0.0, 1.0], JOINTS) is Fault.UNKNOWN_NAME
    assert joint_values(['pan_joint', 'roller_1_joint', 'pan_joint', 'roller_2_joint'],
                        [0.0, 1.0, 0.0, 2.0], JOINTS, other_joints=True) is \
        Fault.DUPLICATE_NAME
    assert joint_values(['pan_joint', 'roller_1_joint'], [0.0, 1.0], JOINTS,
                        other_joints=True) is Fault.MISSING_JOINT


def test_faults_succeed_saying_which_are_malformed():
    assert [f.value for f in Fault] == ['length mismatch', 'duplicate name', 'unknown name',
                                        'missing joint', 'non-finite']
    assert [f for f in Fault if not f.malformed] == [Fault.NON_FINITE]


def test_quote_succeeds_unchanged_when_short_and_showing_invisible_characters():
    assert quote(['roller_1_joint', 'roller_2_joint']) == "['roller_1_joint', 'roller_2_joint']"
    assert quote(array('d', [1.0, 1e300])) == '[1.0, 1e+300]'
    assert quote('roller_2_joint\u200b') == "'roller_2_joint\\u200b'"
    assert quote([]) == '[]'


def test_quote_succeeds_cutting_a_long_sequence_and_saying_how_long_it_was():
    text = quote([float(i) for i in range(1000)])
    assert len(text) <= QUOTE_LIMIT
    assert text.startswith('[0.0, 1.0, 2.0, ') and text.endswith('…] (1000 items)')
    names = quote([f'joint_{i}' for i in range(1000)], limit=60)
    assert len(names) <= 60 and names.endswith('…] (1000 items)')


def test_quote_succeeds_cutting_one_long_item():
    # One 10 000-character name: cut inside the item, the list still bounded.
    text = quote(['x' * 10_000])
    assert len(text) <= QUOTE_LIMIT and '…' in text
    assert len(quote('y' * 10_000)) == QUOTE_LIMIT
    assert quote('y' * 10_000).endswith('…')
