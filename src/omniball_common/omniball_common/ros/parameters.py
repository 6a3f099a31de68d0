"""Turn a :class:`ParameterSpec` table into declared, validated rclpy parameters.

A value outside its range is refused with the reason both at start (the override is
logged as refused and the default kept, so a typo in a YAML file never stops the robot
from coming up safely) and at ``ros2 param set`` (the set fails, the old value stays).
A broken rule between parameters is refused the same way: at start only the overrides the
rule involves fall back to their defaults, every other override is kept (one typo must not
silently undo a gear ratio set beside it), and the node can ask which names were refused
(:attr:`DeclaredParameters.refused_at_start`) to hold back what they would make unsafe.
Once the node runs, a parameter whose spec is not ``runtime`` is refused at every set with
the same reason in every node: it is read once at start.
"""

from __future__ import annotations

import math
from typing import Callable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from omniball_common.parameter_spec import ParameterSpec, Refusal, Value

#: The rules between a node's parameters: one :class:`Refusal` per broken rule, [] if none.
CrossCheck = Callable[[dict[str, Value]], list[Refusal]]

INT64_MIN = -2 ** 63
INT64_MAX = 2 ** 63 - 1


def descriptor_for(spec: ParameterSpec) -> ParameterDescriptor:
    """Return the rclpy descriptor, with the type's native range where rclpy has one."""
    descriptor = ParameterDescriptor(name=spec.name, description=spec.summary())
    default = spec.default
    if isinstance(default, list) and not default:
        # rclpy would type an empty default as a byte array and refuse every other array;
        # the spec's reason_invalid checks the type instead.
        descriptor.dynamic_typing = True
    bounded = spec.minimum is not None or spec.maximum is not None
    if isinstance(default, float) and bounded:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if spec.minimum is None else float(spec.minimum),
            to_value=math.inf if spec.maximum is None else float(spec.maximum),
            step=0.0)]
    elif isinstance(default, int) and not isinstance(default, bool) and bounded:
        descriptor.integer_range = [IntegerRange(
            from_value=INT64_MIN if spec.minimum is None else int(spec.minimum),
            to_value=INT64_MAX if spec.maximum is None else int(spec.maximum),
            step=1)]
    if spec.choices:
        descriptor.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    return descriptor


def _plain(value: object) -> Value:
    """Return lists where rclpy hands arrays back as array.array: the tables work with lists."""
    if isinstance(value, (str, bool, int, float)):
        return value
    return list(value)


class DeclaredParameters:
    """The current values of one node's parameter table, kept up to date.

    :param node: the node that declares the table.
    :param specs: the table.
    :param cross_check: rules that involve several parameters.
    :param on_change: called with the names that changed after a successful runtime set
        (only ``runtime`` parameters can change then).

    .. attribute:: refused_at_start

        The names whose start value (override or YAML) was refused, by its own range or by a
        rule between parameters, and replaced by the default: a ``frozenset[str]``, empty
        when every override was taken. :attr:`start_refusals` maps each to its reason.
    """

    def __init__(self, node: Node, specs: tuple[ParameterSpec, ...],
                 cross_check: CrossCheck | None = None,
                 on_change: Callable[[set[str]], None] | None = None) -> None:
        self._node = node
        self._specs = {spec.name: spec for spec in specs}
        self._cross_check = cross_check
        self._on_change = on_change
        self.values: dict[str, Value] = {}
        self.start_refusals: dict[str, str] = {}
        # Cross-field rules and the start-only rule apply to runtime sets only: while
        # declaring, the table is incomplete, and while falling back to the defaults, the
        # fallback checks the rules itself, on the whole table.
        self._running = False
        node.add_on_set_parameters_callback(self._validate)
        for spec in specs:
            self.values[spec.name] = self._declare(spec)
        if cross_check:
            self._fall_back_where_rules_break(cross_check)
        self.refused_at_start: frozenset[str] = frozenset(self.start_refusals)
        self._running = True
        node.add_post_set_parameters_callback(self._apply)

    def _fall_back_where_rules_break(self, cross_check: CrossCheck) -> None:
        """Set the overrides each broken rule involves back to default, until the rules hold.

        Each round defaults at least one more override, so this ends, at worst with every
        override defaulted; the tables' defaults satisfy their own rules (a test holds them
        to it), so a rule that involves no override left is a broken table: it is logged.
        """
        while refusals := cross_check(self.values):
            fallen = {}
            for refusal in refusals:
                for name in refusal.names:
                    if self.values[name] != self._specs[name].default:
                        fallen.setdefault(name, refusal.reason)
            if not fallen:
                self._node.get_logger().error(
                    'the defaults break a rule between parameters: '
                    f'{"; ".join(refusal.reason for refusal in refusals)}')
                return
            for name, reason in fallen.items():
                default = self._specs[name].default
                self._node.get_logger().error(
                    f'parameter {name}: override {self.values[name]!r} refused ({reason}); '
                    f'using the default {default!r}')
                self.start_refusals[name] = reason
                self.values[name] = default
            self._node.set_parameters([Parameter(name, value=self._specs[name].default)
                                       for name in fallen])

    def __getitem__(self, name: str) -> Value:
        return self.values[name]

    def _declare(self, spec: ParameterSpec) -> Value:
        try:
            parameter = self._node.declare_parameter(spec.name, spec.default,
                                                     descriptor_for(spec))
        except (InvalidParameterValueException, InvalidParameterTypeException) as error:
            self.start_refusals[spec.name] = str(error)
            self._node.get_logger().error(
                f'parameter {spec.name}: override refused ({error}); using the default '
                f'{spec.default!r}')
            parameter = self._node.declare_parameter(spec.name, spec.default,
                                                     descriptor_for(spec), ignore_override=True)
        return _plain(parameter.value)

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        if self._running:
            fixed = [parameter.name for parameter in parameters
                     if parameter.name in self._specs and not self._specs[parameter.name].runtime]
            if fixed:
                return SetParametersResult(
                    successful=False, reason=f'{", ".join(fixed)}: read once at start; restart '
                    f'{self._node.get_name()} to change')
        proposed = dict(self.values)
        for parameter in parameters:
            spec = self._specs.get(parameter.name)
            if spec is None:
                continue
            if parameter.type_ is Parameter.Type.NOT_SET:
                # What rcl makes of an empty YAML value or list.
                return SetParametersResult(successful=False,
                                           reason=f'{parameter.name}: no value given')
            value = _plain(parameter.value)
            reason = spec.reason_invalid(value)
            if reason:
                return SetParametersResult(successful=False,
                                           reason=f'{parameter.name}: {reason}')
            proposed[parameter.name] = value
        if self._cross_check and self._running:
            refusals = self._cross_check(proposed)
            if refusals:
                return SetParametersResult(
                    successful=False, reason='; '.join(refusal.reason for refusal in refusals))
        return SetParametersResult(successful=True)

    def _apply(self, parameters: list[Parameter]) -> None:
        changed = set()
        for parameter in parameters:
            if parameter.name in self._specs:
                self.values[parameter.name] = _plain(parameter.value)
                changed.add(parameter.name)
        if changed and self._on_change:
            self._on_change(changed)
