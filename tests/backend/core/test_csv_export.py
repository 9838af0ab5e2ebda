"""The vectorised CSV formatter: parses back to within 1e-14 relative, shortest forms, fallbacks."""

from __future__ import annotations

import numpy as np
import pytest

from backend.csv_export import SIG_DIGITS, _format_slow, format_block, parse_channels


def _parse(b: bytes) -> np.ndarray:
    return np.array([[float(v) for v in ln.split(",")] for ln in b.decode().splitlines()])


def test_roundtrip_across_magnitudes():
    rng = np.random.default_rng(1)
    a = rng.standard_normal((500, 21)) * 10.0 ** rng.integers(-250, 250, (500, 21))
    back = _parse(format_block(a))
    np.testing.assert_allclose(back, a, rtol=1e-14, atol=0)


@pytest.mark.parametrize("v, text", [(0.0, "0"), (-0.0, "0"), (1.0, "1"), (-2.5, "-2.5"), (0.1, "1e-1"),
                                     (123.0, "1.23e2"), (9.9999999999999999, "1e1"), (1e-5, "1e-5"),
                                     (1.5e100, "1.5e100"), (5e-4, "5e-4")])
def test_shortest_forms(v, text):
    assert format_block(np.array([[v, 1.0]])) == f"{text},1\n".encode()


def test_decade_rounding_edge():
    v = 9.99999999999999999e-3          # rounds up to the next decade at 15 digits
    out = format_block(np.array([[v]])).decode().strip()
    assert float(out) == pytest.approx(v, rel=1e-14)
    assert SIG_DIGITS == 15


def test_non_finite_falls_back():
    a = np.array([[np.nan, np.inf, 1.0]])
    assert format_block(a) == _format_slow(a) == b"nan,inf,1.0\n"


def test_parse_channels():
    assert parse_channels("t, x1") == ["t", "x1"]
    with pytest.raises(ValueError, match="warp"):
        parse_channels("t,warp")
