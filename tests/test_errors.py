"""The library's error type: where it names (file:line:column [field]) and the one re-wrap
helper (a lower error re-raised naming the caller's file)."""

from __future__ import annotations

import pytest

from jaxlrl.errors import JaxlrlError, in_file, relocated


@pytest.mark.parametrize(
    ("kw", "text"),
    [
        ({}, "bad"),
        ({"field": "data.kind"}, "[data.kind]: bad"),
        ({"file": "a.csv"}, "a.csv: bad"),
        ({"file": "a.csv", "line": 3}, "a.csv:3: bad"),
        ({"file": "a.csv", "line": 3, "column": 7, "field": "x"}, "a.csv:3:7 [x]: bad"),
        ({"file": "a.csv", "column": 7}, "a.csv: bad"),  # a column without a line: not shown
    ],
)
def test_where_the_error_names(kw, text):
    assert str(JaxlrlError("bad", **kw)) == text


def test_in_file_names_the_file_of_an_error_that_names_none():
    with pytest.raises(JaxlrlError) as err, in_file("run/config.json"):
        raise JaxlrlError("expected a positive number", field="data.fps")
    assert str(err.value) == "run/config.json [data.fps]: expected a positive number"
    assert err.value.__suppress_context__


def test_in_file_keeps_an_error_that_names_its_file_and_other_errors():
    inner = JaxlrlError("no OFFSET", file="take.bvh", line=4)
    with pytest.raises(JaxlrlError) as err, in_file("run/config.json"):
        raise inner
    assert err.value is inner
    with pytest.raises(JaxlrlError) as err, in_file(None):
        raise JaxlrlError("x", field="f")
    assert err.value.file is None
    with pytest.raises(KeyError), in_file("f.json"):
        raise KeyError("k")


def test_relocated_replaces_the_file_and_optionally_the_field():
    err = JaxlrlError("bad", file="a", line=2, field="reward.scale")
    assert str(relocated(err, file="tasks.toml")) == "tasks.toml [reward.scale]: bad"
    assert str(relocated(err, file="t.toml", field="task A")) == "t.toml [task A]: bad"
