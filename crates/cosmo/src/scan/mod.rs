//! Selective scan (Mamba's S6, DESIGN §5, paper eq. 3-4).
//!
//! Shapes: `u`, `delta` are `[batch, T, E]`; `a` is `[E, N]` and holds the actual
//! (negative) A = -exp(A_log); `b`, `c` are `[batch, T, N]`; `d` is `[E]`.
//! Per batch item the state h is `[E, N]`, h_0 = 0, and
//!
//! ```text
//! h_t = exp(delta_t * a) * h_{t-1} + delta_t * b_t * u_t     (per e, n)
//! y_t = sum_n c_t[n] h_t[:, n] + d * u_t
//! ```
//!
//! Padding: the caller sets `delta = 0` and `u = 0` at padded steps. Then
//! exp(0 * a) = 1 and the input term is 0, so the state passes through
//! untouched and later steps (and the final state) are unchanged; the padded
//! step's own output is C . h + 0 and should be ignored by the caller.
//!
//! f32 tensors run the fused kernels ([`ScanBackend`], with a hand-written
//! backward under `Autodiff`): the CPU ones for Flex, and with the `gpu`
//! feature CubeCL ones on the GPU backend (`cube`); other dtypes, and
//! LibTorch's tensors (the `torch` feature), run [`naive`], the tensor-op
//! oracle. burn 0.22's `Tensor<D>` carries its backend at run time, so these
//! functions take plain `Tensor<D>`; the backend bound lives on
//! [`ScanBackend`] (routed by `Dispatch`).
//! The CPU kernels flush values below 1e-30 to zero (decayed states would
//! otherwise hit slow denormals); results differ from exact by < 1e-30.

mod backend;
#[cfg(feature = "gpu")]
mod cube;
pub mod kernels;
pub mod naive;

pub use backend::{ScanBackend, ScanGradKernels};

use burn::backend::Dispatch;
use burn::prelude::*;
use burn::tensor::DType;

/// The fused kernels apply: f32 tensors on a backend with them (all but
/// LibTorch).
fn fusable(device: &Device, ts: &[DType]) -> bool {
    !crate::device::is_torch(device) && ts.iter().all(|&d| d == DType::F32)
}

/// Selective scan: returns y, [batch, T, E]. See the module docs.
pub fn selective_scan(
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
    c: Tensor<3>,
    d: Tensor<1>,
) -> Tensor<3> {
    if !fusable(
        &u.device(),
        &[
            u.dtype(),
            delta.dtype(),
            a.dtype(),
            b.dtype(),
            c.dtype(),
            d.dtype(),
        ],
    ) {
        return naive::selective_scan(u, delta, a, b, c, d);
    }
    Tensor::from_dispatch(Dispatch::fused_selective_scan(
        u.into_dispatch(),
        delta.into_dispatch(),
        a.into_dispatch(),
        b.into_dispatch(),
        c.into_dispatch(),
        d.into_dispatch(),
    ))
}

/// Final state only: h_T, [batch, E, N]. The caller forms the last output
/// as C . h_T + D u_T (CS3 needs nothing else).
pub fn selective_scan_final_state(
    u: Tensor<3>,
    delta: Tensor<3>,
    a: Tensor<2>,
    b: Tensor<3>,
) -> Tensor<3> {
    if !fusable(
        &u.device(),
        &[u.dtype(), delta.dtype(), a.dtype(), b.dtype()],
    ) {
        return naive::selective_scan_final_state(u, delta, a, b);
    }
    Tensor::from_dispatch(Dispatch::fused_selective_scan_final_state(
        u.into_dispatch(),
        delta.into_dispatch(),
        a.into_dispatch(),
        b.into_dispatch(),
    ))
}
