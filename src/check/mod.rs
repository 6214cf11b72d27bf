//! Verification: the op-case and layer-case registries, finite-difference gradient checks in `f64`, and comparison
//! with PyTorch fixtures. Shared by the test suite and `dmio selfcheck`.

pub mod cases;
pub mod fixtures;
pub mod gradcheck;
pub mod layer_cases;
pub mod layer_check;
pub mod mirror_weights;
pub mod report;

/// The fixture directory of this source tree (`tests/fixtures`).
pub fn default_fixture_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests")
        .join("fixtures")
}
