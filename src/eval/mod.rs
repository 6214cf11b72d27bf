//! Disparity metrics and the evaluation protocol of spec §19.
