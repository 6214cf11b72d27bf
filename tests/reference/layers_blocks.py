"""Torch mirrors of the blocks layer cases, `src/check/layer_cases/blocks.rs`, in the same order."""

CASES: list = []
