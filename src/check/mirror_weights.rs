//! The weights of the PyTorch-mirror fixtures (`tests/reference/mirror/`, "Fixture weights"):
//! a pure function of each tensor's name and element index, so that the fixtures need not store
//! them. Integer arithmetic only, hence identical in Python and Rust.

use crate::layers::{Entry, Module};
use crate::tensor::{Float, Tensor};

/// CRC-32 (IEEE, reflected, as zlib's `crc32`), bit by bit.
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = !0u32;
    for &b in bytes {
        crc ^= b as u32;
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xEDB8_8320 & mask);
        }
    }
    !crc
}

/// The standard splitmix64 output for state `x` (one step).
pub fn splitmix64(x: u64) -> u64 {
    let mut z = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `u ∈ [0, 1)` of element `j` of the tensor called `name`: `splitmix64((crc32(name) << 32) | j)
/// >> 11`, divided by `2^53`.
pub fn unit(name: &str, j: usize) -> f64 {
    let key = ((crc32(name.as_bytes()) as u64) << 32) | j as u64;
    (splitmix64(key) >> 11) as f64 / (1u64 << 53) as f64
}

/// The value of every element of a tensor `name` of `shape`: the range rule of
/// `layer_lib.redraw` (2+ axes: `(2u − 1)/√(numel/shape[0])`; a 1-axis `…weight` or
/// `…running_var`: `0.5 + u`; else `u − 0.5`), `classifier.weight` ×30, in f64, rounded once to
/// f32 (the mirror runs in f32; an f64 model gets the f32 values widened).
pub fn mirror_tensor<T: Float>(name: &str, shape: &[usize]) -> Tensor<T> {
    let numel: usize = shape.iter().product();
    let scale = if name == "classifier.weight" {
        30.0
    } else {
        1.0
    };
    let value = |u: f64| -> f64 {
        if shape.len() >= 2 {
            let fan = (numel / shape[0].max(1)).max(1) as f64;
            (2.0 * u - 1.0) / fan.sqrt() * scale
        } else if name.ends_with("weight") || name.ends_with("running_var") {
            0.5 + u
        } else {
            u - 0.5
        }
    };
    let data = (0..numel)
        .map(|j| T::from_f64_lossy(value(unit(name, j)) as f32 as f64))
        .collect();
    Tensor::new(shape, data)
}

/// Sets every parameter and buffer of `module` to its mirror-fixture value.
pub fn fill_mirror_weights<T: Float>(module: &dyn Module<T>) {
    module.visit(&mut |entry| match entry {
        Entry::Param(p) => {
            let value = mirror_tensor(p.name(), p.value().shape());
            p.set_value(value)
        }
        Entry::Buffer(b) => {
            let value = mirror_tensor(b.name(), b.value().shape());
            b.set_value(value)
        }
        Entry::Mode(_) | Entry::Alias(..) => {}
    });
}
