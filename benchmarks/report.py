"""The benchmark table: one row per figure, with its target, as text and Markdown."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass


@dataclass(frozen=True)
class Row:
    """One line of the table.

    :param measurement: what is measured.
    :param setup: under which conditions.
    :param result: the figures, formatted.
    :param target: the goal, or '' where there is none.
    :param met: whether the goal is met (None without a goal).
    """

    measurement: str
    setup: str
    result: str
    target: str = ''
    met: bool | None = None

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def ms(value: float) -> str:
    return 'n/a' if math.isnan(value) else f'{value:.2f} ms'


def percent(value: float) -> str:
    return 'n/a' if math.isnan(value) else f'{value:.1f} %'


def _met(met: bool | None) -> str:
    return '' if met is None else ('met' if met else 'MISSED')


def text_table(rows: list[Row]) -> str:
    """Aligned columns for a terminal."""
    header = ('measurement', 'setup', 'result', 'target', '')
    cells = [header] + [(r.measurement, r.setup, r.result, r.target, _met(r.met))
                        for r in rows]
    widths = [max(len(line[i]) for line in cells) for i in range(len(header))]
    lines = ['  '.join(cell.ljust(width) for cell, width in zip(line, widths)).rstrip()
             for line in cells]
    lines.insert(1, '  '.join('-' * width for width in widths))
    return '\n'.join(lines)


def markdown_table(rows: list[Row]) -> str:
    """Return the same table in GitHub Markdown (for doc/benchmarks.md)."""
    lines = ['| measurement | setup | result | target | |', '|---|---|---|---|---|']
    lines += ['| ' + ' | '.join(_cell(text) for text in (
        r.measurement, r.setup, r.result, r.target, _met(r.met))) + ' |' for r in rows]
    return '\n'.join(lines)


def _cell(text: str) -> str:
    # A bar inside a cell (|T − 1/f|) would end the cell.
    return text.replace('|', '\\|')
