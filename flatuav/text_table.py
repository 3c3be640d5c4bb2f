"""Plain-text tables with box-drawing borders, for commands that must start fast (``flatuav info``)."""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["render_table"]


def render_table(rows: Sequence[Sequence[str]], headers: Sequence[str] | None = None,
                 title: str | None = None, right_aligned: Sequence[int] = ()) -> str:
    """Render ``rows`` as a bordered table.

    Parameters
    ----------
    rows:
        Cell texts, one sequence per row; every row has the same number of cells.
    headers:
        Column names, or ``None`` for a table without a header row.
    title:
        A line printed above the table, or ``None``.
    right_aligned:
        Indices of the columns aligned to the right (numbers).

    Returns
    -------
    str
        The table, lines joined by ``\\n`` (no trailing newline).

    Raises
    ------
    ValueError
        A row has a different number of cells than the first row or the header.

    Notes
    -----
    Rich renders the same look but costs ~0.3 s of import and layout on a 100-row table; this prints
    cell text verbatim (no markup is parsed), so a ``[topic]`` from a log is shown as it is.
    """
    columns = len(headers) if headers is not None else (len(rows[0]) if rows else 0)
    table = [[str(cell).replace("\n", " ") for cell in row] for row in rows]
    for number, row in enumerate(table):
        if len(row) != columns:
            raise ValueError(f"row {number} has {len(row)} cells, expected {columns}")
    head = [str(h) for h in headers] if headers is not None else None
    widths = [max([len(row[i]) for row in table] + ([len(head[i])] if head else [0]))
              for i in range(columns)]
    right = set(right_aligned)

    def line(cells: Sequence[str]) -> str:
        padded = [cell.rjust(w) if i in right else cell.ljust(w)
                  for i, (cell, w) in enumerate(zip(cells, widths, strict=True))]
        return "│ " + " │ ".join(padded) + " │"

    def rule(left: str, mid: str, end: str) -> str:
        return left + mid.join("─" * (w + 2) for w in widths) + end

    out = [title] if title else []
    out.append(rule("┌", "┬", "┐"))
    if head is not None:
        out.append(line(head))
        out.append(rule("├", "┼", "┤"))
    out.extend(line(row) for row in table)
    out.append(rule("└", "┴", "┘"))
    return "\n".join(out)
