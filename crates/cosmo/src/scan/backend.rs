//! The scan as a burn backend extension: fused CPU kernels for Flex (CubeCL
//! kernels for the GPU backend are in `super::cube`), and a hand-written
//! backward registered for `Autodiff` of either.

use super::kernels::{self, ScanInputs, Seq, Upstream};
use burn::backend::autodiff::{
    checkpoint::{base::Checkpointer, strategy::CheckpointStrategy},
    grads::Gradients,
    ops::{Backward, Ops, OpsKind},
    Autodiff, NodeId,
};
use burn::backend::{backend_extension, tensor::FloatTensor, Flex, TensorMetadata};
use burn::tensor::{DType, TensorData};
use burn_flex::FlexTensor;

/// Backends with a fused selective scan. Implemented for `Flex`, for
/// CubeCL's backend with the `gpu` feature (`super::cube`), and for
/// `Autodiff` of either; reach it through [`super::selective_scan`] and
/// [`super::selective_scan_final_state`], which take care of dispatch.
#[backend_extension(Autodiff, Flex, Cube: cfg(feature = "gpu"))]
pub trait ScanBackend: burn::backend::Backend {
    /// y = scan(u, delta, a, b, c) + d u, shapes as in the module docs.
    fn fused_selective_scan(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
    ) -> FloatTensor<Self>;

    /// h_T, [batch, E, N].
    fn fused_selective_scan_final_state(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
    ) -> FloatTensor<Self>;
}

/// Backward kernels, needed on the inner backend of `Autodiff`.
pub trait ScanGradKernels: burn::backend::Backend {
    /// Gradients w.r.t. (u, delta, a, b, c, d) given dL/dy.
    fn fused_selective_scan_backward(
        inputs: [FloatTensor<Self>; 6],
        gy: FloatTensor<Self>,
    ) -> [FloatTensor<Self>; 6];

    /// Gradients w.r.t. (u, delta, a, b) given dL/dh_T.
    fn fused_selective_scan_final_state_backward(
        inputs: [FloatTensor<Self>; 4],
        gh: FloatTensor<Self>,
    ) -> [FloatTensor<Self>; 4];
}

/// f32, and unit stride on the last dim with non-negative outer strides
/// (copied only when not).
fn usable(t: FlexTensor) -> FlexTensor {
    assert_eq!(t.dtype(), DType::F32, "fused scan kernels take f32 tensors");
    let l = t.layout();
    let dims = l.shape().to_vec();
    let ok = l
        .strides()
        .iter()
        .zip(&dims)
        .enumerate()
        .all(|(i, (&s, &n))| {
            if i + 1 == dims.len() {
                s == 1 || n <= 1
            } else {
                s >= 0
            }
        });
    if ok {
        t
    } else {
        t.to_contiguous()
    }
}

fn seq(t: &FlexTensor) -> Seq<'_> {
    let l = t.layout();
    let st = l.strides();
    Seq {
        data: t.storage::<f32>(),
        offset: l.start_offset(),
        batch_stride: st[0] as usize,
        t_stride: st[1] as usize,
    }
}

/// Small tensors (a, d, dL/dh_T) as one contiguous slice.
fn dense(t: &FlexTensor) -> FlexTensor {
    assert_eq!(t.dtype(), DType::F32, "fused scan kernels take f32 tensors");
    if t.as_slice::<f32>().is_some() {
        t.clone()
    } else {
        t.to_contiguous()
    }
}

fn flex(v: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(v, shape))
}

fn dims3(t: &FlexTensor) -> [usize; 3] {
    let s = t.shape();
    assert_eq!(s.num_dims(), 3, "expected a rank-3 tensor");
    [s[0], s[1], s[2]]
}

fn inputs<'a>(
    u: &'a FlexTensor,
    delta: &'a FlexTensor,
    a: &'a [f32],
    b: &'a FlexTensor,
) -> ScanInputs<'a> {
    let [batch, steps, channels] = dims3(u);
    assert_eq!(dims3(delta), [batch, steps, channels], "delta must match u");
    let state = a.len() / channels.max(1);
    assert_eq!(a.len(), channels * state, "a must be [E, N]");
    assert_eq!(dims3(b), [batch, steps, state], "b must be [batch, T, N]");
    ScanInputs {
        batch,
        steps,
        channels,
        state,
        u: seq(u),
        delta: seq(delta),
        a,
        b: seq(b),
    }
}

impl ScanBackend for Flex {
    fn fused_selective_scan(
        u: FlexTensor,
        delta: FlexTensor,
        a: FlexTensor,
        b: FlexTensor,
        c: FlexTensor,
        d: FlexTensor,
    ) -> FlexTensor {
        let (u, delta, b, c) = (usable(u), usable(delta), usable(b), usable(c));
        let (a, d) = (dense(&a), dense(&d));
        let inp = inputs(&u, &delta, a.as_slice().unwrap(), &b);
        assert_eq!(dims3(&c), dims3(&b), "c must match b");
        let d = d.as_slice::<f32>().unwrap();
        assert_eq!(d.len(), inp.channels, "d must be [E]");
        let y = kernels::forward(&inp, seq(&c), d);
        flex(y, vec![inp.batch, inp.steps, inp.channels])
    }

    fn fused_selective_scan_final_state(
        u: FlexTensor,
        delta: FlexTensor,
        a: FlexTensor,
        b: FlexTensor,
    ) -> FlexTensor {
        let (u, delta, b) = (usable(u), usable(delta), usable(b));
        let a = dense(&a);
        let inp = inputs(&u, &delta, a.as_slice().unwrap(), &b);
        let h = kernels::forward_final_state(&inp);
        flex(h, vec![inp.batch, inp.channels, inp.state])
    }
}

impl ScanGradKernels for Flex {
    fn fused_selective_scan_backward(inputs_: [FlexTensor; 6], gy: FlexTensor) -> [FlexTensor; 6] {
        let [u, delta, a, b, c, d] = inputs_;
        let (u, delta, b, c, gy) = (usable(u), usable(delta), usable(b), usable(c), usable(gy));
        let (a, d) = (dense(&a), dense(&d));
        let inp = inputs(&u, &delta, a.as_slice().unwrap(), &b);
        assert_eq!(
            dims3(&gy),
            [inp.batch, inp.steps, inp.channels],
            "dL/dy must match y"
        );
        let g = kernels::backward(
            &inp,
            Upstream::Output {
                gy: seq(&gy),
                c: seq(&c),
                d: d.as_slice().unwrap(),
            },
        );
        let (bte, btn) = (
            vec![inp.batch, inp.steps, inp.channels],
            vec![inp.batch, inp.steps, inp.state],
        );
        [
            flex(g.gu, bte.clone()),
            flex(g.gdelta, bte),
            flex(g.ga, vec![inp.channels, inp.state]),
            flex(g.gb, btn.clone()),
            flex(g.gc, btn),
            flex(g.gd, vec![inp.channels]),
        ]
    }

    fn fused_selective_scan_final_state_backward(
        inputs_: [FlexTensor; 4],
        gh: FlexTensor,
    ) -> [FlexTensor; 4] {
        let [u, delta, a, b] = inputs_;
        let (u, delta, b) = (usable(u), usable(delta), usable(b));
        let (a, gh) = (dense(&a), dense(&gh));
        let inp = inputs(&u, &delta, a.as_slice().unwrap(), &b);
        let gh = gh.as_slice::<f32>().unwrap();
        assert_eq!(
            gh.len(),
            inp.batch * inp.channels * inp.state,
            "dL/dh_T must match h_T"
        );
        let g = kernels::backward(&inp, Upstream::FinalState { gh });
        let bte = vec![inp.batch, inp.steps, inp.channels];
        [
            flex(g.gu, bte.clone()),
            flex(g.gdelta, bte),
            flex(g.ga, vec![inp.channels, inp.state]),
            flex(g.gb, vec![inp.batch, inp.steps, inp.state]),
        ]
    }
}

/// Backward node of the full scan: the inputs are checkpointed and the
/// states recomputed by the kernel.
#[derive(Debug)]
struct ScanBackward;

impl<B: ScanBackend + ScanGradKernels> Backward<B, 6> for ScanBackward {
    type State = [NodeId; 6];

    fn backward(
        self,
        ops: Ops<Self::State, 6>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let inputs = ops
            .state
            .map(|id| checkpointer.retrieve_node_output::<FloatTensor<B>>(id));
        let out = B::fused_selective_scan_backward(inputs, grad);
        for (parent, g) in ops.parents.into_iter().zip(out) {
            if let Some(node) = parent {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

#[derive(Debug)]
struct FinalStateBackward;

impl<B: ScanBackend + ScanGradKernels> Backward<B, 4> for FinalStateBackward {
    type State = [NodeId; 4];

    fn backward(
        self,
        ops: Ops<Self::State, 4>,
        grads: &mut Gradients,
        checkpointer: &mut Checkpointer,
    ) {
        let grad = grads.consume::<B>(&ops.node);
        let inputs = ops
            .state
            .map(|id| checkpointer.retrieve_node_output::<FloatTensor<B>>(id));
        let out = B::fused_selective_scan_final_state_backward(inputs, grad);
        for (parent, g) in ops.parents.into_iter().zip(out) {
            if let Some(node) = parent {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B: ScanBackend + ScanGradKernels, C: CheckpointStrategy> ScanBackend for Autodiff<B, C> {
    fn fused_selective_scan(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
        c: FloatTensor<Self>,
        d: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let t = [u, delta, a, b, c, d];
        let nodes = [0, 1, 2, 3, 4, 5].map(|i| t[i].node());
        match ScanBackward.prepare::<C>(nodes).compute_bound().stateful() {
            OpsKind::Tracked(mut prep) => {
                let state = [0, 1, 2, 3, 4, 5].map(|i| prep.checkpoint(&t[i]));
                let [u, delta, a, b, c, d] = t.map(|x| x.into_primitive());
                prep.finish(state, B::fused_selective_scan(u, delta, a, b, c, d))
            }
            OpsKind::UnTracked(prep) => {
                let [u, delta, a, b, c, d] = t.map(|x| x.into_primitive());
                prep.finish(B::fused_selective_scan(u, delta, a, b, c, d))
            }
        }
    }

    fn fused_selective_scan_final_state(
        u: FloatTensor<Self>,
        delta: FloatTensor<Self>,
        a: FloatTensor<Self>,
        b: FloatTensor<Self>,
    ) -> FloatTensor<Self> {
        let t = [u, delta, a, b];
        let nodes = [0, 1, 2, 3].map(|i| t[i].node());
        match FinalStateBackward
            .prepare::<C>(nodes)
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(mut prep) => {
                let state = [0, 1, 2, 3].map(|i| prep.checkpoint(&t[i]));
                let [u, delta, a, b] = t.map(|x| x.into_primitive());
                prep.finish(state, B::fused_selective_scan_final_state(u, delta, a, b))
            }
            OpsKind::UnTracked(prep) => {
                let [u, delta, a, b] = t.map(|x| x.into_primitive());
                prep.finish(B::fused_selective_scan_final_state(u, delta, a, b))
            }
        }
    }
}
