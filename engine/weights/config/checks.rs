//! What the engine checks of a config before it plans anything: every size within
//! [`Limits`] (`engine/weights/limits.json`), and the relations
//! between sizes ([`Config::problems`]), every problem at once.

use super::*;

fn check_transformer(problems: &mut Vec<String>, at: &str, t: &TransformerConfig) {
    if t.heads == 0 || !t.d_model.is_multiple_of(t.heads) {
        problems.push(format!(
            "{at}: d_model {} does not divide into {} heads",
            t.d_model, t.heads
        ));
    } else if t.d_model / t.heads > limits().head_dim {
        problems.push(format!(
            "{at}: head dimension {} exceeds the engine's {}",
            t.d_model / t.heads,
            limits().head_dim
        ));
    }
    if t.activation.get().is_none() {
        problems.push(format!(
            "{at}: unknown activation {:?} ({})",
            t.activation.name(),
            Activation::expected()
        ));
    }
    if t.layers == 0 || t.ff == 0 {
        problems.push(format!("{at}: layers and ff must be ≥ 1"));
    }
}

/// The largest value of each size the engine plans (bounds that keep every derived size, buffer
/// and loop finite before anything is allocated), from `engine/weights/limits.json`. The
/// exporter asks the engine ([`Config::from_json_checked`], through the Python package).
#[derive(Debug, Clone, Deserialize)]
pub struct Limits {
    /// Transformer layers per stack.
    pub layers: usize,
    /// Model width (d_model, latent_dim, t_embed_dim, out_features, MLP widths, channels).
    pub width: usize,
    /// Feed-forward width.
    pub ff: usize,
    /// Attention heads.
    pub heads: usize,
    /// Head dimension (d_model / heads) the attention kernel handles.
    pub head_dim: usize,
    /// Down or up blocks (each halves or doubles the frames).
    pub blocks: usize,
    /// Frames of a window (and latent tokens).
    pub window: usize,
    /// Joints.
    pub joints: usize,
    /// Voxels of the scene grid along one axis.
    pub grid_axis: usize,
    /// Voxels of the scene grid in all.
    pub grid_voxels: usize,
    /// Conv3d layers of the scene encoder.
    pub conv_layers: usize,
    /// Diffusion training steps.
    pub train_steps: usize,
    /// Policy MLP layers (token MLP or hidden).
    pub mlp_layers: usize,
    /// Euler steps of the policy.
    pub euler_steps: usize,
    /// Policy horizon and controls (each).
    pub horizon: usize,
}

/// The limits of `engine/weights/limits.json` (compiled in).
pub fn limits() -> &'static Limits {
    static L: std::sync::OnceLock<Limits> = std::sync::OnceLock::new();
    L.get_or_init(|| {
        #[derive(Deserialize)]
        struct File {
            #[serde(rename = "_comment")]
            _comment: String,
            #[serde(flatten)]
            limits: Limits,
        }
        let f: File = serde_json::from_str(include_str!("../limits.json"))
            .expect("engine/weights/limits.json is part of the crate and parses");
        assert_eq!(
            f.limits.head_dim,
            crate::ops::attention::MAX_HEAD_DIM,
            "limits.json head_dim must equal the attention kernel's MAX_HEAD_DIM"
        );
        f.limits
    })
}

fn bound(p: &mut Vec<String>, key: &str, v: usize, lo: usize, hi: usize) {
    if v < lo || v > hi {
        p.push(format!("{key} = {v} is outside {lo}..={hi}"));
    }
}

fn bound_transformer(p: &mut Vec<String>, at: &str, t: &TransformerConfig) {
    let l = limits();
    bound(p, &format!("{at}.d_model"), t.d_model, 1, l.width);
    bound(p, &format!("{at}.layers"), t.layers, 1, l.layers);
    bound(p, &format!("{at}.heads"), t.heads, 1, l.heads);
    bound(p, &format!("{at}.ff"), t.ff, 1, l.ff);
    if !(t.layer_norm_eps.is_finite() && t.layer_norm_eps > 0.0 && t.layer_norm_eps < 1.0) {
        p.push(format!(
            "{at}.layer_norm_eps = {} must be in (0, 1)",
            t.layer_norm_eps
        ));
    }
    if !(t.dropout >= 0.0 && t.dropout < 1.0) {
        p.push(format!("{at}.dropout = {} must be in [0, 1)", t.dropout));
    }
}

impl Config {
    /// Sizes and values out of the ranges the engine can plan ([`limits()`]); these are checked
    /// first, since the other checks compute with them.
    fn out_of_bounds(&self) -> Vec<String> {
        let l = limits();
        let (joints, window, width, blocks) = (l.joints, l.window, l.width, l.blocks);
        let (grid_axis, grid_voxels, conv_layers) = (l.grid_axis, l.grid_voxels, l.conv_layers);
        let (train_steps, horizon, euler_steps, mlp_layers) =
            (l.train_steps, l.horizon, l.euler_steps, l.mlp_layers);
        let mut p = Vec::new();
        if let Some(m) = &self.motion {
            bound(&mut p, "motion.joints", m.joints, 1, joints);
            bound(&mut p, "motion.window", m.window, 1, window);
            bound(&mut p, "motion.latent_dim", m.latent_dim, 1, width);
            bound(&mut p, "motion.latent_tokens", m.latent_tokens, 1, window);
            if let Some(path) = &m.path {
                bound(&mut p, "motion.path.latent_dim", path.latent_dim, 1, width);
            }
            if let Some(f) = &m.follow {
                for (key, v, hi) in [
                    ("motion.follow.prior", f.prior, 1.0),
                    ("motion.follow.sigma", f.sigma, m.window as f64),
                ] {
                    if !(v.is_finite() && (0.0..=hi).contains(&v)) {
                        p.push(format!("{key} = {v} is outside 0..={hi}"));
                    }
                }
            }
            for (name, e) in [
                ("motion.encoder", &m.encoder),
                ("motion.noisy_encoder", &m.noisy_encoder),
            ] {
                bound(
                    &mut p,
                    &format!("{name}.in_features"),
                    e.in_features,
                    1,
                    width,
                );
                bound(
                    &mut p,
                    &format!("{name}.down_blocks"),
                    e.down_blocks,
                    0,
                    blocks,
                );
                bound_transformer(&mut p, &format!("{name}.transformer"), &e.transformer);
            }
            let d = &m.decoder;
            bound(
                &mut p,
                "motion.decoder.out_features",
                d.out_features,
                1,
                width,
            );
            bound(&mut p, "motion.decoder.up_blocks", d.up_blocks, 0, blocks);
            bound_transformer(&mut p, "motion.decoder.transformer", &d.transformer);
            let s = &m.scene_encoder;
            for (a, &n) in ["x", "y", "z"].iter().zip(&s.grid) {
                bound(
                    &mut p,
                    &format!("motion.scene_encoder.grid.{a}"),
                    n,
                    1,
                    grid_axis,
                );
            }
            if s.grid.iter().all(|&n| (1..=grid_axis).contains(&n)) {
                bound(
                    &mut p,
                    "motion.scene_encoder.grid voxels",
                    s.grid.iter().product(),
                    1,
                    grid_voxels,
                );
            }
            if !(s.voxel_size.is_finite() && s.voxel_size > 0.0) {
                p.push(format!(
                    "motion.scene_encoder.voxel_size = {} must be a positive number of metres",
                    s.voxel_size
                ));
            }
            if s.origin.iter().any(|c| !c.is_finite()) {
                p.push("motion.scene_encoder.origin is not finite".into());
            }
            let v = &s.values;
            if ![v.occupied, v.unknown, v.free]
                .iter()
                .all(|x| x.is_finite())
            {
                p.push("motion.scene_encoder.values are not finite".into());
            }
            bound(
                &mut p,
                "motion.scene_encoder.channels (layers)",
                s.channels.len(),
                1,
                conv_layers,
            );
            for (i, &c) in s.channels.iter().enumerate() {
                bound(
                    &mut p,
                    &format!("motion.scene_encoder.channels[{i}]"),
                    c,
                    1,
                    width,
                );
            }
            bound(
                &mut p,
                "motion.scene_encoder.out_features",
                s.out_features,
                1,
                width,
            );
            bound(
                &mut p,
                "motion.denoiser.t_embed_dim",
                m.denoiser.t_embed_dim,
                1,
                width,
            );
            bound_transformer(
                &mut p,
                "motion.denoiser.transformer",
                &m.denoiser.transformer,
            );
            let d = &m.diffusion;
            bound(
                &mut p,
                "motion.diffusion.train_steps",
                d.train_steps,
                1,
                train_steps,
            );
            bound(
                &mut p,
                "motion.diffusion.inference_timesteps (count)",
                d.inference_timesteps.len(),
                1,
                d.train_steps.clamp(1, train_steps),
            );
            if !(d.beta_start.is_finite()
                && d.beta_end.is_finite()
                && d.beta_start > 0.0
                && d.beta_end < 1.0
                && d.beta_start <= d.beta_end)
            {
                p.push(format!(
                    "motion.diffusion: beta_start {} and beta_end {} must satisfy 0 < beta_start ≤ beta_end < 1",
                    d.beta_start, d.beta_end
                ));
            }
        }
        if let Some(pc) = &self.policy {
            bound(&mut p, "policy.latent_dim", pc.latent_dim, 1, width);
            bound(&mut p, "policy.latent_tokens", pc.latent_tokens, 1, window);
            bound(&mut p, "policy.horizon", pc.horizon, 1, horizon);
            bound(&mut p, "policy.controls", pc.controls, 1, horizon);
            bound(&mut p, "policy.euler_steps", pc.euler_steps, 1, euler_steps);
            if pc.conditioning == PolicyConditioning::PastJoints {
                if pc.latent_dim < PAST_JOINT_FEATURES {
                    p.push(format!(
                        "policy.latent_dim {}: past_joints tokens hold 88 values (22 joints × 3 and their mask)",
                        pc.latent_dim
                    ));
                }
                if pc.human_position {
                    p.push(
                        "policy: human_position and conditioning past_joints exclude each other (past joints already say where the human is)"
                            .into(),
                    );
                }
            }
            for (key, list) in [
                ("policy.token_mlp", &pc.token_mlp),
                ("policy.hidden", &pc.hidden),
            ] {
                bound(
                    &mut p,
                    &format!("{key} (layers)"),
                    list.len(),
                    1,
                    mlp_layers,
                );
                for (i, &w) in list.iter().enumerate() {
                    bound(&mut p, &format!("{key}[{i}]"), w, 1, width);
                }
            }
        }
        p
    }

    /// A config given as JSON text (what an exporter holds), read and checked as an engine
    /// file's is: the config where the engine accepts it, or every problem (a key the engine
    /// does not read, a value out of bounds, an inconsistency), in the words the engine uses.
    pub fn from_json_checked(json: &str) -> std::result::Result<Config, Vec<String>> {
        let mut de = serde_json::Deserializer::from_str(json);
        let cfg: Config = serde_path_to_error::deserialize(&mut de).map_err(|e| {
            let at = e.path().to_string();
            // The position is in a JSON text the user did not write (the exporter's dump).
            let text = e.into_inner().to_string();
            let inner = match text.rfind(" at line ") {
                Some(i) => &text[..i],
                None => &text,
            };
            if at.is_empty() || at == "." {
                vec![format!("config does not parse: {inner}")]
            } else {
                vec![format!("config key '{at}': {inner}")]
            }
        })?;
        let p = cfg.problems();
        if p.is_empty() {
            Ok(cfg)
        } else {
            Err(p)
        }
    }

    /// Whether every size is within [`limits()`] (so that the tensor list and every plan are
    /// bounded).
    pub fn within_limits(&self) -> bool {
        self.out_of_bounds().is_empty()
    }

    /// Every inconsistency of the configuration, or none. Sizes out of [`limits()`] are
    /// reported alone (the other checks would compute with them).
    pub fn problems(&self) -> Vec<String> {
        let bounds = self.out_of_bounds();
        if !bounds.is_empty() {
            return bounds;
        }
        let mut p = Vec::new();
        if self.format_version != FORMAT_VERSION {
            p.push(format!(
                "config format_version {} is not the {FORMAT_VERSION} this engine reads",
                self.format_version
            ));
        }
        if self.motion.is_none() && self.policy.is_none() {
            p.push("config has neither `motion` nor `policy`".into());
        }
        if let Some(m) = &self.motion {
            if self.joint_order.len() != m.joints {
                p.push(format!(
                    "joint_order names {} joints, motion.joints is {}",
                    self.joint_order.len(),
                    m.joints
                ));
            }
            if let Some(path) = &m.path {
                if path.latent_dim >= m.latent_dim {
                    p.push(format!(
                        "motion.path.latent_dim {} leaves no pose features of latent_dim {}",
                        path.latent_dim, m.latent_dim
                    ));
                }
            }
            let (width, pose) = (m.pose_width_name(), m.pose_dim());
            for (name, e) in [
                ("motion.encoder", &m.encoder),
                ("motion.noisy_encoder", &m.noisy_encoder),
            ] {
                check_transformer(&mut p, &format!("{name}.transformer"), &e.transformer);
                if e.transformer.d_model != pose {
                    p.push(format!(
                        "{name}: d_model {} differs from {width}",
                        e.transformer.d_model
                    ));
                }
                if m.window >> e.down_blocks != m.latent_tokens
                    || m.window % (1 << e.down_blocks) != 0
                {
                    p.push(format!(
                        "{name}: {} down blocks take {} frames to {}, not latent_tokens {}",
                        e.down_blocks,
                        m.window,
                        m.window as f64 / (1u64 << e.down_blocks) as f64,
                        m.latent_tokens
                    ));
                }
            }
            check_transformer(&mut p, "motion.decoder.transformer", &m.decoder.transformer);
            if m.decoder.transformer.d_model != pose {
                p.push(format!(
                    "motion.decoder: d_model {} differs from {width}",
                    m.decoder.transformer.d_model
                ));
            }
            if m.latent_tokens << m.decoder.up_blocks != m.window {
                p.push(format!(
                    "motion.decoder: {} up blocks take {} tokens to {} frames, not window {}",
                    m.decoder.up_blocks,
                    m.latent_tokens,
                    m.latent_tokens << m.decoder.up_blocks,
                    m.window
                ));
            }
            let s = &m.scene_encoder;
            if s.channels.is_empty() || s.grid.contains(&0) {
                p.push("motion.scene_encoder: needs ≥ 1 conv layer and a non-empty grid".into());
            }
            check_transformer(
                &mut p,
                "motion.denoiser.transformer",
                &m.denoiser.transformer,
            );
            let d = &m.diffusion;
            if d.beta_schedule.get().is_none() {
                p.push(format!(
                    "motion.diffusion.beta_schedule {:?}: the engine computes {}",
                    d.beta_schedule.name(),
                    BetaSchedule::expected()
                ));
            }
            if d.prediction.get().is_none() {
                p.push(format!(
                    "motion.diffusion.prediction {:?}: the engine runs x0-prediction",
                    d.prediction.name()
                ));
            }
            if d.clip_x0 {
                p.push("motion.diffusion.clip_x0 is true: the engine does not clip".into());
            }
            if d.start.get().is_none() {
                p.push(format!(
                    "motion.diffusion.start {:?}: noisy_latent or pure_noise",
                    d.start.name()
                ));
            }
            if d.inference_timesteps.is_empty() {
                p.push("motion.diffusion.inference_timesteps is empty".into());
            }
            if d.inference_timesteps.windows(2).any(|w| w[1] >= w[0]) {
                p.push(format!(
                    "motion.diffusion.inference_timesteps {:?} are not decreasing",
                    d.inference_timesteps
                ));
            }
            if let Some(t) = d.inference_timesteps.iter().find(|&&t| t >= d.train_steps) {
                p.push(format!(
                    "motion.diffusion.inference_timesteps holds {t} ≥ train_steps {}",
                    d.train_steps
                ));
            }
        }
        if let Some(pc) = &self.policy {
            if pc.token_mlp.is_empty()
                || pc.hidden.is_empty()
                || pc.euler_steps == 0
                || pc.y_len() == 0
            {
                p.push("policy: token_mlp, hidden, euler_steps and horizon × controls must be non-empty".into());
            }
            if let Some(m) = &self.motion {
                p.extend(pc.motion_problems(m));
            }
        }
        p
    }
}
