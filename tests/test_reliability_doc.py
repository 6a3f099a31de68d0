"""The reliability table of doc/reliability.md agrees with its cases and with issue 6.

It is the table of tests/reliability_cases.py, every test it names exists, and every row
of issue 6 has its case (no ROS needed).
"""

from __future__ import annotations

import ast
from pathlib import Path

from reliability_cases import (CASES, END_MARKER, RELIABILITY_DOC, START_MARKER, markdown_table,
                               with_table)

TESTS = Path(__file__).resolve().parent

#: The table of issue 6, the first column verbatim.
ISSUE_ROWS = (
    '/cmd_vel goes silent',
    'NaN, Inf, absurd values in Twist, setpoints, joint states, IMU',
    'cmd_vel node dies (setpoints stop)',
    'driver dies (killed)',
    'one drive loses power',
    'drive fault (EMCY)',
    'bus error / bus-off / interface vanishes',
    'malformed CAN frames (wrong DLC, unknown ids, garbage)',
    'SDO timeout at boot',
    'position wrap at ±2³¹ increments',
    'out-of-range parameters at start or `ros2 param set`',
    'out-of-order or duplicate joint states',
    'slope or acceleration beyond traction',
)


def test_doc_table_succeeds_matching_the_cases():
    document = RELIABILITY_DOC.read_text()
    assert document.count(START_MARKER) == 1 and document.count(END_MARKER) == 1
    assert with_table(document) == document, (
        'doc/reliability.md reliability table is out of date: run .venv/bin/python '
        'tests/reliability_cases.py')


def test_cases_succeed_naming_tests_that_exist():
    named = {test for case in CASES for test in case.tests}
    for test in named:
        file, function = test.split('::')
        tree = ast.parse((TESTS / file).read_text())
        functions = {node.name for node in tree.body if isinstance(node, ast.FunctionDef)}
        assert function in functions, f'{test} does not exist'
    # And every reliability test is in the table.
    for path in sorted(TESTS.glob('test_reliability_*.py')):
        if path.name == Path(__file__).name:
            continue
        tree = ast.parse(path.read_text())
        for node in tree.body:
            if isinstance(node, ast.FunctionDef) and node.name.startswith('test_'):
                assert f'{path.name}::{node.name}' in named, f'{node.name} is in no case'


def test_cases_succeed_covering_every_row_of_the_issue():
    answered = [case.issue_row for case in CASES if case.issue_row is not None]
    assert sorted(answered) == sorted(ISSUE_ROWS)
    assert len({case.key for case in CASES}) == len(CASES)
    assert all(case.tests for case in CASES)


def test_table_fails_to_hide_a_changed_case():
    # The check can fail: a table from other data differs from the document's.
    changed = markdown_table(CASES[:-1])
    assert with_table(RELIABILITY_DOC.read_text(), changed) != RELIABILITY_DOC.read_text()
