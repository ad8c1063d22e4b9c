//! The fused one-dispatch act() (`shaders/policy_act.wgsl`) against the per-layer path and a
//! plain-Rust f64 reference, on fresh random weights at shapes that are not multiples of the
//! kernel's workgroup (256) or of the linear kernel's tiles, with the output poisoned first.

use crate::common;

use common::{check_values, gpu, rng};
use humanflow::models::policy::{DenseWeights, Policy, PolicyWeights};
use humanflow::rng::Rng;
use humanflow::sampling::flow::{ActPath, ActPlan};
use humanflow::weights::PolicyConfig;

fn dense(rng: &mut Rng, i: usize, o: usize) -> DenseWeights {
    let a = 1.0 / (i as f32).sqrt();
    DenseWeights {
        weight: rng.vec(i * o, -a, a),
        bias: rng.vec(o, -0.3, 0.3),
    }
}

fn random_policy(rng: &mut Rng, p: &PolicyConfig) -> PolicyWeights {
    let tokens = |rng: &mut Rng| {
        let mut i = p.latent_dim;
        p.token_mlp
            .iter()
            .map(|&o| {
                let l = dense(rng, i, o);
                i = o;
                l
            })
            .collect::<Vec<_>>()
    };
    let cm = tokens(rng);
    let cs = tokens(rng);
    let dims: Vec<usize> = std::iter::once(p.input_features())
        .chain(p.hidden.iter().copied())
        .chain(std::iter::once(p.y_len()))
        .collect();
    let net = dims.windows(2).map(|w| dense(rng, w[0], w[1])).collect();
    PolicyWeights {
        cm,
        cs,
        net,
        y_mean: rng.vec(p.y_len(), -0.5, 0.5),
        y_std: rng.vec(p.y_len(), 0.2, 2.0),
    }
}

fn linear(w: &DenseWeights, x: &[f64], relu: bool) -> Vec<f64> {
    let i = x.len();
    (0..w.bias.len())
        .map(|o| {
            let v = w.bias[o] as f64
                + (0..i)
                    .map(|k| w.weight[o * i + k] as f64 * x[k])
                    .sum::<f64>();
            if relu {
                v.max(0.0)
            } else {
                v
            }
        })
        .collect()
}

/// SPEC §4 act() in f64: y ← y + v(y, t_k)/n for t_k = k/n, then y·std + mean.
fn reference_act(
    p: &PolicyConfig,
    w: &PolicyWeights,
    z_noisy: &[f32],
    z_scene: &[f32],
    state: &[f32],
    y0: &[f32],
) -> Vec<f64> {
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<_>>();
    let token = |mlp: &[DenseWeights], x: &[f32]| {
        let n = mlp.len();
        mlp.iter().enumerate().fold(f(x), |h, (k, l)| {
            linear(l, &h, k + 1 < n || p.token_mlp_final_relu)
        })
    };
    let mut cond = Vec::new();
    for t in 0..p.latent_tokens {
        cond.extend(token(
            &w.cm,
            &z_noisy[t * p.latent_dim..(t + 1) * p.latent_dim],
        ));
    }
    cond.extend(token(&w.cs, z_scene));
    cond.extend(f(state));
    let mut y = f(y0);
    let n = p.euler_steps;
    for k in 0..n {
        let mut x = cond.clone();
        x.extend(&y);
        x.push(k as f64 / n as f64);
        let last = w.net.len() - 1;
        let v = w
            .net
            .iter()
            .enumerate()
            .fold(x, |h, (i, l)| linear(l, &h, i < last));
        for (yi, vi) in y.iter_mut().zip(v) {
            *yi += vi / n as f64;
        }
    }
    y.iter()
        .enumerate()
        .map(|(i, v)| v * w.y_std[i] as f64 + w.y_mean[i] as f64)
        .collect()
}

fn check_paths(what: &str, p: &PolicyConfig, batch: usize, rng: &mut Rng) {
    let g = gpu();
    let w = random_policy(rng, p);
    let policy = Policy::new(g, p, &w).unwrap();
    assert!(
        policy.fused().is_some(),
        "{what}: the fused kernel must take this config"
    );
    let zn = rng.vec(batch * p.latent_tokens * p.latent_dim, -1.5, 1.5);
    let zs = rng.vec(batch * p.latent_dim, -1.5, 1.5);
    let sw = p.state_features();
    let state = rng.vec(batch * sw, -2.0, 2.0);
    let y0 = rng.vec(batch * p.y_len(), -2.0, 2.0);
    let mut want = Vec::new();
    for b in 0..batch {
        let row = |v: &[f32], n: usize| v[b * n..(b + 1) * n].to_vec();
        want.extend(reference_act(
            p,
            &w,
            &row(&zn, p.latent_tokens * p.latent_dim),
            &row(&zs, p.latent_dim),
            &row(&state, sw),
            &row(&y0, p.y_len()),
        ));
    }
    let mut results = Vec::new();
    for path in [ActPath::Fused, ActPath::Layers] {
        let plan = ActPlan::with_path(g, &policy, batch, false, path).unwrap();
        assert_eq!(plan.path(), path);
        plan.write_inputs(g, &zn, &zs, &state, Some(&y0), 0)
            .unwrap();
        plan.output().poison(g);
        let got = plan.run(g).unwrap();
        check_values(&format!("{what} {path:?} vs f64"), &got, &want, 2e-6);
        if path == ActPath::Fused {
            assert_eq!(
                plan.program().len(),
                1,
                "{what}: the fused act() is one dispatch"
            );
        }
        results.push(got);
    }
    let unfused: Vec<f64> = results[1].iter().map(|&v| v as f64).collect();
    check_values(
        &format!("{what} fused vs per-layer"),
        &results[0],
        &unfused,
        2e-6,
    );
}

#[test]
fn fused_act_matches_the_layers_and_f64_at_awkward_shapes() {
    let mut rng = rng("fused_act");
    let odd = PolicyConfig {
        latent_dim: 13,
        latent_tokens: 5,
        horizon: 7,
        controls: 3,
        token_mlp: vec![7, 3],
        token_mlp_final_relu: false,
        hidden: vec![19, 11, 6],
        euler_steps: 4,
        human_position: true,
        conditioning: Default::default(),
    };
    check_paths("odd", &odd, 3, &mut rng);
    // Wider than one workgroup (257 > 256 lanes), one token layer, one hidden layer.
    let wide = PolicyConfig {
        latent_dim: 9,
        latent_tokens: 3,
        horizon: 5,
        controls: 3,
        token_mlp: vec![5],
        token_mlp_final_relu: true,
        hidden: vec![257],
        euler_steps: 3,
        human_position: false,
        conditioning: Default::default(),
    };
    check_paths("wide", &wide, 2, &mut rng);
    // The paper's sizes (SPEC §4), batch 1 as a MAV flies it.
    let paper = PolicyConfig {
        latent_dim: 128,
        latent_tokens: 12,
        horizon: 20,
        controls: 3,
        token_mlp: vec![64, 32, 8],
        token_mlp_final_relu: true,
        hidden: vec![256, 128, 64],
        euler_steps: 10,
        human_position: false,
        conditioning: Default::default(),
    };
    check_paths("paper", &paper, 1, &mut rng);
}

#[test]
fn a_policy_too_wide_for_workgroup_memory_runs_the_layers() {
    let mut rng = rng("fused_act_fallback");
    let p = PolicyConfig {
        latent_dim: 300,
        latent_tokens: 12,
        horizon: 4,
        controls: 3,
        token_mlp: vec![8],
        token_mlp_final_relu: true,
        hidden: vec![16],
        euler_steps: 2,
        human_position: false,
        conditioning: Default::default(),
    };
    let g = gpu();
    let policy = Policy::new(g, &p, &random_policy(&mut rng, &p)).unwrap();
    assert!(policy.fused().is_none());
    let plan = ActPlan::new(g, &policy, 1, true).unwrap();
    assert_eq!(plan.path(), ActPath::Layers);
    let e = ActPlan::with_path(g, &policy, 1, true, ActPath::Fused)
        .err()
        .unwrap();
    assert!(e.to_string().contains("workgroup memory"), "{e}");
}
