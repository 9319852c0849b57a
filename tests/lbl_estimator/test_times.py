"""Times in messages as people read them."""

from __future__ import annotations

import pytest

from lbl_estimator.times import time_text


@pytest.mark.parametrize(
    ("time_s", "text"),
    [
        (1279218804.5, "2010-07-15 18:33:24.5 UTC"),
        (1279218804.96, "2010-07-15 18:33:25.0 UTC"),  # rounded to 0.1 s, carried
        (12.34, "t = 12.3 s"),  # a record's own time (the Section 5 scenario starts at 0)
        (float("nan"), "t = nan"),
        (1e300, "t = 1e+300 s"),  # no date (the robustness tests feed such times)
        (-2e9, "t = -2e+09 s"),
    ],
)
def test_time_text(time_s: float, text: str) -> None:
    assert time_text(time_s) == text
