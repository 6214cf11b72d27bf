//! Kernels of the sampling ops (issue 3).
