//! Padding never changes a result: appending padding (with garbage values) to
//! instructions, panoramas or maps leaves every valid output unchanged, for
//! each encoder (text, node, RSS, CS3, Mamba variants, branches) and the
//! whole step. Also RSS and CS3 against their definitions written out with
//! explicit flips of unpadded sequences.
//!
//! Device-neutral: CI runs it on the GPU path too (`COSMO_TEST_DEVICE`).

use burn::prelude::*;
use burn::tensor::{activation, Distribution};
use cosmo::blocks::ssm::SsmConfig;
use cosmo::config::NavModelConfig;
use cosmo::node::NodeEncoderConfig;
use cosmo::probe::toy_episode;
use cosmo::text::TextEncoderConfig;
use vln::batch::{MapBatch, PanoBatch, TextBatch};

mod common;
use common::max_abs_diff;

const D: usize = 16;
const TOL: f32 = 2e-5;

fn dev() -> Device {
    common::test_device()
}

fn vals<const N: usize>(t: Tensor<N>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn mask(lens: &[usize], s: usize) -> Tensor<2, Bool> {
    let v: Vec<bool> = lens
        .iter()
        .flat_map(|n| (0..s).map(move |i| i < *n))
        .collect();
    Tensor::<1, Bool>::from_data(TensorData::new(v, [lens.len() * s]), &dev())
        .reshape([lens.len(), s])
}

/// x [1,n,D] followed by `pad` garbage tokens.
fn with_garbage(x: Tensor<3>, pad: usize) -> Tensor<3> {
    let g = Tensor::<3>::random([1, pad, D], Distribution::Uniform(-5.0, 5.0), &dev());
    Tensor::cat(vec![x, g], 1)
}

fn rand(shape: [usize; 3]) -> Tensor<3> {
    Tensor::random(shape, Distribution::Uniform(-1.0, 1.0), &dev())
}

/// Runs `f` on each row alone (unpadded) and on the batch of both rows
/// padded with garbage to `s`; returns the worst valid-token difference.
fn batch_vs_rows(
    lens: [usize; 2],
    s: usize,
    f: impl Fn(Tensor<3>, &Tensor<2, Bool>) -> Tensor<3>,
) -> f32 {
    let rows: Vec<Tensor<3>> = lens.iter().map(|n| rand([1, *n, D])).collect();
    let padded = Tensor::cat(
        rows.iter()
            .zip(lens)
            .map(|(r, n)| with_garbage(r.clone(), s - n))
            .collect(),
        0,
    );
    let out = f(padded, &mask(&lens, s));
    let (mut alone, mut batched) = (Vec::new(), Vec::new());
    for (i, (r, n)) in rows.into_iter().zip(lens).enumerate() {
        alone.extend(vals(f(r, &mask(&[n], n))));
        batched.extend(vals(out.clone().narrow(0, i, 1).narrow(1, 0, n)));
    }
    max_abs_diff(&alone, &batched)
}

fn ssm() -> SsmConfig {
    SsmConfig::new(D).with_d_state(4)
}

#[test]
fn text_encoder_ignores_padding() {
    let enc = TextEncoderConfig::new()
        .with_vocab(30)
        .with_d_model(D)
        .with_layers(2)
        .with_heads(2)
        .with_d_ffn(24)
        .with_max_positions(32)
        .init(&dev());
    let run = |ids: Vec<i64>, lens: &[usize], l: usize| {
        let t = Tensor::<1, Int>::from_data(TensorData::new(ids, [lens.len() * l]), &dev())
            .reshape([lens.len(), l]);
        enc.forward(t, &mask(lens, l))
    };
    let a: Vec<i64> = vec![1, 7, 3, 9, 2];
    let b: Vec<i64> = vec![1, 4, 2];
    let mut ids = a.clone();
    ids.extend([11, 12, 13]); // garbage ids in padded positions
    ids.extend(&b);
    ids.extend([5, 6, 7, 8, 9]);
    let both = run(ids, &[5, 3], 8);
    let d1 = max_abs_diff(
        &vals(run(a, &[5], 5)),
        &vals(both.clone().narrow(0, 0, 1).narrow(1, 0, 5)),
    );
    let d2 = max_abs_diff(
        &vals(run(b, &[3], 3)),
        &vals(both.narrow(0, 1, 1).narrow(1, 0, 3)),
    );
    assert!(d1 < TOL && d2 < TOL, "{d1} {d2}");
}

#[test]
fn node_encoder_ignores_padding() {
    let enc = NodeEncoderConfig::new(D, 2, 24).init(&dev());
    let d = batch_vs_rows([5, 3], 7, |x, m| enc.forward(x, m).0);
    assert!(d < TOL, "tokens differ by {d}");
    let rows = [rand([1, 4, D]), rand([1, 2, D])];
    let padded = Tensor::cat(
        vec![
            with_garbage(rows[0].clone(), 2),
            with_garbage(rows[1].clone(), 4),
        ],
        0,
    );
    let pooled = vals(enc.forward(padded, &mask(&[4, 2], 6)).1);
    for (i, n) in [4usize, 2].iter().enumerate() {
        let alone = vals(enc.forward(rows[i].clone(), &mask(&[*n], *n)).1);
        assert!(max_abs_diff(&alone, &pooled[i * D..(i + 1) * D]) < TOL);
    }
}

#[test]
fn rss_ignores_padding() {
    let rss = ssm().init_rss(&dev());
    let d = batch_vs_rows([6, 2], 9, |x, m| rss.forward(x, m));
    assert!(d < TOL, "{d}");
}

#[test]
fn rss_matches_explicit_flip_definition() {
    let rss = ssm().init_rss(&dev());
    let n = 5;
    let x = rand([1, n, D]);
    let got = vals(rss.forward(x.clone(), &mask(&[n], n)));
    // Written out: in_proj, [x | flip x], conv + scan over 2n steps,
    // y_i + y_(2n-1-i) = y_i + flip(second half)_i, gate, out_proj, residual + LN.
    let e = 2 * D;
    let xz = rss.in_proj.forward(x.clone());
    let xi = xz.clone().narrow(2, 0, e);
    let z = xz.narrow(2, e, e);
    let seq = Tensor::cat(vec![xi.clone(), xi.flip([1])], 1);
    let y = rss.core.scan(seq, &mask(&[2 * n], 2 * n));
    let y = y.clone().narrow(1, 0, n) + y.narrow(1, n, n).flip([1]);
    let want = vals(
        rss.norm
            .forward(x + rss.out_proj.forward(y * activation::silu(z))),
    );
    assert!(max_abs_diff(&got, &want) < TOL);
}

#[test]
fn mamba_variants_ignore_padding() {
    for bidir in [false, true] {
        let m = ssm().init_mamba(bidir, &dev());
        let d = batch_vs_rows([4, 7], 8, |x, mk| m.forward(x, mk));
        assert!(d < TOL, "bidirectional={bidir}: {d}");
    }
    // Bi-Mamba over [x | text]: pad both x and text.
    let m = ssm().init_mamba(true, &dev());
    let (x, t) = (rand([1, 3, D]), rand([1, 4, D]));
    let alone = vals(m.forward_concat(x.clone(), &mask(&[3], 3), t.clone(), &mask(&[4], 4)));
    let padded = vals(m.forward_concat(
        with_garbage(x, 2),
        &mask(&[3], 5),
        with_garbage(t, 3),
        &mask(&[4], 7),
    ));
    assert!(max_abs_diff(&alone, &padded[..3 * D]) < TOL);
}

#[test]
fn cs3_ignores_text_and_token_padding() {
    let cs3 = ssm().init_cs3(&dev());
    let (x, t) = (rand([1, 4, D]), rand([1, 6, D]));
    let text = cs3.encode_text(t.clone(), &mask(&[6], 6));
    let text_padded = cs3.encode_text(with_garbage(t.clone(), 5), &mask(&[6], 11));
    assert!(max_abs_diff(&vals(text.h.clone()), &vals(text_padded.h.clone())) < TOL);
    assert!(
        max_abs_diff(
            &vals(text.u_last.clone()),
            &vals(text_padded.u_last.clone())
        ) < TOL
    );
    let alone = vals(cs3.forward(x.clone(), &text));
    let padded = vals(cs3.forward(with_garbage(x.clone(), 3), &text_padded));
    assert!(max_abs_diff(&alone, &padded[..4 * D]) < TOL);

    // Definition: the scan's last output over [y | flip y] equals C.h_T + D u_T.
    let m = 6;
    let u_in = cs3
        .in_proj_y
        .forward(Tensor::cat(vec![t.clone(), t.flip([1])], 1));
    let s = cs3.core.prepare(u_in, &mask(&[2 * m], 2 * m));
    let c = cs3
        .c_proj
        .forward(x.clone().narrow(1, 0, 1))
        .expand([1, 2 * m, 4]);
    let y =
        cosmo::scan::naive::selective_scan(s.u, s.delta, cs3.core.a(), s.b, c, cs3.core.d.val());
    let last = y.narrow(1, 2 * m - 1, 1);
    let gate = activation::silu(cs3.in_proj_x.forward(x.clone()));
    let want = vals(cs3.norm.forward(x + cs3.out_proj.forward(gate * last)));
    assert!(max_abs_diff(&alone, &want) < TOL);
}

#[test]
fn branches_and_whole_step_ignore_padding() {
    let cfg = NavModelConfig {
        og_head: true,
        ..NavModelConfig::tiny()
    };
    let model = cfg.init(&dev());
    let (text, steps) = toy_episode(&cfg, 7, 6, 2, 1);
    let (text2, steps2) = toy_episode(&cfg, 5, 5, 1, 2);

    let run = |text: &TextBatch,
               steps: &[(PanoBatch, MapBatch)]|
     -> Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let mut st = model.begin_episode(text, &dev()).unwrap();
        steps
            .iter()
            .map(|(p, m)| {
                let o = model.step(&mut st, p, m).unwrap();
                (vals(o.fused), vals(o.local), vals(o.objects.unwrap()))
            })
            .collect()
    };
    let alone1 = run(&text, &steps);
    let alone2 = run(&text2, &steps2);
    // Both episodes in one batch, everything padded further, garbage in the pads.
    let mut tb = TextBatch::concat(&[text.clone(), text2.clone()]).padded_to(10);
    tb.ids.iter_mut().zip(&tb.mask.clone()).for_each(|(id, m)| {
        if !m {
            *id = 3
        }
    });
    let mut st = model.begin_episode(&tb, &dev()).unwrap();
    for (k, ((p1, m1), (p2, m2))) in steps.iter().zip(&steps2).enumerate() {
        let mut p = PanoBatch::concat(&[p1.clone(), p2.clone()]).padded_to(11);
        for (i, m) in p.mask.clone().iter().enumerate() {
            if !m {
                p.feats[i * p.feat_dim] = 9.0;
                p.nav_types[i] = 1;
            }
        }
        let mut m = MapBatch::concat(&[m1.clone(), m2.clone()]).padded_to(8);
        for (i, k) in m.kinds.clone().iter().enumerate() {
            if *k == vln::batch::NodeKind::Pad {
                m.pos[i * 7] = 7.0;
                m.step_ids[i] = 3;
            }
        }
        let o = model.step(&mut st, &p, &m).unwrap();
        let (fused, local, objects) = (vals(o.fused), vals(o.local), vals(o.objects.unwrap()));
        for (r, (alone, (pp, mm))) in [(&alone1[k], (p1, m1)), (&alone2[k], (p2, m2))]
            .iter()
            .enumerate()
        {
            let (g, v) = (mm.tokens, pp.tokens);
            let df = max_abs_diff(&alone.0, &fused[r * 8..r * 8 + g]);
            let dl = max_abs_diff(&alone.1, &local[r * 12..r * 12 + v + 1]);
            let dobj = max_abs_diff(&alone.2, &objects[r * 11..r * 11 + v]);
            assert!(
                df < 1e-4 && dl < 1e-4 && dobj < 1e-4,
                "step {k} row {r}: fused {df}, local {dl}, objects {dobj}"
            );
        }
    }
}
