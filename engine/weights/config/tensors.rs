//! The tensors an engine file of a config holds (SPEC §8), with their shapes.

use super::*;

impl Config {
    /// name → shape of every tensor the file must hold (SPEC §8), in a stable order.
    pub fn expected_tensors(&self) -> Vec<(String, Vec<usize>)> {
        let mut out: Vec<(String, Vec<usize>)> = Vec::new();
        let mut put = |n: String, s: Vec<usize>| out.push((n, s));
        fn layer(put: &mut dyn FnMut(String, Vec<usize>), prefix: &str, t: &TransformerConfig) {
            let (d, ff) = (t.d_model, t.ff);
            for (n, s) in [
                ("self_attn.in_proj_weight", vec![3 * d, d]),
                ("self_attn.in_proj_bias", vec![3 * d]),
                ("self_attn.out_proj.weight", vec![d, d]),
                ("self_attn.out_proj.bias", vec![d]),
                ("linear1.weight", vec![ff, d]),
                ("linear1.bias", vec![ff]),
                ("linear2.weight", vec![d, ff]),
                ("linear2.bias", vec![d]),
                ("norm1.weight", vec![d]),
                ("norm1.bias", vec![d]),
                ("norm2.weight", vec![d]),
                ("norm2.bias", vec![d]),
            ] {
                put(format!("{prefix}{n}"), s);
            }
        }
        fn linear(put: &mut dyn FnMut(String, Vec<usize>), name: &str, i: usize, o: usize) {
            put(format!("{name}.weight"), vec![o, i]);
            put(format!("{name}.bias"), vec![o]);
        }
        fn conv1d(
            put: &mut dyn FnMut(String, Vec<usize>),
            name: &str,
            i: usize,
            o: usize,
            k: usize,
        ) {
            put(format!("{name}.weight"), vec![o, i, k]);
            put(format!("{name}.bias"), vec![o]);
        }
        // An encoder's down blocks, or a decoder's up blocks and projection, at width `w`.
        fn down(put: &mut dyn FnMut(String, Vec<usize>), part: &str, e: &EncoderConfig, w: usize) {
            let mut i = e.in_features;
            for b in 0..e.down_blocks {
                conv1d(put, &format!("{part}.down.{b}.c1"), i, w, 3);
                conv1d(put, &format!("{part}.down.{b}.c2"), w, w, 1);
                i = w;
            }
        }
        fn up(put: &mut dyn FnMut(String, Vec<usize>), part: &str, d: &DecoderConfig, w: usize) {
            for b in 0..d.up_blocks {
                conv1d(put, &format!("{part}.up.{b}.c1"), w, w, 3);
                conv1d(put, &format!("{part}.up.{b}.c2"), w, w, 1);
            }
            conv1d(put, &format!("{part}.proj"), w, d.out_features, 1);
        }
        if let Some(m) = &self.motion {
            let d = m.pose_dim();
            for (part, e) in [("encoder", &m.encoder), ("noisy_encoder", &m.noisy_encoder)] {
                down(&mut put, part, e, d);
                for l in 0..e.transformer.layers {
                    layer(&mut put, &format!("{part}.tf.layers.{l}."), &e.transformer);
                }
            }
            for l in 0..m.decoder.transformer.layers {
                layer(
                    &mut put,
                    &format!("decoder.tf.layers.{l}."),
                    &m.decoder.transformer,
                );
            }
            up(&mut put, "decoder", &m.decoder, d);
            if let Some(path) = &m.path {
                let w = path.latent_dim;
                down(&mut put, "path_encoder", &m.encoder, w);
                down(&mut put, "noisy_path_encoder", &m.noisy_encoder, w);
                up(&mut put, "path_decoder", &m.decoder, w);
            }
            let d = m.latent_dim;
            let s = &m.scene_encoder;
            let mut i = 1;
            for (n, &c) in s.channels.iter().enumerate() {
                put(
                    format!("scene_encoder.net.{}.weight", 2 * n),
                    vec![c, i, 3, 3, 3],
                );
                put(format!("scene_encoder.net.{}.bias", 2 * n), vec![c]);
                i = c;
            }
            linear(&mut put, "scene_encoder.fc", i, s.out_features);
            let den = &m.denoiser;
            let dm = den.transformer.d_model;
            let steps = m.diffusion.train_steps;
            linear(&mut put, "denoiser.inp", 2 * d, dm);
            put("denoiser.t_emb.weight".into(), vec![steps, den.t_embed_dim]);
            linear(&mut put, "denoiser.t_mlp.0", den.t_embed_dim, dm);
            linear(&mut put, "denoiser.t_mlp.2", dm, dm);
            for l in 0..den.transformer.layers {
                layer(&mut put, &format!("denoiser.layers.{l}."), &den.transformer);
            }
            if den.film {
                for l in 0..den.transformer.layers {
                    linear(
                        &mut put,
                        &format!("denoiser.film.{l}"),
                        s.out_features,
                        2 * dm,
                    );
                }
            }
            linear(&mut put, "denoiser.out", dm, d);
            put("schedule.alphas_cumprod".into(), vec![steps]);
            put("mean_pose".into(), vec![m.joints, 3]);
        }
        if let Some(p) = &self.policy {
            for mlp in ["policy.cm", "policy.cs"] {
                let mut i = p.latent_dim;
                for (n, &o) in p.token_mlp.iter().enumerate() {
                    linear(&mut put, &format!("{mlp}.{}", 2 * n), i, o);
                    i = o;
                }
            }
            let mut i = p.input_features();
            for (n, &o) in p
                .hidden
                .iter()
                .chain(std::iter::once(&p.y_len()))
                .enumerate()
            {
                linear(&mut put, &format!("policy.net.{}", 2 * n), i, o);
                i = o;
            }
            put("policy_norm.y_mean".into(), vec![p.y_len()]);
            put("policy_norm.y_std".into(), vec![p.y_len()]);
        }
        out
    }
}
