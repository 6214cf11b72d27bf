//! Kernels of the conv ops (issue 3).
