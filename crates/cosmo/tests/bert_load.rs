//! Loading an HF BERT-format safetensors file (written by hand here, PyTorch
//! layout and names) reproduces a naive reference encoder in plain f32 loops.

use std::collections::BTreeMap;
use std::path::PathBuf;

use burn::prelude::*;
use cosmo::text::TextEncoderConfig;

mod common;
use common::max_abs_diff;

const V: usize = 50;
const D: usize = 16;
const H: usize = 2;
const F: usize = 24;
const L: usize = 2;
const P: usize = 32;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.next() * scale).collect()
    }
}

/// name -> (shape, values), PyTorch layout (Linear weight is [out, in]).
type Tensors = BTreeMap<String, (Vec<usize>, Vec<f32>)>;

fn random_bert(seed: u64) -> Tensors {
    let mut r = Rng(seed);
    let mut t = Tensors::new();
    let mut put = |name: &str, shape: Vec<usize>, r: &mut Rng, scale: f32, offset: f32| {
        let n = shape.iter().product();
        let v = r.vec(n, scale).into_iter().map(|x| x + offset).collect();
        t.insert(name.to_string(), (shape, v));
    };
    put(
        "bert.embeddings.word_embeddings.weight",
        vec![V, D],
        &mut r,
        0.5,
        0.0,
    );
    put(
        "bert.embeddings.position_embeddings.weight",
        vec![P, D],
        &mut r,
        0.5,
        0.0,
    );
    put(
        "bert.embeddings.token_type_embeddings.weight",
        vec![2, D],
        &mut r,
        0.5,
        0.0,
    );
    put(
        "bert.embeddings.LayerNorm.weight",
        vec![D],
        &mut r,
        0.2,
        1.0,
    );
    put("bert.embeddings.LayerNorm.bias", vec![D], &mut r, 0.2, 0.0);
    for l in 0..L {
        let p = format!("bert.encoder.layer.{l}.");
        for m in ["query", "key", "value"] {
            put(
                &format!("{p}attention.self.{m}.weight"),
                vec![D, D],
                &mut r,
                0.3,
                0.0,
            );
            put(
                &format!("{p}attention.self.{m}.bias"),
                vec![D],
                &mut r,
                0.1,
                0.0,
            );
        }
        put(
            &format!("{p}attention.output.dense.weight"),
            vec![D, D],
            &mut r,
            0.3,
            0.0,
        );
        put(
            &format!("{p}attention.output.dense.bias"),
            vec![D],
            &mut r,
            0.1,
            0.0,
        );
        put(
            &format!("{p}attention.output.LayerNorm.weight"),
            vec![D],
            &mut r,
            0.2,
            1.0,
        );
        put(
            &format!("{p}attention.output.LayerNorm.bias"),
            vec![D],
            &mut r,
            0.2,
            0.0,
        );
        put(
            &format!("{p}intermediate.dense.weight"),
            vec![F, D],
            &mut r,
            0.3,
            0.0,
        );
        put(
            &format!("{p}intermediate.dense.bias"),
            vec![F],
            &mut r,
            0.1,
            0.0,
        );
        put(
            &format!("{p}output.dense.weight"),
            vec![D, F],
            &mut r,
            0.3,
            0.0,
        );
        put(&format!("{p}output.dense.bias"), vec![D], &mut r, 0.1, 0.0);
        put(
            &format!("{p}output.LayerNorm.weight"),
            vec![D],
            &mut r,
            0.2,
            1.0,
        );
        put(
            &format!("{p}output.LayerNorm.bias"),
            vec![D],
            &mut r,
            0.2,
            0.0,
        );
    }
    // Heads a real checkpoint carries and the encoder does not use.
    put("bert.pooler.dense.weight", vec![D, D], &mut r, 0.3, 0.0);
    put("cls.predictions.bias", vec![V], &mut r, 0.1, 0.0);
    t
}

/// The safetensors format by hand: u64 header size, JSON header, raw LE data.
fn write_safetensors(path: &PathBuf, t: &Tensors) {
    let mut header = String::from("{");
    let mut data = Vec::new();
    for (i, (name, (shape, v))) in t.iter().enumerate() {
        let start = data.len();
        for x in v {
            data.extend_from_slice(&x.to_le_bytes());
        }
        if i > 0 {
            header.push(',');
        }
        let shape: Vec<String> = shape.iter().map(|s| s.to_string()).collect();
        header.push_str(&format!(
            "\"{name}\":{{\"dtype\":\"F32\",\"shape\":[{}],\"data_offsets\":[{start},{}]}}",
            shape.join(","),
            data.len()
        ));
    }
    header.push('}');
    while header.len() % 8 != 0 {
        header.push(' ');
    }
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend_from_slice(header.as_bytes());
    bytes.extend_from_slice(&data);
    std::fs::write(path, bytes).unwrap();
}

fn erf(x: f64) -> f64 {
    // Abramowitz & Stegun 7.1.26 is too coarse for 1e-5; use a series / continued fraction.
    let t = x.abs();
    let r = if t < 3.0 {
        let mut sum = t;
        let mut term = t;
        let mut n = 0.0;
        loop {
            n += 1.0;
            term *= -t * t / n;
            let add = term / (2.0 * n + 1.0);
            sum += add;
            if add.abs() < 1e-17 {
                break;
            }
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    } else {
        1.0
    };
    if x < 0.0 {
        -r
    } else {
        r
    }
}

fn layer_norm(x: &mut [f32], g: &[f32], b: &[f32]) {
    let n = x.len() as f64;
    let mean = x.iter().map(|v| *v as f64).sum::<f64>() / n;
    let var = x.iter().map(|v| (*v as f64 - mean).powi(2)).sum::<f64>() / n;
    for (i, v) in x.iter_mut().enumerate() {
        *v = (((*v as f64 - mean) / (var + 1e-12).sqrt()) * g[i] as f64 + b[i] as f64) as f32;
    }
}

/// y = x W^T + b with W [out, in].
fn dense(x: &[f32], w: &[f32], b: &[f32], d_in: usize) -> Vec<f32> {
    let d_out = b.len();
    x.chunks(d_in)
        .flat_map(|row| {
            (0..d_out).map(move |o| b[o] + (0..d_in).map(|i| row[i] * w[o * d_in + i]).sum::<f32>())
        })
        .collect()
}

/// Reference BERT encoder for one sequence (ids with `valid` real tokens).
fn reference(t: &Tensors, ids: &[i64], valid: usize) -> Vec<f32> {
    let g = |k: &str| &t[k].1;
    let n = ids.len();
    let mut x = vec![0f32; n * D];
    for (i, id) in ids.iter().enumerate() {
        for j in 0..D {
            x[i * D + j] = g("bert.embeddings.word_embeddings.weight")[*id as usize * D + j]
                + g("bert.embeddings.position_embeddings.weight")[i * D + j]
                + g("bert.embeddings.token_type_embeddings.weight")[j];
        }
        layer_norm(
            &mut x[i * D..(i + 1) * D],
            g("bert.embeddings.LayerNorm.weight"),
            g("bert.embeddings.LayerNorm.bias"),
        );
    }
    let hd = D / H;
    for l in 0..L {
        let p = |s: &str| format!("bert.encoder.layer.{l}.{s}");
        let q = dense(
            &x,
            g(&p("attention.self.query.weight")),
            g(&p("attention.self.query.bias")),
            D,
        );
        let k = dense(
            &x,
            g(&p("attention.self.key.weight")),
            g(&p("attention.self.key.bias")),
            D,
        );
        let v = dense(
            &x,
            g(&p("attention.self.value.weight")),
            g(&p("attention.self.value.bias")),
            D,
        );
        let mut ctx = vec![0f32; n * D];
        for h in 0..H {
            for i in 0..n {
                let s: Vec<f64> = (0..valid)
                    .map(|j| {
                        (0..hd)
                            .map(|c| (q[i * D + h * hd + c] * k[j * D + h * hd + c]) as f64)
                            .sum::<f64>()
                            / (hd as f64).sqrt()
                    })
                    .collect();
                let m = s.iter().cloned().fold(f64::MIN, f64::max);
                let z: f64 = s.iter().map(|v| (v - m).exp()).sum();
                for c in 0..hd {
                    ctx[i * D + h * hd + c] = (0..valid)
                        .map(|j| ((s[j] - m).exp() / z) as f32 * v[j * D + h * hd + c])
                        .sum();
                }
            }
        }
        let a = dense(
            &ctx,
            g(&p("attention.output.dense.weight")),
            g(&p("attention.output.dense.bias")),
            D,
        );
        for i in 0..n {
            for j in 0..D {
                x[i * D + j] += a[i * D + j];
            }
            layer_norm(
                &mut x[i * D..(i + 1) * D],
                g(&p("attention.output.LayerNorm.weight")),
                g(&p("attention.output.LayerNorm.bias")),
            );
        }
        let f: Vec<f32> = dense(
            &x,
            g(&p("intermediate.dense.weight")),
            g(&p("intermediate.dense.bias")),
            D,
        )
        .into_iter()
        .map(|v| (0.5 * v as f64 * (1.0 + erf(v as f64 / std::f64::consts::SQRT_2))) as f32)
        .collect();
        let o = dense(
            &f,
            g(&p("output.dense.weight")),
            g(&p("output.dense.bias")),
            F,
        );
        for i in 0..n {
            for j in 0..D {
                x[i * D + j] += o[i * D + j];
            }
            layer_norm(
                &mut x[i * D..(i + 1) * D],
                g(&p("output.LayerNorm.weight")),
                g(&p("output.LayerNorm.bias")),
            );
        }
    }
    x
}

fn config() -> TextEncoderConfig {
    TextEncoderConfig::new()
        .with_vocab(V)
        .with_d_model(D)
        .with_layers(L)
        .with_heads(H)
        .with_d_ffn(F)
        .with_max_positions(P)
}

fn tmp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!(
        "cosmo_bert_{}_{name}.safetensors",
        std::process::id()
    ))
}

#[test]
fn loaded_bert_matches_naive_reference() {
    let tensors = random_bert(7);
    let path = tmp("ok");
    write_safetensors(&path, &tensors);
    let device = Device::flex();
    let mut enc = config().init(&device);
    enc.load_bert_safetensors(&path).expect("load");
    std::fs::remove_file(&path).ok();

    // Two rows: 7 real tokens, and 5 real tokens then padding.
    let ids: Vec<i64> = vec![1, 5, 9, 13, 17, 21, 2, 1, 40, 33, 8, 2, 0, 0];
    let valid = [7usize, 5];
    let mask: Vec<bool> = (0..14).map(|i| (i % 7) < valid[i / 7]).collect();
    let idt =
        Tensor::<1, Int>::from_data(TensorData::new(ids.clone(), [14]), &device).reshape([2, 7]);
    let mt = Tensor::<1, Bool>::from_data(TensorData::new(mask, [14]), &device).reshape([2, 7]);
    let out: Vec<f32> = enc
        .forward(idt, &mt)
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let (mut got, mut want) = (Vec::new(), Vec::new());
    for r in 0..2 {
        want.extend(reference(&tensors, &ids[r * 7..r * 7 + valid[r]], valid[r]));
        got.extend_from_slice(&out[r * 7 * D..(r * 7 + valid[r]) * D]);
    }
    let max_err = max_abs_diff(&got, &want);
    assert!(max_err < 1e-5, "max |burn - reference| = {max_err}");
}

#[test]
fn random_init_differs_from_loaded_weights() {
    // Guards against a loader that silently applies nothing.
    let tensors = random_bert(11);
    let path = tmp("init");
    write_safetensors(&path, &tensors);
    let device = Device::flex();
    let fresh = config().init(&device);
    let mut loaded = config().init(&device);
    loaded.load_bert_safetensors(&path).unwrap();
    std::fs::remove_file(&path).ok();
    let w = |e: &cosmo::text::TextEncoder| -> Vec<f32> {
        e.embeddings
            .word_embeddings
            .weight
            .val()
            .into_data()
            .try_to_vec::<f32>()
            .unwrap()
    };
    assert_eq!(
        w(&loaded)[..D],
        tensors["bert.embeddings.word_embeddings.weight"].1[..D]
    );
    assert_ne!(w(&fresh)[..D], w(&loaded)[..D]);
    // Linear weights arrive transposed into burn's [in, out] layout.
    let q: Vec<f32> = loaded.layers[0]
        .attn
        .query
        .weight
        .val()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    let src = &tensors["bert.encoder.layer.0.attention.self.query.weight"].1;
    assert_eq!(q[1], src[D]); // burn [0][1] = torch [1][0]
}

#[test]
fn missing_key_is_a_clear_error() {
    let mut tensors = random_bert(3);
    tensors.remove("bert.encoder.layer.1.output.dense.weight");
    let path = tmp("missing");
    write_safetensors(&path, &tensors);
    let mut enc = config().init(&Device::flex());
    let err = enc.load_bert_safetensors(&path).unwrap_err().to_string();
    std::fs::remove_file(&path).ok();
    assert!(err.contains(&path.display().to_string()), "{err}");
    assert!(err.contains("layers.1.ffn.fc2.weight"), "{err}");
}
