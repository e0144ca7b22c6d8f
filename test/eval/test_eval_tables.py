"""Plain-text tables (eval.tables): columns as wide as their widest cell, '-' for no figure."""
from relloc_ros.eval.tables import cell, text_table


def test_columns_take_the_widest_cell_and_align():
    text = text_table(('a', 'long head'), [('12345', '1'), ('1', '22')])
    assert text.splitlines() == ['    a  long head', '-----  ---------', '12345          1',
                                 '    1         22']
    left = text_table(('a', 'b'), [('xyz', 'w')], align='<')
    assert left.splitlines() == ['a    b', '---  -', 'xyz  w']


def test_no_rows_gives_the_head_and_its_rule():
    assert text_table(('one', 'two'), []) == 'one  two\n---  ---'


def test_a_missing_figure_is_a_dash():
    assert cell(None, '.3f') == '-'
    assert cell(0.12345, '.3f') == '0.123'
    assert cell(7, 'd') == '7'
