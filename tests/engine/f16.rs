//! f16 weight storage in the linear kernels (products and sums in f32): lossless on weights that
//! are f16 values (an f16 engine file, the shipped default), a stated error when f32 weights are
//! rounded, and a clean f32 fallback where the adapter has no shader-f16.

use crate::common;

use common::{check_values, rng};
use humanflow::gpu::{F16Weights, GpuOptions};
use humanflow::ops::linear::Linear;
use humanflow::ops::Activation;
use humanflow::reference;
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::weights::Weights;
use humanflow::{Gpu, HumanFlow, Program, Tensor};

fn gpu_with(f16: F16Weights) -> Gpu {
    Gpu::with_options(&GpuOptions {
        f16_weights: f16,
        ..GpuOptions::from_env()
    })
    .expect("an adapter")
}

fn run_linear(
    g: &Gpu,
    w: &[f32],
    b: &[f32],
    x: &[f32],
    m: usize,
    k: usize,
    n: usize,
) -> (Vec<f32>, bool) {
    let l = Linear::new(g, "f16 test", w, Some(b), k, n, Activation::Gelu).unwrap();
    let xt = Tensor::from_f32(g, "x", &[m, k], x).unwrap();
    let y = Tensor::zeros(g, "y", &[m, n]);
    y.poison(g);
    let mut p = Program::new();
    l.record(g, &mut p, &xt, &y, m).unwrap();
    p.run(g).unwrap();
    (y.read_f32(g).unwrap(), l.uses_f16())
}

#[test]
fn f16_weights_match_f32_and_the_reference() {
    let exact = gpu_with(F16Weights::Exact);
    let never = gpu_with(F16Weights::Never);
    let always = gpu_with(F16Weights::Always);
    let has = exact.report().shader_f16;
    eprintln!("adapter {}: shader-f16 {has}", exact.adapter_name());
    let mut r = rng("f16 linear");
    // Shapes off the tiles: K both a multiple of 4 (the vec4-x kernel) and not.
    for (m, k, n) in [(13, 36, 21), (7, 33, 70), (120, 256, 257)] {
        let w32 = r.vec(n * k, -0.5, 0.5);
        let w16: Vec<f32> = w32
            .iter()
            .map(|&v| half::f16::from_f32(v).to_f32())
            .collect();
        let b = r.vec(n, -0.2, 0.2);
        let x = r.vec(m * k, -1.0, 1.0);
        // f32 accumulation: its rounding error grows like √K (2e-6 at K = 36; a seed at K = 256
        // reached 2.6e-6).
        let tol = 2e-6 * (k as f64 / 36.0).sqrt().max(1.0);
        let want = |w: &[f32]| -> Vec<f64> {
            let mut out = Vec::with_capacity(m * n);
            for i in 0..m {
                for o in 0..n {
                    let s = b[o] as f64
                        + (0..k)
                            .map(|j| w[o * k + j] as f64 * x[i * k + j] as f64)
                            .sum::<f64>();
                    out.push(reference::activate(Activation::Gelu, s));
                }
            }
            out
        };
        // Weights that are f16 values: f16 storage where the adapter has it, and lossless.
        let (got16, used) = run_linear(&exact, &w16, &b, &x, m, k, n);
        assert_eq!(used, has, "[{m}×{k}]·[{k}×{n}]: f16 storage iff shader-f16");
        let (got32, used32) = run_linear(&never, &w16, &b, &x, m, k, n);
        assert!(!used32);
        let ref16 = want(&w16);
        check_values(
            &format!("f16 storage {m}×{k}×{n} vs f64"),
            &got16,
            &ref16,
            tol,
        );
        let f32_path: Vec<f64> = got32.iter().map(|&v| v as f64).collect();
        check_values(
            &format!("f16 storage {m}×{k}×{n} vs f32 storage"),
            &got16,
            &f32_path,
            1e-6,
        );
        // f32 weights that are not f16 values stay f32 under Exact …
        let (_, used) = run_linear(&exact, &w32, &b, &x, m, k, n);
        assert!(!used, "Exact must not round f32 weights");
        // … and under Always are rounded: the error is that of the rounded weights.
        let (lossy, used) = run_linear(&always, &w32, &b, &x, m, k, n);
        assert_eq!(used, has);
        if has {
            check_values(
                &format!("Always {m}×{k}×{n} vs f64 of the rounded weights"),
                &lossy,
                &ref16,
                tol,
            );
            let (abs, rel, _) = reference::compare(&lossy, &want(&w32));
            eprintln!("Always {m}×{k}×{n}: vs f32 weights {rel:.2e} relative ({abs:.2e} abs)");
            assert!(rel < 5e-3, "f16 rounding error {rel} beyond its bound");
        }
    }
}

/// The shipped default weights are an f16 file: f16 storage gives the f32-storage results.
#[test]
fn the_shipped_f16_file_tracks_the_same_with_f16_storage() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/weights/humanflow-default.safetensors.gz"
    );
    let w = Weights::load(path).unwrap();
    let mut outs = Vec::new();
    for mode in [F16Weights::Exact, F16Weights::Never] {
        let g = gpu_with(mode);
        let model = HumanFlow::load(&g, &w).unwrap();
        let m = model.motion().unwrap();
        let c = m.config();
        let plan = TrackForecastPlan::new(&g, m, 2).unwrap();
        let mut obs = Vec::new();
        for t in 0..c.window {
            obs.extend(
                m.mean_pose()
                    .iter()
                    .enumerate()
                    .map(|(i, v)| v + if i % 3 == 0 { 0.05 * t as f32 } else { 0.0 }),
            );
            obs.extend(std::iter::repeat_n(
                if t < 30 { 1.0 } else { 0.0 },
                c.joints,
            ));
        }
        let grid = vec![c.scene_encoder.values.unknown; c.scene_encoder.grid.iter().product()];
        outs.push(plan.run(&g, &obs, &grid, 5).unwrap());
    }
    let worst = outs[0]
        .iter()
        .zip(&outs[1])
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    eprintln!("shipped weights, f16 vs f32 storage: max |Δ| {worst:.2e} m");
    assert!(
        worst < 1e-5,
        "f16 storage of f16 weights changed the motion by {worst} m"
    );
}
