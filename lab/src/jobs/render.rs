//! Pictures of one window of the user's files: its truth (grey), the observation under a
//! protocol (blue) and the prediction (red), as a PNG strip and a GIF: [`RenderJob::run`],
//! behind `humanflow render`.

use std::path::{Path, PathBuf};

use humanflow::motion::window::{build_observation, Frame, WINDOW};
use humanflow::tracking::TrackingMethod;

use crate::baselines::Baseline;
use crate::eval::{EvalClip, Method, WindowInput};
use crate::inputs::{self, bad, load_weights, weights_mean_pose};
use crate::protocol::Protocol;
use crate::provenance;
use crate::render::{panel, strip, write_gif, Scene};
use crate::report::Report;
use crate::Result;

/// What to draw; the fields are `render`'s flags.
#[derive(Debug, Clone)]
pub struct RenderJob {
    /// A folder of clips (with `clip`), or a motion file or folder of them.
    pub data: PathBuf,
    /// The clip, relative to `data`.
    pub clip: Option<String>,
    /// First frame (10 fps) of the 48-frame window.
    pub start: usize,
    /// `occ-l`, `occ-10` or `forecast`.
    pub protocol: String,
    /// Observed frames of the forecast protocol.
    pub observed: usize,
    /// Noise level.
    pub noise: f64,
    /// Seed of mask and noise.
    pub seed: u64,
    /// Engine weights (else a baseline is drawn).
    pub weights: Option<PathBuf>,
    /// Samples drawn from the model.
    pub samples: usize,
    /// Split file: the mean pose when no weights are given.
    pub split: PathBuf,
    /// Frame rate of joint arrays that store none.
    pub fps: f64,
    /// Output folder.
    pub output: PathBuf,
}

/// The window to draw and how it is corrupted.
struct Window<'a> {
    start: usize,
    protocol: Protocol,
    noise: f64,
    seed: u64,
    mean: &'a Frame,
}

impl RenderJob {
    /// Draw every file; `done` gets each one's line (the files written) as it is written.
    pub fn run(&self, report: &dyn Report, done: &mut dyn FnMut(&str)) -> Result<()> {
        let protocol = Protocol::checked(&self.protocol, self.observed, self.noise, self.samples)?;
        let map = humanflow::motion::skeleton::JointMap::bandai();
        let files = match &self.clip {
            Some(c) => vec![self.data.join(c)],
            None => humanflow::motion::input::find_motion_files(&self.data)?,
        };
        if files.is_empty() {
            return Err(bad(format!(
                "{}: no motion file found",
                self.data.display()
            )));
        }
        // The mean pose of the observation: the weights' (SPEC §1), else the split's.
        let wf = self
            .weights
            .as_deref()
            .map(|w| load_weights(w, report))
            .transpose()?;
        let mut model = match &wf {
            Some(wf) => Some(inputs::model_method(wf, self.samples, self.seed)?),
            None => None,
        };
        let mean: Frame = match self.weights.as_deref().zip(wf.as_ref()) {
            Some((w, wf)) => weights_mean_pose(wf, w)?,
            None => crate::split::Split::load(&self.split)?.1,
        };
        let weights_tag = self
            .weights
            .as_deref()
            .and_then(provenance::sha256_file)
            .map_or("baseline".to_string(), |h| format!("w{}", &h[..8]));
        inputs::for_each_file(&files, "drawn", report, |f| {
            let label = inputs::output_label(&self.data, f);
            let m = humanflow::motion::input::load_motion(f, &map, self.fps)?;
            let window = Window {
                start: self.start,
                protocol,
                noise: self.noise,
                seed: self.seed,
                mean: &mean,
            };
            let line = draw(
                &EvalClip::from_input(m),
                &label,
                window,
                model.as_mut(),
                &weights_tag,
                &self.output,
            )?;
            done(&line);
            Ok(())
        })
    }
}

fn draw(
    c: &EvalClip,
    label: &str,
    w: Window,
    model: Option<&mut TrackingMethod>,
    weights_tag: &str,
    output: &Path,
) -> Result<String> {
    let Window {
        start,
        protocol,
        noise,
        seed,
        mean,
    } = w;
    if start + WINDOW > c.frames() {
        return Err(bad(format!(
            "{}: {} frames at 10 fps, no 48-frame window starts at {start}",
            c.file(),
            c.frames()
        )));
    }
    if !c.complete(start..start + WINDOW) {
        return Err(bad(format!(
            "{}: the file leaves joints unobserved in frames {start}..{}, so there is no ground truth to draw the protocol against",
            c.file(),
            start + WINDOW
        )));
    }
    let (clean, noisy) = c.clean_and_noisy(noise, seed)?;
    let (gt, obs) = (&clean[start..start + WINDOW], &noisy[start..start + WINDOW]);
    let (visible, t_obs) = protocol.visibility(WINDOW, seed);
    let observation = build_observation(obs, &visible, t_obs, mean)?;
    let with_model = model.is_some();
    let predicted: Vec<Vec<Frame>> = if let Some(m) = model {
        m.predict(&WindowInput {
            observed: obs,
            visible: &visible,
            t_obs,
            observation: &observation,
            scene: None,
        })?
    } else {
        // Tracking: linear interpolation; forecasting: constant velocity (per-joint linear
        // extrapolation over 24 frames flies apart).
        let b = if t_obs < WINDOW {
            Baseline::ConstantVelocity
        } else {
            Baseline::Linear
        };
        vec![b.predict(obs, &visible, t_obs, &observation.transform, mean)]
    };
    let tr = &observation.transform;
    let canon = |f: &Frame| tr.frame_to_canonical(f);
    let frame_panel = |k: usize| {
        let truth = canon(&gt[k]);
        let o = canon(&obs[k]);
        let vis = observation.visible[k];
        let preds: Vec<Frame> = predicted.iter().map(|p| canon(&p[k])).collect();
        let scene = Scene {
            truth: Some(&truth),
            observed: Some((&o, &vis)),
            predicted: &preds,
            points: &[],
        };
        let label = format!("t={}{}", k, if k >= t_obs { "*" } else { "" });
        panel(&scene, [truth[0][0], truth[0][1]], &label)
    };
    std::fs::create_dir_all(output).map_err(|e| bad(format!("{}: {e}", output.display())))?;
    let stem = format!(
        "{label}_{start}_{}_noise{noise}_seed{seed}_{weights_tag}",
        protocol.tag()
    );
    let keys: Vec<usize> = (0..WINDOW)
        .step_by(8)
        .chain(std::iter::once(WINDOW - 1))
        .collect();
    let png = output.join(format!("{stem}.png"));
    strip(&keys.iter().map(|&k| frame_panel(k)).collect::<Vec<_>>())
        .save(&png)
        .map_err(|e| bad(format!("{}: {e}", png.display())))?;
    let gif = output.join(format!("{stem}.gif"));
    write_gif(&gif, (0..WINDOW).map(frame_panel).collect(), 10)
        .map_err(|e| bad(format!("{}: {e}", gif.display())))?;
    Ok(format!(
        "wrote {} and {} ({}; grey truth, blue observed, red {})",
        png.display(),
        gif.display(),
        protocol.name(),
        if with_model {
            "model samples"
        } else if t_obs < WINDOW {
            "constant-velocity baseline"
        } else {
            "linear baseline"
        }
    ))
}
