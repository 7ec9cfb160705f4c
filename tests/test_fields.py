"""evorobogami.fields: the one definition of each JSON type, and the one-line messages readers build from it."""

from __future__ import annotations

import json
import math
from enum import StrEnum

import pytest

from evorobogami.fields import Fields, FieldTypeError, flag, is_number, is_whole, list_of, member, number, text, whole


class _Colour(StrEnum):
    RED = "red"
    BLUE = "blue"


class _DamagedError(ValueError):
    pass


def test_a_bool_is_never_a_number_and_nan_only_when_asked_for():
    decoded = json.loads('[true, 1, 1.0, NaN, Infinity, "1"]')
    assert [is_whole(v) for v in decoded] == [False, True, False, False, False, False]
    assert [is_number(v) for v in decoded] == [False, True, True, False, False, False]
    assert [is_number(v, finite=False) for v in decoded] == [False, True, True, True, True, False]
    assert whole(3, minimum=0, maximum=3) == 3 and number(2) == 2.0 and isinstance(number(2), float)
    assert math.isinf(number(math.inf, finite=False))


@pytest.mark.parametrize(("read", "value", "message"), [
    (whole, True, "True is not a whole number"),
    (whole, 1.0, "1.0 is not a whole number"),
    (lambda v: whole(v, minimum=1), 0, "0 is not a whole number of at least 1"),
    (lambda v: whole(v, maximum=9), 10, "10 is not a whole number of at most 9"),
    (number, math.nan, "nan is not a number"),
    (number, False, "False is not a number"),
    (text, 5, "5 is not text"),
    (flag, 0, "0 is not true or false"),
    (lambda v: member(v, _Colour), "green", "'green' is not one of red, blue"),
    (lambda v: member(v, _Colour, show=repr), "green", "'green' is not one of 'red', 'blue'"),
    (lambda v: list_of(v, whole, what="a list of counts"), [1, "2"], r"\[1, '2'\] is not a list of counts"),
    (lambda v: list_of(v, whole), "12", "'12' is not a list"),
])
def test_each_wrong_value_says_what_was_expected(read, value, message):
    with pytest.raises(FieldTypeError, match=f"^{message}$"):
        read(value)


def test_a_long_value_is_cut_in_the_message():
    with pytest.raises(FieldTypeError) as caught:
        text(list(range(100)))
    assert len(str(caught.value)) < 90 and str(caught.value).endswith("... is not text")


def test_fields_name_the_field_in_the_readers_own_error():
    f = Fields({"count": -1, "name": "x", "colour": "red", "note": None, "table": []}, _DamagedError,
               label="result field")
    assert (f.text("name"), f.member("colour", _Colour), f.optional("note", text)) == ("x", _Colour.RED, None)
    assert f.optional("absent", text) is None and f.flag("absent", default=True) is True
    for read, message in [
        (lambda: f.whole("count"), "result field 'count': -1 is not a whole number of at least 0"),
        (lambda: f.text("absent"), "result field 'absent': missing"),
        (lambda: f.table("table"), r"result field 'table': \[\] is not an object"),
    ]:
        with pytest.raises(_DamagedError, match=f"^{message}$"):
            read()
    with pytest.raises(_DamagedError, match=r"^no field 'x' here$"):
        Fields({}, _DamagedError, missing="no field '{name}' here").raw("x")
