"""Torch mirrors of the conv op cases, `src/check/cases/conv.rs`, in the same order."""

from __future__ import annotations

from fixture_lib import Case

CASES: list[Case] = []
