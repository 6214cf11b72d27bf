"""Torch mirrors of the recurrent layer cases, `src/check/layer_cases/recurrent.rs`, in the same order."""

CASES: list = []
