"""The one rule for a well-formed joint message (sensor_msgs/JointState), and a bounded quote.

Every node that reads roller values out of a JointState — setpoints, torques, measured
states — applies :func:`joint_values`, so a message one node takes is never one another
refuses. Names are matched exactly (a name with a zero-width space is another name), each
joint once, in any order; the value array has one entry per name; every value taken is
finite. A message that does not say unambiguously what each joint should do is refused,
never repaired: "the last duplicate wins" or "a missing roller keeps its old value" are
guesses a robot must not act on.

:func:`quote` shows what a refused message held, cut (:func:`cut`) to a length a log line
can carry: a hostile 1000-entry message would otherwise copy kilobytes into every WARN.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum
from math import isfinite

#: Longest text :func:`quote` returns [characters]: enough to show a few names and values.
#: The rollers' joints, as every node names them (and the URDF).
JOINT_NAMES = ('roller_1_joint', 'roller_2_joint')
QUOTE_LIMIT = 200
ELLIPSIS = '…'


class JointMessageFault(Enum):
    """Why a joint message was refused; the value is what a log line says."""

    LENGTH_MISMATCH = 'length mismatch'
    DUPLICATE_NAME = 'duplicate name'
    UNKNOWN_NAME = 'unknown name'
    MISSING_JOINT = 'missing joint'
    NON_FINITE = 'non-finite'

    @property
    def malformed(self) -> bool:
        """True for a message whose shape is wrong.

        False for one that only carries a NaN or infinity (a broken sensor or computation rather
        than a broken sender).
        """
        return self is not JointMessageFault.NON_FINITE


def joint_values(names: Sequence[str], values: Sequence[float], joints: Sequence[str], *,
                 other_joints: bool = False) -> tuple[float, ...] | JointMessageFault:
    """Return the values of ``joints`` in the order of ``joints``, or why the message is refused.

    Contract, checked in this order (the first fault found is returned):

    1. ``len(values) == len(names)``, else ``LENGTH_MISMATCH``;
    2. no name appears twice (among all names, as the message would be ambiguous),
       else ``DUPLICATE_NAME``;
    3. without ``other_joints``, every name is one of ``joints`` (exact string equality),
       else ``UNKNOWN_NAME``; with it, other names are ignored (a /joint_states topic may
       also carry a pan joint, say);
    4. every one of ``joints`` is named, else ``MISSING_JOINT``;
    5. every value taken is finite, else ``NON_FINITE`` (the values of ignored joints are
       not looked at).

    :param names: the message's ``name`` field.
    :param values: one of its ``position``, ``velocity`` or ``effort`` fields.
    :param joints: the joint names the reader expects, in the order it wants them.
    :param other_joints: accept names other than ``joints`` (and ignore their values).
    :returns: ``len(joints)`` floats, or the fault.
    """
    if len(values) != len(names):
        return JointMessageFault.LENGTH_MISMATCH
    index = {}
    for position, name in enumerate(names):
        if name in index:
            return JointMessageFault.DUPLICATE_NAME
        index[name] = position
    if not other_joints and any(name not in joints for name in index):
        return JointMessageFault.UNKNOWN_NAME
    if any(joint not in index for joint in joints):
        return JointMessageFault.MISSING_JOINT
    taken = tuple(float(values[index[joint]]) for joint in joints)
    if not all(isfinite(value) for value in taken):
        return JointMessageFault.NON_FINITE
    return taken


def quote(value: str | Sequence[object], limit: int = QUOTE_LIMIT) -> str:
    r"""Return ``value`` as a log line may show it: a ``repr``, at most ``limit`` characters.

    A string is quoted with its escapes (an invisible character shows as ``\u200b``); a
    sequence as a list of its items' reprs. Text beyond ``limit`` is cut and ends in
    ``…``; a cut sequence also says how many items it had. Only what is shown is
    formatted, so a huge message costs no more than a small one.
    """
    if isinstance(value, str):
        return cut(repr(value[:limit]), limit)
    parts: list[str] = []
    length = 1
    for item in value:
        if length > limit:
            break
        text = cut(repr(item[:limit] if isinstance(item, str) else item), limit)
        parts.append(text)
        length += len(text) + 2
    text = '[' + ', '.join(parts) + ']'
    if length <= limit + 1 and len(parts) == len(value):
        return text
    suffix = f'] ({len(value)} items)'
    return text[:max(limit - len(suffix) - len(ELLIPSIS), 1)] + ELLIPSIS + suffix


def cut(text: str, limit: int = QUOTE_LIMIT) -> str:
    """``text`` if it has at most ``limit`` characters, else its start ending in ``…``."""
    return text if len(text) <= limit else text[:limit - len(ELLIPSIS)] + ELLIPSIS
