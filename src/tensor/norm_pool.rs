//! Kernels of the norm_pool ops (issue 3).
