//! A particle's force accumulator: the pair pass adds into it from the tiles of a phase, which
//! write disjoint particles, and the sweep takes it out once every phase is done.

use std::cell::UnsafeCell;

/// F_i while the pairs are added in, zero between passes. Aligned to 16 bytes so that its
/// components are loaded, added and stored as whole vectors (two f64 in d = 2; two and one in
/// d = 3, padded to 32 bytes).
#[derive(Debug)]
#[repr(C, align(16))]
pub struct Slot<const D: usize>(UnsafeCell<[f64; D]>);

// SAFETY: every access goes through the unsafe methods below, whose callers guarantee that no
// other thread touches the slot during the call.
#[allow(unsafe_code)]
unsafe impl<const D: usize> Sync for Slot<D> {}

impl<const D: usize> Default for Slot<D> {
    fn default() -> Self {
        Self(UnsafeCell::new([0.0; D]))
    }
}

#[allow(unsafe_code)]
impl<const D: usize> Slot<D> {
    /// F += q.
    ///
    /// # Safety
    /// No other thread reads or writes this slot during the call.
    #[inline(always)]
    pub unsafe fn add(&self, q: &[f64; D]) {
        // SAFETY: exclusive for the call (the caller's contract).
        let a = unsafe { &mut *self.0.get() };
        for c in 0..D {
            a[c] += q[c];
        }
    }

    /// F −= q.
    ///
    /// # Safety
    /// As [`Self::add`].
    #[inline(always)]
    pub unsafe fn sub(&self, q: &[f64; D]) {
        // SAFETY: exclusive for the call (the caller's contract).
        let a = unsafe { &mut *self.0.get() };
        for c in 0..D {
            a[c] -= q[c];
        }
    }

    /// F, leaving zero.
    ///
    /// # Safety
    /// As [`Self::add`].
    #[inline(always)]
    pub unsafe fn take(&self) -> [f64; D] {
        // SAFETY: exclusive for the call (the caller's contract).
        unsafe { std::mem::replace(&mut *self.0.get(), [0.0; D]) }
    }
}
