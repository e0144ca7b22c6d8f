"""Plain-text tables of the command-line tools: columns as wide as their widest cell.

Pure: strings in, a string out.
"""
from __future__ import annotations

from collections.abc import Sequence


def cell(value: object, spec: str) -> str:
    """Format a figure for a table: ``format(value, spec)``, or '-' for None (no figure)."""
    return '-' if value is None else format(value, spec)


def text_table(head: Sequence[str], rows: Sequence[Sequence[str]], align: str = '>') -> str:
    """Return the head, a rule of dashes and the rows, each column as wide as its widest cell.

    Args:
        head: the column titles.
        rows: the cells, each row as long as head.
        align: '>' (right, for figures) or '<' (left).
    """
    widths = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h)
              for k, h in enumerate(head)]
    line = '  '.join(f'{{:{align}{w}}}' for w in widths)
    return '\n'.join([line.format(*head), line.format(*('-' * w for w in widths))]
                     + [line.format(*r) for r in rows])
