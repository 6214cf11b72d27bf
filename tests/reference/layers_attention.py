"""Torch mirrors of the attention layer cases, `src/check/layer_cases/attention.rs`, in the same order."""

CASES: list = []
