//! Parity with the PyTorch reference on the committed fixtures (tests/fixtures, made by
//! `python tools/make_fixtures.py`): every golden group — E, E_B, D, E_S, one denoiser step, a
//! whole sampling run with injected noise, and the policy's act() — at the paper's sizes and at
//! a smaller configuration of other sizes, and that one with the trajectory path (`path`:
//! E, E_B and D each with their path module) and that one with one down block (`tokens`: twice
//! the latent tokens), within 1e-4 relative (max |engine − reference| /
//! max |reference|). Plus the seeded paths the golden files cannot cover.

use crate::common;

use common::gpu;
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::verify::{verify, Golden};
use humanflow::weights::Weights;
use humanflow::HumanFlow;

const TOLERANCE: f64 = 1e-4;

fn fixture(name: &str, file: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
        .join(file)
}

fn parity(name: &str) {
    // The paper-size engine file is committed gzip-compressed.
    let file = if name == "paper" {
        "model.safetensors.gz"
    } else {
        "model.safetensors"
    };
    let w = Weights::load(fixture(name, file)).unwrap();
    let g = Golden::load(fixture(name, "golden.safetensors")).unwrap();
    assert_eq!(
        g.groups(),
        [
            "encoder",
            "noisy_encoder",
            "decoder",
            "scene_encoder",
            "denoiser",
            "sample",
            "policy"
        ]
    );
    let model = HumanFlow::load(gpu(), &w).unwrap();
    let results = verify(gpu(), &model, &g).unwrap();
    assert_eq!(results.len(), 8);
    for r in &results {
        eprintln!(
            "{name}: {} max abs {:.2e} relative {:.2e}",
            r.output, r.max_abs, r.relative
        );
        assert!(
            r.relative <= TOLERANCE,
            "{name}: {} relative error {:.3e} > {TOLERANCE:.0e}",
            r.output,
            r.relative
        );
    }
}

#[test]
fn small_config_matches_the_reference() {
    parity("small");
}

#[test]
fn paper_config_matches_the_reference() {
    parity("paper");
}

#[test]
fn trajectory_path_config_matches_the_reference() {
    let w = Weights::load(fixture("path", "model.safetensors")).unwrap();
    let m = w.config().motion.as_ref().unwrap();
    assert_eq!((m.path_dim(), m.pose_dim()), (24, 64));
    parity("path");
}

#[test]
fn one_down_block_config_matches_the_reference() {
    // `tokens`: the `path` configuration with one stride-2 block in E and E_B and one up block
    // in D, so twice the latent tokens (README, Latent tokens).
    let w = Weights::load(fixture("tokens", "model.safetensors")).unwrap();
    let m = w.config().motion.as_ref().unwrap();
    assert_eq!(
        (
            m.encoder.down_blocks,
            m.decoder.up_blocks,
            m.latent_tokens * 2,
            m.window
        ),
        (1, 1, m.window, m.window)
    );
    parity("tokens");
}

#[test]
fn seeded_sampling_is_repeatable_and_seed_dependent() {
    let w = Weights::load(fixture("small", "model.safetensors")).unwrap();
    let model = HumanFlow::load(gpu(), &w).unwrap();
    let m = model.motion().unwrap().config().clone();
    let s = 3;
    let n = s * m.latent_tokens * m.latent_dim;
    let mut r = common::rng("seeded sampling");
    let z = r.vec(n, -1.0, 1.0);
    let zs = r.vec(m.scene_encoder.out_features, -1.0, 1.0);
    let (a, ma) = model.sample(gpu(), &z, &zs, None, 7).unwrap();
    let (b, _) = model.sample(gpu(), &z, &zs, None, 7).unwrap();
    let (c, _) = model.sample(gpu(), &z, &zs, None, 8).unwrap();
    assert_eq!(a, b, "same seed, same samples");
    assert_ne!(a, c, "another seed, other samples");
    assert!(a.iter().chain(&ma).all(|v| v.is_finite()));
    // The samples of one batch differ from each other (each draws its own noise).
    let per = m.latent_tokens * m.latent_dim;
    assert_ne!(a[..per], a[per..2 * per]);
}

#[test]
fn track_forecast_plan_runs_many_times() {
    let w = Weights::load(fixture("small", "model.safetensors")).unwrap();
    let model = HumanFlow::load(gpu(), &w).unwrap();
    let m = model.motion().unwrap();
    let c = m.config();
    let plan = TrackForecastPlan::new(gpu(), m, 4).unwrap();
    let mut r = common::rng("track forecast");
    let obs = r.vec(c.window * c.noisy_encoder.in_features, -1.0, 1.0);
    let grid: Vec<f32> = (0..c.scene_encoder.grid.iter().product::<usize>())
        .map(|_| r.uniform(0.0, 3.0).floor() - 1.0)
        .collect();
    let out1 = plan.run(gpu(), &obs, &grid, 1).unwrap();
    let out2 = plan.run(gpu(), &obs, &grid, 1).unwrap();
    let out3 = plan.run(gpu(), &obs, &grid, 2).unwrap();
    assert_eq!(out1.len(), 4 * c.window * c.decoder.out_features);
    assert_eq!(out1, out2);
    assert_ne!(out1, out3);
    // The plan equals the one-call path: E_B, E_S, then sampling with the same seed.
    let z1 = model.encode_noisy(gpu(), &obs).unwrap();
    let zs = model.encode_scene(gpu(), &grid).unwrap();
    let z: Vec<f32> = z1.iter().copied().cycle().take(4 * z1.len()).collect();
    let (_, motion) = model.sample(gpu(), &z, &zs, None, 1).unwrap();
    common::check_values(
        "track+forecast plan vs one-call path",
        &out1,
        &motion.iter().map(|&v| v as f64).collect::<Vec<_>>(),
        1e-5,
    );
}

#[test]
fn bad_model_inputs_are_typed_errors() {
    let w = Weights::load(fixture("small", "model.safetensors")).unwrap();
    let model = HumanFlow::load(gpu(), &w).unwrap();
    let e = model.encode(gpu(), &[0.0; 7]).unwrap_err();
    assert!(
        e.to_string().contains("encode") && e.to_string().contains("7 values"),
        "{e}"
    );
    let c = model.motion().unwrap().config().clone();
    let n = c.latent_tokens * c.latent_dim;
    let e = model
        .denoise_step(
            gpu(),
            &vec![0.0; n],
            &vec![0.0; n],
            &[c.diffusion.train_steps as u32],
            &vec![0.0; c.scene_encoder.out_features],
        )
        .unwrap_err();
    assert!(e.to_string().contains("past the"), "{e}");
    let e = model
        .act(gpu(), &[0.0; 3], &[0.0; 3], &[0.0; 8], None, 0)
        .unwrap_err();
    assert!(e.to_string().contains("z_noisy"), "{e}");
}
