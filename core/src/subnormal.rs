//! Flushing subnormal floats to zero while the learner updates.
//!
//! When an iteration's rewards are all zero (PPO on a sparse reward that never pays, as on
//! Humanoid), the value errors, gradients and Adam's second moments shrink geometrically
//! into the subnormal range, where x86 arithmetic is about a hundred times slower: a
//! Humanoid update went from 2 s to 70 s after 2.8M steps. Flushing them to zero is what
//! PyTorch's `set_flush_denormal` does; numbers in the normal range are unchanged.
//!
//! The mode is per thread and held by a guard, so actors and the simulator (which step
//! outside it) keep the default IEEE behaviour the conformance trajectories were made with;
//! the learner's own threads, which run nothing else, flush for their whole life.

/// While alive, the current thread flushes subnormal results to zero and reads subnormal
/// inputs as zero (x86-64's MXCSR FTZ and DAZ bits). On dropping, the previous mode returns.
/// Elsewhere than x86-64 it changes nothing.
#[must_use = "the mode lasts only as long as the guard"]
pub struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

#[cfg(target_arch = "x86_64")]
mod mxcsr {
    /// Flush-to-zero (results) and denormals-are-zero (inputs).
    pub const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

    // Not inlined, so the compiler cannot move floating-point work across the mode change.
    #[inline(never)]
    pub fn get() -> u32 {
        let mut csr = 0u32;
        // SAFETY: stmxcsr stores the 4-byte control register into a valid local.
        unsafe {
            std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack, preserves_flags));
        }
        csr
    }

    #[inline(never)]
    pub fn set(csr: u32) {
        // SAFETY: ldmxcsr loads the control register from a valid local; the values written
        // are the saved register or it with FTZ and DAZ set, both valid modes.
        unsafe {
            std::arch::asm!(
                "ldmxcsr [{}]",
                in(reg) &csr,
                options(nostack, readonly, preserves_flags)
            );
        }
    }
}

impl FlushSubnormals {
    pub fn new() -> FlushSubnormals {
        #[cfg(target_arch = "x86_64")]
        {
            let saved = mxcsr::get();
            mxcsr::set(saved | mxcsr::FTZ_DAZ);
            FlushSubnormals { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushSubnormals {}
    }
}

/// The current thread flushes subnormals for the rest of its life: for threads that run
/// nothing but learner updates (the learner's pool, [`crate::threads::Threads`]), where a
/// guard would have to outlive every job the thread is handed.
pub fn flush_for_this_threads_life() {
    std::mem::forget(FlushSubnormals::new());
}

impl Default for FlushSubnormals {
    fn default() -> Self {
        FlushSubnormals::new()
    }
}

impl Drop for FlushSubnormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        mxcsr::set(self.saved);
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;
    use std::hint::black_box;

    fn product(a: f32, b: f32) -> f32 {
        black_box(a) * black_box(b)
    }

    #[test]
    fn subnormals_are_zero_only_while_the_guard_lives() {
        // Powers of two, so every product is exact: 2^-130 is below f32's least normal 2^-126.
        let (a, b) = (2f32.powi(-70), 2f32.powi(-60));
        let smallest = f32::from_bits(1);
        assert_eq!(product(a, b), 2f32.powi(-130), "a subnormal by default");
        assert_eq!(product(smallest, 2.0), f32::from_bits(2));
        {
            let _flush = FlushSubnormals::new();
            assert_eq!(product(a, b), 0.0, "a subnormal result is flushed");
            assert_eq!(
                product(smallest, 2.0),
                0.0,
                "a subnormal input reads as zero"
            );
            assert_eq!(
                product(b, b),
                2f32.powi(-120),
                "normal numbers are unchanged"
            );
        }
        assert_eq!(product(a, b), 2f32.powi(-130), "the previous mode is back");
        assert_eq!(product(smallest, 2.0), f32::from_bits(2));
    }
}
