//! Plain n-dimensional arrays over `f32`/`f64` and the kernels that do the arithmetic.
//!
//! A [`Tensor`] is always contiguous and row-major: a shape and a flat `Vec` of its elements.
//! Views (transpose, slices, broadcasts) are materialised by the strided copy in [`layout`], which
//! keeps every kernel simple and every result's memory layout obvious. Nothing here knows about
//! gradients; the ops in `autograd` call these kernels for both passes.

pub mod conv;
mod float;
pub mod gemm;
pub mod io;
pub mod layout;
pub mod norm_pool;
pub mod parallel;
pub mod random;
pub mod reduce;
pub mod sampling;
mod scratch;
pub mod shape;
pub mod zip;

pub use float::{lit, Float};

use std::fmt;

/// An n-dimensional, contiguous, row-major array.
#[derive(Clone, PartialEq)]
pub struct Tensor<T> {
    shape: Vec<usize>,
    data: Vec<T>,
}

/// A problem with data that came from outside the program (a file, a buffer, an argument).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorError(pub String);

impl fmt::Display for TensorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for TensorError {}

impl<T: Float> Tensor<T> {
    /// A tensor from a shape and row-major data. Panics if the lengths disagree (a programming
    /// error); use [`Tensor::try_new`] for data from outside the program.
    pub fn new(shape: &[usize], data: Vec<T>) -> Self {
        Self::try_new(shape, data).unwrap_or_else(|e| panic!("Tensor::new: {e}"))
    }

    /// A tensor from a shape and row-major data, or an error if `data` has the wrong length.
    pub fn try_new(shape: &[usize], data: Vec<T>) -> Result<Self, TensorError> {
        let expected = shape::numel(shape);
        if data.len() != expected {
            return Err(TensorError(format!(
                "shape {shape:?} needs {expected} elements but {} were given",
                data.len()
            )));
        }
        Ok(Self {
            shape: shape.to_vec(),
            data,
        })
    }

    /// A tensor of the given shape with every element equal to `value`.
    pub fn full(shape: &[usize], value: T) -> Self {
        Self {
            shape: shape.to_vec(),
            data: vec![value; shape::numel(shape)],
        }
    }

    /// All zeros.
    pub fn zeros(shape: &[usize]) -> Self {
        Self::full(shape, T::zero())
    }

    /// All ones.
    pub fn ones(shape: &[usize]) -> Self {
        Self::full(shape, T::one())
    }

    /// A 0-dimensional tensor holding one value.
    pub fn scalar(value: T) -> Self {
        Self {
            shape: Vec::new(),
            data: vec![value],
        }
    }

    /// A tensor whose element at flat index `i` is `f(i)`.
    pub fn from_fn(shape: &[usize], f: impl Fn(usize) -> T + Sync) -> Self {
        let mut data = vec![T::zero(); shape::numel(shape)];
        parallel::fill_indexed(&mut data, f);
        Self {
            shape: shape.to_vec(),
            data,
        }
    }

    /// The dimensions.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Number of dimensions.
    pub fn ndim(&self) -> usize {
        self.shape.len()
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True if the tensor has no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The elements in row-major order.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// The elements in row-major order, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Gives up the tensor and returns its elements.
    pub fn into_data(self) -> Vec<T> {
        self.data
    }

    /// The single value of a one-element tensor; panics otherwise.
    pub fn item(&self) -> T {
        assert_eq!(
            self.len(),
            1,
            "item: tensor of shape {:?} has {} elements",
            self.shape,
            self.len()
        );
        self.data[0]
    }

    /// The same elements under a new shape with the same element count.
    pub fn reshaped(self, shape: &[usize]) -> Self {
        if shape::numel(shape) != self.len() {
            panic!("reshape: cannot view shape {:?} as {shape:?}", self.shape);
        }
        Self {
            shape: shape.to_vec(),
            data: self.data,
        }
    }

    /// Applies `f` to every element.
    pub fn map(&self, f: impl Fn(T) -> T + Sync) -> Self {
        let src = &self.data;
        Self::from_fn(&self.shape, |i| f(src[i]))
    }

    /// Combines two tensors of exactly the same shape elementwise.
    pub fn zip_same(&self, other: &Self, op: &str, f: impl Fn(T, T) -> T + Sync) -> Self {
        if self.shape != other.shape {
            panic!("{op}: shapes {:?} and {:?} differ", self.shape, other.shape);
        }
        let (a, b) = (&self.data, &other.data);
        Self::from_fn(&self.shape, |i| f(a[i], b[i]))
    }

    /// Adds `other` (same shape) into `self`.
    pub fn add_assign(&mut self, other: &Self) {
        if self.shape != other.shape {
            panic!(
                "add_assign: shapes {:?} and {:?} differ",
                self.shape, other.shape
            );
        }
        self.data
            .iter_mut()
            .zip(&other.data)
            .for_each(|(a, &b)| *a += b);
    }

    /// Converts every element to another float type.
    pub fn cast<U: Float>(&self) -> Tensor<U> {
        Tensor {
            shape: self.shape.clone(),
            data: self
                .data
                .iter()
                .map(|&v| U::from_f64_lossy(v.to_f64_exact()))
                .collect(),
        }
    }

    /// The largest absolute value (0 for an empty tensor).
    pub fn max_abs(&self) -> T {
        self.data.iter().fold(T::zero(), |m, v| m.max(v.abs()))
    }

    /// Copies into an `ndarray` array of the same shape.
    pub fn to_ndarray(&self) -> ndarray::ArrayD<T> {
        ndarray::ArrayD::from_shape_vec(self.shape.clone(), self.data.clone())
            .expect("shape and data length agree")
    }

    /// Copies from an `ndarray` array of any layout.
    pub fn from_ndarray(array: &ndarray::ArrayD<T>) -> Self {
        Self {
            shape: array.shape().to_vec(),
            data: array.iter().copied().collect(),
        }
    }
}

impl<T: Float> fmt::Debug for Tensor<T> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        const SHOWN: usize = 8;
        let head: Vec<_> = self.data.iter().take(SHOWN).collect();
        let more = if self.len() > SHOWN { ", …" } else { "" };
        write!(f, "Tensor<{}>{:?} {head:?}{more}", T::NAME, self.shape)
    }
}
