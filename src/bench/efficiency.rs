//! Instructions per FMA in a kernel's inner loop as a real GPU compiler counts them: the
//! instruction-efficiency term of `posefm bench --plan`'s bound, which otherwise assumes that
//! a dispatch's multiply-adds are all its instructions.
//!
//! The figures are RADV's for navi31 (RDNA3, wave64), one K step of each conv GEMM tile
//! (conv_gemm.wgsl, and conv_narrow.wgsl's channel loop) with posefm's default shader checks
//! (none). tests/compiler_verdict.rs counts them again on every run and fails when one here is
//! more than 0.05 from what it counts, so they cannot go stale.
//! Kernels not listed are priced at 1 instruction per FMA: not yet measured.

/// (kernel as [`crate::gpu::Kernel::describe`] names it, instructions per FMA of a K step).
pub const NAVI31_K_STEP: [(&str, f64); 8] = [
    ("conv_gemm.wgsl 64x64/16 4x4 HALF=0", 2.23),
    ("conv_gemm.wgsl 64x64/16 4x4 HALF=1", 2.35),
    ("conv_gemm.wgsl 32x128/16 4x4 HALF=0", 2.14),
    ("conv_gemm.wgsl 32x128/16 4x4 HALF=1", 2.20),
    ("conv_gemm.wgsl 16x128/16 2x4 HALF=0", 2.91),
    ("conv_gemm.wgsl 16x128/16 2x4 HALF=1", 2.97),
    ("conv_narrow.wgsl 4x512 4x8 HALF=0", 2.44),
    ("conv_narrow.wgsl 4x512 4x8 HALF=1", 2.44),
];

/// Instructions per FMA of the kernel named `kernel` ([`NAVI31_K_STEP`]), at least 1; 1 where
/// it is not measured.
pub fn instructions_per_fma(kernel: &str) -> f64 {
    NAVI31_K_STEP
        .iter()
        .find(|(name, _)| *name == kernel)
        .map_or(1.0, |(_, ipf)| ipf.max(1.0))
}
