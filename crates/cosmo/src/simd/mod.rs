//! What the hand-written CPU kernels (the selective scan, the fused
//! element-wise ops) share: instruction-set dispatch and a vectorisable exp.

pub mod exp;

/// Runs `$body` compiled for the best instruction set available: the body
/// is inlined into a `#[target_feature]` wrapper, with the const `$fma`
/// telling the kernels whether `mul_add` is a native instruction.
macro_rules! dispatch {
    ($fma:ident => $body:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f,avx512dq,avx2,fma")]
            unsafe fn v4<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            #[target_feature(enable = "avx2,fma")]
            unsafe fn v3<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                const $fma: bool = true;
                unsafe { v4(|| $body) }
            } else if std::arch::is_x86_feature_detected!("avx2")
                && std::arch::is_x86_feature_detected!("fma")
            {
                const $fma: bool = true;
                unsafe { v3(|| $body) }
            } else {
                const $fma: bool = false;
                $body
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            const $fma: bool = false;
            $body
        }
    }};
}
pub(crate) use dispatch;
