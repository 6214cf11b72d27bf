//! The DMIO network of the paper (issue 5).
