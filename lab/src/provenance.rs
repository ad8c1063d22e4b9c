//! What produced a result: the digests of weights and data files, the engine and the command
//! line, recorded in every JSON a job writes; and the check that a policy flies on the motion
//! model it was trained on.

use std::path::Path;

use sha2::{Digest, Sha256};

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// SHA-256 of a file's bytes, hex.
pub fn sha256_file(path: &Path) -> Option<String> {
    std::fs::read(path).ok().map(|b| hex(&Sha256::digest(&b)))
}

/// SHA-256 of bytes, hex.
pub fn sha256_bytes(bytes: &[u8]) -> String {
    hex(&Sha256::digest(bytes))
}

/// SHA-256 of a file's content, hex: of the decompressed bytes for a `.gz` file, so that a
/// weights file and its gzipped copy have the same digest.
pub fn sha256_content(path: &Path) -> Option<String> {
    humanflow::io::read_file(path)
        .ok()
        .map(|b| hex(&Sha256::digest(&b)))
}

/// The entries of the config's `motion` section that shape those modules.
const LATENT_INPUT_CONFIG: [&str; 7] = [
    "joints",
    "window",
    "latent_dim",
    "latent_tokens",
    "noisy_encoder",
    "scene_encoder",
    "path",
];

/// SHA-256 of what a policy reads from a motion model: the config entries, names, shapes and
/// values of E_B (with its path), E_S and the mean pose, hex. Two motion files with the same
/// digest give a policy the same latents, whatever their denoisers and decoders, so a policy
/// trained on one flies on the other (a fine-tune with `train.py --freeze` keeps it).
/// `None` for a file without a motion section.
pub fn latent_inputs_sha256(w: &humanflow::weights::Weights) -> Option<String> {
    let cfg: serde_json::Value = serde_json::from_str(w.metadata("config")?).ok()?;
    let motion = cfg.get("motion")?.as_object()?;
    let picked: serde_json::Map<String, serde_json::Value> = LATENT_INPUT_CONFIG
        .iter()
        .filter_map(|k| Some((k.to_string(), motion.get(*k)?.clone())))
        .collect();
    let mut h = Sha256::new();
    let head = serde_json::json!({ "joint_order": cfg.get("joint_order"), "motion": picked });
    h.update(head.to_string().as_bytes());
    // The tensors that make the latents a policy reads (the manifest's latent inputs): z_noisy
    // (E_B and its path), z_S (E_S), and the mean pose that fills unobserved joints of E_B's
    // input (SPEC §1).
    let manifest = w.manifest().motion.as_ref()?;
    let mut names: Vec<String> = manifest
        .latent_inputs()
        .into_iter()
        .map(|t| t.name.clone())
        .collect();
    names.sort();
    for name in names {
        let t = w.tensor(&name)?;
        h.update((name.len() as u64).to_le_bytes());
        h.update(name.as_bytes());
        h.update((t.shape.len() as u64).to_le_bytes());
        for d in &t.shape {
            h.update((*d as u64).to_le_bytes());
        }
        for v in &t.data {
            h.update(v.to_le_bytes());
        }
    }
    Some(hex(&h.finalize()))
}

/// A motion-weights file's digests (of the file, of its content and of its latent inputs),
/// read once per command, to check policies against with [`check_policy_motion_record`].
pub struct MotionDigests<'a> {
    path: &'a Path,
    file: Option<String>,
    content: Option<String>,
    latent_inputs: Option<String>,
}

impl<'a> MotionDigests<'a> {
    /// Digest `path`, whose weights `weights` are.
    pub fn of(path: &'a Path, weights: &humanflow::weights::Weights) -> Self {
        MotionDigests {
            path,
            file: sha256_file(path),
            content: sha256_content(path),
            latent_inputs: latent_inputs_sha256(weights),
        }
    }

    /// SHA-256 of the file.
    pub fn file(&self) -> Option<&str> {
        self.file.as_deref()
    }

    /// SHA-256 of the file's content (decompressed).
    pub fn content(&self) -> Option<&str> {
        self.content.as_deref()
    }

    /// [`latent_inputs_sha256`] of its weights.
    pub fn latent_inputs(&self) -> Option<&str> {
        self.latent_inputs.as_deref()
    }
}

/// Content, file and latent-input digests of a policy's record, in that order.
type RecordDigests = (Option<String>, Option<String>, Option<String>);

/// The motion model a policy file says it was trained on: the digests its training record
/// gives under `data.motion_weights` (written by `tools/train/train_policy.py` from the
/// manifests of `make-policy-data`), content first. `None` where the record has none (no
/// record, another trainer, or data from before the manifests named it).
fn policy_motion_digests(policy: &humanflow::weights::Weights) -> Option<RecordDigests> {
    let training: serde_json::Value = serde_json::from_str(policy.training()?).ok()?;
    let m = training.get("data")?.get("motion_weights")?;
    let get = |k: &str| m.get(k).and_then(|v| v.as_str()).map(str::to_string);
    let (content, file) = (get("content_sha256"), get("sha256"));
    (content.is_some() || file.is_some()).then_some((content, file, get("latent_inputs_sha256")))
}

/// Refuse to fly `policy` (read from `policy_path`) on the motion model `motion` when the
/// policy's training record names another one: the latents of two motion models of the same
/// shapes differ, and the shape check (`PolicyConfig::motion_problems`) cannot see it. Where the
/// record names none, say so on stderr and go on.
pub fn check_policy_motion_record(
    policy: &humanflow::weights::Weights,
    policy_path: &Path,
    motion: &MotionDigests,
    report: &dyn crate::report::Report,
) -> Result<(), String> {
    let Some((content, file, latent_inputs)) = policy_motion_digests(policy) else {
        report.say(&format!(
            "note: {} does not say which motion weights its training data came from, so it is not \
             checked against {} beyond the latents' shapes",
            policy_path.display(),
            motion.path.display()
        ));
        return Ok(());
    };
    if file.is_some() && file == motion.file {
        return Ok(());
    }
    match (&content, &motion.content) {
        (Some(a), Some(b)) if a == b => return Ok(()),
        _ if latent_inputs.is_some() && latent_inputs == motion.latent_inputs => {
            // Another motion model whose E_B, E_S and mean pose are the policy's: the policy
            // reads the same latents (the experts of its data planned on the other's futures).
            report.say(&format!(
                "note: {} was trained on data of other motion weights than {}, with the same \
                 latent inputs (E_B, E_S and the mean pose), so it reads the same latents",
                policy_path.display(),
                motion.path.display()
            ));
            return Ok(());
        }
        (Some(_), Some(_)) => {}
        _ => {
            // Only the file digest is recorded: another file may hold the same weights (say,
            // decompressed), so say so and go on.
            report.say(&format!(
                "warning: {} was trained on data of the motion weights file with SHA-256 {}, and {} \
                 is another file; its content cannot be compared (the record has no content digest)",
                policy_path.display(),
                file.as_deref().unwrap_or("?"),
                motion.path.display()
            ));
            return Ok(());
        }
    }
    let short = |d: &Option<String>| {
        d.as_deref()
            .map_or("?".to_string(), |d| d[..d.len().min(12)].to_string())
    };
    Err(format!(
        "{} was trained on the latents of the motion weights with SHA-256 {} (content) / {} (file), \
         but {} is {} / {}: pass the motion weights it was trained with (--weights), or train a \
         policy on these with make-policy-data",
        policy_path.display(),
        short(&content),
        short(&file),
        motion.path.display(),
        short(&motion.content),
        short(&motion.file),
    ))
}

/// Path, SHA-256 (of the file and of its content), latent-input digest, config digest and
/// training record of a weights file.
pub fn weights(path: &Path) -> serde_json::Value {
    let (config_digest, latent_inputs, training) = match humanflow::weights::Weights::load(path) {
        Ok(w) => (
            w.metadata("config")
                .map(|c| hex(&Sha256::digest(c.as_bytes()))[..16].to_string()),
            latent_inputs_sha256(&w),
            w.training()
                .and_then(|t| serde_json::from_str::<serde_json::Value>(t).ok()),
        ),
        Err(_) => (None, None, None),
    };
    serde_json::json!({
        "path": path.display().to_string(),
        "sha256": sha256_file(path),
        "content_sha256": sha256_content(path),
        "latent_inputs_sha256": latent_inputs,
        "config_digest": config_digest,
        "training": training,
    })
}

/// Crate version and adapter.
pub fn engine(gpu: &humanflow::Gpu) -> serde_json::Value {
    serde_json::json!({
        "version": env!("CARGO_PKG_VERSION"),
        "adapter": gpu.adapter_name(),
    })
}

/// The command line.
pub fn command() -> Vec<String> {
    std::env::args().collect()
}

/// Where the following came from when a flag gives it.
pub const FOLLOW_OF_FLAGS: &str = "--follow-prior / --follow-sigma";

/// The following of `--follow-prior` / `--follow-sigma`, each defaulting to the weights file's
/// own (`motion.follow`, else [`humanflow::motion::follow::Follow::default`]), and where it came
/// from (recorded with the result).
pub fn follow_setting(
    prior: Option<f64>,
    sigma: Option<f64>,
    cfg: &humanflow::weights::config::MotionConfig,
) -> (humanflow::motion::follow::Follow, &'static str) {
    (
        cfg.follow_default().with_given(prior, sigma),
        follow_source(prior.is_some() || sigma.is_some(), cfg),
    )
}

/// Where a job's following came from, as its result records it: the flags where one was
/// given, else the weights file's `motion.follow`, else the engine's default.
pub fn follow_source(
    flags_given: bool,
    cfg: &humanflow::weights::config::MotionConfig,
) -> &'static str {
    match (flags_given, cfg.follow.is_some()) {
        (true, _) => FOLLOW_OF_FLAGS,
        (false, true) => "the weights file (motion.follow)",
        (false, false) => "the engine's default (the weights file has no motion.follow)",
    }
}
