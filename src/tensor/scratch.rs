//! Per-thread scratch vectors kept between calls.
//!
//! The tile buffers of the convolutions (windows, column tiles, a wave's partial products) are
//! megabytes that every call used to allocate afresh. glibc hands buffers that large back to the
//! operating system when they are freed, so the next call took a page fault for every 4 KiB it
//! wrote (≈ 4500 faults per forward + backward of the conv benchmark's 2-D layer). Here each
//! thread keeps one buffer per [`Slot`] and lends it out again; what a thread holds is the
//! largest buffer it has been asked for, which the callers bound independently of the image.

use std::any::Any;
use std::cell::Cell;

/// What a scratch buffer is for: one buffer per slot and thread, so that the buffers used at
/// the same time by one thread come from different slots.
#[derive(Clone, Copy)]
pub(crate) enum Slot {
    /// The window or column tile of one running convolution tile (on the worker running it).
    Tile = 0,
    /// A wave's output tiles or weight-gradient partials (on the thread that collects them).
    Results = 1,
}

thread_local! {
    /// Per-thread buffers, one per [`Slot`]: a `Vec<T>` for the element type last asked for.
    static SLOTS: [Cell<Option<Box<dyn Any>>>; 2] = Default::default();
}

/// A scratch vector lent by this thread's [`Slot`], returned to it on drop. Its contents are
/// whatever the last user left (zeros where it grew): callers overwrite every element they read.
/// A second `take` of the same slot while this one is out (rayon may run another task on this
/// thread while one waits) gets a fresh vector instead of aliasing this one.
pub(crate) struct ScratchVec<T: 'static> {
    slot: Slot,
    buf: Vec<T>,
}

impl<T: Copy + Default + 'static> ScratchVec<T> {
    /// This thread's buffer for `slot`, with at least `len` elements.
    pub(crate) fn take(slot: Slot, len: usize) -> Self {
        let kept = SLOTS
            .try_with(|slots| slots[slot as usize].take())
            .ok()
            .flatten();
        let mut buf = kept
            .and_then(|any| any.downcast::<Vec<T>>().ok())
            .map_or_else(Vec::new, |vec| *vec);
        if buf.len() < len {
            buf.resize(len, T::default());
        }
        Self { slot, buf }
    }

    /// The first `len` elements (at most the length asked for at [`ScratchVec::take`]).
    pub(crate) fn slice(&mut self, len: usize) -> &mut [T] {
        &mut self.buf[..len]
    }
}

impl<T: 'static> Drop for ScratchVec<T> {
    fn drop(&mut self) {
        let buf: Box<dyn Any> = Box::new(std::mem::take(&mut self.buf));
        // During thread teardown the slots may be gone already; the buffer is then just freed.
        let _ = SLOTS.try_with(|slots| slots[self.slot as usize].set(Some(buf)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_returned_buffer_is_lent_again_and_a_nested_take_gets_its_own() {
        let first_ptr = {
            let mut a = ScratchVec::<f32>::take(Slot::Tile, 1000);
            a.slice(1000).fill(7.0);
            let mut nested = ScratchVec::<f32>::take(Slot::Tile, 10);
            assert_ne!(a.slice(1).as_ptr(), nested.slice(1).as_ptr());
            drop(nested);
            a.slice(1).as_ptr()
        };
        let mut again = ScratchVec::<f32>::take(Slot::Tile, 500);
        assert_eq!(again.slice(1).as_ptr(), first_ptr);
        assert_eq!(
            again.slice(500)[499],
            7.0,
            "contents are left over, not cleared"
        );
        // Another element type in the same slot gets a buffer of its own type.
        drop(again);
        let mut wide = ScratchVec::<f64>::take(Slot::Tile, 4);
        assert_eq!(wide.slice(4), &[0.0; 4]);
    }
}
