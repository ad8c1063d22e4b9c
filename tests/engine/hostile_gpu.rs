//! Hostile values at the engine's public entries (on the adapter): non-finite inputs are
//! refused, never turned into plausible outputs; a sample count over the adapter's limits is a
//! typed error before anything is recorded; `verify` fails when it compares nothing or when a
//! group's shapes disagree.

use crate::common;

use std::collections::HashMap;
use std::path::Path;

use common::gpu;
use humanflow::sampling::ddpm::TrackForecastPlan;
use humanflow::verify::{verify, Golden};
use humanflow::weights::Weights;
use humanflow::HumanFlow;

fn small() -> HumanFlow {
    let w = Weights::load(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/small/model.safetensors"),
    )
    .unwrap();
    HumanFlow::load(gpu(), &w).unwrap()
}

fn assert_not_finite_error<T: std::fmt::Debug>(what: &str, r: humanflow::Result<T>) {
    match r {
        Ok(v) => panic!("{what}: a non-finite input gave an output: {v:?}"),
        Err(e) => {
            let m = e.to_string();
            assert!(m.contains("not finite"), "{what}: {m}");
        }
    }
}

#[test]
fn non_finite_inputs_are_refused_at_every_entry() {
    let model = small();
    let m = model.motion().unwrap();
    let c = m.config().clone();
    let (w, f_in, f_obs) = (c.window, c.encoder.in_features, c.noisy_encoder.in_features);
    let (tok, d, ds) = (c.latent_tokens, c.latent_dim, c.scene_encoder.out_features);
    let voxels: usize = c.scene_encoder.grid.iter().product();
    let g = gpu();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        let mut x = vec![0.1f32; w * f_in];
        x[7] = bad;
        assert_not_finite_error("encode", model.encode(g, &x));
        let mut obs = vec![0.1f32; w * f_obs];
        obs[w * f_obs - 1] = bad; // a mask entry
        assert_not_finite_error("encode_noisy", model.encode_noisy(g, &obs));
        let mut z = vec![0.0f32; tok * d];
        z[3] = bad;
        assert_not_finite_error("decode", model.decode(g, &z));
        let mut grid = vec![0.0f32; voxels];
        grid[voxels / 2] = bad;
        assert_not_finite_error("encode_scene", model.encode_scene(g, &grid));
        let zs = vec![0.0f32; ds];
        assert_not_finite_error("sample", model.sample(g, &z, &zs, None, 0));
        let ok_z = vec![0.0f32; tok * d];
        let mut noise = vec![0.0f32; humanflow::sampling::ddpm::noise_rows(m) * tok * d];
        noise[5] = bad;
        assert_not_finite_error(
            "sample (noise)",
            model.sample(g, &ok_z, &zs, Some(&noise), 0),
        );
        // A planned call: the same rule on every run.
        let plan = TrackForecastPlan::new(g, m, 2).unwrap();
        let obs_ok = vec![0.1f32; w * f_obs];
        assert_not_finite_error(
            "TrackForecastPlan::run (grid)",
            plan.run(g, &obs_ok, &grid, 1),
        );
        assert!(plan.run(g, &obs_ok, &vec![0.0; voxels], 1).is_ok());
        if let Ok(p) = model.policy() {
            let pc = p.config().clone();
            let mut state = vec![0.0f32; 8];
            state[6] = bad;
            assert_not_finite_error(
                "act",
                model.act(
                    g,
                    &vec![0.0; pc.latent_tokens * pc.latent_dim],
                    &vec![0.0; pc.latent_dim],
                    &state,
                    None,
                    0,
                ),
            );
        }
    }
}

#[test]
fn too_many_samples_is_a_typed_error_naming_the_limit() {
    let model = small();
    let m = model.motion().unwrap();
    let e = TrackForecastPlan::new(gpu(), m, 50_000_000)
        .err()
        .expect("50 M samples planned");
    let msg = e.to_string();
    assert!(
        msg.contains("max_storage_buffer_binding_size") && msg.contains("at most"),
        "{msg}"
    );
    // The GPU still works afterwards, and a plan that fits still runs.
    assert!(TrackForecastPlan::new(gpu(), m, 3).is_ok());
}

/// A safetensors file of named f32 tensors.
fn safetensors(tensors: &[(&str, Vec<usize>, Vec<f32>)]) -> Vec<u8> {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, s, v)| {
            (
                n.to_string(),
                safetensors::tensor::TensorView::new(
                    safetensors::Dtype::F32,
                    s.clone(),
                    bytemuck::cast_slice(v),
                )
                .unwrap(),
            )
        })
        .collect();
    safetensors::serialize(views, None::<HashMap<String, String>>).unwrap()
}

#[test]
fn verify_fails_when_it_compares_nothing_or_shapes_disagree() {
    let model = small();
    let empty = Golden::from_bytes("empty.safetensors", &safetensors(&[])).unwrap();
    let e = verify(gpu(), &model, &empty).unwrap_err().to_string();
    assert!(e.contains("holds no group"), "{e}");

    // A policy group whose velocity has one row for a batch of two.
    let pc = model.policy().unwrap().config().clone();
    let b = 2;
    let golden = safetensors(&[
        ("policy.goal", vec![b, 3], vec![0.1; b * 3]),
        ("policy.velocity", vec![1, 3], vec![0.0; 3]),
        ("policy.pitch", vec![b], vec![0.0; b]),
        ("policy.roll", vec![b], vec![0.0; b]),
        (
            "policy.z_noisy",
            vec![b, pc.latent_tokens, pc.latent_dim],
            vec![0.0; b * pc.latent_tokens * pc.latent_dim],
        ),
        (
            "policy.z_scene",
            vec![b, pc.latent_dim],
            vec![0.0; b * pc.latent_dim],
        ),
        ("policy.y0", vec![b, pc.y_len()], vec![0.0; b * pc.y_len()]),
        (
            "policy.output",
            vec![b, pc.horizon, pc.controls],
            vec![0.0; b * pc.y_len()],
        ),
    ]);
    let g = Golden::from_bytes("bad-policy.safetensors", &golden).unwrap();
    let e = verify(gpu(), &model, &g).unwrap_err().to_string();
    assert!(e.contains("policy.velocity holds 3 values"), "{e}");
}
