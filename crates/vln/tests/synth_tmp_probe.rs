use vln::synth::*;
#[test]
fn probe() {
    let w = generate(&SynthConfig { houses: 20, feature_dim: 32, logit_dim: 0, ..SynthConfig::default() });
    let (mut deg, mut n, mut len, mut e) = (0, 0, 0.0, 0);
    for h in &w.houses { n += h.n(); for i in 0..h.n() { deg += h.adj[i].len(); for &j in &h.adj[i] { if j>i { len += h.edge_len(i,j); e+=1; } } } }
    println!("vps/house {} deg {} edge {}", n as f64/20.0, deg as f64/n as f64, len/e as f64);
    println!("r2r {} reverie {}", w.r2r.len(), w.reverie.len());
    for it in w.r2r.iter().take(6) { for s in &it.instructions { println!("R2R: {s}"); } }
    for it in w.reverie.iter().take(4) { for s in &it.instructions { println!("REV: {s}"); } }
}
