//! Fused epilogues against the unfused path and the f64 references: FiLM (and the residual
//! addend) in the linear kernels, FiLM in the residual layer norm, and whole encoder layers with
//! the FiLM fused into their last kernel, pre- and post-norm — at shapes off the tiles, with γβ
//! per sample and shared, outputs poisoned first.

use crate::common;

use common::{check, check_values, gpu, output, rng, upload};
use humanflow::models::transformer::{EncoderLayer, EncoderLayerConfig};
use humanflow::ops::layer_norm::LayerNorm;
use humanflow::ops::linear::{Epilogue, Linear};
use humanflow::ops::{film, Activation, Film};
use humanflow::reference::{self, EncoderLayerWeights};
use humanflow::{Program, Tensor};

/// y · (1 + γ) + β on the host, in f64, rows of `width`, `t` rows per sample.
fn film_host(y: &[f64], gb: &[f32], width: usize, t: usize) -> Vec<f64> {
    let gb_rows = gb.len() / (2 * width);
    y.iter()
        .enumerate()
        .map(|(i, &v)| {
            let (row, c) = (i / width, i % width);
            let b = if gb_rows == 1 { 0 } else { row / t };
            let g = gb[b * 2 * width + c] as f64;
            let be = gb[b * 2 * width + width + c] as f64;
            v * (1.0 + g) + be
        })
        .collect()
}

/// Both test fixtures (small and paper-size random weights).
const FIXTURES: [&str; 2] = ["small/model.safetensors", "paper/model.safetensors.gz"];

fn fixture_weights(fixture: &str) -> humanflow::weights::Weights {
    let path = format!("{}/tests/fixtures/{fixture}", env!("CARGO_MANIFEST_DIR"));
    humanflow::weights::Weights::load(&path).unwrap()
}

fn unfused_vs_fused(what: &str, fused: &Tensor, unfused: &Tensor, p: &Program) {
    p.run(gpu()).unwrap();
    let a = fused.read_f32(gpu()).unwrap();
    let b: Vec<f64> = unfused
        .read_f32(gpu())
        .unwrap()
        .iter()
        .map(|&v| v as f64)
        .collect();
    check_values(&format!("{what}: fused vs unfused"), &a, &b, 1e-6);
}

#[test]
fn linear_with_addends_and_film_matches_linear_then_film() {
    let g = gpu();
    let mut r = rng("fused linear film");
    for (batch, t, k, n, shared) in [
        (3, 5, 37, 22, false),
        (2, 12, 64, 257, true),
        (1, 7, 9, 3, false),
    ] {
        let m = batch * t;
        let w = r.vec(n * k, -0.4, 0.4);
        let b = r.vec(n, -0.2, 0.2);
        let x = r.vec(m * k, -1.0, 1.0);
        let add = r.vec(m * n, -1.0, 1.0);
        let period = r.vec(t * n, -1.0, 1.0);
        let gb_rows = if shared { 1 } else { batch };
        let gb = r.vec(gb_rows * 2 * n, -0.5, 0.5);
        let l = Linear::new(g, "lin", &w, Some(&b), k, n, Activation::Gelu).unwrap();
        let (xt, at, gbt) = (
            upload("x", &[m, k], &x),
            upload("addend", &[m, n], &add),
            upload("gb", &[gb_rows, 2 * n], &gb),
        );
        let rt = upload("row addend", &[t, n], &period);
        // The unfused path adds the row addend into the addend on the host.
        let add_rows: Vec<f32> = (0..m * n)
            .map(|i| add[i] + period[(i / n % t) * n + i % n])
            .collect();
        let at_rows = upload("addend + rows", &[m, n], &add_rows);
        let fused = output("fused", &[m, n]);
        let mid = output("mid", &[m, n]);
        let unfused = output("unfused", &[m, n]);
        let mut p = Program::new();
        let f = Film {
            gamma_beta: &gbt,
            rows_per_sample: t,
        };
        let epilogue = Epilogue {
            addend: Some(&at),
            row_addend: Some((&rt, t)),
            film: Some(f),
        };
        l.record_fused(g, &mut p, &xt, epilogue, &fused, m).unwrap();
        l.record_with_addend(g, &mut p, &xt, Some(&at_rows), &mid, m)
            .unwrap();
        film::record(g, &mut p, "film", &mid, &gbt, &unfused, batch, t, n).unwrap();
        let pre: Vec<f64> = (0..m * n)
            .map(|i| {
                let (row, o) = (i / n, i % n);
                let s = b[o] as f64
                    + add[i] as f64
                    + period[(row % t) * n + o] as f64
                    + (0..k)
                        .map(|j| w[o * k + j] as f64 * x[row * k + j] as f64)
                        .sum::<f64>();
                reference::activate(Activation::Gelu, s)
            })
            .collect();
        let what = format!("linear+film b{batch} t{t} k{k} n{n} shared {shared}");
        check(&what, &p, &fused, &film_host(&pre, &gb, n, t), 2e-6);
        unfused_vs_fused(&what, &fused, &unfused, &p);
    }
}

#[test]
fn residual_layer_norm_with_film_matches_norm_then_film() {
    let g = gpu();
    let mut r = rng("fused norm film");
    for (batch, t, d, shared) in [(3, 5, 37, false), (2, 12, 256, true)] {
        let rows = batch * t;
        let gamma = r.vec(d, 0.5, 1.5);
        let beta = r.vec(d, -0.3, 0.3);
        let x = r.vec(rows * d, -2.0, 2.0);
        let res = r.vec(rows * d, -1.0, 1.0);
        let gb_rows = if shared { 1 } else { batch };
        let gb = r.vec(gb_rows * 2 * d, -0.5, 0.5);
        let ln = LayerNorm::new(g, "ln", &gamma, &beta, d, 1e-5).unwrap();
        let (xt, rt, gbt) = (
            upload("x", &[rows, d], &x),
            upload("res", &[rows, d], &res),
            upload("gb", &[gb_rows, 2 * d], &gb),
        );
        let fused = output("fused", &[rows, d]);
        let mid = output("mid", &[rows, d]);
        let unfused = output("unfused", &[rows, d]);
        let mut p = Program::new();
        let f = Film {
            gamma_beta: &gbt,
            rows_per_sample: t,
        };
        ln.record_film(g, &mut p, &xt, Some(&rt), Some(f), &fused, rows)
            .unwrap();
        ln.record(g, &mut p, &xt, Some(&rt), &mid, rows).unwrap();
        film::record(g, &mut p, "film", &mid, &gbt, &unfused, batch, t, d).unwrap();
        let mut pre = Vec::with_capacity(rows * d);
        for row in 0..rows {
            let v: Vec<f64> = (0..d)
                .map(|i| x[row * d + i] as f64 + res[row * d + i] as f64)
                .collect();
            let mean = v.iter().sum::<f64>() / d as f64;
            let var = v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / d as f64;
            let inv = 1.0 / (var + 1e-5).sqrt();
            pre.extend((0..d).map(|i| (v[i] - mean) * inv * gamma[i] as f64 + beta[i] as f64));
        }
        let what = format!("norm+film b{batch} t{t} d{d} shared {shared}");
        check(&what, &p, &fused, &film_host(&pre, &gb, d, t), 2e-6);
        unfused_vs_fused(&what, &fused, &unfused, &p);
        // FiLM needs the residual norm.
        let mut q = Program::new();
        assert!(ln
            .record_film(g, &mut q, &xt, None, Some(f), &fused, rows)
            .is_err());
    }
}

#[test]
fn encoder_layer_with_fused_film_matches_layer_then_film() {
    let g = gpu();
    let mut r = rng("fused layer film");
    for (norm_first, act, batch, seq, d, heads, ff) in [
        (true, Activation::Gelu, 3, 12, 64, 4, 96),
        (false, Activation::Gelu, 2, 13, 96, 8, 200),
        (true, Activation::Relu, 2, 7, 40, 5, 72),
    ] {
        let w = EncoderLayerWeights::random(&mut r, d, ff);
        let x = r.vec(batch * seq * d, -1.0, 1.0);
        // One γβ row for every sample in the third case (the denoiser's shared scene).
        let gb_rows = if seq == 7 { 1 } else { batch };
        let gb = r.vec(gb_rows * 2 * d, -0.5, 0.5);
        let cfg = EncoderLayerConfig {
            d_model: d,
            heads,
            ff,
            norm_first,
            activation: act,
            eps: 1e-5,
        };
        let layer = EncoderLayer::unfused(g, "layers.0", cfg, &w).unwrap();
        let one = EncoderLayer::fused(g, "layers.0", cfg, &w).unwrap();
        assert!(
            one.is_fused(),
            "d{d} h{heads} ff{ff}: the fused kernel covers it"
        );
        let xt = upload("x", &[batch * seq, d], &x);
        let gbt = upload("gb", &[gb_rows, 2 * d], &gb);
        let fused = output("fused", &[batch * seq, d]);
        let mid = output("mid", &[batch * seq, d]);
        let unfused = output("unfused", &[batch * seq, d]);
        let mut p = Program::new();
        layer
            .record_film(g, &mut p, &xt, &fused, batch, seq, Some(&gbt))
            .unwrap();
        layer.record(g, &mut p, &xt, &mid, batch, seq).unwrap();
        film::record(g, &mut p, "film", &mid, &gbt, &unfused, batch, seq, d).unwrap();
        let want =
            reference::encoder_layer(&x, &w, batch, seq, d, heads, ff, norm_first, act, 1e-5);
        let what = format!("layer+film norm_first {norm_first} {act:?} b{batch} t{seq} d{d}");
        check(&what, &p, &fused, &film_host(&want, &gb, d, seq), 2e-5);
        unfused_vs_fused(&what, &fused, &unfused, &p);
        assert_eq!(
            p.len(),
            7 + 7 + 1,
            "{what}: a layer is 7 dispatches, FiLM included"
        );
        // The one-dispatch layer with its FiLM against the same reference and the unfused pair.
        let whole = output("whole", &[batch * seq, d]);
        let mut q = Program::new();
        one.record_film(g, &mut q, &xt, &whole, batch, seq, Some(&gbt))
            .unwrap();
        assert_eq!(
            q.len(),
            1,
            "{what}: the fused layer is one dispatch, FiLM included"
        );
        check(
            &format!("{what} (one dispatch)"),
            &q,
            &whole,
            &film_host(&want, &gb, d, seq),
            2e-5,
        );
        unfused_vs_fused(&format!("{what} (one dispatch)"), &whole, &unfused, &q);
    }
}

/// A planned denoiser step (timestep embedding + positional encoding precomputed, added in the
/// input projection's epilogue) against the step that computes them per sample, on both fixtures.
#[test]
fn planned_denoiser_step_matches_the_per_sample_step() {
    let g = gpu();
    let mut r = rng("planned step");
    for fixture in FIXTURES {
        let w = fixture_weights(fixture);
        let model = humanflow::HumanFlow::load(g, &w).unwrap();
        let m = model.motion().unwrap();
        let c = m.config();
        let (batch, tok, d) = (3, c.latent_tokens, c.latent_dim);
        let den = m.denoiser();
        let zn = upload(
            "z_noisy",
            &[batch, tok, d],
            &r.vec(batch * tok * d, -1.0, 1.0),
        );
        let ds = c.scene_encoder.out_features;
        let zs = upload("z_scene", &[batch, ds], &r.vec(batch * ds, -1.0, 1.0));
        let x = upload("x_t", &[batch, tok, d], &r.vec(batch * tok * d, -1.5, 1.5));
        let ts = &c.diffusion.inference_timesteps;
        for t in [ts[0], ts[ts.len() / 2] + 1, 0] {
            let mut p = Program::new();
            let cond = den
                .record_conditioning(g, &mut p, &zn, &zs, batch, tok)
                .unwrap();
            let ti = Tensor::from_u32(g, "t", &[batch], &vec![t as u32; batch]).unwrap();
            let a = den
                .record_step(g, &mut p, &cond, &x, &ti, batch, tok)
                .unwrap();
            let step = &den.step_constants(g, &[t], tok).unwrap()[0];
            let (b, _) = den
                .record_planned_step(g, &mut p, &cond, &x, step, None, batch, tok)
                .unwrap();
            p.keep(&a);
            p.keep(&b);
            p.run(g).unwrap();
            let want: Vec<f64> = a.read_f32(g).unwrap().iter().map(|&v| v as f64).collect();
            check_values(
                &format!("{fixture} t={t}: planned vs per-sample step"),
                &b.read_f32(g).unwrap(),
                &want,
                1e-5,
            );
        }
    }
}

/// The whole denoising step as one dispatch (input projection, every layer with its FiLM,
/// output projection, DDPM posterior) against the per-layer path on the same weights, on both
/// fixtures: x̂0 and the next x_t, with noise, without, and the last step without an update
/// (the paper fixture: with noise, for a batch of scene rows); and the per-sample-timestep
/// step.
#[test]
fn fused_denoiser_step_matches_the_per_layer_step() {
    use humanflow::models::denoiser::Denoiser;
    use humanflow::ops::sampler::DdpmStep;
    let g = gpu();
    let mut r = rng("fused denoiser step");
    for fixture in FIXTURES {
        let w = fixture_weights(fixture);
        let model = humanflow::HumanFlow::load(g, &w).unwrap();
        let m = model.motion().unwrap();
        let c = m.config();
        let spec = &w.manifest().motion.as_ref().unwrap().denoiser;
        let fused = &Denoiser::load_fused(g, &w, spec, c).unwrap();
        assert!(fused.is_fused(), "{fixture}: the kernel covers the fixture");
        let layers = Denoiser::load_unfused(g, &w, spec, c).unwrap();
        assert!(!layers.is_fused());
        let (batch, tok, d) = (3, c.latent_tokens, c.latent_dim);
        let ds = c.scene_encoder.out_features;
        let zn = upload(
            "z_noisy",
            &[batch, tok, d],
            &r.vec(batch * tok * d, -1.0, 1.0),
        );
        let x = upload("x_t", &[batch, tok, d], &r.vec(batch * tok * d, -1.5, 1.5));
        let eps = upload("eps", &[batch, tok, d], &r.vec(batch * tok * d, -2.0, 2.0));
        // The branches (one scene row for the batch, no noise, no update) on the small fixture;
        // the paper fixture checks the kernel at its size on the main path (a batch of scene
        // rows, with noise), each other variant of it being one more shader to compile.
        let full = fixture == FIXTURES[0];
        let scene_rows_cases: &[usize] = if full { &[1, batch] } else { &[batch] };
        for &scene_rows in scene_rows_cases {
            let zs = upload(
                "z_scene",
                &[scene_rows, ds],
                &r.vec(scene_rows * ds, -1.0, 1.0),
            );
            let ts = &c.diffusion.inference_timesteps;
            let (t, t_s) = (ts[1], ts[2]);
            let ab = m.alphas_cumprod();
            for (what, update) in [
                (
                    "noise",
                    Some((DdpmStep::new(ab[t], ab[t_s], true), Some(&eps))),
                ),
                (
                    "no noise",
                    Some((DdpmStep::new(ab[t], ab[t_s], false), None)),
                ),
                ("no update", None),
            ]
            .into_iter()
            .take(if full { 3 } else { 1 })
            {
                let mut outs = Vec::new();
                for den in [fused, &layers] {
                    let mut p = Program::new();
                    let cond = den
                        .record_conditioning(g, &mut p, &zn, &zs, batch, tok)
                        .unwrap();
                    let step = &den.step_constants(g, &[t], tok).unwrap()[0];
                    let (x0, next) = den
                        .record_planned_step(g, &mut p, &cond, &x, step, update, batch, tok)
                        .unwrap();
                    assert_eq!(next.is_some(), update.is_some());
                    let ti = Tensor::from_u32(g, "t", &[batch], &vec![t as u32; batch]).unwrap();
                    let per_sample = den
                        .record_step(g, &mut p, &cond, &x, &ti, batch, tok)
                        .unwrap();
                    for o in [&x0, &per_sample].into_iter().chain(next.as_ref()) {
                        p.keep(o);
                    }
                    p.run(g).unwrap();
                    let read = |t: &Tensor| t.read_f32(g).unwrap();
                    outs.push((read(&x0), next.as_ref().map(read), read(&per_sample)));
                    if den.is_fused() {
                        let steps = p
                            .labels()
                            .filter(|l| l.starts_with("denoiser.step"))
                            .count();
                        assert_eq!(steps, 2, "{fixture}: one dispatch per step");
                    }
                }
                let f64s = |v: &[f32]| v.iter().map(|&v| v as f64).collect::<Vec<_>>();
                let what = format!("{fixture} {what}, {scene_rows} scene rows");
                let (a, b) = (&outs[0], &outs[1]);
                check_values(&format!("{what}: fused x̂0"), &a.0, &f64s(&b.0), 1e-5);
                if let (Some(an), Some(bn)) = (&a.1, &b.1) {
                    check_values(&format!("{what}: fused x_s"), an, &f64s(bn), 1e-5);
                }
                check_values(
                    &format!("{what}: fused per-sample step"),
                    &a.2,
                    &f64s(&b.2),
                    1e-5,
                );
            }
        }
    }
}
