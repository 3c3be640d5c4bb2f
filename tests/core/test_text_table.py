"""Plain-text tables of ``flatuav info``: aligned columns, cell text verbatim, one width per column."""

from __future__ import annotations

import pytest

from flatuav.text_table import render_table


def test_columns_line_up_and_numbers_align_right() -> None:
    text = render_table([("vehicle_status", "44", "2.0"), ("a", "1234", "10.5")],
                        ("topic", "messages", "rate Hz"), title="topics", right_aligned=(1, 2))
    lines = text.splitlines()
    assert lines[0] == "topics"
    assert len({len(line) for line in lines[1:]}) == 1  # every border and row has one width
    assert lines[4] == "│ vehicle_status │       44 │     2.0 │"
    assert lines[5] == "│ a              │     1234 │    10.5 │"


def test_cell_text_is_verbatim_and_kept_on_one_line() -> None:
    text = render_table([("[actuator_armed] wrong size\nsecond line",)], ("what",))
    assert "│ [actuator_armed] wrong size second line │" in text


def test_a_row_of_the_wrong_width_is_refused() -> None:
    with pytest.raises(ValueError, match="row 1 has 1 cells, expected 2"):
        render_table([("a", "b"), ("c",)])
