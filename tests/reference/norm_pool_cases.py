"""Torch mirrors of the norm_pool op cases, `src/check/cases/norm_pool.rs`, in the same order."""

from __future__ import annotations

from fixture_lib import Case

CASES: list[Case] = []
