//! The fused ops as a burn backend extension: CPU kernels for Flex (CubeCL
//! kernels for the GPU backend are in `super::cube`), and hand-written
//! backward passes registered for `Autodiff` of either (the inference
//! linear has none: under autodiff it is burn's).

use super::{kernels, linear};
use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff, NodeId,
};
use burn::backend::ops::ModuleOps;
use burn::backend::{backend_extension, tensor::FloatTensor, Flex, TensorMetadata};
use burn::tensor::{DType, Shape, TensorData};
use burn_flex::FlexTensor;

/// Backends with fused LayerNorm, GELU, SiLU, softplus and masked softmax.
/// Implemented for `Flex`, for CubeCL's backend with the `gpu` feature, and
/// for `Autodiff` of either; reach them through the functions of [`super`],
/// which fall back to composed ops where these do not apply.
#[backend_extension(Autodiff, Flex, Cube: cfg(feature = "gpu"))]
pub trait FusedBackend: burn::backend::Backend {
    /// LayerNorm over the last dim; gamma, beta are `[d]`.
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self>;

    /// Exact (erf) GELU.
    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self>;

    /// SiLU, x sigmoid(x).
    fn fused_silu(x: FloatTensor<Self>) -> FloatTensor<Self>;

    /// burn's softplus: ln(1 + exp(beta x)) / beta, x above beta x > 20.
    fn fused_softplus(x: FloatTensor<Self>, beta: f64) -> FloatTensor<Self>;

    /// softmax(x * scale + mask) over the last dim; `mask` has x's rank and
    /// last dim, other dims equal to x's or 1 (broadcast).
    fn fused_masked_softmax(
        x: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        scale: f64,
    ) -> FloatTensor<Self>;

    /// x `[.., k]` @ weight `[k, n]` + bias `[n]`. Flex runs the unpacked
    /// product of [`mod@super::linear`] where that pays; otherwise, and under autodiff, it
    /// is burn's own `linear`.
    fn fused_linear(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// Backward kernels, needed on the inner backend of `Autodiff`.
pub trait FusedGradKernels: burn::backend::Backend {
    /// (dx, dgamma, dbeta) given dL/dy.
    fn fused_layer_norm_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        gy: FloatTensor<Self>,
        epsilon: f64,
    ) -> [FloatTensor<Self>; 3];

    fn fused_gelu_backward(x: FloatTensor<Self>, gy: FloatTensor<Self>) -> FloatTensor<Self>;

    fn fused_silu_backward(x: FloatTensor<Self>, gy: FloatTensor<Self>) -> FloatTensor<Self>;

    fn fused_softplus_backward(
        x: FloatTensor<Self>,
        gy: FloatTensor<Self>,
        beta: f64,
    ) -> FloatTensor<Self>;

    /// scale * dL/dz for z = x scale + mask, given the output y and dL/dy.
    fn fused_masked_softmax_backward(
        y: FloatTensor<Self>,
        gy: FloatTensor<Self>,
        scale: f64,
    ) -> FloatTensor<Self>;
}

/// A contiguous f32 copy only when the tensor is not one already.
fn dense(t: FlexTensor) -> FlexTensor {
    assert_eq!(t.dtype(), DType::F32, "fused kernels take f32 tensors");
    if t.as_slice::<f32>().is_some() {
        t
    } else {
        t.to_contiguous()
    }
}

fn slice(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().expect("dense tensor")
}

fn flex(v: Vec<f32>, shape: Shape) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(v, shape))
}

fn last_dim(t: &FlexTensor) -> usize {
    let s = t.shape();
    assert!(s.num_dims() >= 1, "fused kernels need rank >= 1");
    s[s.num_dims() - 1]
}

/// Start of each row's mask row: the mask's strides on x's outer dims, 0
/// where the mask broadcasts.
fn mask_rows(x: &Shape, mask: &FlexTensor) -> Vec<usize> {
    let rank = x.num_dims();
    let l = mask.layout();
    let (ms, st) = (l.shape(), l.strides());
    assert_eq!(ms.num_dims(), rank, "mask must have x's rank");
    assert_eq!(ms[rank - 1], x[rank - 1], "mask must have x's last dim");
    let strides: Vec<usize> = (0..rank - 1)
        .map(|i| {
            assert!(
                ms[i] == x[i] || ms[i] == 1,
                "mask dim {i} must be 1 or match x"
            );
            if ms[i] == 1 {
                0
            } else {
                assert!(st[i] >= 0, "negative mask stride");
                st[i] as usize
            }
        })
        .collect();
    let rows: usize = (0..rank - 1).map(|i| x[i]).product();
    let mut out = Vec::with_capacity(rows);
    let mut idx = vec![0usize; rank.saturating_sub(1)];
    let mut off = l.start_offset();
    for _ in 0..rows {
        out.push(off);
        // odometer over x's outer dims, updating the offset incrementally
        for i in (0..rank - 1).rev() {
            idx[i] += 1;
            off += strides[i];
            if idx[i] < x[i] {
                break;
            }
            off -= strides[i] * idx[i];
            idx[i] = 0;
        }
    }
    out
}

impl FusedBackend for Flex {
    fn fused_layer_norm(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        eps: f64,
    ) -> FlexTensor {
        let (x, g, b) = (dense(x), dense(gamma), dense(beta));
        assert_eq!(last_dim(&x), slice(&g).len(), "gamma must be [d]");
        let y = kernels::layer_norm(slice(&x), slice(&g), slice(&b), eps as f32);
        flex(y, x.shape())
    }

    fn fused_gelu(x: FlexTensor) -> FlexTensor {
        let x = dense(x);
        flex(kernels::gelu(slice(&x)), x.shape())
    }

    fn fused_silu(x: FlexTensor) -> FlexTensor {
        let x = dense(x);
        flex(kernels::silu(slice(&x)), x.shape())
    }

    fn fused_softplus(x: FlexTensor, beta: f64) -> FlexTensor {
        let x = dense(x);
        flex(kernels::softplus(slice(&x), beta as f32), x.shape())
    }

    fn fused_masked_softmax(x: FlexTensor, mask: FlexTensor, scale: f64) -> FlexTensor {
        let x = dense(x);
        assert_eq!(mask.dtype(), DType::F32, "fused kernels take f32 tensors");
        // Broadcast (stride-0) outer dims are read in place; anything else
        // odd is copied.
        let st = mask.layout().strides();
        let odd = st.iter().any(|&s| s < 0)
            || (st.last().is_some_and(|&s| s != 1) && last_dim(&mask) > 1);
        let mask = if odd { mask.to_contiguous() } else { mask };
        let shape = x.shape();
        let rows = mask_rows(&shape, &mask);
        let n = last_dim(&x);
        let y = kernels::masked_softmax(slice(&x), n, mask.storage::<f32>(), &rows, scale as f32);
        flex(y, shape)
    }

    fn fused_linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor) -> FlexTensor {
        let (k, ws) = (last_dim(&x), weight.shape());
        assert!(
            ws.num_dims() == 2 && ws[0] == k,
            "linear: weight must be [{k}, n]"
        );
        let n = ws[1];
        let rows = x.shape().num_elements() / k.max(1);
        // Decided before any dense copy: burn's product reads strides itself.
        if !linear::unpacked_pays(rows, n) {
            return <Flex as ModuleOps<Flex>>::linear(x, weight, Some(bias));
        }
        let (x, w, b) = (dense(x), dense(weight), dense(bias));
        let y = linear::linear_rows(slice(&x), rows, slice(&w), k, n, slice(&b));
        let mut dims = x.shape().to_vec();
        *dims.last_mut().expect("rank >= 1") = n;
        flex(y, Shape::from(dims))
    }
}

impl FusedGradKernels for Flex {
    fn fused_layer_norm_backward(
        x: FlexTensor,
        gamma: FlexTensor,
        gy: FlexTensor,
        eps: f64,
    ) -> [FlexTensor; 3] {
        let (x, g, gy) = (dense(x), dense(gamma), dense(gy));
        let (dx, dg, db) =
            kernels::layer_norm_backward(slice(&x), slice(&g), slice(&gy), eps as f32);
        let d = g.shape();
        [flex(dx, x.shape()), flex(dg, d.clone()), flex(db, d)]
    }

    fn fused_gelu_backward(x: FlexTensor, gy: FlexTensor) -> FlexTensor {
        let (x, gy) = (dense(x), dense(gy));
        flex(kernels::gelu_backward(slice(&x), slice(&gy)), x.shape())
    }

    fn fused_silu_backward(x: FlexTensor, gy: FlexTensor) -> FlexTensor {
        let (x, gy) = (dense(x), dense(gy));
        flex(kernels::silu_backward(slice(&x), slice(&gy)), x.shape())
    }

    fn fused_softplus_backward(x: FlexTensor, gy: FlexTensor, beta: f64) -> FlexTensor {
        let (x, gy) = (dense(x), dense(gy));
        flex(
            kernels::softplus_backward(slice(&x), slice(&gy), beta as f32),
            x.shape(),
        )
    }

    fn fused_masked_softmax_backward(y: FlexTensor, gy: FlexTensor, scale: f64) -> FlexTensor {
        let (y, gy) = (dense(y), dense(gy));
        let n = last_dim(&y);
        let dz = kernels::masked_softmax_backward(slice(&y), slice(&gy), n, scale as f32);
        flex(dz, y.shape())
    }
}

#[derive(Debug)]
struct LayerNormBackward;

impl<B: FusedBackend + FusedGradKernels> Backward<B, 3> for LayerNormBackward {
    /// (x, gamma) checkpoints and epsilon; the row statistics are recomputed.
    type State = (NodeId, NodeId, f64);

    fn backward(
        self,
        ops: Ops<Self::State, 3>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let (x, g, eps) = ops.state;
        let x = checkpointer.retrieve_node_output::<FloatTensor<B>>(x);
        let g = checkpointer.retrieve_node_output::<FloatTensor<B>>(g);
        let out = B::fused_layer_norm_backward(x, g, grad, eps);
        for (parent, g) in ops.parents.into_iter().zip(out) {
            if let Some(node) = parent {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

/// The element-wise activations whose backward needs only their input x.
#[derive(Clone, Copy, Debug)]
enum Act {
    Gelu,
    Silu,
    Softplus(f64),
}

impl Act {
    fn forward<B: FusedBackend>(self, x: FloatTensor<B>) -> FloatTensor<B> {
        match self {
            Act::Gelu => B::fused_gelu(x),
            Act::Silu => B::fused_silu(x),
            Act::Softplus(beta) => B::fused_softplus(x, beta),
        }
    }

    fn backward<B: FusedGradKernels>(
        self,
        x: FloatTensor<B>,
        gy: FloatTensor<B>,
    ) -> FloatTensor<B> {
        match self {
            Act::Gelu => B::fused_gelu_backward(x, gy),
            Act::Silu => B::fused_silu_backward(x, gy),
            Act::Softplus(beta) => B::fused_softplus_backward(x, gy, beta),
        }
    }
}

#[derive(Debug)]
struct ActBackward;

impl<B: FusedBackend + FusedGradKernels> Backward<B, 1> for ActBackward {
    type State = (NodeId, Act);

    fn backward(
        self,
        ops: Ops<Self::State, 1>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let (x, act) = ops.state;
        let x = checkpointer.retrieve_node_output::<FloatTensor<B>>(x);
        let [parent] = ops.parents;
        if let Some(node) = parent {
            grads.register::<B>(node.id, act.backward::<B>(x, grad));
        }
    }
}

/// A fused activation under autodiff: its input is checkpointed for the backward.
fn act<B: FusedBackend + FusedGradKernels, C: CheckpointStrategy>(
    x: FloatTensor<Autodiff<B, C>>,
    act: Act,
) -> FloatTensor<Autodiff<B, C>> {
    match ActBackward
        .prepare::<C>([x.node()])
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(mut prep) => {
            let state = (prep.checkpoint(&x), act);
            prep.finish(state, act.forward::<B>(x.into_primitive()))
        }
        OpsKind::UnTracked(prep) => prep.finish(act.forward::<B>(x.into_primitive())),
    }
}

#[derive(Debug)]
struct SoftmaxBackward;

impl<B: FusedBackend + FusedGradKernels> Backward<B, 2> for SoftmaxBackward {
    /// The output y (softmax's backward needs only it), scale, mask shape.
    type State = (FloatTensor<B>, f64, Shape);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let grad = grads.consume::<B>(&ops.node);
        let (y, scale, mask_shape) = ops.state;
        let [px, pm] = ops.parents;
        let Some(pm) = pm else {
            if let Some(px) = px {
                let dx = B::fused_masked_softmax_backward(y, grad, scale);
                grads.register::<B>(px.id, dx);
            }
            return;
        };
        // A tracked additive term (e.g. a learned attention bias): dL/dz
        // summed over the dims it broadcasts along.
        let dz = B::fused_masked_softmax_backward(y, grad, 1.0);
        if let Some(px) = px {
            grads.register::<B>(px.id, B::float_mul_scalar(dz.clone(), scale.into()));
        }
        let full = dz.shape();
        let mut dm = dz;
        for i in 0..full.num_dims() {
            if mask_shape[i] == 1 && full[i] != 1 {
                dm = B::float_sum_dim(dm, i);
            }
        }
        grads.register::<B>(pm.id, dm);
    }
}

impl<B: FusedBackend + FusedGradKernels, C: CheckpointStrategy> FusedBackend for Autodiff<B, C> {
    fn fused_layer_norm(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self> {
        let nodes = [x.node(), gamma.node(), beta.node()];
        match LayerNormBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let state = (prep.checkpoint(&x), prep.checkpoint(&gamma), epsilon);
                let y = B::fused_layer_norm(
                    x.into_primitive(),
                    gamma.into_primitive(),
                    beta.into_primitive(),
                    epsilon,
                );
                prep.finish(state, y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_layer_norm(
                x.into_primitive(),
                gamma.into_primitive(),
                beta.into_primitive(),
                epsilon,
            )),
        }
    }

    fn fused_gelu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        act::<B, C>(x, Act::Gelu)
    }

    fn fused_silu(x: FloatTensor<Self>) -> FloatTensor<Self> {
        act::<B, C>(x, Act::Silu)
    }

    fn fused_softplus(x: FloatTensor<Self>, beta: f64) -> FloatTensor<Self> {
        act::<B, C>(x, Act::Softplus(beta))
    }

    fn fused_masked_softmax(
        x: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        scale: f64,
    ) -> FloatTensor<Self> {
        let mask_shape = mask.shape();
        match SoftmaxBackward
            .prepare::<C>([x.node(), mask.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => {
                let y = B::fused_masked_softmax(x.into_primitive(), mask.into_primitive(), scale);
                prep.finish((y.clone(), scale, mask_shape), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::fused_masked_softmax(
                x.into_primitive(),
                mask.into_primitive(),
                scale,
            )),
        }
    }

    fn fused_linear(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        // Training keeps burn's linear: its backward, and at training's row
        // counts the weight copy is spread over hundreds of rows.
        <Self as ModuleOps<Self>>::linear(x, weight, Some(bias))
    }
}
