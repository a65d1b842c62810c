//! What cosmo's CubeCL kernel modules ([`crate::scan`]'s and
//! [`crate::fused`]'s, the `gpu` feature) share: outputs allocated like an
//! input, and the element type a launch is compiled for.

use burn::tensor::Shape;
use burn_cubecl::ops::numeric::empty_device_contiguous_dtype;
use burn_cubecl::tensor::CubeTensor;
use cubecl::prelude::ElemType;

/// An uninitialised contiguous tensor of `shape` on `like`'s device, of its
/// dtype.
pub(crate) fn empty(like: &CubeTensor, shape: impl Into<Shape>) -> CubeTensor {
    empty_device_contiguous_dtype(
        like.client.clone(),
        like.device.clone(),
        shape.into(),
        like.dtype,
    )
}

/// The element type of `t`, as a launch's `#[define(F)]` argument.
pub(crate) fn elem_type(t: &CubeTensor) -> ElemType {
    burn::backend::cubecl::dtype_to_storage_type(t.dtype)
}
