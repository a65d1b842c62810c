//! Selective state-space blocks: the shared SSM core (causal conv, x_proj,
//! dt_proj, A, D), RSS (sec. 4.2.1), CS3 (Algorithm 1), and the Mamba /
//! Bi-Mamba blocks of the ablations.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::{Dropout, DropoutConfig, LayerNorm, Linear, LinearConfig};
use burn::prelude::*;
use burn::tensor::Distribution;

use super::attention::layer_norm;
use crate::fused;
use crate::layout;
use crate::ops;

#[derive(Config, Debug)]
pub struct SsmConfig {
    pub d_model: usize,
    #[config(default = 2)]
    pub expand: usize,
    #[config(default = 16)]
    pub d_state: usize,
    /// Low rank of dt; 0 means ceil(d_model / 16) (Mamba's default).
    #[config(default = 0)]
    pub dt_rank: usize,
    #[config(default = 4)]
    pub conv_width: usize,
    #[config(default = 1e-12)]
    pub ln_eps: f64,
    #[config(default = 0.0)]
    pub dropout: f64,
}

impl SsmConfig {
    pub fn d_inner(&self) -> usize {
        self.expand * self.d_model
    }
    pub fn rank(&self) -> usize {
        if self.dt_rank == 0 {
            self.d_model.div_ceil(16)
        } else {
            self.dt_rank
        }
    }
    fn lin(&self, i: usize, o: usize, device: &Device) -> Linear {
        LinearConfig::new(i, o).with_bias(false).init(device)
    }

    /// The core; `with_c` makes x_proj emit C as well as dt and B.
    pub fn init_core(&self, with_c: bool, device: &Device) -> SsmCore {
        let (e, n, r, k) = (self.d_inner(), self.d_state, self.rank(), self.conv_width);
        let bound = 1.0 / (k as f64).sqrt(); // PyTorch's conv default for a depthwise kernel
        let conv_weight = Tensor::<2>::random([e, k], Distribution::Uniform(-bound, bound), device);
        let conv_bias = Tensor::<1>::random([e], Distribution::Uniform(-bound, bound), device);
        let dt_std = 1.0 / (r as f64).sqrt();
        let mut dt_proj = LinearConfig::new(r, e).init(device);
        dt_proj.weight = Param::from_tensor(Tensor::random(
            [r, e],
            Distribution::Uniform(-dt_std, dt_std),
            device,
        ));
        // bias = softplus^-1(dt), dt log-uniform in [1e-3, 0.1] (Mamba's dt init).
        let (lo, hi) = (1e-3f64.ln(), 0.1f64.ln());
        let dt = Tensor::<1>::random([e], Distribution::Uniform(0.0, 1.0), device)
            .mul_scalar(hi - lo)
            .add_scalar(lo)
            .exp()
            .clamp_min(1e-4);
        let dt_bias = (dt.clone().exp() - 1.0).log();
        dt_proj.bias = Some(Param::from_tensor(dt_bias));
        let a = Tensor::<1, Int>::arange(1..n as i64 + 1, device)
            .float()
            .log()
            .reshape([1, n])
            .expand([e, n]);
        SsmCore {
            conv_weight: Param::from_tensor(conv_weight),
            conv_bias: Param::from_tensor(conv_bias),
            x_proj: self.lin(e, r + n * if with_c { 2 } else { 1 }, device),
            dt_proj,
            a_log: Param::from_tensor(a),
            d: Param::from_tensor(Tensor::ones([e], device)),
            dt_rank: r,
            d_state: n,
            with_c,
        }
    }

    pub fn init_rss(&self, device: &Device) -> Rss {
        let e = self.d_inner();
        Rss {
            in_proj: self.lin(self.d_model, 2 * e, device),
            core: self.init_core(true, device),
            out_proj: self.lin(e, self.d_model, device),
            norm: layer_norm(self.d_model, self.ln_eps, device),
            dropout: DropoutConfig::new(self.dropout).init(),
        }
    }

    pub fn init_cs3(&self, device: &Device) -> Cs3 {
        let e = self.d_inner();
        Cs3 {
            in_proj_y: self.lin(self.d_model, e, device),
            core: self.init_core(false, device),
            c_proj: self.lin(self.d_model, self.d_state, device),
            in_proj_x: self.lin(self.d_model, e, device),
            out_proj: self.lin(e, self.d_model, device),
            norm: layer_norm(self.d_model, self.ln_eps, device),
            dropout: DropoutConfig::new(self.dropout).init(),
        }
    }

    /// Mamba block (one direction) or Bi-Mamba (a second core over the
    /// reversed valid part, sharing in_proj and out_proj, as Vision Mamba).
    pub fn init_mamba(&self, bidirectional: bool, device: &Device) -> MambaBlock {
        let e = self.d_inner();
        MambaBlock {
            in_proj: self.lin(self.d_model, 2 * e, device),
            fwd: self.init_core(true, device),
            bwd: bidirectional.then(|| self.init_core(true, device)),
            out_proj: self.lin(e, self.d_model, device),
            norm: layer_norm(self.d_model, self.ln_eps, device),
            dropout: DropoutConfig::new(self.dropout).init(),
        }
    }
}

/// Conv + SiLU, x_proj, dt_proj + softplus and the scan parameters.
#[derive(Module, Debug)]
pub struct SsmCore {
    /// Depthwise causal conv kernel `[E, K]` and bias `[E]`.
    pub conv_weight: Param<Tensor<2>>,
    pub conv_bias: Param<Tensor<1>>,
    pub x_proj: Linear,
    pub dt_proj: Linear,
    /// A = -exp(a_log), [E, N].
    pub a_log: Param<Tensor<2>>,
    pub d: Param<Tensor<1>>,
    pub dt_rank: usize,
    pub d_state: usize,
    pub with_c: bool,
}

/// Scan inputs after conv and projections; padded steps have u = delta = 0.
pub struct ScanInputs {
    pub u: Tensor<3>,
    pub delta: Tensor<3>,
    pub b: Tensor<3>,
    pub c: Option<Tensor<3>>,
}

impl SsmCore {
    pub fn a(&self) -> Tensor<2> {
        self.a_log.val().exp().neg()
    }

    /// u_in `[B,T,E]` before the conv; valid `[B,T]` marks the steps that count.
    pub fn prepare(&self, u_in: Tensor<3>, valid: &Tensor<2, Bool>) -> ScanInputs {
        let (r, n) = (self.dt_rank, self.d_state);
        let u_in = layout::zero_masked(u_in, valid);
        let u = fused::silu(ops::causal_conv1d(
            u_in,
            self.conv_weight.val(),
            self.conv_bias.val(),
        ));
        let u = layout::zero_masked(u, valid);
        let proj = ops::linear(&self.x_proj, u.clone());
        let dt = proj.clone().narrow(2, 0, r);
        let b = proj.clone().narrow(2, r, n);
        let c = self.with_c.then(|| proj.narrow(2, r + n, n));
        let delta =
            layout::zero_masked(fused::softplus(ops::linear(&self.dt_proj, dt), 1.0), valid);
        ScanInputs { u, delta, b, c }
    }

    /// The full scan y `[B,T,E]` over u_in (needs `with_c`).
    pub fn scan(&self, u_in: Tensor<3>, valid: &Tensor<2, Bool>) -> Tensor<3> {
        let s = self.prepare(u_in, valid);
        let c =
            s.c.expect("scan needs C from x_proj (core built with with_c)");
        ops::selective_scan(s.u, s.delta, self.a(), s.b, c, self.d.val())
    }
}

/// RSS: one causal conv and one scan over [x | flip(x)] of the valid tokens;
/// token i takes y_i + y_(2n-1-i), gated by SiLU(z).
#[derive(Module, Debug)]
pub struct Rss {
    pub in_proj: Linear,
    pub core: SsmCore,
    pub out_proj: Linear,
    pub norm: LayerNorm,
    pub dropout: Dropout,
}

impl Rss {
    /// x `[B,S,D]` with prefix mask `[B,S]` -> `[B,S,D]`.
    pub fn forward(&self, x: Tensor<3>, mask: &Tensor<2, Bool>) -> Tensor<3> {
        let [_, s, _] = x.dims();
        let e = self.out_proj.weight.dims()[0];
        let xz = ops::linear(&self.in_proj, x.clone());
        let xi = xz.clone().narrow(2, 0, e);
        let z = xz.narrow(2, e, e);
        let (idx, valid) = layout::bidirectional(mask);
        let y = self.core.scan(layout::gather_steps(xi, idx), &valid);
        let y = y.clone().narrow(1, 0, s) + layout::gather_steps(y, layout::mirror(mask));
        let out = ops::linear(&self.out_proj, y * fused::silu(z));
        ops::layer_norm(&self.norm, x + self.dropout.forward(out))
    }
}

/// What CS3 needs from the text, computed once per episode.
#[derive(Clone, Debug)]
pub struct Cs3Text {
    /// Final scan state over `[y | flip(y)]`, `[B,E,N]`.
    pub h: Tensor<3>,
    /// The scan input at the last valid step, `[B,E]` (for the D skip).
    pub u_last: Tensor<2>,
}

/// CS3 (Algorithm 1): B and Delta from the text laid out [y | flip(y)], C from
/// the visual class token; the final output gates SiLU(in_proj_x(x)).
#[derive(Module, Debug)]
pub struct Cs3 {
    pub in_proj_y: Linear,
    pub core: SsmCore,
    pub c_proj: Linear,
    pub in_proj_x: Linear,
    pub out_proj: Linear,
    pub norm: LayerNorm,
    pub dropout: Dropout,
}

impl Cs3 {
    /// The once-per-episode text part: text `[B,M,D]`, prefix mask `[B,M]`.
    pub fn encode_text(&self, text: Tensor<3>, text_mask: &Tensor<2, Bool>) -> Cs3Text {
        let b = text.dims()[0];
        let (idx, valid) = layout::bidirectional(text_mask);
        let u_in = ops::linear(&self.in_proj_y, layout::gather_steps(text, idx));
        let s = self.core.prepare(u_in, &valid);
        let h = ops::selective_scan_final_state(s.u.clone(), s.delta, self.core.a(), s.b);
        let last = text_mask
            .clone()
            .int()
            .sum_dim(1)
            .mul_scalar(2)
            .sub_scalar(1)
            .clamp_min(0);
        let u_last = layout::gather_steps(s.u, last).reshape([b, h.dims()[1]]);
        Cs3Text { h, u_last }
    }

    /// The per-step part: x `[B,S,D]` (token 0 is the class token).
    pub fn forward(&self, x: Tensor<3>, text: &Cs3Text) -> Tensor<3> {
        let [b, _, _] = x.dims();
        let [_, e, n] = text.h.dims();
        let c = ops::linear(&self.c_proj, x.clone().narrow(1, 0, 1)); // [B,1,N]
        crate::cost::add((b * e * n) as u64);
        let o = (text.h.clone() * c).sum_dim(2).reshape([b, 1, e])
            + (text.u_last.clone() * self.core.d.val().reshape([1, e])).reshape([b, 1, e]);
        let g = fused::silu(ops::linear(&self.in_proj_x, x.clone()));
        let out = ops::linear(&self.out_proj, g * o);
        ops::layer_norm(&self.norm, x + self.dropout.forward(out))
    }
}

/// Mamba / Bi-Mamba block with residual + LN (ablations).
#[derive(Module, Debug)]
pub struct MambaBlock {
    pub in_proj: Linear,
    pub fwd: SsmCore,
    pub bwd: Option<SsmCore>,
    pub out_proj: Linear,
    pub norm: LayerNorm,
    pub dropout: Dropout,
}

impl MambaBlock {
    /// Mixer output (before residual) over seq [B,T,D] with prefix mask [B,T].
    fn mix(&self, seq: Tensor<3>, valid: &Tensor<2, Bool>) -> Tensor<3> {
        let e = self.out_proj.weight.dims()[0];
        let xz = ops::linear(&self.in_proj, seq);
        let xi = xz.clone().narrow(2, 0, e);
        let z = xz.narrow(2, e, e);
        let mut y = self.fwd.scan(xi.clone(), valid);
        if let Some(bwd) = &self.bwd {
            let rev = layout::reverse(valid);
            let yb = bwd.scan(layout::gather_steps(xi, rev.clone()), valid);
            y = y + layout::gather_steps(yb, rev);
        }
        ops::linear(&self.out_proj, y * fused::silu(z))
    }

    /// Over x's own tokens (RSS replacement).
    pub fn forward(&self, x: Tensor<3>, mask: &Tensor<2, Bool>) -> Tensor<3> {
        let out = self.mix(x.clone(), mask);
        ops::layer_norm(&self.norm, x + self.dropout.forward(out))
    }

    /// Over [x | text] valid tokens, keeping x's outputs (CS3 replacement).
    pub fn forward_concat(
        &self,
        x: Tensor<3>,
        mask: &Tensor<2, Bool>,
        text: Tensor<3>,
        text_mask: &Tensor<2, Bool>,
    ) -> Tensor<3> {
        let s = x.dims()[1];
        let (idx, valid) = layout::concat(mask, text_mask);
        let seq = layout::gather_steps(Tensor::cat(vec![x.clone(), text], 1), idx);
        let out = self.mix(seq, &valid).narrow(1, 0, s);
        ops::layer_norm(&self.norm, x + self.dropout.forward(out))
    }
}
