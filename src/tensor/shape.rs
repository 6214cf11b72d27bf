//! Shape arithmetic: element counts, row-major strides, broadcasting and axis normalisation.

/// Number of elements of a tensor with this shape (1 for a scalar).
pub fn numel(shape: &[usize]) -> usize {
    shape.iter().product()
}

/// Row-major (C-order) strides of a contiguous tensor, in elements.
pub fn strides(shape: &[usize]) -> Vec<usize> {
    let mut strides = vec![1; shape.len()];
    for axis in (0..shape.len().saturating_sub(1)).rev() {
        strides[axis] = strides[axis + 1] * shape[axis + 1];
    }
    strides
}

/// The NumPy/PyTorch broadcast of two shapes: align on the right, a dimension of 1 stretches.
/// Panics with the op's name and both shapes if they are incompatible.
pub fn broadcast_shapes(op: &str, a: &[usize], b: &[usize]) -> Vec<usize> {
    let ndim = a.len().max(b.len());
    (0..ndim)
        .map(|i| {
            let da = dim_from_right(a, ndim - 1 - i);
            let db = dim_from_right(b, ndim - 1 - i);
            match (da, db) {
                (x, y) if x == y => x,
                (1, y) => y,
                (x, 1) => x,
                _ => panic!("{op}: shapes {a:?} and {b:?} cannot be broadcast together"),
            }
        })
        .collect()
}

/// Dimension `k` counted from the right (0 = last), or 1 where the shape is too short.
fn dim_from_right(shape: &[usize], k: usize) -> usize {
    if k < shape.len() {
        shape[shape.len() - 1 - k]
    } else {
        1
    }
}

/// Strides with which a tensor of shape `from` is read when broadcast to shape `to`:
/// broadcast (stretched or missing) dimensions get stride 0.
pub fn broadcast_strides(from: &[usize], to: &[usize]) -> Vec<usize> {
    let own = strides(from);
    let offset = to.len() - from.len();
    (0..to.len())
        .map(|i| {
            if i < offset || from[i - offset] == 1 {
                0
            } else {
                own[i - offset]
            }
        })
        .collect()
}

/// Turns a possibly negative axis (`-1` = last) into an index, panicking with the op's name if it
/// is out of range.
pub fn normalize_axis(op: &str, axis: isize, ndim: usize) -> usize {
    let resolved = if axis < 0 { axis + ndim as isize } else { axis };
    if resolved < 0 || resolved >= ndim as isize {
        panic!("{op}: axis {axis} is out of range for a tensor of {ndim} dimensions");
    }
    resolved as usize
}

/// Normalises a list of axes, sorted and without duplicates (panics on a repeated axis).
pub fn normalize_axes(op: &str, axes: &[isize], ndim: usize) -> Vec<usize> {
    let mut out: Vec<usize> = axes.iter().map(|&a| normalize_axis(op, a, ndim)).collect();
    out.sort_unstable();
    if out.windows(2).any(|w| w[0] == w[1]) {
        panic!("{op}: axis list {axes:?} repeats an axis");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strides_are_row_major() {
        assert_eq!(strides(&[2, 3, 4]), vec![12, 4, 1]);
        assert_eq!(strides(&[]), Vec::<usize>::new());
    }

    #[test]
    fn broadcast_aligns_on_the_right() {
        assert_eq!(broadcast_shapes("t", &[2, 1, 4], &[3, 1]), vec![2, 3, 4]);
        assert_eq!(broadcast_shapes("t", &[], &[5]), vec![5]);
        assert_eq!(broadcast_strides(&[3, 1], &[2, 3, 4]), vec![0, 1, 0]);
    }

    #[test]
    #[should_panic(expected = "add: shapes [2, 3] and [4] cannot be broadcast")]
    fn broadcast_mismatch_names_op_and_shapes() {
        broadcast_shapes("add", &[2, 3], &[4]);
    }

    #[test]
    fn negative_axes_count_from_the_end() {
        assert_eq!(normalize_axis("t", -1, 3), 2);
        assert_eq!(normalize_axes("t", &[-1, 0], 3), vec![0, 2]);
    }
}
