"""ingest.cli_options: the shared option parsers return the value or fail with one line naming it."""
from __future__ import annotations

import argparse

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ingest import cli_options as O
from server.cli import build_parser


@given(st.integers(1, 8192), st.integers(1, 8192))
def test_image_size_reads_width_x_height(w, h):
    assert O.image_size(f"{w}x{h}") == (w, h)
    assert O.image_size(f"{w}X{h}") == (w, h)


@pytest.mark.parametrize("text", ["12", "0x5", "5x-1", "axb", "8193x8192", "1x2x3", ""])
def test_image_size_refuses_naming_the_text(text):
    with pytest.raises(argparse.ArgumentTypeError, match=repr(text).replace("\\", "\\\\")):
        O.image_size(text)


def test_extent():
    assert O.extent("-122.5,37.7,-122.3,37.8") == (-122.5, 37.7, -122.3, 37.8)
    for bad in ("1,2,3", "1,2,3,x", "1,2,3,4,5"):
        with pytest.raises(argparse.ArgumentTypeError, match=repr(bad)):
            O.extent(bad)


def test_integer_and_finite_float_bounds():
    at_least_3 = O.integer(minimum=3, what="vertices")
    assert at_least_3("3") == 3
    with pytest.raises(argparse.ArgumentTypeError, match="at least 3 vertices, got 2"):
        at_least_3("2")
    with pytest.raises(argparse.ArgumentTypeError, match="'3.5'"):
        at_least_3("3.5")
    non_negative, positive = O.finite_float(0.0), O.finite_float(0.0, above=True)
    assert non_negative("0") == 0.0 and positive("0.25") == 0.25
    for parse, bad in ((non_negative, "-1"), (positive, "0"), (non_negative, "nan"), (positive, "inf"),
                       (non_negative, "one")):
        with pytest.raises(argparse.ArgumentTypeError, match=repr(bad)):
            parse(bad)


@pytest.mark.parametrize("argv, shown", [
    (["render", "in.npy", "--out", "o.png", "--size", "wide"], "argument --size: must be WIDTHxHEIGHT, got 'wide'"),
    (["export-usd", "in", "--out", "o.usdz", "--max-vertices", "2"], "argument --max-vertices: must be at least 3"),
    (["export-usd", "in", "--out", "o.usdz", "--exaggeration", "0"], "argument --exaggeration: must be > 0, got '0'"),
    (["ingest", "a.dem", "--out", "o", "--extent", "1,2"], "argument --extent: extent must be four numbers"),
])
def test_the_heightcast_parsers_fail_with_status_2_naming_the_value(argv, shown, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(argv)
    assert exc.value.code == 2
    assert shown in capsys.readouterr().err
