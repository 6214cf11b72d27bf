"""Torch mirrors of the sampling op cases, `src/check/cases/sampling.rs`, in the same order."""

from __future__ import annotations

from fixture_lib import Case

CASES: list[Case] = []
