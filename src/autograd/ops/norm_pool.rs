//! The norm_pool ops (issue 3).
