//! Verification: the op-case registry, finite-difference gradient checks in `f64`, and comparison
//! with PyTorch fixtures. Shared by the test suite and `dmio selfcheck`.

pub mod cases;
